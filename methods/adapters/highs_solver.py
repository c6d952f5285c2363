"""HiGHS through highspy: ``qp-highs`` (the pyramid QP) and the linear programs on the pyramid,
``lp-sum-normal`` (min sum_i fn_i, Kerr-Roth style) and ``lp-max-normal`` (min max_i fn_i, an
epigraph variable t with fn_i <= t, Cheng-Orin style).

Both LPs are bounded whenever feasible (the pyramid makes fn >= 0), but their optimum is often
not unique: the forces are the vertex HiGHS returns. Presolve is off (about 2x faster on these
small dense problems). The accuracy knob sets the primal and dual feasibility
tolerances (and the optimality tolerance). The build phase passes the model to a Highs instance,
the solve phase is ``run``. HiGHS has no warm start here (its hot start after a change of row
bounds was unreliable on these problems); along a trajectory ``qp-highs`` changes its row bounds in
place and solves cold. The LPs' epigraph rows depend on f_p, so they are rebuilt.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from graspbench.problems.model import FEATURES

from ..base import ACCURACY, MethodResult, Objective, Status
from ..external import ExternalQpMethod
from .qp_data import QpData, QuietStdout, csc_parts, row_bounds, stacked_rows

_banner_silenced = False


def new_highs() -> Any:
    """A fresh, silent Highs instance (the first one of a process prints a banner: swallowed)."""
    global _banner_silenced
    import highspy

    if not _banner_silenced:
        with QuietStdout():
            highs = highspy.Highs()
        _banner_silenced = True
    else:
        highs = highspy.Highs()
    highs.setOptionValue("output_flag", False)
    return highs


def highs_status(highs: Any) -> tuple[Status, str]:
    import highspy

    code = highs.getModelStatus()
    s = highspy.HighsModelStatus
    table = {
        s.kOptimal: Status.OPTIMAL,
        s.kInfeasible: Status.INFEASIBLE,
        # Every objective here is bounded below on the pyramid, so "unbounded or infeasible" is infeasible.
        s.kUnboundedOrInfeasible: Status.INFEASIBLE,
        s.kIterationLimit: Status.ITERATION_LIMIT,
        s.kTimeLimit: Status.TIME_LIMIT,
    }
    return table.get(code, Status.NUMERICAL_ERROR), f"highs: {highs.modelStatusToString(code)}"


@dataclass(eq=False, slots=True)
class BuiltHighs:
    """A Highs instance holding the model; forces from the first ``dim`` entries of its solution."""

    highs: Any
    data: QpData
    dim: int
    counts_qp: bool  # a QP: iterations are simplex (the feasible start) plus QP iterations
    clock_start: float = 0.0  # HiGHS's run-time clock adds up over an instance's runs: read before each


def highs_build(
    cost: np.ndarray,
    matrix: np.ndarray,
    row_lower: np.ndarray,
    row_upper: np.ndarray,
    options: Mapping[str, Any],
    data: QpData,
    hessian_diagonal: float | None = None,
) -> BuiltHighs:
    """min cost.x (+ hessian_diagonal ||x||^2 / 2) s.t. row_lower <= matrix x <= row_upper, x free,
    passed to a fresh Highs instance with graspbench's options."""
    import highspy

    n = len(cost)
    inf = highspy.kHighsInf
    lp = highspy.HighsLp()
    lp.num_col_ = n
    lp.num_row_ = matrix.shape[0]
    lp.col_cost_ = np.asarray(cost, float)
    lp.col_lower_ = np.full(n, -inf)
    lp.col_upper_ = np.full(n, inf)
    lp.row_lower_ = np.where(np.isfinite(row_lower), row_lower, -inf)
    lp.row_upper_ = np.where(np.isfinite(row_upper), row_upper, inf)
    start, index, value = csc_parts(matrix)
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_ = start
    lp.a_matrix_.index_ = index
    lp.a_matrix_.value_ = value
    model = highspy.HighsModel()
    model.lp_ = lp
    if hessian_diagonal is not None:
        model.hessian_.dim_ = n
        model.hessian_.format_ = highspy.HessianFormat.kTriangular
        model.hessian_.start_ = np.arange(n + 1, dtype=np.int32)
        model.hessian_.index_ = np.arange(n, dtype=np.int32)
        model.hessian_.value_ = np.full(n, hessian_diagonal)
    highs = new_highs()
    tol = max(ACCURACY[options["accuracy"]], 1e-10)  # HiGHS rejects tolerances below 1e-10
    highs.setOptionValue("primal_feasibility_tolerance", tol)
    highs.setOptionValue("dual_feasibility_tolerance", tol)
    highs.setOptionValue("optimality_tolerance", tol)
    highs.setOptionValue("presolve", "off")  # nothing to presolve in these small dense problems
    if hessian_diagonal is None:
        highs.setOptionValue("simplex_iteration_limit", int(options["max_iter"]))
    else:
        highs.setOptionValue("qp_iteration_limit", int(options["max_iter"]))
    highs.passModel(model)
    return BuiltHighs(highs, data, data.n, hessian_diagonal is not None)


def highs_update(built: BuiltHighs, lower: np.ndarray, upper: np.ndarray) -> None:
    """New row bounds in place; the next run starts cold (clearSolver): HiGHS's hot start after a
    change of row bounds was unreliable on these problems."""
    import highspy

    inf = highspy.kHighsInf
    rows = lower.size
    built.highs.changeRowsBounds(
        rows,
        np.arange(rows, dtype=np.int32),
        np.where(np.isfinite(lower), lower, -inf),
        np.where(np.isfinite(upper), upper, inf),
    )
    built.highs.clearSolver()
    built.clock_start = built.highs.getRunTime()


class _HighsPhases:
    """The solve and result phases shared by the HiGHS adapters."""

    def solve_built(self, built: BuiltHighs, options: Mapping[str, Any], warm_start: Any = None) -> Any:
        return built.highs.run()

    def to_result(self, built: BuiltHighs, raw: Any, options: Mapping[str, Any]) -> MethodResult:
        highs = built.highs
        status, message = highs_status(highs)
        info = highs.getInfo()
        # The QP solver starts from a feasible point found by simplex: count both.
        counts = [info.simplex_iteration_count] + ([info.qp_iteration_count] if built.counts_qp else [])
        iterations = sum(max(0, int(c)) for c in counts)  # a count is -1 after a solve error
        solver_time = {"solver_time_s": float(highs.getRunTime()) - built.clock_start}
        if status is not Status.OPTIMAL:
            return MethodResult.failure(status, message, iterations, **solver_time)
        x = np.array(highs.getSolution().col_value)[: built.dim]
        return MethodResult(status, built.data.to_forces(x), iterations, message, None, solver_time)


class QpHighs(_HighsPhases, ExternalQpMethod):
    supports = frozenset(FEATURES)  # the faces and limits are rows of its QP (qp_data)
    name = "qp-highs"
    description = "The pyramid QP through HiGHS's QP solver (highspy, own API)"
    family = "active-set"
    requires = ("highspy",)

    def prepare(self, options: Mapping[str, Any]) -> None:
        new_highs()  # the first instance of a process prints a banner (swallowed): not in a timing

    def build_qp(self, data: QpData, options: Mapping[str, Any]) -> BuiltHighs:
        matrix, lower, upper = stacked_rows(data)
        return highs_build(np.zeros(data.n), matrix, lower, upper, options, data, 2.0)

    def update_qp(self, built: BuiltHighs, data: QpData) -> bool:
        highs_update(built, *row_bounds(data))
        return True


class _NormalForceLp(_HighsPhases, ExternalQpMethod):
    """min sum_i fn_i or max_i fn_i over the pyramid, in f (full) or h (reduced)."""
    supports = frozenset(FEATURES)  # the faces and limits are rows of its QP (qp_data)

    family = "lp"
    requires = ("highspy",)

    def prepare(self, options: Mapping[str, Any]) -> None:
        new_highs()  # the first instance of a process prints a banner (swallowed): not in a timing

    def build_qp(self, data: QpData, options: Mapping[str, Any]) -> BuiltHighs:
        # fn_i = offset[3i] + basis[3i] x in either form (at each contact's fn for the other
        # contact models: W is 1 there, so the scaled rows are fn's own).
        index = slice(0, None, 3) if data.normal_index is None else data.normal_index
        normal_rows, normal_offset = data.basis[index], data.offset[index]
        n = normal_rows.shape[0]
        matrix, lower, upper = stacked_rows(data)
        dim = matrix.shape[1]
        if self.objective is Objective.SUM_NORMAL:
            cost = normal_rows.sum(axis=0)  # the offsets' sum is a constant
        else:
            # Epigraph: x = [vars, t], min t s.t. normal_rows vars - t <= -normal_offset.
            cost = np.zeros(dim + 1)
            cost[-1] = 1.0
            matrix = np.block([[matrix, np.zeros((matrix.shape[0], 1))], [normal_rows, -np.ones((n, 1))]])
            lower = np.concatenate([lower, np.full(n, -np.inf)])
            upper = np.concatenate([upper, -normal_offset])
        built = highs_build(cost, matrix, lower, upper, options, data)
        built.dim = dim
        return built


class LpSumNormal(_NormalForceLp):
    name = "lp-sum-normal"
    description = "LP on the pyramid: min sum of normal forces (HiGHS simplex via highspy)"
    objective = Objective.SUM_NORMAL


class LpMaxNormal(_NormalForceLp):
    name = "lp-max-normal"
    description = "LP on the pyramid: min the largest normal force (epigraph; HiGHS simplex via highspy)"
    objective = Objective.MAX_NORMAL
