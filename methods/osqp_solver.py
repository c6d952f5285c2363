"""``qp-osqp``: the pyramid QP through OSQP's own API (ADMM), ``algebra="builtin"``.

OSQP's eps are ADMM residual tolerances, not objective errors: a 1e-6 answer needs eps ~1e-7, so
the accuracy knob maps tol -> eps_abs = eps_rel = tol / 10, and polishing (an active-set
refinement of the ADMM point) is on. Cold solves set ``warm_starting`` off (else a reused solver
silently warm-starts); a warm start passes the previous primal and dual vectors.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ._qp_data import QpData, _QpMethod, diagonal_csc, to_csc, warm_key, warm_vectors
from .base import ACCURACY, MethodResult, Status


def osqp_settings(accuracy: str, max_iter: int, warm: bool) -> dict[str, Any]:
    eps = ACCURACY[accuracy] / 10.0
    return {
        "eps_abs": eps,
        "eps_rel": eps,
        "eps_prim_inf": min(1e-6, eps),
        "eps_dual_inf": min(1e-6, eps),
        "polishing": True,
        "max_iter": int(max_iter),
        "warm_starting": warm,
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


class QpOsqp(_QpMethod):
    name = "qp-osqp"
    description = "The pyramid QP through OSQP's own API (ADMM, polished); warm start from x, y"
    family = "first-order"
    requires = ("osqp",)
    supports_warm_start = True
    options = {"accuracy": "high", "form": "reduced", "max_iter": 100000}

    def solve_qp(self, data: QpData, options: Mapping[str, Any], warm_start: Any) -> MethodResult:
        import osqp

        rows = data.n_eq + data.n_in
        key = warm_key(self.name, data)
        warm = warm_vectors(warm_start, key, (data.n, rows))
        p = diagonal_csc(data.n, 2.0)  # upper triangular, as OSQP wants
        a = to_csc(np.vstack([data.eq_matrix, data.in_matrix]) if data.n_eq else data.in_matrix)
        lower = np.concatenate([data.eq_rhs, np.full(data.n_in, -np.inf)])
        upper = np.concatenate([data.eq_rhs, data.in_upper])
        solver = osqp.OSQP(algebra="builtin")
        solver.setup(
            p,
            np.zeros(data.n),
            a,
            lower,
            upper,
            **osqp_settings(options["accuracy"], options["max_iter"], warm is not None),
        )
        if warm is not None:
            solver.warm_start(x=warm[0], y=warm[1])
        result = solver.solve(raise_error=False)
        info = result.info
        status = osqp_status(info.status_val)
        iterations = int(info.iter)
        message = f"osqp: {info.status} (polish status {info.status_polish})"
        if status is not Status.OPTIMAL:
            return MethodResult.failure(status, message, iterations)
        x, y = np.array(result.x), np.array(result.y)
        return MethodResult(status, data.to_forces(x), iterations, message, (key, x, y))
