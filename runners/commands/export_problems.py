"""``graspbench export-problems``: a sweep's (or a set's) problems for the QP and conic benchmarks.

    graspbench export-problems --format qpbenchmark|cbf --out PATH [--config FILE] [--families F,G]
        [--set DIR|NAME ...] [--set-cases K] [--n 3,4] [--mu 0.5] [--problems-per-cell K] [--seed S]
        [--faces 4,8] [--pyramids outer,inner]

``qpbenchmark`` writes one Parquet problem list (a row per problem, face count and pyramid);
``cbf`` writes a folder of CBF files (one exact-cone SOCP per problem). Both also write
``index.json`` (beside the Parquet file, or in the folder): each exported name with its problem id,
family, case, contact count and the face count and pyramid where there is one.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
from pathlib import Path
from typing import Any

from graspbench.problems.exchange import exact_socp_cbf, is_own_qp_parquet, pyramid_qp, write_qp_parquet
from graspbench.problems.owned import OwnershipError, write_atomic
from graspbench.problems.sets import SetError

from ..errors import UsageError
from ..sweep import ConfigError, apply_overrides, expand_cases, load_config

OVERRIDES = ("families", "sets", "set_cases", "n", "mu", "problems_per_cell", "seed", "faces", "pyramids")
SAFE_NAME = re.compile(r"[^A-Za-z0-9._-]+")


def add_parser(sub: Any) -> None:
    p = sub.add_parser("export-problems", help="write a sweep's problems as qpbenchmark Parquet or CBF files")
    p.add_argument("--format", required=True, choices=["qpbenchmark", "cbf"], help="qpbenchmark (Parquet) or cbf")
    p.add_argument("--out", required=True, help="the Parquet file (qpbenchmark) or folder (cbf) to write")
    p.add_argument("--config", help="sweep file whose problems to export (default quick.toml)")
    p.add_argument("--families", help="comma-separated problem families")
    p.add_argument("--set", action="append", dest="sets", metavar="DIR|NAME", help="a problem set (repeatable)")
    p.add_argument("--set-cases", type=int, dest="set_cases", help="cases taken from each set (0: all)")
    p.add_argument("--n", help="comma-separated contact counts")
    p.add_argument("--mu", help="comma-separated friction coefficients")
    p.add_argument("--problems-per-cell", type=int, dest="problems_per_cell", help="problems per grid point")
    p.add_argument("--seed", type=int, help="generation seed")
    p.add_argument("--faces", help="comma-separated face counts m (qpbenchmark)")
    p.add_argument("--pyramids", help="outer, inner or both (qpbenchmark)")
    p.set_defaults(handler=run)


def _usage(message: str) -> Exception:

    return UsageError(message)


def _config(args: argparse.Namespace) -> dict[str, Any]:
    overrides = {key: getattr(args, key, None) for key in OVERRIDES}
    if overrides["sets"]:  # as in `graspbench run`: --set alone exports only the sets, in full
        overrides["families"] = [] if overrides["families"] is None else overrides["families"]
        overrides["set_cases"] = 0 if overrides["set_cases"] is None else overrides["set_cases"]
    elif overrides["families"] is not None:
        overrides["sets"] = []
    return apply_overrides(load_config(args.config), overrides)


def export_problems(config: dict[str, Any], fmt: str, out: Path) -> list[dict[str, Any]]:
    """Write the problems of a sweep configuration; returns the index rows. Nothing is replaced
    that an earlier export did not write (``OwnershipError``, before a file is written); each file
    is written whole or not at all, and a failed export removes the files it had added."""
    seen: set[str] = set()
    skipped: list[str] = []
    index: list[dict[str, Any]] = []
    outputs: dict[str, str] = {}  # CBF file name -> text
    qps: list[dict[str, Any]] = []
    for case in expand_cases(config):
        for problem, pid in zip(case.problems, case.ids, strict=True):
            if pid in seen:
                continue
            seen.add(pid)
            if problem.features:  # the formats hold point contacts only: never a wrong QP or SOCP
                skipped.append(problem.name)
                continue
            label = SAFE_NAME.sub("_", f"{problem.name}-{pid}")
            facts = {"problem_id": pid, "family": case.family, "case": case.name, "n": problem.n_contacts}
            if fmt == "cbf":
                outputs[f"{label}.cbf"] = exact_socp_cbf(problem, label)
                index.append({"name": label, "file": f"{label}.cbf", **facts})
                continue
            for faces in config["faces"]:
                for pyramid in config["pyramids"]:
                    qp = pyramid_qp(problem, faces, pyramid, label)
                    qps.append(qp)
                    index.append({"name": qp["name"], "faces": faces, "pyramid": pyramid, **facts})
    if skipped:
        print(
            f"export-problems: skipped {len(skipped)} problems with soft contacts, normal bounds or torque rows "
            f"(e.g. {skipped[0]}): the exchange formats hold point contacts only",
            file=sys.stderr,
        )
    if not index:
        raise UsageError("no point-contact problems to export (the exchange formats hold point contacts only)")
    index_path = out / "index.json" if fmt == "cbf" else out.with_suffix(".index.json")
    _check_owned(out, index_path, outputs, fmt)
    added: list[Path] = []
    try:
        if fmt == "cbf":
            out.mkdir(parents=True, exist_ok=True)
            for name, text in outputs.items():
                if not (out / name).exists():
                    added.append(out / name)
                write_atomic(out / name, text)
        else:
            out.parent.mkdir(parents=True, exist_ok=True)
            if not out.exists():
                added.append(out)
            _write_parquet(qps, out)
        write_atomic(index_path, json.dumps(index, indent=1) + "\n")
    except BaseException:
        for path in added:
            path.unlink(missing_ok=True)
        raise
    return index


def _write_parquet(qps: list[dict[str, Any]], out: Path) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}-", suffix=".tmp", dir=out.parent)
    os.close(fd)
    try:
        write_qp_parquet(qps, tmp)
        os.replace(tmp, out)
    finally:
        Path(tmp).unlink(missing_ok=True)


def _own_index(path: Path) -> list[dict[str, Any]] | None:
    """An index.json an export wrote (a list of rows naming problems), or None."""
    try:
        rows = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return None
    if isinstance(rows, list) and all(isinstance(r, dict) and "name" in r and "problem_id" in r for r in rows):
        return rows
    return None


def _check_owned(out: Path, index_path: Path, cbf_files: dict[str, str], fmt: str) -> None:
    def refuse(path: Path) -> None:
        raise OwnershipError(
            f"{path}: exists and was not written by graspbench export-problems; "
            "refusing to replace it (move it away or choose another --out)"
        )

    previous = _own_index(index_path) if index_path.exists() else []
    if previous is None or index_path.is_dir():
        refuse(index_path)
    if fmt == "qpbenchmark":
        if out.exists() and not is_own_qp_parquet(out):
            refuse(out)
        return
    owned = {str(row.get("file")) for row in previous or []}
    for name in cbf_files:
        if (out / name).exists() and name not in owned:
            refuse(out / name)


def run(args: argparse.Namespace) -> int:
    try:
        config = _config(args)
    except (ConfigError, SetError) as err:
        raise _usage(str(err)) from None
    out = Path(args.out)
    if args.format == "qpbenchmark":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise _usage("--format qpbenchmark needs pyarrow (pip install 'graspbench[parquet]')") from None
        if out.is_dir():
            raise _usage(f"{out} is a folder; give the Parquet file to write")
    elif out.exists() and not out.is_dir():
        raise _usage(f"{out} is a file; give a folder for the CBF files")
    try:
        index = export_problems(config, args.format, out)
    except OwnershipError as err:
        raise _usage(str(err)) from None
    except OSError as err:
        raise _usage(f"--out {out}: cannot write: {err.strerror or err}") from None
    problems = len({row["problem_id"] for row in index})
    print(f"{out}: {len(index)} {'QPs' if args.format == 'qpbenchmark' else 'CBF files'} from {problems} problems")
    return 0


__all__ = ["add_parser", "export_problems", "run"]
