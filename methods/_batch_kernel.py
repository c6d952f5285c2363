"""The compiled batch loop of ``methods.batched`` (imported only when a batch is solved: it imports
numba at import time). numba's cache does not see edits to the kernels it calls
(``problems._setup_kernel``, ``methods._kernels``): clear ``__pycache__`` after changing them.

Every array is allocated once per share of the grasps (again only when a grasp's rank differs
from the last one's), so the per-grasp cost is the arithmetic: the setup helpers and the
active-set core write into the same workspace grasp after grasp.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from problems._setup_kernel import LANES, compiled_namespace

from . import _kernels

_setup = compiled_namespace()
_factor = _setup["_factor"]
_factor_workspace = _setup["_factor_workspace"]
_factor_lanes = _setup["_factor_lanes"]
_full_rank_lanes = _setup["_full_rank_lanes"]
_particular_and_basis_lanes = _setup["_particular_and_basis_lanes"]
_rank = _setup["_rank"]
_particular_and_basis = _setup["_particular_and_basis"]
_reduce = _setup["_reduce"]
_range_residual = _setup["_range_residual"]
_workspace = _kernels.active_set_workspace
_active_set = _kernels.active_set_core
_ray_radius = _kernels.ray_radius


@njit(cache=True, nogil=True)
def _batch_workspace(rows, d):
    """The active set's arrays for R of rows x d, an empty warm start (cold) and R^T."""
    q, t, vectors, c, dual, active, is_active = _workspace(rows, d)
    return q, t, vectors, c, dual, active, is_active, np.zeros(0, dtype=np.int64), np.empty((d, rows))


@njit(cache=True, nogil=True)
def _norm(x):
    s = 0.0
    for value in x:
        s += value * value
    return np.sqrt(s)


@njit(cache=True, nogil=True)
def _finish(i, g, w, faces, f_p, basis_t, offset, settings, workspace, forces, codes, iterations):
    """Grasp i from its f_p and N^T: the range check, R = F N and b = F f_p, the dual active set,
    and its forces, code and iteration count."""
    accuracy, max_iter, dep_tol, range_tol, certificate = settings
    q, t, vectors, c, dual, active, is_active, cold, reduced_t = workspace
    residual, _ = _range_residual(g, w, f_p)
    if residual > range_tol:
        codes[i] = 4
        return
    # R is kept only as R^T, C-ordered (see active_set_core); _reduce writes it through R^T's .T.
    _reduce(faces, basis_t, f_p, reduced_t.T, offset)
    tol = accuracy * max(1.0, _norm(w))
    _, its, code = _active_set(
        reduced_t, offset, cold, tol, max_iter, dep_tol, q, t, vectors, c, dual, active, is_active
    )
    iterations[i] = its
    if code == 0:
        for row in range(f_p.shape[0]):
            forces[i, row] = f_p[row]
        for col in range(basis_t.shape[0]):
            coef = vectors[1, col]  # h
            for row in range(f_p.shape[0]):
                forces[i, row] += coef * basis_t[col, row]
    elif code == 2:
        scale = max(1.0, _norm(f_p), _norm(offset))
        code = 2 if _ray_radius(reduced_t.T, offset, dual) > certificate * scale else 3
    codes[i] = code


@njit(cache=True, nogil=True)
def _run_range(g_all, w_all, blocks_all, settings, rank_tol, start, stop, forces, codes, iterations):
    """Grasps start..stop-1: LANES at a time through the lane setup where all of them have full
    rank, one at a time otherwise (a pinch, or the last few), each then finished by :func:`_finish`."""
    k = g_all.shape[2]
    rows = blocks_all.shape[1] * blocks_all.shape[2]
    at, vecs, betas, norms, rhs, perm = _factor_workspace(k)  # one grasp at a time
    # LANES grasps at a time.
    at_lanes = np.empty((6, k, LANES))
    vecs_lanes = np.empty((6, k, LANES))
    small_lanes = np.empty((12, LANES))
    betas_lanes, norms_lanes = small_lanes[:6], small_lanes[6:]
    perm_lanes = np.empty((6, LANES), np.int64)
    x_lanes = np.empty((k, LANES))
    dots = np.empty(LANES)
    steps_full = min(k, 6)
    fp_lanes = np.empty((LANES, k))
    nt_lanes = np.empty((LANES, k - steps_full, k))
    # The reduction and the active set, sized for full rank (again when a grasp's rank differs).
    offset = np.empty(rows)
    d = k - steps_full
    workspace = _batch_workspace(rows, d)
    i = start
    while i < stop:
        full_block = False
        if stop - i >= LANES:
            _factor_lanes(g_all, i, at_lanes, vecs_lanes, betas_lanes, perm_lanes, norms_lanes, dots)
            full_block = _full_rank_lanes(at_lanes, steps_full, rank_tol)
        if full_block:
            _particular_and_basis_lanes(
                w_all, i, at_lanes, vecs_lanes, betas_lanes, perm_lanes, steps_full, x_lanes, dots, fp_lanes, nt_lanes
            )
            if d != k - steps_full:
                d = k - steps_full
                workspace = _batch_workspace(rows, d)
            for lane in range(LANES):
                j = i + lane
                _finish(
                    j, g_all[j], w_all[j], blocks_all[j], fp_lanes[lane], nt_lanes[lane], offset, settings,
                    workspace, forces, codes, iterations,
                )
            i += LANES
            continue
        for j in range(i, min(i + LANES, stop)):  # one at a time (the block had a rank-deficient grasp)
            g, w = g_all[j], w_all[j]
            steps = _factor(g, at, vecs, betas, perm, norms)
            rank = _rank(at, steps, rank_tol)
            if k - rank != d:  # a null space of another size (a pinch)
                d = k - rank
                workspace = _batch_workspace(rows, d)
            f_p = np.empty(k)
            basis_t = np.empty((d, k))
            _particular_and_basis(w, at, vecs, betas, perm, steps, rank, rhs, f_p, basis_t)
            _finish(
                j, g, w, blocks_all[j], f_p, basis_t, offset, settings, workspace, forces, codes, iterations
            )
        i = min(i + LANES, stop)


@njit(cache=True, nogil=True)
def _outputs(count, k):
    """(forces, codes, iterations) of a batch before it is solved: NaN forces, code 0."""
    return np.full((count, k), np.nan), np.zeros(count, dtype=np.int64), np.zeros(count, dtype=np.int64)


@njit(cache=True, nogil=True)
def run_batch_serial(g_all, w_all, blocks_all, accuracy, max_iter, dep_tol, rank_tol, range_tol, certificate):
    """Setup and dual active set for each grasp on the calling thread (no thread-pool launch:
    small batches); codes as in ``methods.batched``."""
    forces, codes, iterations = _outputs(g_all.shape[0], g_all.shape[2])
    settings = (accuracy, max_iter, dep_tol, range_tol, certificate)
    _run_range(g_all, w_all, blocks_all, settings, rank_tol, 0, g_all.shape[0], forces, codes, iterations)
    return forces, codes, iterations


@njit(cache=True, nogil=True, parallel=True)
def run_batch(g_all, w_all, blocks_all, accuracy, max_iter, dep_tol, rank_tol, range_tol, certificate, chunks):
    """Setup and dual active set for each grasp, in ``chunks`` contiguous shares run in parallel
    (dynamically when numba's parallel chunk size is 1); codes as in ``methods.batched``."""
    count = g_all.shape[0]
    forces, codes, iterations = _outputs(count, g_all.shape[2])
    settings = (accuracy, max_iter, dep_tol, range_tol, certificate)
    for chunk in prange(chunks):
        start = chunk * count // chunks
        stop = (chunk + 1) * count // chunks
        _run_range(g_all, w_all, blocks_all, settings, rank_tol, start, stop, forces, codes, iterations)
    return forces, codes, iterations
