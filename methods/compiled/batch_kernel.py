"""The compiled batch loop of ``methods.batched`` (imported only when a batch is solved: it imports
numba at import time). Its cache is keyed on the sources of the kernels it calls
(``methods.compiled.jit``), so an edit of any of them compiles it anew.

Every array is allocated once per share of the grasps (again for R's workspace when a grasp's rank
differs from the last one's), so the per-grasp cost is the arithmetic: the setup helpers and the active-set core
write into the same workspace grasp after grasp.
"""

from __future__ import annotations

import numpy as np
from graspbench.problems.setup_kernel import compiled_kernels
from numba import prange

from . import kernels as _kernels
from . import setup_lanes
from .codes import AS_INFEASIBLE, AS_NUMERICAL, AS_OPTIMAL, BATCH_UNBALANCEABLE
from .jit import njit

_setup = compiled_kernels()
_factor = _setup.factor
_factor_workspace = _setup.factor_workspace
_rank = _setup.numerical_rank
_particular_and_basis = _setup.particular_and_basis
_range_residual = _setup.range_residual
_reduce = _setup.reduce_faces
LANES = setup_lanes.LANES
_factor_lanes = setup_lanes.factor_lanes
_full_rank_lanes = setup_lanes.full_rank_lanes
_particular_and_basis_lanes = setup_lanes.particular_and_basis_lanes
_workspace = _kernels.active_set_workspace
_active_set = _kernels.active_set_core
_equality_basis = _kernels.equality_basis
_uses_structure = _kernels.uses_structure
_givens_workspace = _kernels.givens_workspace
_givens_core = _kernels.givens_core


@njit(cache=True, nogil=True)
def _batch_workspace(rows, k):
    """The active set's arrays for ``rows`` faces on k = 3n forces, and an empty warm start
    (cold); the same for every rank of G."""
    qt, t, vectors, c, dual, active, is_active = _workspace(rows, k)
    return qt, t, vectors, c, dual, active, is_active, np.zeros(0, dtype=np.int64)


@njit(cache=True, nogil=True)
def _norm(x):
    s = 0.0
    for value in x:
        s += value * value
    return np.sqrt(s)


@njit(cache=True, nogil=True)
def _face_offset(faces, f_p, offset):
    """b = F f_p, contact by contact (F is block diagonal: n blocks of m x 3)."""
    n, m = faces.shape[0], faces.shape[1]
    for ci in range(n):
        i = 3 * ci
        for fj in range(m):
            f0, f1, f2 = faces[ci, fj, 0], faces[ci, fj, 1], faces[ci, fj, 2]
            offset[ci * m + fj] = f0 * f_p[i] + f1 * f_p[i + 1] + f2 * f_p[i + 2]


@njit(cache=True, nogil=True)
def _certificate_radius(faces, basis_t, offset, dual, scratch):
    """Farkas radius of v = max(dual, 0) (``methods.compiled.kernels.ray_radius`` on R = F N and b, from
    the structure): b.v / ||N^T F^T v||; ``scratch`` holds F^T v (3n)."""
    n, m = faces.shape[0], faces.shape[1]
    bv = 0.0
    for e in range(scratch.shape[0]):
        scratch[e] = 0.0
    for ci in range(n):
        for fj in range(m):
            vi = max(dual[ci * m + fj], 0.0)
            bv += offset[ci * m + fj] * vi
            for e in range(3):
                scratch[3 * ci + e] += faces[ci, fj, e] * vi
    if not bv > 0.0:
        return 0.0
    rv2 = 0.0
    for c in range(basis_t.shape[0]):
        s = 0.0
        for e in range(basis_t.shape[1]):
            s += basis_t[c, e] * scratch[e]
        rv2 += s * s
    if rv2 == 0.0:
        return np.inf
    return bv / np.sqrt(rv2)


@njit(cache=True, nogil=True)
def finish_grasp(
    i, g, w, faces, f_p, basis_t, offset, settings, workspace, dense, warm, kept, n_eq, forces, codes, iterations
):
    """Grasp i from its f_p and N^T: the range check, then as ``methods.compiled.kernels``'s
    ``dual_active_set_grasp``: where ``uses_structure`` says so, b = F f_p, E = range(G^T) and
    the dual active set on the faces themselves (x = f - f_p, in ``workspace``; R = F N is never
    formed), else R^T = (F N)^T, C-ordered, and the active set on R with the full Q (``dense``:
    its workspace and R^T); and the grasp's forces, code and iteration count. The batch starts
    cold (``warm`` empty, ``kept`` 0); ``kept`` > 0 is a trajectory step of the real-time solver
    (``methods.compiled.realtime_kernel``): the same G and faces as the last solve, whose active
    set (``kept`` rows) and E's basis (``n_eq`` rows) are still factorized in the workspace, and
    R^T in ``dense`` is the last solve's (only b = F f_p is new).
    Returns (k, n_eq): the answer's active rows (active[:k]) and E's basis rows."""
    accuracy, max_iter, dep_tol, range_tol, certificate = settings
    residual, _ = _range_residual(g, w, f_p)
    if residual > range_tol:
        codes[i] = BATCH_UNBALANCEABLE
        return 0, n_eq
    size, d, rows = f_p.shape[0], basis_t.shape[0], offset.shape[0]
    tol = accuracy * max(1.0, _norm(w))
    structured = _uses_structure(rows, d, size)
    if structured:
        qt, t, vectors, c, dual, active, is_active, _ = workspace
        _face_offset(faces, f_p, offset)
        if kept == 0:  # E's basis overwrites t (its scratch): only where nothing is kept
            n_eq = _equality_basis(g, size - d, qt, t)
        k, its, code = _active_set(
            faces, offset, n_eq, warm, kept, tol, max_iter, dep_tol, qt, t, vectors, c, dual, active, is_active
        )
    else:
        (qt, t, vectors, c, dual, active, is_active), reduced_t = dense
        if kept == 0:
            # R is kept only as R^T, C-ordered (see givens_core); _reduce writes it through R^T's .T.
            _reduce(faces, basis_t, f_p, reduced_t.T, offset)
        else:  # a trajectory step: R (of G and the faces alone) is the last solve's; b is new
            _face_offset(faces, f_p, offset)
        k, its, code = _givens_core(
            reduced_t, offset, warm, kept, tol, max_iter, dep_tol, qt, t, vectors, c, dual, active, is_active
        )
    iterations[i] = its
    if code == AS_OPTIMAL:
        x = vectors[1]
        for row in range(size):
            forces[i, row] = f_p[row]
        if structured:
            for row in range(size):
                forces[i, row] += x[row]  # f = f_p + x
        else:
            for col in range(d):
                coef = x[col]  # h
                for row in range(size):
                    forces[i, row] += coef * basis_t[col, row]
    elif code == AS_INFEASIBLE:
        scale = max(1.0, _norm(f_p), _norm(offset))
        scratch = workspace[2][5]  # 3n wide (R's workspace is only d wide)
        certified = _certificate_radius(faces, basis_t, offset, dual, scratch) > certificate * scale
        code = AS_INFEASIBLE if certified else AS_NUMERICAL
    codes[i] = code
    return k, n_eq


@njit(cache=True, nogil=True)
def _dense_workspace(rows, d):
    """The arrays of the active set on R (rows x d) and R^T."""
    return _givens_workspace(rows, d), np.empty((d, rows))


@njit(cache=True, nogil=True)
def _run_range(g_all, w_all, blocks_all, settings, rank_tol, start, stop, forces, codes, iterations):
    """Grasps start..stop-1: LANES at a time through the lane setup where all of them have full
    rank, one at a time otherwise (a pinch, or the last few), each then finished by :func:`finish_grasp`."""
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
    # b = F f_p and the active set's workspaces: on the faces (the same for every rank) and on R
    # (for the null-space dimension of the last grasp).
    offset = np.empty(rows)
    workspace = _batch_workspace(rows, k)
    d = k - steps_full
    dense = _dense_workspace(rows, d)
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
                dense = _dense_workspace(rows, d)
            for lane in range(LANES):
                j = i + lane
                finish_grasp(
                    j,
                    g_all[j],
                    w_all[j],
                    blocks_all[j],
                    fp_lanes[lane],
                    nt_lanes[lane],
                    offset,
                    settings,
                    workspace,
                    dense,
                    workspace[7],
                    0,
                    0,
                    forces,
                    codes,
                    iterations,
                )
            i += LANES
            continue
        for j in range(i, min(i + LANES, stop)):  # one at a time (the block had a rank-deficient grasp)
            g, w = g_all[j], w_all[j]
            steps = _factor(g, at, vecs, betas, perm, norms)
            rank = _rank(at, steps, rank_tol)
            if k - rank != d:  # a null space of another size (a pinch)
                d = k - rank
                dense = _dense_workspace(rows, d)
            f_p = np.empty(k)
            basis_t = np.empty((d, k))
            _particular_and_basis(w, at, vecs, betas, perm, steps, rank, rhs, f_p, basis_t)
            cold = workspace[7]
            faces = blocks_all[j]
            finish_grasp(
                j, g, w, faces, f_p, basis_t, offset, settings, workspace, dense, cold, 0, 0, forces, codes, iterations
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
