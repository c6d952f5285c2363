"""A plugin cell's answers as plain data: what its worker (which imported the plugin) sends, and
what the judging worker (which never did) rebuilds. Nothing of the plugin's objects crosses: a
pickled result of a plugin's class would import the plugin's module where it is unpickled.

Per step: the method's result (``status``, ``forces``, ``iterations``, ``message``, ``multipliers``
and the ``radius`` of a forces_unbounded claim, each as numbers, strings and lists), the timing
summary, the setup time, the repeat count and the inputs the method changed. A field that cannot be
sent as such makes the whole result ``unreadable``, which the judge records as a broken result."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from graspbench.methods.base import MethodResult
from graspbench.problems.contract import Status

MAX_TEXT = 2000  # characters of a message sent (the judge cleans and shortens it again)


def _numbers(value: Any) -> list[float] | None:
    """Multipliers: a vector of numbers, or None (anything else certifies nothing)."""
    if value is None or type(value) not in (np.ndarray, list, tuple):
        return None
    arr = np.asarray(value)
    return [float(v) for v in arr] if arr.dtype.kind in "fiu" and arr.ndim == 1 else None


def _forces(value: Any) -> Any:
    """Forces as the judge must see them: numbers (any shape, the check tests it), or what makes
    the check refuse them as it would the original (their type's name, or their dtype and shape)."""
    if value is None:
        return None
    if type(value) not in (np.ndarray, list, tuple):
        return {"type": type(value).__name__[:100]}
    arr = np.asarray(value)
    if arr.dtype.kind in "fiu":
        return arr.tolist()
    return {"dtype": arr.dtype.str, "shape": list(arr.shape)}


def _forces_back(sent: Any) -> Any:
    if isinstance(sent, dict) and "type" in sent:
        name = "".join(ch for ch in str(sent["type"]) if ch.isalnum() or ch == "_")[:100]
        return type(name if name.isidentifier() else "object", (), {})()
    if isinstance(sent, dict):
        return np.zeros(tuple(int(s) for s in sent["shape"]), dtype=np.dtype(str(sent["dtype"])))
    return None if sent is None else np.asarray(sent, dtype=np.float64)


def wire_result(result: Any) -> dict[str, Any]:
    """``result`` (a method's return value: not trusted) as plain data."""
    if not isinstance(result, MethodResult):
        return {"not_result": type(result).__name__[:100]}
    try:
        status = result.status
        if not isinstance(status, str):
            raise TypeError(f"status is {type(status).__name__}")
        message = result.message
        if not isinstance(message, str):
            raise TypeError(f"message is {type(message).__name__}, not a string")
        iterations = result.iterations
        if not isinstance(iterations, (int, np.integer)) or isinstance(iterations, (bool, np.bool_)):
            raise TypeError(f"iteration count is {type(iterations).__name__}, not an int")
        info = result.info
        radius = info.get("radius") if isinstance(info, dict) else None
        return {
            "status": str.__str__(status),
            "forces": _forces(result.forces),
            "iterations": int(iterations),
            "message": str.__str__(message)[:MAX_TEXT],
            "multipliers": _numbers(result.multipliers),
            "radius": float(radius) if isinstance(radius, (int, float)) and not isinstance(radius, bool) else None,
        }
    except Exception as err:
        return {"unreadable": f"{type(err).__name__}: {err}"[:300]}


class _Unreadable:
    """What the judge receives for a result that could not be sent: not a MethodResult."""


def result_from_wire(sent: Any) -> Any:
    """The judged object: a MethodResult rebuilt from plain data, or an object the check refuses."""
    if not isinstance(sent, Mapping):
        return _Unreadable()
    if "not_result" in sent:
        name = "".join(ch for ch in str(sent["not_result"]) if ch.isidentifier() or ch.isalnum())[:100] or "object"
        return type(name if name.isidentifier() else "object", (), {})()
    if "unreadable" in sent:
        return type("unreadable_result", (), {})()
    try:
        value = str(sent["status"])
        status: Any = Status(value) if value in Status._value2member_map_ else value
        forces = sent.get("forces")
        multipliers = sent.get("multipliers")
        radius = sent.get("radius")
        info = {"radius": float(radius)} if isinstance(radius, (int, float)) and math.isfinite(radius) else {}
        return MethodResult(
            status,
            _forces_back(forces),
            int(sent["iterations"]),
            str(sent.get("message", "")),
            None,
            info,
            None if multipliers is None else np.asarray(multipliers, dtype=np.float64),
        )
    except (KeyError, TypeError, ValueError):
        return _Unreadable()
