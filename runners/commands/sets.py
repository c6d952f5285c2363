"""``graspbench make-set`` (write a committed problem set) and ``graspbench check-set`` (validate a
set folder, optionally re-solving its stored references).

    graspbench make-set paper-published [--out DIR]
    graspbench make-set physics --assets WHEEL|DIR [--episodes E] [--seed S] [--out DIR] [--check]
    graspbench check-set DIR|NAME [--verify] [--json]
"""

from __future__ import annotations

import argparse
import json
import zipfile
from pathlib import Path
from typing import Any

from graspbench.problems.paper import PAPER_FACES, PAPER_RESULTS, paper_example
from graspbench.problems.sets import SETS_DIR, find_set

from ..errors import UsageError
from ..set_refs import computed_reference, solve_reference, verify_set, write_set

PAPER_CITATION = "Cornella, Suarez, Carloni and Melchiorri (2006), 'Grasping force optimization using dual methods'"


def add_parser(sub: Any) -> None:
    p = sub.add_parser("make-set", help="generate a problem set folder (problem files + manifest)")
    p.add_argument("which", choices=["paper-published", "physics"], help="which set to generate")
    p.add_argument("--out", help="the parent folder of the set folders (default problems/sets)")
    p.add_argument("--assets", help="physics: the gymnasium-robotics wheel (.whl) or its unpacked folder")
    p.add_argument("--episodes", type=int, default=6, help="physics: seeded closing episodes per scene (default 6)")
    p.add_argument("--seed", type=int, default=0, help="physics: the base seed (default 0)")
    p.add_argument(
        "--check",
        action="store_true",
        help="physics: regenerate into a temporary folder and compare with the sets in --out (exit 1 if they differ)",
    )
    p.set_defaults(handler=run_make)

    c = sub.add_parser("check-set", help="validate a problem set folder; --verify re-solves its stored references")
    c.add_argument("set", metavar="DIR|NAME", help="a set folder or a committed set's name")
    c.add_argument("--verify", action="store_true", help="re-solve every stored reference and compare")
    c.add_argument("--json", action="store_true", help="print the verification rows as JSON")
    c.set_defaults(handler=run_check)


def _usage(message: str) -> Exception:

    return UsageError(message)


def _printed_tolerance(value: float) -> float:
    """Half a unit in the last printed digit of a published number (the paper prints 4 decimals)."""
    text = repr(value)
    decimals = len(text.split(".")[1]) if "." in text else 0
    return 0.5 * 10.0**-decimals


def _paper_dual_norm(problem: Any) -> float:
    import numpy as np
    from graspbench.methods import get_method
    from graspbench.problems import build_formulation
    from graspbench.problems.paper import PAPER_EPS, PAPER_STEP

    cls = get_method("paper-dual")
    options = cls.resolve_options({"alpha": PAPER_STEP, "eps": PAPER_EPS})
    return float(np.linalg.norm(cls().solve(build_formulation(problem, PAPER_FACES, "outer"), options).forces))


def paper_published_set(out: Path) -> Path:
    """The paper's Examples 1 and 2 with the objectives the paper prints (outer pyramid, m = 12), each
    marked verified or disputed against the optimum reproduced here, beside our own references."""
    problems, references = [], []
    for number in (1, 2):
        problem = paper_example(number)
        file = f"paper-example-{number}.json"
        problem = type(problem).create(
            problem.grasp, problem.wrench, problem.name, {"expected": "feasible", "case": problem.name}
        )
        problems.append((file, problem))
        published = float(PAPER_RESULTS[number]["objective"])
        ours = [solve_reference(problem, "outer", PAPER_FACES, m) for m in ("qp-clarabel", "dual-active-set")]
        tolerance = _printed_tolerance(published)
        reproduced = all(s == "optimal" and abs(v - published) <= tolerance for s, v in ours)
        found = ", ".join(f"{v:.6f}" for _, v in ours)
        iterate = _paper_dual_norm(problem)
        references.append(
            {
                "problem": file,
                "cone": "outer",
                "faces": PAPER_FACES,
                "status": "optimal",
                "objective": published,
                "mark": "verified" if reproduced else "disputed",
                "source": f"published: the paper's Example {number} (||f|| of its dual iteration, eps 1e-4)",
                "note": (
                    f"the pyramid optimum reproduced here is {found} (qp-clarabel, dual-active-set); the paper's "
                    f"own iteration (paper-dual, alpha 0.7, eps 1e-4) stops at ||f|| = {iterate:.6f}: "
                    + ("the printed value is the optimum" if reproduced else "the printed value is not the optimum")
                ),
            }
        )
        for cone, faces in (("outer", PAPER_FACES), ("inner", PAPER_FACES), ("exact", None)):
            entry = computed_reference(problem, file, cone, faces)
            if entry is not None:
                references.append(entry)
    fields = {
        "name": "paper-published",
        "description": "The paper's Examples 1 and 2: its printed optima (disputed) beside the optima reproduced here",
        "source": "problems/paper.py: the contacts of the paper's Fig. 3, wrenches of Examples 1 and 2",
        "citation": PAPER_CITATION,
        "licence": "MIT (graspbench); the published numbers are quoted from the paper",
        "command": "graspbench make-set paper-published",
    }
    return write_set(out / "paper-published", fields, problems, references)


def run_make(args: argparse.Namespace) -> int:
    from graspbench.problems.owned import OwnershipError

    try:
        return _make(args)
    except OwnershipError as err:
        raise _usage(str(err)) from None
    except OSError as err:
        raise _usage(f"--out {args.out or SETS_DIR}: cannot write: {err.strerror or err}") from None


def _make(args: argparse.Namespace) -> int:
    out = Path(args.out) if args.out else SETS_DIR
    if args.which == "paper-published":
        print(paper_published_set(out))
        return 0
    if not args.assets:
        raise _usage("make-set physics needs --assets (the gymnasium-robotics wheel or its unpacked folder)")
    if args.episodes < 1:
        raise _usage(f"--episodes must be >= 1, got {args.episodes}")
    from graspbench.problems.physics import check_assets

    try:
        check_assets(Path(args.assets))
    except (FileNotFoundError, zipfile.BadZipFile) as err:
        raise _usage(f"--assets {args.assets}: {err}") from None
    try:
        import mujoco  # noqa: F401
    except ImportError as err:
        raise _usage(f"make-set physics needs mujoco (pip install 'graspbench[physics]'): {err}") from None
    from ..physics_sets import compare_sets, make_physics_sets

    if args.check:
        return _check_physics(args, out, compare_sets, make_physics_sets)
    try:
        folders = make_physics_sets(Path(args.assets), out, args.episodes, args.seed)
    except (FileNotFoundError, zipfile.BadZipFile, KeyError) as err:
        raise _usage(f"--assets {args.assets}: {err}") from None
    for folder in folders:
        print(folder)
    return 0


def _check_physics(args: argparse.Namespace, out: Path, compare: Any, make: Any) -> int:
    """Regenerate the physics sets into a temporary folder and compare them with those in ``out``."""
    import tempfile

    with tempfile.TemporaryDirectory() as scratch:
        try:
            folders = make(Path(args.assets), Path(scratch), args.episodes, args.seed)
        except (FileNotFoundError, zipfile.BadZipFile, KeyError) as err:
            raise _usage(f"--assets {args.assets}: {err}") from None
        failed = 0
        for folder in folders:
            if not (out / folder.name).is_dir():
                print(f"{folder.name}: no committed set in {out}")
                failed += 1
                continue
            differences = compare(out / folder.name, folder)
            failed += bool(differences)
            for line in differences[:10]:
                print(f"{folder.name}: {line}")
            more = f" ({len(differences) - 10} more)" if len(differences) > 10 else ""
            print(f"{folder.name}: {'reproduced' if not differences else f'{len(differences)} differences{more}'}")
    return 1 if failed else 0


def run_check(args: argparse.Namespace) -> int:
    problem_set = find_set(args.set)
    lo, hi = problem_set.contact_range()
    if not args.verify:
        print(
            f"{problem_set.name}: valid; {problem_set.problem_count} problems in {len(problem_set.cases)} cases, "
            f"n {lo}..{hi}, {len(problem_set.references())} stored references"
        )
        return 0
    rows = verify_set(problem_set)
    if args.json:
        print(json.dumps(rows, indent=1))
    bad = [r for r in rows if r["mark"] == "verified" and not r["reproduced"]]
    disputed = [r for r in rows if r["mark"] == "disputed"]
    if not args.json:
        for r in bad:
            print(f"NOT REPRODUCED (marked verified) {r['problem']} {r['cone']}: stored {r['objective']}; {r['found']}")
        for r in disputed:
            state = "reproduced" if r["reproduced"] else "not reproduced"
            print(f"disputed {r['problem']} {r['cone']}: stored {r['objective']}, {state}; {r['found']}")
        print(
            f"{problem_set.name}: {len(rows) - len(disputed) - len(bad)} verified references reproduced, "
            f"{len(bad)} not, {len(disputed)} disputed"
        )
    return 1 if bad else 0


__all__ = ["add_parser", "paper_published_set", "run_check", "run_make"]
