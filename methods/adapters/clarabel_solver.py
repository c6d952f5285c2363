"""Clarabel through its own API: ``socp-clarabel`` (exact cones) and ``qp-clarabel`` (pyramid QP).

At ``accuracy=high`` these are graspbench's references. Both default to the null-space form, which
has no equality rows, so a rank-deficient G (a pinch) poses no degenerate equalities; ``form=full``
solves in f with the 6 equalities G f = -w.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from graspbench.problems import Formulation
from graspbench.problems.model import FEATURES

from ..base import ACCURACY, Cone, MethodResult, Status, unbalanceable
from ..external import ExternalQpMethod, SolverAdapter
from .qp_data import (
    QpData,
    cone_data,
    cone_rhs,
    cone_rows,
    cone_sizes,
    diagonal_csc,
    n_limits,
    stacked_rows,
    to_csc,
    updated_cone_data,
)

ALL_FEATURES = frozenset(FEATURES)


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


@dataclass(eq=False, slots=True)
class BuiltClarabel:
    """A Clarabel solver set up on min ||x||^2 (or a linear cost) s.t. A x + s = rhs / scale, s in
    the cones; forces from x * scale by ``data.to_forces`` (``data`` a QpData or ConeData)."""

    solver: Any
    scale: float
    data: Any
    dim: int  # the leading entries of x that ``data.to_forces`` takes (an epigraph variable follows)


def rhs_scale(rhs: np.ndarray) -> float:
    """The cones are homogeneous, so the solution scales with rhs: solving with rhs / c and scaling
    x back by c makes Clarabel's absolute tolerances relative to the wrench (a wrench of 1e6 is
    not called infeasible, nor one of 1e-3 solved loosely)."""
    c = float(np.max(np.abs(rhs))) if rhs.size else 0.0
    return c if c > 0.0 else 1.0


def clarabel_build(
    cost_hessian: Any,
    cost: np.ndarray,
    constraint: np.ndarray,
    rhs: np.ndarray,
    cones: list[Any],
    options: Mapping[str, Any],
    data: Any,
    dim: int | None = None,
) -> BuiltClarabel:
    """A Clarabel solver for min x^T P x / 2 + cost.x s.t. constraint x + s = rhs, s in cones (its
    constructor does the setup: equilibration and the KKT system's symbolic factorization)."""
    import clarabel

    rhs = np.asarray(rhs, float)
    c = rhs_scale(rhs)
    settings = clarabel_settings(options["accuracy"], options["max_iter"])
    solver = clarabel.DefaultSolver(cost_hessian, cost, to_csc(constraint), rhs / c, cones, settings)
    return BuiltClarabel(solver, c, data, len(cost) if dim is None else dim)


def clarabel_update(built: BuiltClarabel, rhs: np.ndarray) -> bool:
    """New right-hand sides in place (same matrices and cones), when Clarabel allows it."""
    if not built.solver.is_data_update_allowed():
        return False
    built.scale = rhs_scale(rhs)
    built.solver.update(b=np.asarray(rhs, float) / built.scale)
    return True


def clarabel_result(built: BuiltClarabel, solution: Any) -> MethodResult:
    status, message = clarabel_status(solution)
    iterations = int(solution.iterations)
    solver_time = {"solver_time_s": float(solution.solve_time)}
    if status is not Status.OPTIMAL:
        return MethodResult.failure(status, message, iterations, **solver_time)
    x = np.array(solution.x)[: built.dim] * built.scale
    faces = None
    if isinstance(built.data, QpData):  # the pyramid QP: z of the face rows (after the equalities) is lam
        faces = np.array(solution.z)[built.data.n_eq :] * built.scale
    return MethodResult(status, built.data.to_forces(x), iterations, message, info=solver_time, multipliers=faces)


class _ClarabelPhases:
    """The solve and result phases shared by every Clarabel adapter (the build differs)."""

    def solve_built(self, built: BuiltClarabel, options: Mapping[str, Any], warm_start: Any = None) -> Any:
        return built.solver.solve()

    def to_result(self, built: BuiltClarabel, raw: Any, options: Mapping[str, Any]) -> MethodResult:
        return clarabel_result(built, raw)


class _ClarabelMethod(_ClarabelPhases, SolverAdapter):
    family = "interior-point"
    requires = ("clarabel",)
    options = {"accuracy": "high", "form": "reduced", "max_iter": 200}


class SocpClarabel(_ClarabelMethod):
    name = "socp-clarabel"
    description = "Exact friction cones, min ||f||^2, Clarabel's own API (the exact-cone reference)"
    cone = Cone.EXACT
    supports = ALL_FEATURES

    def build(self, formulation: Formulation, options: Mapping[str, Any]) -> Any:
        import clarabel

        early = unbalanceable(formulation)
        if early is not None:
            return early
        cd = cone_data(formulation, options["form"])
        # The cone slack is scale * f = scale * (offset + basis x): diag(mu_i, 1, 1) f_i in SOC(3),
        # diag(mu_i, 1, 1, 1) x_i in SOC(4) for a soft contact (x = W f); then the limits.
        a = cone_rows(cd)
        n_eq = cd.eq_matrix.shape[0]
        cones = [clarabel.ZeroConeT(n_eq)] if n_eq else []
        cones += [clarabel.SecondOrderConeT(d) for d in cone_sizes(cd, formulation.n_contacts)]
        if n_limits(cd):
            cones.append(clarabel.NonnegativeConeT(n_limits(cd)))
        return clarabel_build(diagonal_csc(cd.dim, 2.0), np.zeros(cd.dim), a, cone_rhs(cd), cones, options, cd)

    def update(self, built: Any, formulation: Formulation, options: Mapping[str, Any]) -> bool:
        if not isinstance(built, BuiltClarabel) or unbalanceable(formulation) is not None:
            return False
        cd = updated_cone_data(built.data, formulation)
        if not clarabel_update(built, cone_rhs(cd)):
            return False
        built.data = cd
        return True


class QpClarabel(_ClarabelPhases, ExternalQpMethod):
    name = "qp-clarabel"
    description = "The pyramid QP through Clarabel's own API (the pyramid reference)"
    family = "interior-point"
    supports = ALL_FEATURES
    requires = ("clarabel",)
    options = _ClarabelMethod.options

    def build_qp(self, data: QpData, options: Mapping[str, Any]) -> BuiltClarabel:
        import clarabel

        matrix, _, upper = stacked_rows(data)
        cones = ([clarabel.ZeroConeT(data.n_eq)] if data.n_eq else []) + [clarabel.NonnegativeConeT(data.n_in)]
        return clarabel_build(diagonal_csc(data.n, 2.0), np.zeros(data.n), matrix, upper, cones, options, data)

    def update_qp(self, built: BuiltClarabel, data: QpData) -> bool:
        return clarabel_update(built, np.concatenate([data.eq_rhs, data.in_upper]))
