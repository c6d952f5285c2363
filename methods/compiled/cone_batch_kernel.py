"""The compiled batch loop of ``methods.batched_exact`` (imported only when a batch is solved: it
imports numba at import time). Its cache is keyed on the sources of the kernels it calls
(``methods.compiled.jit``), so an edit of any of them compiles it anew.

Per grasp: ``dual-exact-newton``'s Newton method on G, w and mu as they are (G's blocks formed, from
lam = 0, whose first step is the least-squares one): its answer, optimal or a certificate of
infeasibility (as the kernel computed it: the single solve's numpy re-check is not repeated here),
stands. Where it gives up (and ``fallback`` is true), the path of ``socp-ipm``: the compiled null-space setup of
one grasp (a pivoted Householder QR of G^T: rank, f_p and N), the range check, then its core (its
interior point without its own Newton stage), as ``dual-exact-newton``'s fallback. Work buffers
are allocated once per share of the grasps (the interior point's again only when a grasp's
null-space dimension differs from the last one's).
"""

from __future__ import annotations

import math

import numpy as np
from graspbench.problems.setup_kernel import compiled_kernels
from numba import prange

from . import cone_kernels as _cone_kernels
from . import cone_newton as _cone_newton
from .codes import (
    BATCH_CAPPED,
    BATCH_INFEASIBLE,
    BATCH_NUMERICAL,
    BATCH_OPTIMAL,
    BATCH_UNBALANCEABLE,
    IPM_OPTIMAL,
    NEWTON_GAVE_UP,
    NEWTON_INFEASIBLE,
    NEWTON_OPTIMAL,
)
from .jit import njit

_setup = compiled_kernels()
_factor = _setup.factor
_factor_workspace = _setup.factor_workspace
_rank = _setup.numerical_rank
_particular_and_basis = _setup.particular_and_basis
_range_residual = _setup.range_residual
_ipm = _cone_kernels.socp_ipm_core
_work_size = _cone_kernels.ipm_work_size
_newton = _cone_newton.dual_newton
_grams = _cone_newton.grams


@njit(cache=True, nogil=True)
def _trivial(f_p, mu, tol):
    """No null space: f = f_p, inside the cones (within tol max(1, ||f_p||)) or not."""
    norm = 0.0
    for value in f_p:
        norm += value * value
    limit = tol * max(1.0, math.sqrt(norm))
    for i in range(mu.shape[0]):
        if math.sqrt(f_p[3 * i + 1] ** 2 + f_p[3 * i + 2] ** 2) - mu[i] * f_p[3 * i] > limit:
            return BATCH_INFEASIBLE
    return BATCH_OPTIMAL


@njit(cache=True, nogil=True, _nrt=False)
def newton_grasp(g, w, mu, tol, newton_steps, certificate, forces, gram, lam, ray, scratch, warm):
    """The Newton method on one grasp (no allocation, compiled without numba's reference counting,
    as its kernel: the views of each grasp's arrays would otherwise cost atomic counts): from
    lam = 0, or (``warm``) from the lam already in ``lam`` (a trajectory step of the real-time
    solver, ``methods.compiled.realtime_kernel``; G's blocks in ``gram`` then are the last call's).
    Returns (batch code, steps). Its optimal answers and certificates are final; a grasp it gives
    up on gets BATCH_CAPPED or BATCH_NUMERICAL and NaN forces."""
    if not warm:
        _grams(g, gram)
        for r in range(6):
            lam[r] = 0.0
    code, its, _, _, _ = _newton(g, gram, w, mu, tol, newton_steps, certificate, 0.0, lam, forces, ray, scratch)
    if code == NEWTON_OPTIMAL:
        return BATCH_OPTIMAL, its
    if code == NEWTON_INFEASIBLE:
        batch_code = BATCH_INFEASIBLE
    else:
        batch_code = BATCH_CAPPED if code == NEWTON_GAVE_UP else BATCH_NUMERICAL
    for row in range(forces.shape[0]):
        forces[row] = np.nan  # a certificate has no forces; the last iterate is no answer
    return batch_code, its


@njit(cache=True, nogil=True, _nrt=False)
def _newton_range(
    g_all, w_all, mu_all, tol, newton_steps, certificate, start, stop, forces, codes, iterations, buffers
):
    """The Newton method on grasps start..stop-1 (:func:`newton_grasp`, from lam = 0)."""
    gram, lam, ray, scratch = buffers
    for j in range(start, stop):
        codes[j], iterations[j] = newton_grasp(
            g_all[j], w_all[j], mu_all[j], tol, newton_steps, certificate, forces[j], gram, lam, ray, scratch, False
        )


@njit(cache=True, nogil=True)
def newton_buffers(contacts):
    """(gram, lam, ray, scratch) of :func:`newton_grasp` for n contacts."""
    return np.empty(21 * contacts), np.empty(6), np.empty(6), np.empty(6 * contacts + 84)


@njit(cache=True, nogil=True)
def ipm_buffers(k):
    """The buffers of :func:`fallback_grasp` for 3n = k, sized for every rank of G (so that a
    pinch grasp allocates nothing): the setup's factor workspace, f_p, z, N^T's and the interior
    point's flat buffers."""
    return _factor_workspace(k), np.empty(k), np.empty(k), np.empty(k * k), np.empty(ipm_work_size_max(k))


@njit(cache=True, nogil=True)
def ipm_work_size_max(k):
    """The interior point's buffer for 3n = k at the largest of its sizes over every rank of G."""
    most = 0
    for d in range(k + 1):
        most = max(most, _work_size(k, d))
    return most


@njit(cache=True, nogil=True)
def fallback_grasp(g, w, mu, settings, buffers, taken, forces):
    """``dual-exact-newton``'s fallback on one grasp the Newton method gave up on (``taken`` steps):
    the null-space setup (a pivoted Householder QR of G^T), the range check, then socp-ipm's core
    (its interior point without its own Newton stage), in ``buffers`` (:func:`ipm_buffers`).
    Returns (batch code, iterations); NaN forces where it has no answer."""
    tol, _, _, max_iter, rank_tol, range_tol, certificate = settings
    (at, vecs, betas, norms, rhs, perm), f_p, z, basis_flat, work_flat = buffers
    k = g.shape[1]
    steps = _factor(g, at, vecs, betas, perm, norms)
    rank = _rank(at, steps, rank_tol)
    d = k - rank
    basis_t = basis_flat[: d * k].reshape((d, k))
    _particular_and_basis(w, at, vecs, betas, perm, steps, rank, rhs, f_p, basis_t)
    residual, _ = _range_residual(g, w, f_p)
    if residual > range_tol:
        return BATCH_UNBALANCEABLE, taken
    if d == 0:
        code = _trivial(f_p, mu, tol)
        if code == BATCH_OPTIMAL:
            for row in range(k):
                forces[row] = f_p[row]
        return code, taken
    # the interior point alone, as dual-exact-newton's fallback: the Newton method has had its go
    work = work_flat[: _work_size(k, d)]
    its, code, _ = _ipm(basis_t.T, f_p, mu, tol, max_iter, certificate, work, forces, z, 0)
    if code != IPM_OPTIMAL:
        for row in range(k):
            forces[row] = np.nan
    return code, taken + its


@njit(cache=True, nogil=True)
def _run_range(g_all, w_all, mu_all, settings, start, stop, forces, codes, iterations):
    """Grasps start..stop-1, one after the other, in workspaces allocated once: the Newton method
    on all of them, then (``fallback``) the interior point on those it gave up on."""
    tol, newton_steps, fallback, _, _, _, certificate = settings
    k = g_all.shape[2]
    _newton_range(
        g_all, w_all, mu_all, tol, newton_steps, certificate, start, stop, forces, codes, iterations,
        newton_buffers(k // 3),
    )  # fmt: skip
    if not fallback:
        return
    buffers = ipm_buffers(k)
    for j in range(start, stop):
        if codes[j] == BATCH_CAPPED or codes[j] == BATCH_NUMERICAL:
            codes[j], iterations[j] = fallback_grasp(
                g_all[j], w_all[j], mu_all[j], settings, buffers, iterations[j], forces[j]
            )


@njit(cache=True, nogil=True)
def _outputs(count, k):
    """(forces, codes, iterations) of a batch before it is solved: NaN forces, code 0."""
    return np.full((count, k), np.nan), np.zeros(count, dtype=np.int64), np.zeros(count, dtype=np.int64)


@njit(cache=True, nogil=True)
def run_exact_batch_serial(
    g_all, w_all, mu_all, tol, newton_steps, fallback, max_iter, rank_tol, range_tol, certificate
):
    """Each grasp's Newton method (and where needed setup and interior point) on the calling thread."""
    forces, codes, iterations = _outputs(g_all.shape[0], g_all.shape[2])
    settings = (tol, newton_steps, fallback, max_iter, rank_tol, range_tol, certificate)
    _run_range(g_all, w_all, mu_all, settings, 0, g_all.shape[0], forces, codes, iterations)
    return forces, codes, iterations


@njit(cache=True, nogil=True, parallel=True)
def run_exact_batch(
    g_all, w_all, mu_all, tol, newton_steps, fallback, max_iter, rank_tol, range_tol, certificate, chunks
):
    """The same in ``chunks`` contiguous shares run in parallel."""
    count = g_all.shape[0]
    forces, codes, iterations = _outputs(count, g_all.shape[2])
    settings = (tol, newton_steps, fallback, max_iter, rank_tol, range_tol, certificate)
    for chunk in prange(chunks):
        first = chunk * count // chunks
        last = (chunk + 1) * count // chunks
        _run_range(g_all, w_all, mu_all, settings, first, last, forces, codes, iterations)
    return forces, codes, iterations
