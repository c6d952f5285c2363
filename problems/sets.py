"""Problem sets: a folder of problem files plus ``manifest.json`` (provenance and stored references).

The manifest (documented in the README, "Problem sets")::

    {"format": "graspbench-problem-set/1",
     "name": "shadow-hand",
     "description": "...", "source": "...", "citation": "...", "licence": "...",
     "command": "the command that generated the folder",
     "problems": ["file.json", ...],
     "references": [{"problem": "file.json", "cone": "exact" | "outer" | "inner", "faces": 12,
                     "status": "optimal" | "infeasible", "objective": 1.23 | null,
                     "mark": "verified" | "disputed", "source": "...", "note": "..."}]}

A problem's case is its ``metadata.case`` (else its file name); a case of several problems is a
trajectory, ordered by each problem's integer ``metadata.step``. Committed sets live in
``problems/sets/<name>/`` and are package data.
"""

from __future__ import annotations

import functools
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .io import _read_text, _unique_keys, loads_problem
from .model import GraspProblem, ProblemError, one_line

SETS_DIR = Path(__file__).resolve().parent / "sets"
MANIFEST_NAME = "manifest.json"
FORMAT = "graspbench-problem-set/1"
REQUIRED_KEYS = ("format", "name", "description", "source", "citation", "licence", "command", "problems")
OPTIONAL_KEYS = ("references", "assets")
# "assets": the file a physics set was simulated from, {"file": name, "sha256": hex digest, "mujoco": version}.
ASSET_KEYS = ("file", "sha256", "mujoco")
REFERENCE_KEYS = {"problem", "cone", "faces", "status", "objective", "mark", "source", "note"}
REFERENCE_REQUIRED = ("problem", "cone", "status", "objective", "mark", "source")
MARKS = ("verified", "disputed")
NAME_PATTERN = re.compile(r"^[a-z0-9][a-z0-9-]{0,63}$")
# One file name per problem in the folder itself: no paths, so a manifest cannot reach outside it.
FILE_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}\.json$")
MAX_SET_PROBLEMS = 10_000


class SetError(ProblemError):
    """A bad problem set; ``str(err)`` is one line naming the manifest (or file) and the field."""


@dataclass(frozen=True)
class SetCase:
    name: str
    problems: tuple[GraspProblem, ...]
    files: tuple[str, ...]
    trajectory: bool


@dataclass(frozen=True)
class ProblemSet:
    name: str
    path: Path
    manifest: dict[str, Any]
    cases: tuple[SetCase, ...]

    @property
    def problem_count(self) -> int:
        return sum(len(case.problems) for case in self.cases)

    def contact_range(self) -> tuple[int, int]:
        counts = [p.n_contacts for case in self.cases for p in case.problems]
        return min(counts), max(counts)

    def friction_range(self) -> tuple[float, float]:
        mus = [float(v) for case in self.cases for p in case.problems for v in p.grasp.mu]
        return min(mus), max(mus)

    def references(self) -> list[dict[str, Any]]:
        return list(self.manifest.get("references", []))


def _text(manifest: dict[str, Any], key: str, where: str) -> str:
    value = manifest[key]
    if not isinstance(value, str) or not value.strip():
        raise SetError(f"{where}: {key}", "must be a non-empty string")
    return value


def _check_reference(ref: Any, index: int, files: set[str], where: str) -> None:
    at = f"{where}: references[{index}]"
    if not isinstance(ref, dict):
        raise SetError(at, "must be an object")
    unknown = sorted(set(ref) - REFERENCE_KEYS)
    if unknown:
        raise SetError(f"{at}.{unknown[0]}", f"unknown field (allowed: {', '.join(sorted(REFERENCE_KEYS))})")
    for key in REFERENCE_REQUIRED:
        if key not in ref:
            raise SetError(f"{at}.{key}", "missing field")
    if ref["problem"] not in files:
        raise SetError(f"{at}.problem", f"{ref['problem']!r} is not one of the set's problems")
    cone = ref["cone"]
    if cone not in ("exact", "outer", "inner"):
        raise SetError(f"{at}.cone", f"must be exact, outer or inner, got {cone!r}")
    faces = ref.get("faces")
    if cone == "exact":
        if faces is not None:
            raise SetError(f"{at}.faces", "is only for pyramids (cone outer or inner)")
    elif isinstance(faces, bool) or not isinstance(faces, int) or not 3 <= faces <= 4096:
        raise SetError(f"{at}.faces", "a pyramid reference needs an integer face count in [3, 4096]")
    status, objective = ref["status"], ref["objective"]
    if status == "optimal":
        if isinstance(objective, bool) or not isinstance(objective, (int, float)) or not math.isfinite(objective):
            raise SetError(f"{at}.objective", "an optimal reference needs the minimum ||f|| as a finite number")
        if objective < 0:
            raise SetError(f"{at}.objective", f"a norm cannot be negative, got {objective!r}")
    elif status == "infeasible":
        if objective is not None:
            raise SetError(f"{at}.objective", "an infeasible reference has objective null")
    else:
        raise SetError(f"{at}.status", f"must be optimal or infeasible, got {status!r}")
    if ref["mark"] not in MARKS:
        raise SetError(f"{at}.mark", f"must be verified or disputed, got {ref['mark']!r}")
    for key in ("source", "note"):
        if key in ref and (not isinstance(ref[key], str) or not ref[key].strip()):
            raise SetError(f"{at}.{key}", "must be a non-empty string")


def validate_manifest(manifest: Any, where: str = MANIFEST_NAME) -> dict[str, Any]:
    """Check a decoded manifest (not the problem files); raises :class:`SetError` naming the field."""
    if not isinstance(manifest, dict):
        raise SetError(where, "the manifest must be a JSON object")
    unknown = sorted(set(manifest) - set(REQUIRED_KEYS) - set(OPTIONAL_KEYS))
    if unknown:
        known = ", ".join((*REQUIRED_KEYS, *OPTIONAL_KEYS))
        raise SetError(f"{where}: {unknown[0]}", f"unknown field (allowed: {known})")
    for key in REQUIRED_KEYS:
        if key not in manifest:
            raise SetError(f"{where}: {key}", "missing field")
    if manifest["format"] != FORMAT:
        raise SetError(f"{where}: format", f"must be {FORMAT!r}, got {manifest['format']!r}")
    for key in ("description", "source", "citation", "licence", "command"):
        _text(manifest, key, where)
    assets = manifest.get("assets", {})
    if not isinstance(assets, dict) or set(assets) - set(ASSET_KEYS):
        raise SetError(f"{where}: assets", f"must be an object with the fields {', '.join(ASSET_KEYS)}")
    for key, value in assets.items():
        if not isinstance(value, str) or not value:
            raise SetError(f"{where}: assets.{key}", "must be a non-empty string")
    name = _text(manifest, "name", where)
    if not NAME_PATTERN.match(name):
        raise SetError(f"{where}: name", f"must be lower-case letters, digits and '-' (at most 64), got {name!r}")
    from .families import FAMILIES  # a set is listed and reported beside the generated families

    if name in FAMILIES:
        raise SetError(f"{where}: name", f"{name!r} is a generated family's name; choose another")
    files = manifest["problems"]
    if not isinstance(files, list) or not files:
        raise SetError(f"{where}: problems", "must be a non-empty list of file names")
    if len(files) > MAX_SET_PROBLEMS:
        raise SetError(f"{where}: problems", f"at most {MAX_SET_PROBLEMS} problems, got {len(files)}")
    for i, file in enumerate(files):
        if not isinstance(file, str) or not FILE_PATTERN.match(file):
            raise SetError(f"{where}: problems[{i}]", f"must be a .json file name in the set's folder, got {file!r}")
    if len(set(files)) != len(files):
        duplicate = next(f for f in files if files.count(f) > 1)
        raise SetError(f"{where}: problems", f"{duplicate!r} is listed twice")
    references = manifest.get("references", [])
    if not isinstance(references, list):
        raise SetError(f"{where}: references", "must be a list")
    for i, ref in enumerate(references):
        _check_reference(ref, i, set(files), where)
    return manifest


def _group_cases(loaded: list[tuple[str, GraspProblem]], where: str) -> tuple[SetCase, ...]:
    groups: dict[str, list[tuple[str, GraspProblem]]] = {}
    for file, problem in loaded:
        case = problem.metadata.get("case", Path(file).stem)
        if not isinstance(case, str) or not case:
            raise SetError(f"{where}/{file}: metadata.case", "must be a non-empty string")
        case = one_line(case)  # printable and storable (no lone surrogate, no control byte)
        groups.setdefault(case, []).append((file, problem))
    cases = []
    for case, members in groups.items():
        if len(members) > 1:
            steps = [p.metadata.get("step") for _, p in members]
            if any(isinstance(s, bool) or not isinstance(s, int) for s in steps) or len(set(steps)) != len(steps):
                file = members[0][0]
                raise SetError(
                    f"{where}/{file}: metadata.step",
                    f"case {case!r} has {len(members)} problems: each needs a distinct integer step",
                )
            members.sort(key=lambda item: item[1].metadata["step"])
        trajectory = len(members) > 1
        cases.append(SetCase(case, tuple(p for _, p in members), tuple(f for f, _ in members), trajectory))
    return tuple(cases)


@functools.lru_cache(maxsize=32)
def _load_cached(path: str, stamp: float) -> ProblemSet:
    folder = Path(path)
    manifest_path = folder / MANIFEST_NAME
    where = str(manifest_path)
    try:
        manifest = json.loads(_read_text(manifest_path), object_pairs_hook=_unique_keys)
    except ProblemError as err:
        raise SetError(f"{where}: {err.field}" if err.field != where else where, err.message) from None
    except (json.JSONDecodeError, RecursionError, ValueError) as err:
        raise SetError(where, f"malformed JSON: {err}") from None
    validate_manifest(manifest, where)
    loaded = []
    for file in manifest["problems"]:
        file_path = folder / file
        if not file_path.is_file():
            raise SetError(f"{where}: problems", f"{file!r} is listed but not in {folder}")
        text = _read_text(file_path)
        try:
            loaded.append((file, loads_problem(text, default_name=file_path.stem)))
        except ProblemError as err:
            raise SetError(f"{file_path}: {err.field}", err.message) from None
    return ProblemSet(str(manifest["name"]), folder, manifest, _group_cases(loaded, str(folder)))


def load_set(path: str | Path) -> ProblemSet:
    """Load and validate a set folder (cached while its manifest is unchanged)."""
    folder = Path(path).resolve()
    manifest_path = folder / MANIFEST_NAME
    if not folder.is_dir():
        raise SetError(str(path), "not a problem-set folder (no such directory)")
    if not manifest_path.is_file():
        raise SetError(str(path), f"not a problem-set folder (no {MANIFEST_NAME})")
    return _load_cached(str(folder), manifest_path.stat().st_mtime_ns)


def committed_sets() -> list[str]:
    """Names of the sets shipped in ``problems/sets/``."""
    if not SETS_DIR.is_dir():
        return []
    return sorted(p.name for p in SETS_DIR.iterdir() if (p / MANIFEST_NAME).is_file())


def find_set(name_or_path: str) -> ProblemSet:
    """A set folder given as a path, else a committed set by name."""
    path = Path(name_or_path)
    if (path / MANIFEST_NAME).is_file():
        return load_set(path)
    if NAME_PATTERN.match(name_or_path) and (SETS_DIR / name_or_path / MANIFEST_NAME).is_file():
        return load_set(SETS_DIR / name_or_path)
    if path.is_dir():
        return load_set(path)  # a folder without a manifest: load_set names what is missing
    known = ", ".join(committed_sets()) or "none"
    raise SetError(name_or_path, f"no problem-set folder or committed set of that name (committed: {known})")


def pick_cases(problem_set: ProblemSet, count: int) -> tuple[SetCase, ...]:
    """``count`` cases spread evenly over the set (its first and last included); 0 takes all."""
    cases = problem_set.cases
    if count <= 0 or count >= len(cases):
        return cases
    if count == 1:
        return cases[:1]
    step = (len(cases) - 1) / (count - 1)
    return tuple(cases[round(i * step)] for i in range(count))


def describe_sets() -> list[dict[str, Any]]:
    """Each committed set's name, provenance and ranges (for ``graspbench list families``)."""
    rows = []
    for name in committed_sets():
        problem_set = load_set(SETS_DIR / name)
        manifest = problem_set.manifest
        refs = problem_set.references()
        rows.append(
            {
                "name": problem_set.name,
                "kind": "set",
                "description": manifest["description"],
                "path": str(problem_set.path),
                "problems": problem_set.problem_count,
                "cases": len(problem_set.cases),
                "trajectory_cases": sum(case.trajectory for case in problem_set.cases),
                "n": list(problem_set.contact_range()),
                "mu": list(problem_set.friction_range()),
                "source": manifest["source"],
                "licence": manifest["licence"],
                "command": manifest["command"],
                "references": {mark: sum(r["mark"] == mark for r in refs) for mark in MARKS},
            }
        )
    return rows


__all__ = [
    "FORMAT",
    "MANIFEST_NAME",
    "SETS_DIR",
    "ProblemSet",
    "SetCase",
    "SetError",
    "committed_sets",
    "describe_sets",
    "find_set",
    "load_set",
    "pick_cases",
    "validate_manifest",
]
