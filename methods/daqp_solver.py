"""``qp-daqp``: the pyramid QP through DAQP's own ``daqp.solve`` (a dual active-set solver).

DAQP is exact up to its feasibility tolerance ``primal_tol``, which the accuracy knob sets; a
warm start passes the previous multipliers (``dual_start``), which seeds the active set.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ._qp_data import QpData, _QpMethod, warm_key, warm_vectors
from .base import ACCURACY, MethodResult, Status

EQUALITY_SENSE = 5  # DAQP's constraint type for an equality row
# DAQP exit flags (daqp/include/constants.h).
EXITFLAGS = {
    1: (Status.OPTIMAL, "optimal"),
    2: (Status.NUMERICAL_ERROR, "soft optimal (soft constraints violated)"),
    -1: (Status.INFEASIBLE, "primal infeasible"),
    -2: (Status.NUMERICAL_ERROR, "cycling detected"),
    -3: (Status.NUMERICAL_ERROR, "unbounded"),
    -4: (Status.ITERATION_LIMIT, "iteration limit reached"),
    -5: (Status.NUMERICAL_ERROR, "nonconvex problem"),
    -6: (Status.NUMERICAL_ERROR, "initial working set overdetermined"),
}


class QpDaqp(_QpMethod):
    name = "qp-daqp"
    description = "The pyramid QP through DAQP's own API (dual active set); warm start from multipliers"
    family = "active-set"
    requires = ("daqp",)
    supports_warm_start = True
    options = {"accuracy": "high", "form": "reduced", "max_iter": 10000}

    def solve_qp(self, data: QpData, options: Mapping[str, Any], warm_start: Any) -> MethodResult:
        import daqp

        rows = data.n_eq + data.n_in
        key = warm_key(self.name, data)
        warm = warm_vectors(warm_start, key, (rows,))
        if data.n_eq == 0:  # the reduced form: one-sided rows, DAQP's default lower bound is -inf
            a, upper, lower, sense = data.in_matrix, data.in_upper, None, None
        else:
            a = np.vstack([data.eq_matrix, data.in_matrix])
            upper = np.concatenate([data.eq_rhs, data.in_upper])
            lower = np.concatenate([data.eq_rhs, np.full(data.n_in, -np.inf)])
            sense = np.zeros(rows, dtype=np.int32)
            sense[: data.n_eq] = EQUALITY_SENSE
        x, _, exitflag, info = daqp.solve(
            2.0 * np.eye(data.n),
            np.zeros(data.n),
            a,
            upper,
            lower,
            sense,
            primal_tol=ACCURACY[options["accuracy"]],
            iter_limit=int(options["max_iter"]),
            dual_start=None if warm is None else warm[0],
        )
        status, text = EXITFLAGS.get(int(exitflag), (Status.NUMERICAL_ERROR, f"exit flag {exitflag}"))
        iterations = int(info.get("iterations", 0))
        message = f"daqp: {text}"
        if status is not Status.OPTIMAL:
            return MethodResult.failure(status, message, iterations)
        lam = np.array(info["lam"], dtype=float)
        return MethodResult(status, data.to_forces(np.array(x)), iterations, message, (key, lam))
