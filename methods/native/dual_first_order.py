"""Faster first-order methods on the paper's dual: ``dual-safe-step``, ``dual-fista``, ``dual-bb``.

All three maximize q(lam) = -||R^T lam||^2 / 4 + b.lam over lam >= 0 (the paper's dual QP,
S = -R R^T / 4, in factored form) and recover h = -R^T lam / 2, f = f_p + N h.

- ``dual-safe-step``: projected gradient with the step 1/L, L = lambda_max(R R^T) / 2 (always
  convergent, where the paper's fixed 0.7 diverges once 0.7 > 2/L).
- ``dual-fista``: Nesterov/FISTA acceleration with the gradient-based adaptive restart.
- ``dual-bb``: spectral projected gradient (Barzilai-Borwein step, safeguarded, with a
  nonmonotone line search).

Stopping rule (physical, checked at every iterate): equilibrium holds by construction in the null
space; the pyramid violation max(R h + b)_+ <= tol * max(1, ||w||), and the duality gap
||h||^2 - q(lam) = -lam.(R h + b) <= tol * max(1, ||f||^2), which bounds how far ||f||^2 is above
the optimum. tol is ``ACCURACY[accuracy]`` or the explicit option ``tol`` (> 0 overrides).

The default accuracy is ``mid`` (1e-6): first-order methods need many iterations for 1e-9 on
ill-conditioned grasps, and at the cap they answer ``iteration_limit`` (never ``optimal``), with
the last lam as warm state to resume from. A growing dual that is a Farkas ray (v >= 0,
R^T v ~ 0, b.v > 0) gives ``infeasible``. Warm start: a previous lam (of any dual method).

``backend=auto`` uses the numba kernels when numba is installed (compiled in ``prepare``), else
the same kernels run as numpy code.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, ClassVar

import numpy as np
from graspbench.problems import Formulation

from ..base import (
    TOL_OPTION,
    Cone,
    Method,
    MethodResult,
    Option,
    Status,
    accuracy_option,
    accuracy_tolerance,
    unbalanceable,
)
from ..compiled.codes import BLOWUP, CONVERGED, RAY, STALLED
from .backend import backend_kernel, backend_option, kernel_arrays, readonly
from .reduced_dual import (
    BLOWUP_FACTOR,
    CERTIFICATE_RADIUS,
    RAY_CHECK_EVERY,
    classify_divergence,
    farkas_radius,
    force_scale,
    initial_dual,
)


def lipschitz(r: np.ndarray) -> float:
    """L = lambda_max(R R^T) / 2 = lambda_max(R^T R) / 2 (the small Gram matrix, dim h square)."""
    if r.size == 0:
        return 0.0
    return float(np.linalg.eigvalsh(r.T @ r)[-1]) / 2.0


def tolerance(options: Mapping[str, Any]) -> float:
    return accuracy_tolerance(options)


class _DualFirstOrder(Method):
    family = "dual-first-order"
    cone = Cone.PYRAMID
    supports_warm_start = True
    options = {
        "accuracy": accuracy_option("mid"),
        "tol": TOL_OPTION,
        "max_iter": Option(50_000, above=0),
        "backend": backend_option(),
    }
    kernel_name: ClassVar[str]

    def kernel(self, options: Mapping[str, Any]) -> Callable[..., tuple[np.ndarray, np.ndarray, int, int]]:
        return backend_kernel(self.kernel_name, options["backend"])

    def prepare(self, options: Mapping[str, Any]) -> None:
        # One tiny solve compiles the kernel (or loads it from numba's cache) for the array types
        # of a built formulation: read-only C-contiguous R and b, a writable lam.
        kernel = self.kernel(options)
        r, b = readonly(np.array([[1.0], [-1.0]])), readonly(np.array([-1.0, -1.0]))
        kernel(r, b, np.zeros(2), 0.5, 1e-6, 1e-6, 1.0, 4, RAY_CHECK_EVERY, 1e6, 1e12)

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        early = unbalanceable(formulation)
        if early is not None:
            return early
        kernel = self.kernel(options)
        r, b = kernel_arrays(formulation)
        tol = tolerance(options)
        max_iter = int(options["max_iter"])
        lip = lipschitz(r)
        step = 1.0 / lip if lip > 0.0 else 1.0
        tol_viol = tol * max(1.0, float(np.linalg.norm(formulation.wrench)))
        fp2 = float(formulation.particular @ formulation.particular)
        scale = force_scale(formulation)
        certify = CERTIFICATE_RADIUS * scale
        lam = initial_dual(formulation, warm_start)
        total = 0
        while True:
            lam, direction, steps, code = kernel(
                r, b, lam, step, tol_viol, tol, fp2, max_iter - total, RAY_CHECK_EVERY, certify, BLOWUP_FACTOR * scale
            )
            total += steps
            if code == CONVERGED:
                return MethodResult(
                    Status.OPTIMAL,
                    formulation.forces_from_dual(lam),
                    total,
                    f"converged: pyramid violation <= {tol_viol:.3g} and duality gap <= {tol:g} max(1, ||f||^2)",
                    lam,
                    multipliers=np.array(lam, dtype=float),
                )
            if code == BLOWUP or (code == RAY and farkas_radius(formulation, direction) > certify):
                result = classify_divergence(formulation, lam, direction, step)
                return MethodResult(result.status, None, total, result.message)
            if code == RAY and total < max_iter:
                continue  # the kernel's ray test did not survive the exact check: go on
            if code == STALLED:
                return MethodResult(
                    Status.NUMERICAL_ERROR,
                    None,
                    total,
                    f"stalled at rounding level before the stopping rule held (tol {tol:g}); try a looser accuracy",
                    lam,
                )
            return MethodResult(
                Status.ITERATION_LIMIT,
                None,
                total,
                f"stopped at the iteration cap max_iter={max_iter} before the stopping rule held (tol {tol:g})",
                lam,
            )


class DualSafeStep(_DualFirstOrder):
    name = "dual-safe-step"
    description = "Projected gradient ascent on the paper's dual with the safe step 1/L (L = lambda_max(R R^T)/2)"
    kernel_name = "dual_projected_gradient"


class DualFista(_DualFirstOrder):
    name = "dual-fista"
    description = "FISTA (Nesterov) on the paper's dual, step 1/L, gradient-based adaptive restart"
    kernel_name = "dual_fista"


class DualBarzilaiBorwein(_DualFirstOrder):
    name = "dual-bb"
    description = "Spectral projected gradient on the paper's dual: safeguarded Barzilai-Borwein, nonmonotone search"
    kernel_name = "dual_barzilai_borwein"
