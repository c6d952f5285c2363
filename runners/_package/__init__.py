"""graspbench: the benchmark and comparison suite for grasping-force optimization.

The library entry point (see the README's "From Python"):

    import graspbench
    result = graspbench.solve("problems/examples/paper-example-2.json", method="qp-daqp", accuracy="high")

``solve``, ``load_problem``, ``list_methods``, ``run_sweep`` and ``Result`` come from
``graspbench.runners.api``, ``RealtimeSolver`` (a controller's entry point) from
``graspbench.methods.realtime``; the parts are ``graspbench.problems``, ``graspbench.methods``,
``graspbench.runners`` and ``graspbench.report``. (In the repository this file is
``runners/_package/__init__.py``: the four folders stay at the top level and map into this package.)
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from graspbench.methods.realtime import RealtimeSolver
    from graspbench.runners.api import Result, list_methods, load_problem, run_sweep, solve

try:
    __version__ = version("graspbench")
except PackageNotFoundError:  # running from an uninstalled checkout
    __version__ = "0+unknown"

__all__ = ["RealtimeSolver", "Result", "__version__", "list_methods", "load_problem", "run_sweep", "solve"]
_API = frozenset(__all__) - {"__version__", "RealtimeSolver"}


def __getattr__(name: str) -> Any:
    # The API is loaded on first use, so that ``import graspbench.problems`` (or any one part) loads
    # that part alone, not the runners and methods behind the API.
    if name in _API:
        from graspbench.runners import api

        return getattr(api, name)
    if name == "RealtimeSolver":  # a controller's entry point: methods alone, no runner
        from graspbench.methods.realtime import RealtimeSolver

        return RealtimeSolver
    raise AttributeError(f"module 'graspbench' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])
