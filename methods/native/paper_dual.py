"""``paper-dual``: the paper's fixed-step projected gradient ascent on the dual (Steps 1-3).

    lam_0 = 0;  lam_{t+1} = max(0, lam_t + alpha (2 S lam_t + b)),  2 S lam = -R (R^T lam) / 2
    stop when ||lam_{t+1} - lam_t|| < eps;  h = -R^T lam / 2,  f = f_p + N h

The iteration uses R in factored form (O(n m (3n-6)) a step, S never formed). Divergence is detected:
a dual ray (a Farkas certificate that no forces satisfy the pyramid) gives ``infeasible``; a blow-up
without one (alpha > 2/L) gives ``numerical_error``, with L = lambda_max(R R^T)/2 in the message.

``backend=numba`` runs the same steps compiled (``methods._kernels.paper_steps``, the same
arithmetic in loops, returning the same codes to the same driver below); it is compiled in
``prepare`` and needs the optional extra numba. ``backend=numpy`` never imports numba.
"""

from __future__ import annotations

import functools
import importlib.util
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from graspbench.problems import Formulation

from ..base import Cone, Method, MethodResult, OptionError, Status, check_choice, check_positive, unbalanceable
from ..compiled.codes import BLOWUP, CAPPED, CONVERGED, RAY

# A dual increment v >= 0 with b.v > 0 proves that no feasible h has ||h|| < b.v / ||R^T v||;
# beyond this many times the problem's force scale we call the grasp infeasible.
CERTIFICATE_RADIUS = 1e6
# ||lam|| beyond this many times the force scale is a blow-up, not progress.
BLOWUP_FACTOR = 1e12
CHECK_EVERY = 32
BACKENDS = ("numpy", "numba")


def check_backend(options: Mapping[str, Any], backends: tuple[str, ...] = BACKENDS) -> None:
    """Reject an unknown backend, and ``numba`` when numba is not installed (an optional extra)."""
    check_choice(options, "backend", backends)
    if options["backend"] == "numba" and importlib.util.find_spec("numba") is None:
        raise OptionError(
            "option backend=numba needs the optional package numba (pip install 'graspbench[fast]'); use backend=numpy"
        )


def dual_lipschitz(formulation: Formulation) -> float:
    """L = lambda_max(R R^T) / 2, the Lipschitz constant of the dual gradient."""
    r = formulation.reduced_matrix
    if r.size == 0:
        return 0.0
    return float(np.linalg.norm(r, 2) ** 2 / 2.0)


def force_scale(formulation: Formulation) -> float:
    return max(1.0, float(np.linalg.norm(formulation.particular)), float(np.linalg.norm(formulation.reduced_offset)))


def farkas_radius(formulation: Formulation, direction: np.ndarray) -> float:
    """For v >= 0 with b.v > 0: no h with R h + b <= 0 has ||h|| below the returned radius."""
    v = np.maximum(direction, 0.0)
    bv = float(formulation.reduced_offset @ v)
    if bv <= 0.0:
        return 0.0
    rv = float(np.linalg.norm(formulation.reduced_matrix.T @ v))
    return np.inf if rv == 0.0 else bv / rv


def classify_divergence(formulation: Formulation, lam: np.ndarray, step: np.ndarray, alpha: float) -> MethodResult:
    """Status for a dual that ran away: infeasible if it left a Farkas certificate, else a blow-up."""
    scale = force_scale(formulation)
    for direction in (step, lam):
        if np.all(np.isfinite(direction)) and farkas_radius(formulation, direction) > CERTIFICATE_RADIUS * scale:
            return MethodResult.failure(
                Status.INFEASIBLE,
                "the dual is unbounded along a Farkas ray: no forces inside the pyramids balance the wrench",
            )
    lip = dual_lipschitz(formulation)
    return MethodResult.failure(
        Status.NUMERICAL_ERROR,
        f"diverged: the fixed step alpha={alpha:g} exceeds 2/L={2.0 / lip:.4g} (L = lambda_max(R R^T)/2 = {lip:.4g})"
        if alpha * lip > 2.0
        else "diverged without a certificate of infeasibility",
    )


def initial_dual(formulation: Formulation, warm_start: Any) -> np.ndarray:
    rows = formulation.reduced_matrix.shape[0]
    if warm_start is not None:
        lam = np.asarray(warm_start, dtype=float)
        if lam.shape == (rows,) and np.all(np.isfinite(lam)):
            return np.maximum(lam, 0.0)
    return np.zeros(rows)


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
    options = {"alpha": 0.7, "eps": 1e-4, "max_iter": 100_000, "backend": "numpy"}
    supports_warm_start = True

    @classmethod
    def check_options(cls, options: Mapping[str, Any]) -> None:
        check_positive(options, "alpha", "eps", "max_iter")
        check_backend(options)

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


def readonly(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


def kernel_arrays(formulation: Formulation) -> tuple[np.ndarray, np.ndarray]:
    """R and b as the kernels are compiled for them: read-only C-contiguous float64, as a built
    formulation holds them (copied only if not, so no solve ever triggers a new compile)."""

    def canonical(arr: np.ndarray) -> np.ndarray:
        if arr.flags.c_contiguous and arr.dtype == np.float64 and not arr.flags.writeable:
            return arr
        return readonly(np.array(arr, dtype=np.float64, order="C"))

    return canonical(formulation.reduced_matrix), canonical(formulation.reduced_offset)


def _with_iterations(result: MethodResult, iterations: int) -> MethodResult:
    return MethodResult(result.status, result.forces, iterations, result.message, None, result.info)


__all__ = ["OptionError", "PaperDual", "classify_divergence", "dual_lipschitz", "farkas_radius"]
