"""``qp-quadprog``: the pyramid QP through quadprog's ``solve_qp`` (Goldfarb-Idnani dual active set).

quadprog has no tolerances and no warm start (the accuracy option is accepted for uniformity and
changes nothing: the method is exact up to rounding). It raises ``ValueError`` instead of returning
a status: only its "constraints are inconsistent" message means infeasible; any other is a
numerical error.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ._qp_data import FORMS, QpData, _QpMethod
from .base import ACCURACY, MethodResult, Status, check_choice


class QpQuadprog(_QpMethod):
    name = "qp-quadprog"
    description = "The pyramid QP through quadprog (Goldfarb-Idnani); no tolerances, no warm start"
    family = "active-set"
    requires = ("quadprog",)
    options = {"accuracy": "high", "form": "reduced"}

    @classmethod
    def check_options(cls, options: Mapping[str, Any]) -> None:
        check_choice(options, "accuracy", tuple(ACCURACY))
        check_choice(options, "form", FORMS)

    def solve_qp(self, data: QpData, options: Mapping[str, Any], warm_start: Any) -> MethodResult:
        import quadprog

        # quadprog: min x^T G x / 2 - a^T x  s.t.  C^T x >= b, the first meq rows as equalities.
        c = np.vstack([data.eq_matrix, -data.in_matrix]).T
        b = np.concatenate([data.eq_rhs, -data.in_upper])
        try:
            x, _, _, iterations, _, _ = quadprog.solve_qp(2.0 * np.eye(data.n), np.zeros(data.n), c, b, data.n_eq)
        except ValueError as err:
            text = str(err)
            status = Status.INFEASIBLE if "inconsistent" in text else Status.NUMERICAL_ERROR
            return MethodResult.failure(status, f"quadprog: {text}")
        return MethodResult(Status.OPTIMAL, data.to_forces(np.array(x)), int(iterations[0]), "quadprog: solved")
