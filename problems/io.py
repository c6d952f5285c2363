"""Problem files (JSON): load and save with an exact round trip.

    {"name": "...", "mu": 0.3,
     "contacts": [{"position": [x, y, z], "normal": [..], "tangents": [[..], [..]], "mu": 0.3}, ...],
     "wrench": [fx, fy, fz, tx, ty, tz], "metadata": {...}}

or ``"grasp_matrix": [[... 6 rows of 3n ...]]`` with ``"mu"`` a number or a list instead of contacts.
A contact's ``mu`` overrides the top-level one; ``tangents`` are optional (see
:func:`problems.model.default_tangents`).

The contact models (docs/formats.md): a contact may carry ``"torsion": mu_t`` (m, > 0: a soft
finger, force ``[fn, ft1, ft2, tn]``), ``"min_normal"`` and ``"max_normal"`` (N, 0 <= min <= max);
with ``grasp_matrix`` these are top-level, a number or one per contact (null for none), and a soft
contact has 4 columns. A problem may carry ``"torque_rows"`` (k x len(f)) and ``"max_torque"`` (k, > 0):
``|T f| <= max_torque``. A problem without them is written exactly as before (same file, same id).
"""

from __future__ import annotations

import errno
import json
import math
import os
import stat
from pathlib import Path
from typing import Any

import numpy as np

from .model import Contact, Grasp, GraspProblem, ProblemError, check_mu, one_line

TOP_LEVEL_KEYS = {
    "name", "mu", "contacts", "grasp_matrix", "wrench", "metadata", "torque_rows", "max_torque",
    "torsion", "min_normal", "max_normal",
}  # fmt: skip
CONTACT_KEYS = {"position", "normal", "tangents", "mu", "torsion", "min_normal", "max_normal"}
# The per-contact model fields: per contact with contacts, top-level with a raw grasp matrix.
CONTACT_MODEL_KEYS = ("torsion", "min_normal", "max_normal")
# A problem file is small (a 1000-contact grasp is well under 1 MiB); reading stops beyond this,
# so a device such as /dev/zero or a huge file cannot exhaust memory.
MAX_FILE_BYTES = 16 * 2**20


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object that repeats a key is ambiguous (the last value would silently win)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ProblemError(key, "duplicate key in a JSON object")
        out[key] = value
    return out


def _check_metadata(metadata: Any) -> None:
    """Metadata is free-form but must survive the round trip: no inf (1e999) anywhere in it."""
    pending: list[tuple[Any, str]] = [(metadata, "metadata")]
    while pending:
        item, where = pending.pop()
        if isinstance(item, float) and not math.isfinite(item):
            raise ProblemError(where, "must be finite (no NaN or inf)")
        if isinstance(item, dict):
            pending.extend((v, f"{where}.{k}") for k, v in item.items())
        elif isinstance(item, list):
            pending.extend((v, f"{where}[{i}]") for i, v in enumerate(item))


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
    # Escaped once, here: a lone surrogate cannot be printed or stored, a control byte would drive
    # a terminal, wherever the name goes next.
    name = one_line(name)
    metadata = data.get("metadata", {})
    if not isinstance(metadata, dict):
        raise ProblemError("metadata", "must be an object")
    _check_metadata(metadata)
    if has_contacts:
        raw_contacts = data["contacts"]
        if not isinstance(raw_contacts, list) or not raw_contacts:
            raise ProblemError("contacts", "must be a non-empty list")
        if isinstance(data.get("mu"), list):
            raise ProblemError("mu", "must be a number with contacts (give a contact its own mu instead)")
        for key in CONTACT_MODEL_KEYS:
            if key in data:
                raise ProblemError(key, "with contacts, give it per contact (a top-level one is for grasp_matrix)")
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
            if "tangents" in raw and raw["tangents"] is None:
                raise ProblemError(f"{where}.tangents", "must be two vectors (or left out for the default)")
            for key in CONTACT_MODEL_KEYS:
                if key in raw and raw[key] is None:
                    raise ProblemError(f"{where}.{key}", "must be a number (or left out)")
            contacts.append(
                Contact.create(
                    raw["position"],
                    raw["normal"],
                    mu,
                    raw.get("tangents"),
                    where,
                    raw.get("torsion"),
                    raw.get("min_normal"),
                    raw.get("max_normal"),
                )
            )
        if "mu" in data and all("mu" in raw for raw in raw_contacts):
            check_mu(data["mu"], "mu")  # unused by every contact, but a bad value is still an error
        grasp = Grasp.from_contacts(contacts, data.get("torque_rows"), data.get("max_torque"))
    else:
        if "mu" not in data:
            raise ProblemError("mu", "missing field (a number or one per contact)")
        for key in (*CONTACT_MODEL_KEYS, "torque_rows", "max_torque"):
            if key in data and data[key] is None:
                raise ProblemError(key, "must be given (or left out)")
        grasp = Grasp.from_matrix(
            data["grasp_matrix"],
            data["mu"],
            data.get("torsion"),
            data.get("min_normal"),
            data.get("max_normal"),
            data.get("torque_rows"),
            data.get("max_torque"),
        )
    return GraspProblem.create(grasp, data["wrench"], name, metadata)


def _plain(arr: Any) -> list:
    """An array as nested lists of floats, -0.0 as 0.0 (-0.0 + 0.0 is +0.0)."""
    return (np.asarray(arr, dtype=float) + 0.0).tolist()


def _contact_dict(c: Contact) -> dict[str, Any]:
    out: dict[str, Any] = {
        "position": _plain(c.position),
        "normal": _plain(c.normal),
        "tangents": [_plain(c.t1), _plain(c.t2)],
        "mu": c.mu,
    }
    for key in CONTACT_MODEL_KEYS:
        value = getattr(c, key)
        if value is not None:
            out[key] = float(value)
    return out


def problem_to_dict(problem: GraspProblem) -> dict[str, Any]:
    """The JSON document of a problem; tangents are always written so reloading is exact, and a
    negative zero is written 0.0 (files and ids equal across machines)."""
    out: dict[str, Any] = {"name": problem.name}
    grasp = problem.grasp
    if grasp.contacts is not None:
        out["contacts"] = [_contact_dict(c) for c in grasp.contacts]
    else:
        out["grasp_matrix"] = _plain(grasp.grasp_matrix)
        mu = grasp.mu.tolist()
        out["mu"] = mu[0] if len(set(mu)) == 1 else mu
        # Only what a grasp has is written: a point-contact file stays byte for byte as before.
        if grasp.has_soft:
            out["torsion"] = [float(v) if v > 0.0 else None for v in grasp.torsion]
        if np.any(grasp.min_normal > 0.0):
            out["min_normal"] = [float(v) if v > 0.0 else None for v in grasp.min_normal]
        if np.any(np.isfinite(grasp.max_normal)):
            out["max_normal"] = [float(v) if np.isfinite(v) else None for v in grasp.max_normal]
    if grasp.has_torque_limits:
        out["torque_rows"] = _plain(grasp.torque_rows)
        out["max_torque"] = _plain(grasp.max_torque)
    out["wrench"] = _plain(problem.wrench)
    if problem.metadata:
        out["metadata"] = problem.metadata
    return out


def loads_problem(text: str, default_name: str = "problem") -> GraspProblem:
    """Parse and validate a problem document; raises :class:`ProblemError` naming the field."""
    try:
        # NaN and Infinity parse to floats here so that the field holding one is named when it is rejected.
        data = json.loads(text, object_pairs_hook=_unique_keys)
    except ProblemError:
        raise
    except json.JSONDecodeError as err:
        raise ProblemError("json", f"malformed JSON at line {err.lineno} column {err.colno}: {err.msg}") from None
    except RecursionError:
        raise ProblemError("json", "nested too deeply") from None
    except ValueError:  # json raises only this besides JSONDecodeError: an integer beyond the digit limit
        raise ProblemError("json", "a number has too many digits to read") from None
    return problem_from_dict(data, default_name)


def _read_text(path: Path) -> str:
    try:
        # A FIFO or a device would block the open or never end: only regular files are read. The
        # check is made on the opened file (non-blocking open, then fstat): a FIFO swapped in after
        # a check of the path would otherwise block the open.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
        with os.fdopen(fd, "rb") as handle:
            mode = os.fstat(handle.fileno()).st_mode
            if stat.S_ISDIR(mode):
                raise ProblemError(str(path), "is a directory, not a problem file")
            if not stat.S_ISREG(mode):
                raise ProblemError(str(path), "not a regular file (a FIFO, device or socket)")
            raw = handle.read(MAX_FILE_BYTES + 1)
    except OSError as err:
        if err.errno == errno.EISDIR:
            raise ProblemError(str(path), "is a directory, not a problem file") from None
        raise ProblemError(str(path), f"cannot read file: {err.strerror or err}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ProblemError(str(path), f"file too large (more than {MAX_FILE_BYTES} bytes)")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ProblemError(str(path), f"not UTF-8 text (byte {err.start})") from None


def load_problem(path: str | Path) -> GraspProblem:
    """Load a problem file; errors are :class:`ProblemError` prefixed with the file name."""
    path = Path(path)
    text = _read_text(path)
    try:
        return loads_problem(text, default_name=path.stem or "problem")
    except ProblemError as err:
        raise ProblemError(f"{path}: {err.field}", err.message) from None


def dumps_problem(problem: GraspProblem) -> str:
    return json.dumps(problem_to_dict(problem), indent=2, allow_nan=False)


def save_problem(problem: GraspProblem, path: str | Path) -> None:
    Path(path).write_text(dumps_problem(problem) + "\n", encoding="utf-8")
