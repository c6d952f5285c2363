"""``socp-scs``: exact friction cones, min ||f||^2, through SCS's own API (``scs.SCS``).

SCS is a first-order (ADMM, Anderson-accelerated) conic solver; its default eps 1e-4 is far too
loose, so the accuracy knob sets eps_abs = eps_rel = tol and eps_infeas. The linear solver is
QDLDL (the automatic choice picked MKL, ~2x slower on these problems). The solver object is made
(and its KKT matrix factored) in the build phase, a fresh one per cold solve (a reused one keeps
its adapted scale); a warm start passes the previous x, y, s; along a trajectory b is updated in
place (``SCS.update``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from graspbench.problems import Formulation
from graspbench.problems.model import FEATURES

from ..base import ACCURACY, Cone, MethodResult, Status, unbalanceable
from ..external import SolverAdapter
from .qp_data import (
    ConeData,
    cone_data,
    cone_rhs,
    cone_rows,
    cone_sizes,
    diagonal_csc,
    n_limits,
    to_csc,
    updated_cone_data,
    warm_vectors,
)

# SCS status values (scs/include/glbopts.h).
SCS_STATUS = {
    1: Status.OPTIMAL,
    2: Status.NUMERICAL_ERROR,  # solved inaccurate: not at the requested accuracy
    -2: Status.INFEASIBLE,
    -7: Status.INFEASIBLE,  # infeasible inaccurate: SCS's best guess is a Farkas certificate
}


def _scs_order(cd: Any) -> np.ndarray:
    """The rows of ``cone_rows`` in SCS's cone order: zero, nonnegative (the limits), second-order."""
    k, n_eq = n_limits(cd), cd.eq_matrix.shape[0]
    total = n_eq + cd.scale.size + k
    return np.concatenate([np.arange(n_eq), np.arange(total - k, total), np.arange(n_eq, total - k)])


def _scs_rhs(cd: Any) -> np.ndarray:
    return cone_rhs(cd)[_scs_order(cd)] if n_limits(cd) else cone_rhs(cd)


@dataclass(eq=False, slots=True)
class BuiltScs:
    solver: Any  # an scs.SCS object (set up: its KKT matrix factored)
    data: ConeData
    key: tuple  # the warm-state key: (method, form, dim, rows)


class SocpScs(SolverAdapter):
    name = "socp-scs"
    description = "Exact friction cones, min ||f||^2, through SCS's own API (ADMM conic solver)"
    family = "first-order"
    cone = Cone.EXACT
    requires = ("scs",)
    supports_warm_start = True
    supports = frozenset(FEATURES)
    options = {"accuracy": "high", "form": "reduced", "max_iter": 100000}

    def build(self, formulation: Formulation, options: Mapping[str, Any]) -> Any:
        import scs

        early = unbalanceable(formulation)
        if early is not None:
            return early
        cd = cone_data(formulation, options["form"])
        dim = cd.dim
        # SCS: A x + s = b, s in {0}^eq x SOC(3 or 4)^n x R+^limits; the cone slack is scale * f.
        # SCS orders its cones zero, nonnegative, second-order: the limit rows move ahead of the cones.
        a = cone_rows(cd)[_scs_order(cd)]
        b = _scs_rhs(cd)
        k, n_eq = n_limits(cd), cd.eq_matrix.shape[0]
        data = {"P": diagonal_csc(dim, 2.0), "A": to_csc(a), "b": b, "c": np.zeros(dim)}
        cone = {"z": n_eq, "l": k, "q": cone_sizes(cd, formulation.n_contacts)}
        tol = ACCURACY[options["accuracy"]]
        solver = scs.SCS(
            data,
            cone,
            linear_solver=scs.LinearSolver.QDLDL,
            eps_abs=tol,
            eps_rel=tol,
            eps_infeas=min(1e-9, tol),
            max_iters=int(options["max_iter"]),
            verbose=False,
        )
        return BuiltScs(solver, cd, (self.name, cd.form, dim, a.shape[0]))

    def update(self, built: Any, formulation: Formulation, options: Mapping[str, Any]) -> bool:
        if not isinstance(built, BuiltScs) or unbalanceable(formulation) is not None:
            return False
        cd = updated_cone_data(built.data, formulation)
        built.solver.update(b=_scs_rhs(cd))
        built.data = cd
        return True

    def solve_built(self, built: BuiltScs, options: Mapping[str, Any], warm_start: Any = None) -> Any:
        if warm_start is not None:
            rows = built.key[3]
            warm = warm_vectors(warm_start, built.key, (built.data.dim, rows, rows))
            if warm is not None:
                return built.solver.solve(warm_start=True, x=warm[0], y=warm[1], s=warm[2])
        return built.solver.solve(warm_start=False)

    def to_result(self, built: BuiltScs, raw: Any, options: Mapping[str, Any]) -> MethodResult:
        info = raw["info"]
        code = int(info["status_val"])
        status = SCS_STATUS.get(code, Status.NUMERICAL_ERROR)
        iterations = int(info["iter"])
        if code == 0 or (status is Status.NUMERICAL_ERROR and iterations >= options["max_iter"]):
            status = Status.ITERATION_LIMIT
        message = f"scs: {info['status']}"
        solver_time = {"solver_time_s": float(info["solve_time"]) * 1e-3}  # SCS reports milliseconds
        if status is not Status.OPTIMAL:
            return MethodResult.failure(status, message, iterations, **solver_time)
        x, y, s = (np.array(raw[k]) for k in ("x", "y", "s"))
        return MethodResult(status, built.data.to_forces(x), iterations, message, (built.key, x, y, s), solver_time)
