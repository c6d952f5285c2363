"""``paper-dual``: the paper's fixed-step projected gradient ascent on the dual (Steps 1-3).

    lam_0 = 0;  lam_{t+1} = max(0, lam_t + alpha (2 S lam_t + b)),  2 S lam = -R (R^T lam) / 2
    stop when ||lam_{t+1} - lam_t|| < eps;  h = -R^T lam / 2,  f = f_p + N h

The iteration uses R in factored form (O(n m (3n-6)) a step, S never formed). Divergence is detected:
a dual ray (a Farkas certificate that no forces satisfy the pyramid) gives ``infeasible``; a blow-up
without one (alpha > 2/L) gives ``numerical_error``, with L = lambda_max(R R^T)/2 in the message.

``backend=numba`` runs the same steps compiled (``methods.compiled.kernels.paper_steps``, the same
arithmetic in loops, returning the same codes to the same driver below); it is compiled in
``prepare`` and needs the optional extra numba. ``backend=numpy`` never imports numba.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from graspbench.problems import Formulation

from ..base import Cone, Method, MethodResult, Option, Status, unbalanceable
from ..compiled.codes import BLOWUP, CAPPED, CONVERGED, RAY
from .backend import PAPER_BACKENDS, backend_option, kernel_arrays, readonly
from .reduced_dual import (
    BLOWUP_FACTOR,
    CERTIFICATE_RADIUS,
    classify_divergence,
    farkas_radius,
    force_scale,
    initial_dual,
)

# How often (steps) the paper's iteration tests a step for a dual ray (paper-dual-exact too).
CHECK_EVERY = 32


def paper_iterations(
    r: np.ndarray, b: np.ndarray, lam: np.ndarray, alpha: float, eps: float, max_iter: int, blowup: float
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Run Steps 2-3 from ``lam``. Returns (lam, last step, steps, code): CONVERGED, CAPPED,
    BLOWUP, or RAY (a step that may be a dual ray: the caller tests it)."""
    rt = r.T
    step = np.zeros_like(lam)
    for t in range(1, max_iter + 1):
        grad = b - r @ (rt @ lam) * 0.5
        new = lam + alpha * grad
        np.maximum(new, 0.0, out=new)
        np.subtract(new, lam, out=step)
        lam = new
        delta = float(np.sqrt(step @ step))
        if delta < eps:
            return lam, step, t, CONVERGED
        if not delta <= blowup:  # also catches NaN
            return lam, step, t, BLOWUP
        if t % CHECK_EVERY == 0 and float(b @ step) > 0.0 and np.all(step >= 0.0):
            # A nonnegative step that still gains: possibly a dual ray; the caller tests it.
            return lam, step, t, RAY
    return lam, step, max_iter, CAPPED


class PaperDual(Method):
    name = "paper-dual"
    description = "The paper's fixed-step projected gradient ascent on the dual QP (Steps 1-3)"
    family = "dual-first-order"
    cone = Cone.PYRAMID
    options = {
        "alpha": Option(0.7, above=0),
        "eps": Option(1e-4, above=0),
        "max_iter": Option(100_000, above=0),
        "backend": backend_option("numpy", PAPER_BACKENDS),
    }
    supports_warm_start = True

    def prepare(self, options: Mapping[str, Any]) -> None:
        if options["backend"] == "numba":
            compile_paper_kernel()

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        early = unbalanceable(formulation)
        if early is not None:
            return early
        alpha, eps, max_iter = float(options["alpha"]), float(options["eps"]), int(options["max_iter"])
        r, b = kernel_arrays(formulation)
        lam = initial_dual(formulation, warm_start)
        blowup = BLOWUP_FACTOR * force_scale(formulation)
        iterate = paper_iterations if options["backend"] == "numpy" else _compiled_iterations()
        total = 0
        while True:
            lam, step, steps, code = iterate(r, b, lam, alpha, eps, max_iter - total, blowup)
            total += steps
            if code == CONVERGED:
                forces = formulation.forces_from_dual(lam)
                return MethodResult(
                    Status.OPTIMAL, forces, total, f"converged: ||dlam|| < {eps:g}", lam.copy(), multipliers=lam.copy()
                )
            if code == BLOWUP:
                return _with_iterations(classify_divergence(formulation, lam, step, alpha), total)
            if code == RAY:
                if farkas_radius(formulation, step) > CERTIFICATE_RADIUS * force_scale(formulation):
                    return _with_iterations(classify_divergence(formulation, lam, step, alpha), total)
                if total < max_iter:
                    continue
            return MethodResult(
                Status.ITERATION_LIMIT,
                None,
                total,
                f"stopped at the iteration cap max_iter={max_iter} with ||dlam|| = {np.linalg.norm(step):.3g}",
                lam.copy(),
            )


@functools.cache
def _compiled_iterations() -> Callable[..., tuple[np.ndarray, np.ndarray, int, int]]:
    """``paper_iterations`` compiled: the numba kernel with the same signature and codes."""
    from ..compiled.kernels import paper_steps

    def iterate(
        r: np.ndarray, b: np.ndarray, lam: np.ndarray, alpha: float, eps: float, max_iter: int, blowup: float
    ) -> tuple[np.ndarray, np.ndarray, int, int]:
        return paper_steps(r, b, lam, alpha, eps, max_iter, blowup, CHECK_EVERY)

    return iterate


def compile_paper_kernel() -> None:
    """JIT-compile (or load from numba's cache) the kernel for the array types it will get:
    read-only C-contiguous R and b (see ``kernel_arrays``), a writable lam."""
    from ..compiled.kernels import paper_steps

    r, b = readonly(np.zeros((2, 1))), readonly(np.zeros(2))
    paper_steps(r, b, np.zeros(2), 0.5, 1e-3, 2, 1e12, CHECK_EVERY)


def _with_iterations(result: MethodResult, iterations: int) -> MethodResult:
    return MethodResult(result.status, result.forces, iterations, result.message, None, result.info)


__all__ = ["PaperDual", "paper_iterations"]
