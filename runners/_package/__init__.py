"""graspbench: the benchmark and comparison suite for grasping-force optimization.

The library entry point (see the README's "From Python"):

    import graspbench
    result = graspbench.solve("problems/examples/paper-example-2.json", method="qp-daqp", accuracy="high")

    s = graspbench.RealtimeSolver("dual-active-set", n=4, faces=8)  # a controller: once per grasp size
    status, forces = s.solve(G, w, mu)  # every control cycle, microseconds

``solve``, ``load_problem``, ``list_methods``, ``run_sweep`` and ``Result`` come from
``graspbench.runners.api``, ``RealtimeSolver`` from ``graspbench.methods.realtime``; the parts are
``graspbench.problems``, ``graspbench.methods``,
``graspbench.runners`` and ``graspbench.report``. (In the repository this file is
``runners/_package/__init__.py``: the four folders stay at the top level and map into this package.)
"""

from importlib.metadata import PackageNotFoundError, version

from graspbench.methods.realtime import RealtimeSolver
from graspbench.runners.api import Result, list_methods, load_problem, run_sweep, solve

try:
    __version__ = version("graspbench")
except PackageNotFoundError:  # running from an uninstalled checkout
    __version__ = "0+unknown"

__all__ = ["RealtimeSolver", "Result", "__version__", "list_methods", "load_problem", "run_sweep", "solve"]
