"""A worker process's state: whether it is set up, and one prepared instance per (method, options).

Shared by the worker's runtime (``runners.worker``), the sweep's cells (``runners.cells``) and one
file of ``graspbench solve`` (``runners.solving``), so that none of them imports another for it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

STATE: dict[str, Any] = {"initialized": False, "prepared": {}}


def prepared(name: str, options: Mapping[str, Any], options_key: str) -> Any:
    """One method instance per (method, options) per process, prepared once before any timing."""
    from graspbench.methods import get_method

    key = (name, options_key)
    if key not in STATE["prepared"]:
        instance = get_method(name)()
        instance.prepare(options)
        STATE["prepared"][key] = instance
    return STATE["prepared"][key]


def forget(name: str, options_key: str) -> None:
    """Drop a method's instance (one that wrote into its inputs is never reused)."""
    STATE["prepared"].pop((name, options_key), None)
