"""``qp-osqp``: the pyramid QP through OSQP's own API (ADMM), ``algebra="builtin"``.

OSQP's eps are ADMM residual tolerances, not objective errors: a 1e-6 answer needs eps ~1e-7, so
the accuracy knob maps tol -> eps_abs = eps_rel = tol / 10, and polishing (an active-set
refinement of the ADMM point) is on. The solver object is set up (and its KKT matrix factored) in
the build phase; the solve phase is ``solve``. ``warm_starting`` is off, so a repeated solve of one
object is cold; a warm start passes the previous primal and dual vectors (OSQP then keeps warm
starting that object). Along a trajectory the bounds are updated in place (``update``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from graspbench.problems.model import FEATURES

from ..base import ACCURACY, MethodResult, Status
from ..external import BuiltQp, ExternalQpMethod
from .qp_data import (
    QpData,
    diagonal_csc,
    row_bounds,
    stacked_rows,
    to_csc,
    warm_key,
    warm_vectors,
)


def osqp_settings(accuracy: str, max_iter: int) -> dict[str, Any]:
    eps = ACCURACY[accuracy] / 10.0
    return {
        "eps_abs": eps,
        "eps_rel": eps,
        "eps_prim_inf": min(1e-6, eps),
        "eps_dual_inf": min(1e-6, eps),
        "polishing": True,
        "max_iter": int(max_iter),
        "warm_starting": False,
        "verbose": False,
    }


def osqp_status(code: int) -> Status:
    import osqp

    s = osqp.SolverStatus
    table = {
        s.OSQP_SOLVED: Status.OPTIMAL,
        s.OSQP_PRIMAL_INFEASIBLE: Status.INFEASIBLE,
        s.OSQP_PRIMAL_INFEASIBLE_INACCURATE: Status.INFEASIBLE,
        s.OSQP_MAX_ITER_REACHED: Status.ITERATION_LIMIT,
        # "solved inaccurate" is OSQP's answer at the iteration limit within 10x its tolerances.
        s.OSQP_SOLVED_INACCURATE: Status.ITERATION_LIMIT,
        s.OSQP_TIME_LIMIT_REACHED: Status.TIME_LIMIT,
    }
    return table.get(code, Status.NUMERICAL_ERROR)


class QpOsqp(ExternalQpMethod):
    supports = frozenset(FEATURES)  # the faces and limits are rows of its QP (qp_data)
    name = "qp-osqp"
    description = "The pyramid QP through OSQP's own API (ADMM, polished); warm start from x, y"
    family = "first-order"
    requires = ("osqp",)
    supports_warm_start = True
    options = {"accuracy": "high", "form": "reduced", "max_iter": 100000}

    def build_qp(self, data: QpData, options: Mapping[str, Any]) -> BuiltQp:
        import osqp

        matrix, lower, upper = stacked_rows(data)
        solver = osqp.OSQP(algebra="builtin")
        solver.setup(
            diagonal_csc(data.n, 2.0),  # upper triangular, as OSQP wants
            np.zeros(data.n),
            to_csc(matrix),
            lower,
            upper,
            **osqp_settings(options["accuracy"], options["max_iter"]),
        )
        return BuiltQp(data, solver, solver.solve, warm_key(self.name, data))

    def update_qp(self, built: BuiltQp, data: QpData) -> bool:
        lower, upper = row_bounds(data)
        built.solver.update(l=lower, u=upper)
        return True

    def solve_built(self, built: BuiltQp, options: Mapping[str, Any], warm_start: Any = None) -> Any:
        if warm_start is not None:
            data = built.data
            warm = warm_vectors(warm_start, built.extra, (data.n, data.n_eq + data.n_in))
            if warm is not None:
                built.solver.warm_start(x=warm[0], y=warm[1])
        return built.call(raise_error=False)

    def to_result(self, built: BuiltQp, raw: Any, options: Mapping[str, Any]) -> MethodResult:
        info = raw.info
        status = osqp_status(info.status_val)
        iterations = int(info.iter)
        message = f"osqp: {info.status} (polish status {info.status_polish})"
        solver_time = {"solver_time_s": float(info.solve_time) + float(info.polish_time)}
        if status is not Status.OPTIMAL:
            return MethodResult.failure(status, message, iterations, **solver_time)
        x, y = np.array(raw.x), np.array(raw.y)
        faces = y[built.data.n_eq :].copy()  # min ||x||^2 = x^T (2I) x / 2: OSQP's y is the paper's lam
        return MethodResult(
            status, built.data.to_forces(x), iterations, message, (built.extra, x, y), solver_time, multipliers=faces
        )
