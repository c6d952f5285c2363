"""The paper's dual method on the true friction cones: ``paper-dual-exact`` and ``dual-exact-fista``.

The exact-cone problem min ||h||^2 s.t. f = f_p + N h in C_1 x ... x C_n (mu_i fn >= ||ft||) has the
dual max q(lam) = -||N^T lam||^2 / 4 - f_p.lam over lam_i in C_i^*, the cone of friction 1/mu_i
(the multipliers of the forces, one 3-vector per contact), with h = N^T lam / 2 and
grad q = -f(lam). The projection onto C_i^* is closed-form (``compiled.cone_kernels.project_dual_cone``),
so the paper's Steps 1-3 run unchanged with it in place of max(0, .):

    lam_0 = 0;  lam_{t+1} = P_{C^*}(lam_t - alpha f(lam_t));  stop when ||lam_{t+1} - lam_t|| < eps

- ``paper-dual-exact``: exactly that, alpha 0.7 and eps 1e-4 as ``paper-dual``; ``backend=numpy``
  (default, the faithful reference, numpy arrays) or ``numba`` (the same steps compiled, the same
  iterates). The gradient is Lipschitz with L = 1/2 whatever the grasp (N is orthonormal), so the
  fixed step 0.7 < 2/L = 4 never diverges here, unlike the pyramid's (L grows with m).
- ``dual-exact-fista``: FISTA with step 1/L = 2 and the gradient-based adaptive restart on the
  same dual, stopped honestly: cone violation of f(lam) <= tol max(1, ||w||) and duality gap
  lam.f <= tol max(1, ||f||^2) (tol from ``accuracy``, default mid; ``tol`` > 0 overrides).

Both: a dual that grows along a Farkas ray (lam in C^*, N^T lam ~ 0, f_p.lam < 0, so every
balancing force inside the cones needs ||h|| >= -f_p.lam / ||N^T lam||, beyond 1e6 times the
force scale) gives ``infeasible``; the cap gives ``iteration_limit`` (no forces); warm start from a
previous lam (its ``warm_state``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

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
from ..compiled.codes import EXACT_BLOWUP, EXACT_CAPPED, EXACT_CONVERGED, EXACT_RAY
from .backend import PAPER_BACKENDS, backend_option, cone_kernel
from .paper_dual import CHECK_EVERY
from .reduced_dual import BLOWUP_FACTOR, CERTIFICATE_RADIUS, RAY_CHECK_EVERY, force_scale
from .socp_ipm import cone_arrays, ray_result

LIPSCHITZ = 0.5  # of grad q = -(f_p + N N^T lam / 2): N has orthonormal columns


def project_dual_cone(lam: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """The projection onto C_1^* x ... x C_n^* (C_i^* = {||y_t|| <= y_n / mu_i}), numpy, a new array."""
    y = np.array(lam, dtype=float).reshape(-1, 3)
    a = 1.0 / np.asarray(mu, dtype=float)
    t = y[:, 0]
    r = np.hypot(y[:, 1], y[:, 2])
    inside = r <= a * t
    polar = ~inside & (a * r <= -t)
    edge = ~inside & ~polar
    coef = (t + a * r) / (1.0 + a * a)
    out = y.copy()
    out[polar] = 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(edge, coef * a / np.where(r > 0.0, r, 1.0), 0.0)
    out[edge, 0] = coef[edge]
    out[edge, 1:] = y[edge, 1:] * ratio[edge, None]
    return out.ravel()


def exact_forces(formulation: Formulation, lam: np.ndarray) -> np.ndarray:
    """f = f_p + N (N^T lam) / 2."""
    basis = formulation.null_space.basis
    return formulation.particular + basis @ (basis.T @ lam) * 0.5


def exact_radius(formulation: Formulation, direction: np.ndarray) -> float:
    """For v = the direction projected onto C^*: no feasible h has ||h|| < -f_p.v / ||N^T v||
    (0 when f_p.v >= 0)."""
    v = project_dual_cone(direction, formulation.mu)
    fv = float(formulation.particular @ v)
    if not fv < 0.0:
        return 0.0
    nv = float(np.linalg.norm(formulation.null_space.basis.T @ v))
    return np.inf if nv == 0.0 else -fv / nv


def exact_iterations(
    basis: np.ndarray,
    particular: np.ndarray,
    mu: np.ndarray,
    lam: np.ndarray,
    alpha: float,
    eps: float,
    max_iter: int,
    blowup: float,
    check_every: int,
    certify_radius: float,
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """The numpy reference of ``compiled.cone_kernels.paper_exact_steps`` (same steps, same codes)."""
    basis_t = basis.T
    step = np.zeros_like(lam)
    for t in range(1, max_iter + 1):
        forces = particular + basis @ (basis_t @ lam) * 0.5
        new = project_dual_cone(lam - alpha * forces, mu)
        np.subtract(new, lam, out=step)
        lam = new
        delta = float(np.sqrt(step @ step))
        if delta < eps:
            return lam, step, t, EXACT_CONVERGED
        if not delta <= blowup:  # also catches NaN
            return lam, step, t, EXACT_BLOWUP
        if t % check_every == 0 and float(particular @ step) < 0.0:
            probe = project_dual_cone(step, mu)
            fv = float(particular @ probe)
            nv = float(np.linalg.norm(basis_t @ probe))
            if fv < 0.0 and (nv == 0.0 or -fv / nv > certify_radius):
                return lam, step, t, EXACT_RAY
    return lam, step, max_iter, EXACT_CAPPED


def initial_multipliers(formulation: Formulation, warm_start: Any) -> np.ndarray:
    rows = formulation.n_vars
    if warm_start is not None:
        lam = np.asarray(warm_start)
        if lam.dtype.kind == "f" and lam.shape == (rows,) and np.all(np.isfinite(lam)):
            return project_dual_cone(lam, formulation.mu)
    return np.zeros(rows)


def divergence(formulation: Formulation, lam: np.ndarray, step: np.ndarray, iterations: int) -> MethodResult:
    """A dual that ran away: ``infeasible`` with a certificate (the step or lam itself), else a
    blow-up (``numerical_error``)."""
    certify = CERTIFICATE_RADIUS * force_scale(formulation)
    for direction in (step, lam):
        if np.all(np.isfinite(direction)) and exact_radius(formulation, direction) > certify:
            return ray_result(float(exact_radius(formulation, direction)), iterations)
    return MethodResult.failure(Status.NUMERICAL_ERROR, "diverged without a certificate of infeasibility", iterations)


def compile_exact(kernel: Callable[..., tuple], *extra: Any) -> None:
    """Compile (or load from numba's cache) ``kernel(N, f_p, mu, lam, *extra)`` for a built
    formulation's array types (read-only N, f_p, mu; a writable lam)."""
    from graspbench.problems import build_formulation
    from graspbench.problems.paper import paper_example

    built = build_formulation(paper_example(1), 4)
    kernel(*cone_arrays(built), np.zeros(built.n_vars), *extra)


class PaperDualExact(Method):
    name = "paper-dual-exact"
    description = "The paper's fixed-step projected dual ascent on the exact cones (multipliers in the dual cones)"
    family = "dual-first-order"
    cone = Cone.EXACT
    options = {
        "alpha": Option(0.7, above=0),
        "eps": Option(1e-4, above=0),
        "max_iter": Option(100_000, above=0),
        "backend": backend_option("numpy", PAPER_BACKENDS),
    }
    supports_warm_start = True

    def prepare(self, options: Mapping[str, Any]) -> None:
        if options["backend"] == "numba":
            compile_exact(cone_kernel("paper_exact_steps", "numba"), 0.7, 1e-4, 3, 1e12, CHECK_EVERY, 1e6)

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        early = unbalanceable(formulation)
        if early is not None:
            return early
        alpha, eps, max_iter = float(options["alpha"]), float(options["eps"]), int(options["max_iter"])
        basis, particular, mu = cone_arrays(formulation)
        lam = initial_multipliers(formulation, warm_start)
        blowup = BLOWUP_FACTOR * force_scale(formulation)
        iterate = exact_iterations if options["backend"] == "numpy" else cone_kernel("paper_exact_steps", "numba")
        certify = CERTIFICATE_RADIUS * force_scale(formulation)
        total = 0
        while True:
            lam, step, steps, code = iterate(
                basis, particular, mu, lam, alpha, eps, max_iter - total, blowup, CHECK_EVERY, certify
            )
            total += steps
            if code == EXACT_CONVERGED:
                forces = exact_forces(formulation, lam)
                return MethodResult(Status.OPTIMAL, forces, total, f"converged: ||dlam|| < {eps:g}", lam.copy())
            if code == EXACT_BLOWUP or (code == EXACT_RAY and exact_radius(formulation, step) > certify):
                return divergence(formulation, lam, step, total)
            if code == EXACT_RAY and total < max_iter:
                continue
            return MethodResult(
                Status.ITERATION_LIMIT,
                None,
                total,
                f"stopped at the iteration cap max_iter={max_iter} with ||dlam|| = {np.linalg.norm(step):.3g}",
                lam.copy(),
            )


class DualExactFista(Method):
    name = "dual-exact-fista"
    description = "FISTA with adaptive restart on the exact cones' dual (step 2 = 1/L), duality-gap stop"
    family = "dual-first-order"
    cone = Cone.EXACT
    options = {
        "accuracy": accuracy_option("mid"),
        "tol": TOL_OPTION,
        "max_iter": Option(50_000, above=0),
        "backend": backend_option(),
    }
    supports_warm_start = True

    def prepare(self, options: Mapping[str, Any]) -> None:
        compile_exact(cone_kernel("dual_exact_fista", options["backend"]), 2.0, 1e-6, 1e-6, 3, 16, 1e6, 1e12)

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        early = unbalanceable(formulation)
        if early is not None:
            return early
        tol = accuracy_tolerance(options)
        max_iter = int(options["max_iter"])
        tol_viol = tol * max(1.0, float(np.linalg.norm(formulation.wrench)))
        scale = force_scale(formulation)
        certify = CERTIFICATE_RADIUS * scale
        kernel = cone_kernel("dual_exact_fista", options["backend"])
        lam = initial_multipliers(formulation, warm_start)
        total = 0
        while True:
            lam, direction, steps, code = kernel(
                *cone_arrays(formulation),
                lam,
                1.0 / LIPSCHITZ,
                tol_viol,
                tol,
                max_iter - total,
                RAY_CHECK_EVERY,
                certify,
                BLOWUP_FACTOR * scale,
            )
            total += steps
            if code == EXACT_CONVERGED:
                return MethodResult(
                    Status.OPTIMAL,
                    exact_forces(formulation, lam),
                    total,
                    f"converged: cone violation <= {tol_viol:.3g} and duality gap <= {tol:g} max(1, ||f||^2)",
                    lam,
                )
            if code == EXACT_BLOWUP or (code == EXACT_RAY and exact_radius(formulation, direction) > certify):
                return divergence(formulation, lam, direction, total)
            if code == EXACT_RAY and total < max_iter:
                continue
            return MethodResult(
                Status.ITERATION_LIMIT,
                None,
                total,
                f"stopped at the iteration cap max_iter={max_iter} before the stopping rule held (tol {tol:g})",
                lam,
            )


__all__ = ["DualExactFista", "PaperDualExact", "exact_forces", "project_dual_cone"]
