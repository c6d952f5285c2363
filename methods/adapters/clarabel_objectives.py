"""The normal-force objectives on the exact friction cones, through Clarabel's own API:
``socp-sum-normal`` (min sum_i fn_i) and ``socp-max-normal`` (min max_i fn_i via an epigraph t).

Linear objectives over second-order cones (P = 0). Rows, in Clarabel's order: the equalities
(full form), the epigraph rows fn_i <= t (max form), then one 3-d cone per contact,
diag(mu_i, 1, 1) f_i in SOC(3). The optimum may not be unique; Clarabel returns a point near the
centre of the optimal face. Settings are ``qp-clarabel``'s (the same accuracy mapping).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import scipy.sparse as sp
from graspbench.problems import Formulation

from ..base import Cone, Objective, unbalanceable
from ..external import SolverAdapter
from .clarabel_solver import _ClarabelPhases, clarabel_build
from .qp_data import cone_data


class _ExactConeLinear(_ClarabelPhases, SolverAdapter):
    family = "socp"
    cone = Cone.EXACT
    requires = ("clarabel",)
    options = {"accuracy": "high", "form": "reduced", "max_iter": 200}

    def build(self, formulation: Formulation, options: Mapping[str, Any]) -> Any:
        import clarabel

        early = unbalanceable(formulation)
        if early is not None:
            return early
        n = formulation.n_contacts
        cd = cone_data(formulation, options["form"])
        dim, basis = cd.dim, cd.basis
        # Clarabel: A x + s = b; the cone slack is scale * f = scale * (offset + basis x).
        blocks = [cd.eq_matrix, -(cd.scale[:, None] * basis)]
        rhs = [cd.eq_rhs, cd.scale * cd.offset]
        n_eq = cd.eq_matrix.shape[0]
        cones: list[Any] = [clarabel.ZeroConeT(n_eq)] if n_eq else []
        if self.objective is Objective.SUM_NORMAL:
            cost = basis[0::3].sum(axis=0)
            cones.extend(clarabel.SecondOrderConeT(3) for _ in range(n))
        else:
            # x = [vars, t]; fn_i - t <= 0 as a nonnegative slack t - fn_i (placed before the cones).
            cost = np.zeros(dim + 1)
            cost[-1] = 1.0
            blocks = [np.hstack([b, np.zeros((b.shape[0], 1))]) for b in blocks]
            epigraph = np.hstack([basis[0::3], -np.ones((n, 1))])
            blocks.insert(1, epigraph)
            rhs.insert(1, -cd.offset[0::3])
            cones.append(clarabel.NonnegativeConeT(n))
            cones.extend(clarabel.SecondOrderConeT(3) for _ in range(n))
        no_hessian = sp.csc_matrix((len(cost), len(cost)))
        return clarabel_build(no_hessian, cost, np.vstack(blocks), np.concatenate(rhs), cones, options, cd, dim)


class SocpSumNormal(_ExactConeLinear):
    name = "socp-sum-normal"
    description = "Exact friction cones: min sum of normal forces (Clarabel's own API)"
    objective = Objective.SUM_NORMAL


class SocpMaxNormal(_ExactConeLinear):
    name = "socp-max-normal"
    description = "Exact friction cones: min the largest normal force (epigraph; Clarabel's own API)"
    objective = Objective.MAX_NORMAL
