"""``qp-quadprog``: the pyramid QP through quadprog's ``solve_qp`` (Goldfarb-Idnani dual active set).

quadprog has no tolerances and no warm start (the accuracy option is accepted for uniformity and
changes nothing: the method is exact up to rounding). Its one call takes prebuilt arrays (made in
the build phase; quadprog copies them, it never writes them). It raises ``ValueError`` instead of
returning a status: only its "constraints are inconsistent" message means infeasible; any other
is a numerical error.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from graspbench.problems.model import FEATURES

from ..base import MethodResult, Status
from ..external import BuiltQp, ExternalQpMethod
from .qp_data import QpData


class QpQuadprog(ExternalQpMethod):
    supports = frozenset(FEATURES)  # the faces and limits are rows of its QP (qp_data)
    name = "qp-quadprog"
    description = "The pyramid QP through quadprog (Goldfarb-Idnani); no tolerances, no warm start"
    family = "active-set"
    requires = ("quadprog",)
    options = {"accuracy": "high", "form": "reduced"}

    def build_qp(self, data: QpData, options: Mapping[str, Any]) -> BuiltQp:
        import quadprog

        # quadprog: min x^T G x / 2 - a^T x  s.t.  C^T x >= b, the first meq rows as equalities.
        c = np.ascontiguousarray(np.vstack([data.eq_matrix, -data.in_matrix]).T)
        b = np.concatenate([data.eq_rhs, -data.in_upper])
        return BuiltQp(data, (2.0 * np.eye(data.n), np.zeros(data.n), c, b, data.n_eq), quadprog.solve_qp)

    def update_qp(self, built: BuiltQp, data: QpData) -> bool:
        built.solver = (*built.solver[:3], np.concatenate([data.eq_rhs, -data.in_upper]), data.n_eq)
        return True

    def solve_built(self, built: BuiltQp, options: Mapping[str, Any], warm_start: Any = None) -> Any:
        try:
            return built.call(*built.solver)
        except ValueError as err:
            return err

    def to_result(self, built: BuiltQp, raw: Any, options: Mapping[str, Any]) -> MethodResult:
        if isinstance(raw, ValueError):
            text = str(raw)
            status = Status.INFEASIBLE if "inconsistent" in text else Status.NUMERICAL_ERROR
            return MethodResult.failure(status, f"quadprog: {text}")
        faces = np.array(raw[4][built.data.n_eq :], dtype=float)  # the Lagrangian of the rows C^T x >= b
        return MethodResult(
            Status.OPTIMAL, built.data.to_forces(raw[0]), int(raw[3][0]), "quadprog: solved", multipliers=faces
        )
