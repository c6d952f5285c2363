"""Reference values for problem sets: computed by two independent methods, and stored marked
``verified`` only where both reproduce the value.

A pyramid optimum is solved by ``qp-clarabel`` (interior point) and ``dual-active-set`` (the exact
KKT point of an active-set method); the exact-cone optimum by ``socp-clarabel`` and ``socp-scs``
(ADMM). Both must agree on the status and, for an optimum, on ||f|| to ``VERIFY_RTOL``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from graspbench.methods import Status, get_method
from graspbench.problems import GraspProblem, build_formulation, problem_to_dict
from graspbench.problems.owned import OwnershipError, write_atomic
from graspbench.problems.sets import FORMAT, MANIFEST_NAME, ProblemSet, validate_manifest

# Two solvers at their high-accuracy presets agree on ||f|| to about 1e-8 on these problems; 1e-5
# leaves room for SCS's first-order accuracy without accepting a different optimum.
VERIFY_RTOL = 1e-5
SOLVERS = {"exact": ("socp-clarabel", "socp-scs"), "pyramid": ("qp-clarabel", "dual-active-set")}
# The second pyramid solver where dual-active-set cannot express the problem (soft contacts, bounds,
# torque rows: issue 22): DAQP, another dual active set, through its own API.
FALLBACK = {"dual-active-set": "qp-daqp"}


def solvers(problem: GraspProblem, cone: str) -> tuple[str, str]:
    """The two solvers whose agreement verifies a reference of ``cone`` on ``problem``."""
    from graspbench.methods.base import unsupported_features

    pair = SOLVERS["exact" if cone == "exact" else "pyramid"]
    return tuple(  # type: ignore[return-value]
        FALLBACK.get(name, name) if unsupported_features(get_method(name), problem) else name for name in pair
    )


def solve_reference(problem: GraspProblem, cone: str, faces: int | None, method: str) -> tuple[str, float | None]:
    """(status, ||f|| or None) of one method at its high-accuracy preset."""
    cls = get_method(method)
    options = cls.resolve_options({"accuracy": "high"} if "accuracy" in cls.options else {})
    formulation = build_formulation(problem, faces or 3, "outer" if cone == "exact" else cone)
    try:
        result = cls().solve(formulation, options)
    except Exception as err:  # a solver failure is a missing reference, not a crash of the writer
        return f"error: {type(err).__name__}: {err}", None
    if result.status is Status.OPTIMAL and result.forces is not None:
        return "optimal", problem.grasp.objective(result.forces)  # ||W f||: ||f|| for point contacts
    return str(result.status), None


def agree(a: tuple[str, float | None], b: tuple[str, float | None], rtol: float = VERIFY_RTOL) -> bool:
    if a[0] != b[0] or a[0] not in ("optimal", "infeasible"):
        return False
    if a[0] == "infeasible":
        return True
    return abs(a[1] - b[1]) <= rtol * max(1.0, abs(a[1]))


def computed_reference(problem: GraspProblem, file: str, cone: str, faces: int | None = None) -> dict[str, Any] | None:
    """A reference entry for the manifest: verified where both solvers agree, else None (nothing
    is stored that this machine cannot reproduce)."""
    first, second = solvers(problem, cone)
    a = solve_reference(problem, cone, faces, first)
    b = solve_reference(problem, cone, faces, second)
    if not agree(a, b):
        return None
    entry: dict[str, Any] = {"problem": file, "cone": cone}
    if cone != "exact":
        entry["faces"] = faces
    entry.update(
        {
            "status": a[0],
            "objective": a[1],
            "mark": "verified",
            "source": f"computed here: {first}, reproduced by {second} (rtol {VERIFY_RTOL:g})",
        }
    )
    return entry


def check_reference(problem: GraspProblem, ref: Mapping[str, Any], rtol: float) -> tuple[bool, str]:
    """Does this machine reproduce a stored reference? (reproduced, what was found)."""
    cone = ref["cone"]
    first, second = solvers(problem, cone)
    found = [solve_reference(problem, cone, ref.get("faces"), name) for name in (first, second)]
    stored = (ref["status"], ref["objective"])
    ok = all(agree(stored, value, rtol) for value in found)
    text = "; ".join(
        f"{name}: {status}" + (f" {objective:.10g}" if objective is not None else "")
        for name, (status, objective) in zip((first, second), found, strict=True)
    )
    return ok, text


def write_set(
    folder: Path,
    fields: Mapping[str, str],
    problems: list[tuple[str, GraspProblem]],
    references: list[dict[str, Any]],
) -> Path:
    """Write the problem files (compact JSON) and the manifest, validated before anything is written.
    The folder's set manifest is the marker of what an earlier ``make-set`` wrote: only its files are
    replaced or removed, and any other file this would overwrite is an ``OwnershipError``."""
    manifest = {
        "format": FORMAT,
        **fields,
        "problems": [file for file, _ in problems],
        "references": references,
    }
    validate_manifest(json.loads(json.dumps(manifest)), str(folder / MANIFEST_NAME))
    planned = [file for file, _ in problems] + [MANIFEST_NAME]
    before = _written_before(folder)
    for name in planned:
        if (folder / name).exists() and name not in before:
            raise OwnershipError(
                f"{folder / name}: exists and is not a file of the set make-set wrote there; "
                "refusing to replace it (move it away or choose another --out)"
            )
    folder.mkdir(parents=True, exist_ok=True)
    for old in before - set(planned):  # an earlier make-set's problems this one no longer has
        (folder / old).unlink(missing_ok=True)
    for file, problem in problems:
        text = json.dumps(problem_to_dict(problem), separators=(",", ":"), allow_nan=False)
        write_atomic(folder / file, text + "\n")
    write_atomic(folder / MANIFEST_NAME, json.dumps(manifest, indent=1, allow_nan=False) + "\n")
    return folder


def _written_before(folder: Path) -> set[str]:
    """The files a set manifest in ``folder`` names (and the manifest): none where there is no set."""
    try:
        manifest = json.loads((folder / MANIFEST_NAME).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return set()
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        return set()
    if not isinstance(manifest.get("problems"), list):
        return set()
    files = {f for f in manifest["problems"] if isinstance(f, str) and f and "/" not in f and f not in (".", "..")}
    return files | {MANIFEST_NAME}


def verify_set(problem_set: ProblemSet, rtol: float = VERIFY_RTOL) -> list[dict[str, Any]]:
    """Re-solve every stored reference: one row per reference with the stored mark and whether
    this machine reproduces it."""
    by_file = {file: p for case in problem_set.cases for file, p in zip(case.files, case.problems, strict=True)}
    rows = []
    for ref in problem_set.references():
        ok, found = check_reference(by_file[ref["problem"]], ref, rtol)
        rows.append({**ref, "reproduced": ok, "found": found})
    return rows


__all__ = ["VERIFY_RTOL", "agree", "check_reference", "computed_reference", "verify_set", "write_set"]
