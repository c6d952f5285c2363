"""``dual-exact-newton`` on soft-finger contacts and normal-force bounds: the data its general kernel
(``methods.compiled.contact_newton``) takes, in scaled coordinates, and the way back.

A soft contact's force (fn, ft1, ft2, tn) enters as (fn, ft1, ft2, s), s = mu tn / mu_t, and its tn
column of G times mu_t / mu: then G_s f_s = G f, the elliptic cone is the Lorentz cone
||(ft1, ft2, s)|| <= mu fn, and ||f_s||^2 is the model's objective fn^2 + ft^2 + (mu tn / mu_t)^2.
A point contact is (fn, ft1, ft2) as it is. Bounds: lo = min_normal (0 without), hi = max_normal
(inf without)."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .backend import resolve_backend

SOLVE_SIGNATURE = "int64(float64[::1])"
WARM_SIGNATURE = "int64(float64[::1], float64[::1])"


@dataclass(frozen=True, slots=True)
class ContactLayout:
    """Per contact: mu, mu_t (0 for a point contact), lo, hi; the column offsets (n + 1) and the
    column scales (1, or mu_t / mu on a soft contact's tn)."""

    mu: np.ndarray
    torsion: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    offsets: np.ndarray
    column_scale: np.ndarray

    @property
    def cols(self) -> int:
        return int(self.offsets[-1])


def contact_layout(
    mu: Sequence[float],
    torsion: Sequence[float | None] | None = None,
    lo: Sequence[float | None] | None = None,
    hi: Sequence[float | None] | None = None,
) -> ContactLayout:
    n = len(mu)
    mu_a = np.ascontiguousarray(mu, dtype=np.float64)
    tors = np.array([0.0 if t is None else float(t) for t in (torsion or [None] * n)])
    lo_a = np.array([0.0 if v is None else float(v) for v in (lo or [None] * n)])
    hi_a = np.array([math.inf if v is None else float(v) for v in (hi or [None] * n)])
    dims = np.where(tors > 0.0, 4, 3)
    offsets = np.concatenate([[0], np.cumsum(dims)]).astype(np.int64)
    scale = np.ones(int(offsets[-1]))
    for i in np.flatnonzero(tors > 0.0):
        scale[offsets[i] + 3] = tors[i] / mu_a[i]
    return ContactLayout(mu_a, tors, lo_a, hi_a, offsets, scale)


@dataclass(frozen=True, slots=True)
class ContactKernels:
    setup: Callable[..., None]
    set_wrench: Callable[..., None]
    solve: Callable[[np.ndarray], int]
    solve_warm: Callable[[np.ndarray, np.ndarray], int]
    work_size: Callable[[int, int], int]
    outputs_at: Callable[[int, int], int]


@functools.cache
def contact_kernels(backend: str) -> ContactKernels:
    from ..compiled import contact_newton as cn

    if resolve_backend(backend) == "numba" and hasattr(cn.contact_solve, "compile"):
        solve, warm = cn.contact_solve.compile(SOLVE_SIGNATURE), cn.contact_solve_warm.compile(WARM_SIGNATURE)
        setup, set_wrench = cn.contact_setup, cn.contact_set_wrench
    else:
        kernels = (cn.contact_setup, cn.contact_set_wrench, cn.contact_solve, cn.contact_solve_warm)
        setup, set_wrench, solve, warm = (cn.interpreted(k) for k in kernels)
    return ContactKernels(setup, set_wrench, solve, warm, cn.contact_work_size, cn.outputs_offset)


def start_and_scale(grasp: np.ndarray, wrench: np.ndarray, pinv: np.ndarray | None) -> tuple[np.ndarray, float]:
    """The cold start lam_p (G^T lam_p = f_p, the least-norm balancing force of the unscaled G: a
    dual point like any, near the answer where no bound binds) and the certificate's force scale
    max(||w||, ||f_p||); pinv(G) from the shared setup when given, else computed."""
    p = np.linalg.pinv(grasp) if pinv is None else pinv
    f_p = -(p @ wrench)
    return np.ascontiguousarray(p.T @ f_p), max(float(np.linalg.norm(wrench)), float(np.linalg.norm(f_p)))


def contact_buffer(
    kernels: ContactKernels,
    layout: ContactLayout,
    grasp: np.ndarray,
    wrench: np.ndarray,
    tol: float,
    max_steps: int,
    radius: float,
    pinv: np.ndarray | None = None,
) -> np.ndarray:
    """The build: the scaled G and the layout in one buffer (``contact_setup``)."""
    n = layout.mu.shape[0]
    work = np.empty(kernels.work_size(n, layout.cols))
    start, scale = start_and_scale(grasp, wrench, pinv)
    scaled = np.ascontiguousarray(grasp * layout.column_scale[None, :])
    w = np.ascontiguousarray(wrench, dtype=np.float64)
    kernels.setup(
        scaled, w, layout.mu, layout.lo, layout.hi, layout.offsets, start, scale, tol, max_steps, radius, work
    )
    return work


def unscaled_forces(layout: ContactLayout, scaled: np.ndarray) -> np.ndarray:
    """(fn, ft1, ft2, s) back to (fn, ft1, ft2, tn)."""
    return scaled * layout.column_scale


def contact_outputs(kernels: ContactKernels, layout: ContactLayout, work: np.ndarray) -> tuple[np.ndarray, ...]:
    """lam, the forces (unscaled) and the certificate's v, copied out of the buffer."""
    at = kernels.outputs_at(layout.mu.shape[0], layout.cols)
    lam = work[at : at + 6].copy()
    forces = unscaled_forces(layout, work[at + 6 : at + 6 + layout.cols])
    ray = work[at + 6 + layout.cols : at + 12 + layout.cols].copy()
    return lam, forces, ray


def has_contact_model(formulation: object) -> bool:
    """Whether a formulation has a soft contact or a normal bound (the general kernel's work); the
    point cone without bounds keeps ``cone_newton``'s specialized kernel. Attribute reads only (a
    build of a point grasp must not pay for it): the scaled variables, or limit rows that are not
    all torque rows."""
    if getattr(formulation, "scaled", False):
        return True
    limits = getattr(formulation, "limit_matrix", None)
    if limits is None or limits.shape[0] == 0:
        return False
    return limits.shape[0] > 2 * formulation.problem.grasp.torque_rows.shape[0]  # type: ignore[attr-defined]


def has_torque_rows(formulation: object) -> bool:
    rows = getattr(getattr(getattr(formulation, "problem", None), "grasp", None), "torque_rows", None)
    return rows is not None and rows.shape[0] > 0


def problem_layout(problem: object) -> ContactLayout:
    grasp = problem.grasp  # type: ignore[attr-defined]
    n = len(grasp.mu)
    torsion = getattr(grasp, "torsion", np.zeros(n))
    lo = getattr(grasp, "min_normal", np.zeros(n))
    hi = getattr(grasp, "max_normal", np.full(n, math.inf))
    return contact_layout(
        grasp.mu,
        [float(t) if t > 0.0 else None for t in torsion],
        [float(v) for v in lo],
        [float(v) for v in hi],
    )


@dataclass(eq=False, slots=True)
class BuiltContactNewton:
    """A soft or bounded problem in ``contact_newton``'s buffer."""

    formulation: object
    layout: ContactLayout
    work: np.ndarray
    kernels: ContactKernels
    max_steps: int


def least_squares_start(scaled: np.ndarray, wrench: np.ndarray) -> tuple[np.ndarray, float]:
    """lam_p = -(G_s G_s^T)^-1 w (a ridge of 1e-13 trace for a rank-deficient G): G_s^T lam_p is the
    least-norm balancing force of the scaled problem, the point the first Newton step from 0 reaches
    where no bound binds; and the certificate's force scale max(||w||, ||G_s^T lam_p||)."""
    gram = scaled @ scaled.T
    gram[np.diag_indices(6)] += 1e-13 * max(float(np.trace(gram)), 1e-300)
    lam = -np.linalg.solve(gram, wrench)
    return np.ascontiguousarray(lam), max(float(np.linalg.norm(wrench)), float(np.linalg.norm(scaled.T @ lam)))


def formulation_grasp(formulation: object, layout: ContactLayout) -> np.ndarray:
    """G in the scaled variables x = W f: a formulation of a soft grasp holds it so already
    (``formulation.scaled``: G / W, W = mu / mu_t at each tn, i.e. times ``column_scale``)."""
    grasp = np.asarray(formulation.grasp_matrix, dtype=np.float64)  # type: ignore[attr-defined]
    if not getattr(formulation, "scaled", False):
        grasp = grasp * layout.column_scale[None, :]
    return np.ascontiguousarray(grasp)


def build_contact_newton(
    formulation: object, backend: str, tol: float, max_steps: int, radius: float
) -> BuiltContactNewton:
    kernels = contact_kernels(backend)
    layout = problem_layout(formulation.problem)  # type: ignore[attr-defined]
    scaled = formulation_grasp(formulation, layout)
    wrench = np.ascontiguousarray(formulation.wrench, dtype=np.float64)  # type: ignore[attr-defined]
    start, scale = least_squares_start(scaled, wrench)
    work = np.empty(kernels.work_size(layout.mu.shape[0], layout.cols))
    kernels.setup(
        scaled, wrench, layout.mu, layout.lo, layout.hi, layout.offsets, start, scale, tol, max_steps, radius, work
    )
    return BuiltContactNewton(formulation, layout, work, kernels, max_steps)


def update_contact_newton(built: BuiltContactNewton, formulation: object) -> None:
    """A new wrench on the same grasp: w, the start and the scale."""
    wrench = np.ascontiguousarray(formulation.wrench, dtype=np.float64)  # type: ignore[attr-defined]
    scaled = formulation_grasp(formulation, built.layout)
    start, scale = least_squares_start(scaled, wrench)
    built.kernels.set_wrench(wrench, start, scale, built.work)
    built.formulation = formulation


def contact_certificate(built: BuiltContactNewton, v: np.ndarray) -> tuple[float, float, float]:
    """(N, D, M) of ``contact_newton``'s module text for v, evaluated again in plain Python from the
    buffer's data (the driver's own check of a kernel's certificate)."""
    from ..compiled import contact_newton as cn

    layout, work = built.layout, built.work
    cols = layout.cols
    g = work[cn.HEADER : cn.HEADER + 6 * cols].reshape(6, cols)
    w = np.asarray(built.formulation.wrench, dtype=np.float64)  # type: ignore[attr-defined]
    u = np.empty(cols)
    offsets = layout.offsets.astype(np.float64)
    return cn.interpreted(cn.certificate)(g, w, layout.mu, layout.lo, layout.hi, offsets, v, u)


def certificate_verdict(built: BuiltContactNewton, v: np.ndarray) -> tuple[bool, float]:
    """(a Farkas certificate, the radius): every balancing f in C has ||f|| >= radius (inf: none)."""
    from ..compiled.contact_newton import REACH_FLOOR, ROUNDING_FLOOR

    numerator, denominator, size = contact_certificate(built, v)
    w_norm = float(np.linalg.norm(built.formulation.wrench))  # type: ignore[attr-defined]
    if not numerator > max(REACH_FLOOR * float(np.linalg.norm(v)) * max(w_norm, 1e-300), ROUNDING_FLOOR * size):
        return False, 0.0
    if denominator == 0.0:
        return True, math.inf
    return False, numerator / denominator
