"""Clarabel through its own API: ``socp-clarabel`` (exact cones) and ``qp-clarabel`` (pyramid QP).

At ``accuracy=high`` these are graspbench's references. Both default to the null-space form, which
has no equality rows, so a rank-deficient G (a pinch) poses no degenerate equalities; ``form=full``
solves in f with the 6 equalities G f = -w.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import scipy.sparse as sp

from problems import Formulation

from ._qp_data import QpData, SolverAdapter, _QpMethod, cone_data
from .base import ACCURACY, Cone, MethodResult, Status, unbalanceable


def clarabel_settings(accuracy: str, max_iter: int) -> Any:
    import clarabel

    tol = ACCURACY[accuracy]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = max_iter
    settings.tol_gap_abs = tol
    settings.tol_gap_rel = tol
    settings.tol_feas = tol
    settings.tol_ktratio = min(1e-6, tol)
    settings.tol_infeas_abs = min(1e-8, tol)
    settings.tol_infeas_rel = min(1e-8, tol)
    return settings


def clarabel_status(solution: Any) -> tuple[Status, str]:
    import clarabel

    code = solution.status
    table = {
        clarabel.SolverStatus.Solved: Status.OPTIMAL,
        clarabel.SolverStatus.PrimalInfeasible: Status.INFEASIBLE,
        clarabel.SolverStatus.AlmostPrimalInfeasible: Status.INFEASIBLE,
        clarabel.SolverStatus.MaxIterations: Status.ITERATION_LIMIT,
        clarabel.SolverStatus.MaxTime: Status.TIME_LIMIT,
    }
    return table.get(code, Status.NUMERICAL_ERROR), f"clarabel: {code}"


def clarabel_solve(
    objective_dim: int,
    constraint: np.ndarray,
    rhs: np.ndarray,
    cones: list[Any],
    options: Mapping[str, Any],
    to_forces: Any,
) -> MethodResult:
    """min ||x||^2 s.t. constraint x + s = rhs, s in cones; forces from x by ``to_forces``.

    The cones are homogeneous, so the solution scales with rhs: solving with rhs / c and scaling
    x back by c makes Clarabel's absolute tolerances relative to the wrench (a wrench of 1e6 is
    not called infeasible, nor one of 1e-3 solved loosely).
    """
    import clarabel

    rhs = np.asarray(rhs, float)
    c = float(np.max(np.abs(rhs))) if rhs.size else 0.0
    c = c if c > 0.0 else 1.0
    p = sp.identity(objective_dim, format="csc") * 2.0
    q = np.zeros(objective_dim)
    settings = clarabel_settings(options["accuracy"], options["max_iter"])
    solver = clarabel.DefaultSolver(p, q, sp.csc_matrix(constraint), rhs / c, cones, settings)
    solution = solver.solve()
    status, message = clarabel_status(solution)
    iterations = int(solution.iterations)
    if status is not Status.OPTIMAL:
        return MethodResult.failure(status, message, iterations)
    return MethodResult(status, to_forces(np.array(solution.x) * c), iterations, message)


class _ClarabelMethod(SolverAdapter):
    family = "interior-point"
    requires = ("clarabel",)
    options = {"accuracy": "high", "form": "reduced", "max_iter": 200}


class SocpClarabel(_ClarabelMethod):
    name = "socp-clarabel"
    description = "Exact friction cones, min ||f||^2, Clarabel's own API (the exact-cone reference)"
    cone = Cone.EXACT

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        import clarabel

        early = unbalanceable(formulation)
        if early is not None:
            return early
        cd = cone_data(formulation, options["form"])
        # The cone slack is scale * f = scale * (offset + basis x): diag(mu_i, 1, 1) f_i in SOC(3).
        a = np.vstack([cd.eq_matrix, -(cd.scale[:, None] * cd.basis)])
        rhs = np.concatenate([cd.eq_rhs, cd.scale * cd.offset])
        n_eq = cd.eq_matrix.shape[0]
        cones = [clarabel.ZeroConeT(n_eq)] if n_eq else []
        cones += [clarabel.SecondOrderConeT(3) for _ in range(formulation.n_contacts)]
        return clarabel_solve(cd.dim, a, rhs, cones, options, cd.to_forces)


class QpClarabel(_QpMethod):
    name = "qp-clarabel"
    description = "The pyramid QP through Clarabel's own API (the pyramid reference)"
    family = "interior-point"
    requires = ("clarabel",)
    options = _ClarabelMethod.options

    def solve_qp(self, data: QpData, options: Mapping[str, Any], warm_start: Any) -> MethodResult:
        import clarabel

        a = np.vstack([data.eq_matrix, data.in_matrix])
        rhs = np.concatenate([data.eq_rhs, data.in_upper])
        cones = ([clarabel.ZeroConeT(data.n_eq)] if data.n_eq else []) + [clarabel.NonnegativeConeT(data.n_in)]
        return clarabel_solve(data.n, a, rhs, cones, options, data.to_forces)
