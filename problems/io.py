"""Problem files (JSON): load and save with an exact round trip.

    {"name": "...", "mu": 0.3,
     "contacts": [{"position": [x, y, z], "normal": [..], "tangents": [[..], [..]], "mu": 0.3}, ...],
     "wrench": [fx, fy, fz, tx, ty, tz], "metadata": {...}}

or ``"grasp_matrix": [[... 6 rows of 3n ...]]`` with ``"mu"`` a number or a list instead of contacts.
A contact's ``mu`` overrides the top-level one; ``tangents`` are optional (see
:func:`problems.model.default_tangents`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from .model import Contact, Grasp, GraspProblem, ProblemError

TOP_LEVEL_KEYS = {"name", "mu", "contacts", "grasp_matrix", "wrench", "metadata"}
CONTACT_KEYS = {"position", "normal", "tangents", "mu"}


def _reject_constant(token: str) -> float:
    raise ProblemError("json", f"{token} is not a number")


def problem_from_dict(data: Any, default_name: str = "problem") -> GraspProblem:
    """Validate a decoded problem document; raises :class:`ProblemError` naming the field."""
    if not isinstance(data, dict):
        raise ProblemError("document", "the top level must be a JSON object")
    unknown = sorted(set(data) - TOP_LEVEL_KEYS)
    if unknown:
        raise ProblemError(unknown[0], f"unknown field (allowed: {', '.join(sorted(TOP_LEVEL_KEYS))})")
    if "wrench" not in data:
        raise ProblemError("wrench", "missing field")
    has_contacts, has_matrix = "contacts" in data, "grasp_matrix" in data
    if has_contacts == has_matrix:
        raise ProblemError("contacts", "give exactly one of 'contacts' and 'grasp_matrix'")
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise ProblemError("name", "must be a non-empty string")
    metadata = data.get("metadata", {})
    if not isinstance(metadata, dict):
        raise ProblemError("metadata", "must be an object")
    if has_contacts:
        raw_contacts = data["contacts"]
        if not isinstance(raw_contacts, list) or not raw_contacts:
            raise ProblemError("contacts", "must be a non-empty list")
        contacts = []
        for i, raw in enumerate(raw_contacts):
            where = f"contacts[{i}]"
            if not isinstance(raw, dict):
                raise ProblemError(where, "must be an object")
            unknown = sorted(set(raw) - CONTACT_KEYS)
            if unknown:
                raise ProblemError(f"{where}.{unknown[0]}", "unknown field")
            for key in ("position", "normal"):
                if key not in raw:
                    raise ProblemError(f"{where}.{key}", "missing field")
            if "mu" in raw:
                mu = raw["mu"]
            elif "mu" in data:
                mu = data["mu"]
            else:
                raise ProblemError(f"{where}.mu", "missing (give it per contact or at the top level)")
            if isinstance(mu, list):
                raise ProblemError(f"{where}.mu", "must be a number")
            contacts.append(Contact.create(raw["position"], raw["normal"], mu, raw.get("tangents"), where))
        grasp = Grasp.from_contacts(contacts)
    else:
        if "mu" not in data:
            raise ProblemError("mu", "missing field (a number or one per contact)")
        grasp = Grasp.from_matrix(data["grasp_matrix"], data["mu"])
    return GraspProblem.create(grasp, data["wrench"], name, metadata)


def problem_to_dict(problem: GraspProblem) -> dict[str, Any]:
    """The JSON document of a problem; tangents are always written so reloading is exact."""
    out: dict[str, Any] = {"name": problem.name}
    grasp = problem.grasp
    if grasp.contacts is not None:
        out["contacts"] = [
            {
                "position": c.position.tolist(),
                "normal": c.normal.tolist(),
                "tangents": [c.t1.tolist(), c.t2.tolist()],
                "mu": c.mu,
            }
            for c in grasp.contacts
        ]
    else:
        out["grasp_matrix"] = grasp.grasp_matrix.tolist()
        mu = grasp.mu.tolist()
        out["mu"] = mu[0] if len(set(mu)) == 1 else mu
    out["wrench"] = problem.wrench.tolist()
    if problem.metadata:
        out["metadata"] = problem.metadata
    return out


def loads_problem(text: str, default_name: str = "problem") -> GraspProblem:
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as err:
        raise ProblemError("json", f"malformed JSON at line {err.lineno} column {err.colno}: {err.msg}") from None
    except RecursionError:
        raise ProblemError("json", "nested too deeply") from None
    return problem_from_dict(data, default_name)


def load_problem(path: str | Path) -> GraspProblem:
    """Load a problem file; errors are :class:`ProblemError` prefixed with the file name."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ProblemError(str(path), f"cannot read file: {err.strerror or err}") from None
    except UnicodeDecodeError:
        raise ProblemError(str(path), "not UTF-8 text") from None
    try:
        return loads_problem(text, default_name=path.stem)
    except ProblemError as err:
        raise ProblemError(f"{path}: {err.field}", str(err)[len(err.field) + 2 :]) from None


def dumps_problem(problem: GraspProblem) -> str:
    return json.dumps(problem_to_dict(problem), indent=2, allow_nan=False)


def save_problem(problem: GraspProblem, path: str | Path) -> None:
    Path(path).write_text(dumps_problem(problem) + "\n", encoding="utf-8")
