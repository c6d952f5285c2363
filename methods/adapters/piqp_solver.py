"""``qp-piqp``: the pyramid QP through PIQP's dense interface (proximal interior point).

PIQP stops on residuals and on the duality gap: the accuracy knob sets eps_abs, eps_rel and both
gap tolerances (with the gap check on). An interior-point method gains nothing from a previous
solution, so it has no warm start.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from graspbench.problems.model import FEATURES

from ..base import ACCURACY, MethodResult, Status
from ..external import BuiltQp, ExternalQpMethod
from .qp_data import QpData


def piqp_status(code: Any) -> Status:
    import piqp

    table = {
        piqp.PIQP_SOLVED: Status.OPTIMAL,
        piqp.PIQP_PRIMAL_INFEASIBLE: Status.INFEASIBLE,
        piqp.PIQP_MAX_ITER_REACHED: Status.ITERATION_LIMIT,
        piqp.PIQP_INVALID_SETTINGS: Status.ERROR,
    }
    return table.get(code, Status.NUMERICAL_ERROR)


class QpPiqp(ExternalQpMethod):
    supports = frozenset(FEATURES)  # the faces and limits are rows of its QP (qp_data)
    name = "qp-piqp"
    description = "The pyramid QP through PIQP's dense interface (proximal interior point)"
    family = "interior-point"
    requires = ("piqp",)
    options = {"accuracy": "high", "form": "reduced", "max_iter": 250}

    def build_qp(self, data: QpData, options: Mapping[str, Any]) -> BuiltQp:
        import piqp

        tol = ACCURACY[options["accuracy"]]
        solver = piqp.DenseSolver()
        settings = solver.settings
        settings.eps_abs = tol
        settings.eps_rel = tol
        settings.check_duality_gap = True
        settings.eps_duality_gap_abs = tol
        settings.eps_duality_gap_rel = tol
        settings.max_iter = int(options["max_iter"])
        settings.verbose = False
        settings.compute_timings = True
        has_eq = data.n_eq > 0
        solver.setup(
            np.asfortranarray(2.0 * np.eye(data.n)),
            np.zeros(data.n),
            np.asfortranarray(data.eq_matrix) if has_eq else None,
            data.eq_rhs if has_eq else None,
            np.asfortranarray(data.in_matrix),
            None,
            data.in_upper,
        )
        return BuiltQp(data, solver, solver.solve)

    def update_qp(self, built: BuiltQp, data: QpData) -> bool:
        if data.n_eq:
            built.solver.update(b=data.eq_rhs, h_u=data.in_upper)
        else:
            built.solver.update(h_u=data.in_upper)
        return True

    def solve_built(self, built: BuiltQp, options: Mapping[str, Any], warm_start: Any = None) -> Any:
        return built.call()

    def to_result(self, built: BuiltQp, raw: Any, options: Mapping[str, Any]) -> MethodResult:
        status = piqp_status(raw)
        info = built.solver.result.info
        iterations = int(info.iter)
        message = f"piqp: {raw.name if hasattr(raw, 'name') else raw}"
        solver_time = {"solver_time_s": float(info.solve_time)}
        if status is not Status.OPTIMAL:
            return MethodResult.failure(status, message, iterations, **solver_time)
        forces = built.data.to_forces(np.array(built.solver.result.x))
        return MethodResult(status, forces, iterations, message, None, solver_time)
