"""The modelling layer's cost: ``qp-cvxpy`` (the pyramid QP) and ``socp-cvxpy`` (exact cones),
both min ||f||^2 through cvxpy with the Clarabel backend and ``qp-clarabel``'s settings, so the
difference from ``qp-clarabel`` / ``socp-clarabel`` is cvxpy's own overhead.

Each problem is DPP-parametrized and built once per shape (form, n, rows, rank), cached, and
re-solved with new parameter values: cvxpy then skips canonicalization. The build phase sets the
parameters; the first build of a shape pays for the compile (``info["compiled"]`` says so;
``prepare`` cannot do it, having no shape). The solve phase is ``problem.solve``, which still
includes cvxpy's parameter-to-solver-data step: that is the modelling layer's cost.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from graspbench.problems import Formulation
from graspbench.problems.model import FEATURES

from ..base import Cone, MethodResult, Status, unbalanceable
from ..external import SolverAdapter
from .clarabel_solver import clarabel_settings
from .qp_data import cone_data, qp_data

CACHE_SIZE = 64
_problems: OrderedDict[tuple, tuple[Any, dict[str, Any], Any]] = OrderedDict()
CLARABEL_KEYS = (
    "max_iter",
    "tol_gap_abs",
    "tol_gap_rel",
    "tol_feas",
    "tol_ktratio",
    "tol_infeas_abs",
    "tol_infeas_rel",
)


def cvxpy_status(text: str) -> Status:
    table = {
        "optimal": Status.OPTIMAL,
        "infeasible": Status.INFEASIBLE,
        "infeasible_inaccurate": Status.INFEASIBLE,
        "user_limit": Status.ITERATION_LIMIT,
    }
    return table.get(text, Status.NUMERICAL_ERROR)


def _cached(key: tuple, build: Any) -> tuple[tuple[Any, dict[str, Any], Any], bool]:
    if key in _problems:
        _problems.move_to_end(key)
        return _problems[key], False
    entry = build()
    _problems[key] = entry
    if len(_problems) > CACHE_SIZE:
        _problems.popitem(last=False)
    return entry, True


def _pyramid_problem(form: str, dim: int, eq_rows: int, rows: int) -> tuple[Any, dict[str, Any], Any]:
    import cvxpy as cp

    x = cp.Variable(dim)
    params: dict[str, Any] = {"in_matrix": cp.Parameter((rows, dim)), "in_upper": cp.Parameter(rows)}
    constraints = [params["in_matrix"] @ x <= params["in_upper"]]
    if form == "full":
        params["eq_matrix"] = cp.Parameter((eq_rows, dim))
        params["eq_rhs"] = cp.Parameter(eq_rows)
        constraints.append(params["eq_matrix"] @ x == params["eq_rhs"])
    return cp.Problem(cp.Minimize(cp.sum_squares(x)), constraints), params, x


def _cone_problem(form: str, n: int, dim: int, eq_rows: int) -> tuple[Any, dict[str, Any], Any]:
    """f = offset + basis x; cone i: ||(f_t1, f_t2)_i|| <= mu_i fn_i, with mu folded into the data
    (a parameter times a parameter-times-variable product is not DPP)."""
    import cvxpy as cp

    x = cp.Variable(dim)
    params: dict[str, Any] = {}
    if form == "full":
        params["mu"] = cp.Parameter(n, nonneg=True)
        params["eq_matrix"] = cp.Parameter((eq_rows, dim))
        params["eq_rhs"] = cp.Parameter(eq_rows)
        normal = cp.multiply(params["mu"], x[0::3])
        tangent = cp.vstack([x[1::3], x[2::3]])
        constraints = [params["eq_matrix"] @ x == params["eq_rhs"]]
    else:
        for part in ("normal", "t1", "t2"):
            params[f"{part}_basis"] = cp.Parameter((n, dim))
            params[f"{part}_offset"] = cp.Parameter(n)
        normal = params["normal_basis"] @ x + params["normal_offset"]
        tangent = cp.vstack(
            [params["t1_basis"] @ x + params["t1_offset"], params["t2_basis"] @ x + params["t2_offset"]]
        )
        constraints = []
    constraints.append(cp.SOC(normal, tangent, axis=0))
    return cp.Problem(cp.Minimize(cp.sum_squares(x)), constraints), params, x


def _model_problem(
    form: str, dim: int, eq_rows: int, groups: tuple[tuple[int, int], ...], limits: int
) -> tuple[Any, dict[str, Any], Any]:
    """The exact cones of the other contact models (soft cones, limits), in either form: the cone
    slack ``scale * f`` (x = W f for a soft contact) as parameters ``B x + o`` per group of contacts
    of one cone dimension d (``groups``: (d, count)), ``||(B x + o)[1:d]|| <= (B x + o)[0]`` with mu
    folded into the normal rows; the limits ``L x <= u`` as parameters."""
    import cvxpy as cp

    x = cp.Variable(dim)
    params: dict[str, Any] = {}
    constraints = []
    if form == "full":
        params["eq_matrix"] = cp.Parameter((eq_rows, dim))
        params["eq_rhs"] = cp.Parameter(eq_rows)
        constraints.append(params["eq_matrix"] @ x == params["eq_rhs"])
    for d, count in groups:
        parts = []
        for k in range(d):
            params[f"g{d}_{k}_basis"] = cp.Parameter((count, dim))
            params[f"g{d}_{k}_offset"] = cp.Parameter(count)
            parts.append(params[f"g{d}_{k}_basis"] @ x + params[f"g{d}_{k}_offset"])
        constraints.append(cp.SOC(parts[0], cp.vstack(parts[1:]), axis=0))
    if limits:
        params["limit_matrix"] = cp.Parameter((limits, dim))
        params["limit_upper"] = cp.Parameter(limits)
        constraints.append(params["limit_matrix"] @ x <= params["limit_upper"])
    return cp.Problem(cp.Minimize(cp.sum_squares(x)), constraints), params, x


@dataclass(eq=False, slots=True)
class BuiltCvxpy:
    problem: Any  # a cached DPP problem with its parameters set
    variable: Any
    settings: dict[str, Any]  # Clarabel's settings as cvxpy's solve keywords
    to_forces: Any
    compiled: bool  # this build compiled the problem (the first of its shape)


class _CvxpyMethod(SolverAdapter):
    family = "modelling-layer"
    requires = ("cvxpy", "clarabel")
    options = {"accuracy": "high", "form": "reduced", "max_iter": 200}

    def solve_built(self, built: BuiltCvxpy, options: Mapping[str, Any], warm_start: Any = None) -> Any:
        import cvxpy as cp

        try:
            # warm_start=False: cvxpy would otherwise update the Clarabel solver of the previous solve
            # of this shape in place, and the iterates would depend on which problem a worker solved
            # before (different rows for --jobs 1 and 2, and repeats that are not cold).
            return built.problem.solve(solver=cp.CLARABEL, warm_start=False, **built.settings)
        except cp.error.SolverError as err:
            return err

    def to_result(self, built: BuiltCvxpy, raw: Any, options: Mapping[str, Any]) -> MethodResult:
        problem, compiled = built.problem, built.compiled
        if isinstance(raw, Exception):
            return MethodResult.failure(Status.NUMERICAL_ERROR, f"cvxpy: {raw}", compiled=compiled)
        stats = problem.solver_stats
        iterations = int(stats.num_iters or 0) if stats is not None else 0
        info = {"compiled": compiled}
        if stats is not None and stats.solve_time is not None:
            info["solver_time_s"] = float(stats.solve_time)
        status = cvxpy_status(problem.status)
        message = f"cvxpy/clarabel: {problem.status}"
        if status is Status.OPTIMAL and built.variable.value is None:
            status = Status.NUMERICAL_ERROR
        if status is not Status.OPTIMAL:
            return MethodResult.failure(status, message, iterations, **info)
        return MethodResult(status, built.to_forces(np.array(built.variable.value)), iterations, message, info=info)

    @staticmethod
    def _built(
        entry: tuple[Any, dict[str, Any], Any],
        compiled: bool,
        values: Mapping[str, Any],
        options: Mapping[str, Any],
        to_forces: Any,
    ) -> BuiltCvxpy:
        """A cached problem with its parameters set to ``values``."""
        problem, params, x = entry
        for name, value in values.items():
            params[name].value = np.array(value)
        settings = clarabel_settings(options["accuracy"], options["max_iter"])
        kwargs = {key: getattr(settings, key) for key in CLARABEL_KEYS}
        return BuiltCvxpy(problem, x, kwargs, to_forces, compiled)


class QpCvxpy(_CvxpyMethod):
    name = "qp-cvxpy"
    description = "The pyramid QP through cvxpy (DPP, built once per shape) with Clarabel: the modelling layer's cost"
    cone = Cone.PYRAMID
    supports = frozenset(FEATURES)

    def build(self, formulation: Formulation, options: Mapping[str, Any]) -> Any:
        early = unbalanceable(formulation)
        if early is not None:
            return early
        # A zero-dimensional reduced problem has no variable for cvxpy: solve it in f.
        data = qp_data(formulation, "full" if formulation.null_dim == 0 else options["form"])
        values = {"in_matrix": data.in_matrix, "in_upper": data.in_upper}
        if data.form == "full":
            values.update(eq_matrix=data.eq_matrix, eq_rhs=data.eq_rhs)
        key = ("qp", data.form, data.n, data.n_eq, data.n_in)
        entry, compiled = _cached(key, lambda: _pyramid_problem(data.form, data.n, data.n_eq, data.n_in))
        return self._built(entry, compiled, values, options, data.to_forces)


class SocpCvxpy(_CvxpyMethod):
    name = "socp-cvxpy"
    description = "Exact friction cones, min ||f||^2, through cvxpy (DPP, built once per shape) with Clarabel"
    cone = Cone.EXACT
    supports = frozenset(FEATURES)

    def build(self, formulation: Formulation, options: Mapping[str, Any]) -> Any:
        early = unbalanceable(formulation)
        if early is not None:
            return early
        n = formulation.n_contacts
        cd = cone_data(formulation, options["form"])  # the full form when the null space is empty
        if formulation.scaled or cd.limit_matrix is not None:
            return self._build_models(formulation, cd, options)
        if cd.form == "full":
            values = {"mu": formulation.mu, "eq_matrix": cd.eq_matrix, "eq_rhs": cd.eq_rhs}
        else:
            basis, offset = cd.scale[:, None] * cd.basis, cd.scale * cd.offset  # mu folded into fn
            values = {}
            for k, part in enumerate(("normal", "t1", "t2")):
                values[f"{part}_basis"] = basis[k::3]
                values[f"{part}_offset"] = offset[k::3]
        n_eq = cd.eq_matrix.shape[0]
        key = ("socp", cd.form, n, cd.dim, n_eq)
        entry, compiled = _cached(key, lambda: _cone_problem(cd.form, n, cd.dim, n_eq))
        return self._built(entry, compiled, values, options, cd.to_forces)

    def _build_models(self, formulation: Formulation, cd: Any, options: Mapping[str, Any]) -> Any:
        dims = np.array(cd.dims or [3] * formulation.n_contacts)
        starts = np.concatenate([[0], np.cumsum(dims)])[:-1]
        basis, offset = cd.scale[:, None] * cd.basis, cd.scale * cd.offset  # mu folded into fn
        values: dict[str, Any] = {}
        groups = []
        for d in (3, 4):
            members = starts[dims == d]
            if not len(members):
                continue
            groups.append((d, len(members)))
            for k in range(d):
                values[f"g{d}_{k}_basis"] = basis[members + k]
                values[f"g{d}_{k}_offset"] = offset[members + k]
        n_eq = cd.eq_matrix.shape[0]
        if cd.form == "full":
            values.update(eq_matrix=cd.eq_matrix, eq_rhs=cd.eq_rhs)
        limits = 0 if cd.limit_matrix is None else cd.limit_matrix.shape[0]
        if limits:
            values.update(limit_matrix=cd.limit_matrix, limit_upper=cd.limit_upper)
        key = ("socp-models", cd.form, cd.dim, n_eq, tuple(groups), limits)
        entry, compiled = _cached(key, lambda: _model_problem(cd.form, cd.dim, n_eq, tuple(groups), limits))
        return self._built(entry, compiled, values, options, cd.to_forces)
