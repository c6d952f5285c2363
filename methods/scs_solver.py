"""``socp-scs``: exact friction cones, min ||f||^2, through SCS's own API (``scs.SCS``).

SCS is a first-order (ADMM, Anderson-accelerated) conic solver; its default eps 1e-4 is far too
loose, so the accuracy knob sets eps_abs = eps_rel = tol and eps_infeas. The linear solver is
QDLDL (the automatic choice picked MKL, ~2x slower on these problems). A fresh solver object per
solve keeps cold timings cold (a reused one keeps its adapted scale); a warm start passes the
previous x, y, s.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from problems import Formulation

from ._qp_data import SolverAdapter, cone_data, diagonal_csc, to_csc, warm_vectors
from .base import ACCURACY, Cone, MethodResult, Status, unbalanceable

# SCS status values (scs/include/glbopts.h).
SCS_STATUS = {
    1: Status.OPTIMAL,
    2: Status.NUMERICAL_ERROR,  # solved inaccurate: not at the requested accuracy
    -2: Status.INFEASIBLE,
    -7: Status.INFEASIBLE,  # infeasible inaccurate: SCS's best guess is a Farkas certificate
}


class SocpScs(SolverAdapter):
    name = "socp-scs"
    description = "Exact friction cones, min ||f||^2, through SCS's own API (ADMM conic solver)"
    family = "first-order"
    cone = Cone.EXACT
    requires = ("scs",)
    supports_warm_start = True
    options = {"accuracy": "high", "form": "reduced", "max_iter": 100000}

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        import scs

        early = unbalanceable(formulation)
        if early is not None:
            return early
        cd = cone_data(formulation, options["form"])
        dim = cd.dim
        # SCS: A x + s = b, s in {0}^eq x SOC(3)^n; the cone slack is scale * f.
        a = np.vstack([cd.eq_matrix, -(cd.scale[:, None] * cd.basis)])
        b = np.concatenate([cd.eq_rhs, cd.scale * cd.offset])
        data = {
            "P": diagonal_csc(dim, 2.0),
            "A": to_csc(a),
            "b": b,
            "c": np.zeros(dim),
        }
        cone = {"z": cd.eq_matrix.shape[0], "q": [3] * formulation.n_contacts}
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
        key = (self.name, cd.form, dim, a.shape[0])
        warm = warm_vectors(warm_start, key, (dim, a.shape[0], a.shape[0]))
        if warm is None:
            sol = solver.solve(warm_start=False)
        else:
            sol = solver.solve(warm_start=True, x=warm[0], y=warm[1], s=warm[2])
        info = sol["info"]
        code = int(info["status_val"])
        status = SCS_STATUS.get(code, Status.NUMERICAL_ERROR)
        iterations = int(info["iter"])
        if code == 0 or (status is Status.NUMERICAL_ERROR and iterations >= options["max_iter"]):
            status = Status.ITERATION_LIMIT
        message = f"scs: {info['status']}"
        if status is not Status.OPTIMAL:
            return MethodResult.failure(status, message, iterations)
        x, y, s = (np.array(sol[k]) for k in ("x", "y", "s"))
        return MethodResult(status, cd.to_forces(x), iterations, message, (key, x, y, s))
