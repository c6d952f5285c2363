"""``qp-proxqp``: the pyramid QP through ProxSuite's ProxQP, dense backend, own API.

Pitfalls handled: without ``check_duality_gap`` ProxQP stops at wrong points, so it is on with
the gap tolerances set from the accuracy knob; its default ``eps_primal_inf`` (1e-4) calls
feasible grasps infeasible, so the infeasibility tolerances are tightened; the dense dimensions
(n, n_eq, n_in) are given explicitly. A warm start passes the previous x, y, z.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from graspbench.problems.model import FEATURES

from ..base import ACCURACY, MethodResult, Status
from ..external import BuiltQp, ExternalQpMethod
from .qp_data import QpData, warm_key, warm_vectors

NO_LOWER_BOUND = -1e20  # ProxQP's "no lower bound"


def proxqp_status(code: Any) -> Status:
    from proxsuite import proxqp

    out = proxqp.QPSolverOutput
    table = {
        out.PROXQP_SOLVED: Status.OPTIMAL,
        out.PROXQP_PRIMAL_INFEASIBLE: Status.INFEASIBLE,
        out.PROXQP_MAX_ITER_REACHED: Status.ITERATION_LIMIT,
        # "closest primal feasible" is an answer to a relaxed problem: not the QP's optimum.
        out.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: Status.INFEASIBLE,
    }
    return table.get(code, Status.NUMERICAL_ERROR)


class QpProxqp(ExternalQpMethod):
    supports = frozenset(FEATURES)  # the faces and limits are rows of its QP (qp_data)
    name = "qp-proxqp"
    description = "The pyramid QP through ProxQP (proxsuite, dense backend); warm start from x, y, z"
    family = "aug-lagrangian"
    requires = ("proxsuite",)
    supports_warm_start = True
    options = {"accuracy": "high", "form": "reduced", "max_iter": 10000}

    def build_qp(self, data: QpData, options: Mapping[str, Any]) -> BuiltQp:
        from proxsuite import proxqp

        qp = proxqp.dense.QP(data.n, data.n_eq, data.n_in)
        # Residual tolerances one decade below the target: at tol itself the objective missed
        # the 1e-3 / 1e-6 targets by up to 2x on random grasps.
        tol = ACCURACY[options["accuracy"]] / 10.0
        settings = qp.settings
        settings.eps_abs = tol
        settings.eps_rel = tol
        settings.check_duality_gap = True
        settings.eps_duality_gap_abs = tol
        settings.eps_duality_gap_rel = tol
        settings.eps_primal_inf = min(1e-9, tol)  # the default 1e-4 calls feasible grasps infeasible
        settings.eps_dual_inf = min(1e-9, tol)
        settings.max_iter = int(options["max_iter"])
        settings.verbose = False
        settings.compute_timings = True
        # Every solve of this object starts cold unless it is handed x, y, z (a warm start).
        settings.initial_guess = proxqp.InitialGuess.NO_INITIAL_GUESS
        has_eq = data.n_eq > 0
        qp.init(
            2.0 * np.eye(data.n),
            np.zeros(data.n),
            data.eq_matrix if has_eq else None,
            data.eq_rhs if has_eq else None,
            data.in_matrix,
            np.full(data.n_in, NO_LOWER_BOUND),
            data.in_upper,
        )
        return BuiltQp(data, qp, qp.solve, warm_key(self.name, data))

    def update_qp(self, built: BuiltQp, data: QpData) -> bool:
        has_eq = data.n_eq > 0
        built.solver.update(b=data.eq_rhs if has_eq else None, u=data.in_upper, update_preconditioner=False)
        return True

    def solve_built(self, built: BuiltQp, options: Mapping[str, Any], warm_start: Any = None) -> Any:
        if warm_start is not None:
            data = built.data
            warm = warm_vectors(warm_start, built.extra, (data.n, data.n_eq, data.n_in))
            if warm is not None:
                return built.call(*warm)
        return built.call()

    def to_result(self, built: BuiltQp, raw: Any, options: Mapping[str, Any]) -> MethodResult:
        results = built.solver.results
        info = results.info
        status = proxqp_status(info.status)
        iterations = int(info.iter)
        message = f"proxqp: {info.status.name}"
        solver_time = {"solver_time_s": float(info.solve_time) * 1e-6}  # ProxQP reports microseconds
        if status is not Status.OPTIMAL:
            return MethodResult.failure(status, message, iterations, **solver_time)
        x, y, z = np.array(results.x), np.array(results.y), np.array(results.z)
        return MethodResult(status, built.data.to_forces(x), iterations, message, (built.extra, x, y, z), solver_time)
