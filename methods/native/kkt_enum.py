"""``kkt-enum``: the paper's Section 3.2, enumeration of active sets with the KKT test.

Active sets A are tried in order of size 0, 1, ..., dim h (lexicographic within a size); a set
whose rows of R are linearly dependent is skipped. For each other set the equality-constrained
least-norm system min ||h||^2 s.t. R_A h = -b_A is solved (h = -R_A^T lam_A / 2,
R_A R_A^T lam_A = 2 b_A, through a QR kept for the unchanged prefix of consecutive sets), and the
first set meeting every KKT condition is accepted: primal feasible, R h + b <= tol, and
lam_A >= -tol, with tol = ACCURACY[accuracy] * max(1, ||w||).

Exact but exponential. ``budget`` bounds the systems solved (and, separately, the dependent sets
skipped): beyond it the answer is ``budget_exhausted``; ``iterations`` is the number of systems
solved. When every set up to size dim h fails, the answer is ``infeasible``: a convex QP with a
feasible point has a KKT point with at most dim h linearly independent active constraints.

Compiled with numba when installed (``methods.compiled.kernels.kkt_enumerate``), else the same code runs
as Python. Warm starts are meaningless for an enumeration and are ignored.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from graspbench.problems import Formulation

from ..base import ACCURACY, Cone, Method, MethodResult, Option, Status, accuracy_option, unbalanceable
from ..compiled.codes import KKT_BUDGET, KKT_FOUND
from .backend import backend_kernel, backend_option
from .dual_active_set import call_kernel, compile_for_formulations

# A row within this relative distance of the span of the rows chosen before it is dependent.
DEPENDENCE_TOLERANCE = 1e-9


class KktEnumeration(Method):
    name = "kkt-enum"
    description = "The paper's Section 3.2: active sets by size, least-norm systems, first KKT point (exact)"
    family = "enumeration"
    cone = Cone.PYRAMID
    options = {"accuracy": accuracy_option("high"), "budget": Option(200_000, above=0), "backend": backend_option()}

    @staticmethod
    def kernel(options: Mapping[str, Any]) -> Callable[..., tuple]:
        return backend_kernel("kkt_enumerate", options["backend"])

    def prepare(self, options: Mapping[str, Any]) -> None:
        compile_for_formulations(self.kernel(options), 1e-9, 10, DEPENDENCE_TOLERANCE)

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        early = unbalanceable(formulation)
        if early is not None:
            return early
        kernel = self.kernel(options)
        accuracy, budget = ACCURACY[options["accuracy"]], int(options["budget"])
        forces, lam, active, solved, skipped, code = call_kernel(
            kernel, formulation, accuracy, budget, DEPENDENCE_TOLERANCE
        )
        info = {"systems_solved": solved, "dependent_sets_skipped": skipped}
        if code == KKT_FOUND:
            return MethodResult(
                Status.OPTIMAL,
                forces,
                solved,
                f"KKT point on an active set of {active.size} faces after {solved} systems "
                f"({skipped} dependent sets skipped)",
                None,
                {**info, "dual": lam, "active": active},
            )
        if code == KKT_BUDGET:
            return MethodResult(
                Status.BUDGET_EXHAUSTED,
                None,
                solved,
                f"budget exhausted: {solved} systems solved, {skipped} dependent sets skipped "
                f"(budget {budget}), no KKT point yet",
                None,
                info,
            )
        return MethodResult(
            Status.INFEASIBLE,
            None,
            solved,
            f"no active set of up to {formulation.null_dim} faces meets the KKT conditions ({solved} systems): "
            "the pyramid QP has no feasible point",
            None,
            info,
        )
