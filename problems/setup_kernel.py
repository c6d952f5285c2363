"""Compiled setup of the null-space reduction (numba, optional): one pivoted Householder QR of G^T.

``G^T P = Q R`` gives the rank (R's diagonal), an orthonormal basis of null(G) (Q's last columns)
and the minimum-norm particular solution f_p = Q [y; 0] with R_11^T y = -(P^T w)_{1..r}, all from
one decomposition; then R = F N and b = F f_p blockwise, contact by contact. The independent
equality rows are rows perm[:r] of G itself (R_11 is triangular, so P^T G = R^T Q^T holds row by
row), and pinv(G) = Q_1 R_11^{-T} P_1^T.

The helpers work on preallocated arrays, so that the batched solver (``methods._batch_kernel``)
runs them grasp after grasp with no allocation, and their ``_lanes`` twins set up LANES grasps at
once with the grasp as the innermost index (SIMD across grasps). :func:`_null_space_setup` (one
grasp) packs all its outputs into one array, because each array a compiled function returns costs
a few hundred nanoseconds to hand to Python. For n <= 5 this is a few microseconds where numpy's
SVD alone costs 10-25. Without numba, ``problems.formulation`` uses numpy's SVD instead.

The functions here are plain Python; :func:`compiled_namespace` compiles them on first use, so
that importing ``problems`` never imports numba.
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable
from functools import cache
from typing import Any

import numpy as np

# |R_jj| below this times |R_00| counts as zero (the SVD path uses the same relative rule).
QR_RANK_RTOL = 1e-12


def _factor_workspace(k):  # pragma: no cover - compiled
    """(at, vecs, betas, norms, rhs, perm): the arrays :func:`_factor` and
    :func:`_particular_and_basis` work in, for 3n = k."""
    small = np.empty(18)
    return np.empty((6, k)), np.empty((6, k)), small[:6], small[6:12], small[12:], np.empty(6, np.int64)


def _factor(g, at, vecs, betas, perm, norms):  # pragma: no cover - compiled
    """Pivoted Householder QR of G^T, kept transposed: ``at`` (6 x 3n) starts as G and ends with
    R^T in its lower triangle (R[i, c] = at[c, i]); reflector j is I - betas[j] v v^T with
    v = vecs[j] (zero before j). Returns the number of reflectors, min(3n, 6)."""
    k = g.shape[1]
    for c in range(6):
        s = 0.0
        for i in range(k):
            at[c, i] = g[c, i]
            s += g[c, i] * g[c, i]
        norms[c] = s
        perm[c] = c
    steps = min(k, 6)
    for j in range(steps):
        p = j
        for c in range(j + 1, 6):
            if norms[c] > norms[p]:
                p = c
        if p != j:
            for i in range(k):
                at[j, i], at[p, i] = at[p, i], at[j, i]
            perm[j], perm[p] = perm[p], perm[j]
            norms[j], norms[p] = norms[p], norms[j]
        xnorm2 = 0.0
        for i in range(j, k):
            xnorm2 += at[j, i] * at[j, i]
        betas[j] = 0.0
        for i in range(j):
            vecs[j, i] = 0.0
        for i in range(j, k):
            vecs[j, i] = at[j, i]
        if xnorm2 == 0.0:
            continue
        xnorm = math.sqrt(xnorm2)
        alpha = -xnorm if at[j, j] >= 0.0 else xnorm
        vecs[j, j] -= alpha
        vnorm2 = xnorm2 - 2.0 * alpha * at[j, j] + alpha * alpha  # ||x - alpha e_j||^2
        beta = 2.0 / vnorm2
        betas[j] = beta
        for c in range(j, 6):  # column c of G^T P  <-  (I - beta v v^T) column c
            dot = 0.0
            for i in range(j, k):
                dot += vecs[j, i] * at[c, i]
            dot *= beta
            for i in range(j, k):
                at[c, i] -= dot * vecs[j, i]
        for c in range(j + 1, 6):
            s = 0.0
            for i in range(j + 1, k):
                s += at[c, i] * at[c, i]
            norms[c] = s
    return steps


def _rank(at, steps, tol):  # pragma: no cover - compiled
    """Numerical rank: leading diagonal entries of R above tol * |R_00|."""
    lead = abs(at[0, 0]) if steps > 0 else 0.0
    rank = 0
    for j in range(steps):
        if abs(at[j, j]) > tol * lead:
            rank += 1
        else:
            break
    return rank


def _apply_q(vecs, betas, steps, x):  # pragma: no cover - compiled
    """x <- Q x for the vector x (3n): the reflectors in reverse order."""
    k = x.shape[0]
    for j in range(steps - 1, -1, -1):
        beta = betas[j]
        if beta == 0.0:
            continue
        dot = 0.0
        for i in range(j, k):
            dot += vecs[j, i] * x[i]
        dot *= beta
        for i in range(j, k):
            x[i] -= dot * vecs[j, i]


def _lower_solve(at, rank, rhs, y):  # pragma: no cover - compiled
    """y[:rank] = R_11^{-T} rhs[:rank] (forward substitution; R_11^T[i, c] = at[i, c]), rest 0."""
    for i in range(y.shape[0]):
        y[i] = 0.0
    for i in range(rank):
        s = rhs[i]
        for c in range(i):
            s -= at[i, c] * y[c]
        y[i] = s / at[i, i]


def _particular_and_basis(w, at, vecs, betas, perm, steps, rank, rhs, f_p, basis_t):  # pragma: no cover
    """f_p = Q [R_11^{-T} (-P^T w)_{1..r}; 0] (the minimum-norm balancing force, ``rhs`` is scratch
    of 6) and N^T = Q[:, r:]^T ((3n - r) x 3n: N's columns as contiguous rows)."""
    k = f_p.shape[0]
    for i in range(rank):
        rhs[i] = -w[perm[i]]
    _lower_solve(at, rank, rhs, f_p)
    _apply_q(vecs, betas, steps, f_p)
    for c in range(k - rank):
        column = basis_t[c]
        for i in range(k):
            column[i] = 0.0
        column[rank + c] = 1.0
        _apply_q(vecs, betas, steps, column)


def _reduce(faces, basis_t, f_p, reduced, offset):  # pragma: no cover - compiled
    """R = F N and b = F f_p, contact by contact (F is block diagonal: n blocks of m x 3), from
    N^T."""
    n, m = faces.shape[0], faces.shape[1]
    d = basis_t.shape[0]
    for ci in range(n):
        i = 3 * ci
        for fj in range(m):
            row = ci * m + fj
            f0, f1, f2 = faces[ci, fj, 0], faces[ci, fj, 1], faces[ci, fj, 2]
            offset[row] = f0 * f_p[i] + f1 * f_p[i + 1] + f2 * f_p[i + 2]
            for c in range(d):  # 2-D indexing, no row views: each view costs reference counting
                reduced[row, c] = f0 * basis_t[c, i] + f1 * basis_t[c, i + 1] + f2 * basis_t[c, i + 2]


def _range_residual(g, w, f_p):  # pragma: no cover - compiled
    """(||G f_p + w|| / max(1, ||w||, ||G||_F ||f_p||), ||G||_F): zero (to round-off) when w lies
    in range(G)."""
    k = g.shape[1]
    res2, w2, g2, fp2 = 0.0, 0.0, 0.0, 0.0
    for row in range(6):
        s = w[row]
        for i in range(k):
            s += g[row, i] * f_p[i]
            g2 += g[row, i] * g[row, i]
        res2 += s * s
        w2 += w[row] * w[row]
    for i in range(k):
        fp2 += f_p[i] * f_p[i]
    return math.sqrt(res2) / max(1.0, math.sqrt(w2), math.sqrt(g2 * fp2)), math.sqrt(g2)


# Grasps set up together by the batch (``methods._batch_kernel``): the same steps as above, with
# the grasp as the innermost, contiguous index of every array, so that each arithmetic step runs
# over LANES grasps at once in SIMD registers (a constant, so that the compiler can unroll it).
LANES = 8


def _factor_lanes(g_all, first, at, vecs, betas, perm, norms, dots):  # pragma: no cover - compiled
    """:func:`_factor` of the grasps first..first+LANES-1 of ``g_all`` (K x 6 x 3n) at once, each
    array with a last axis of LANES (``at`` 6 x 3n x LANES, ``perm`` 6 x LANES, ...). Returns the
    number of reflectors, min(3n, 6)."""
    k = g_all.shape[2]
    for c in range(6):
        for i in range(k):
            for lane in range(LANES):
                at[c, i, lane] = g_all[first + lane, c, i]
        for lane in range(LANES):
            norms[c, lane] = 0.0
            perm[c, lane] = c
        for i in range(k):
            for lane in range(LANES):
                norms[c, lane] += at[c, i, lane] * at[c, i, lane]
    steps = min(k, 6)
    for j in range(steps):
        for lane in range(LANES):  # the pivot differs from grasp to grasp: one at a time
            p = j
            for c in range(j + 1, 6):
                if norms[c, lane] > norms[p, lane]:
                    p = c
            if p != j:
                for i in range(k):
                    at[j, i, lane], at[p, i, lane] = at[p, i, lane], at[j, i, lane]
                perm[j, lane], perm[p, lane] = perm[p, lane], perm[j, lane]
                norms[j, lane], norms[p, lane] = norms[p, lane], norms[j, lane]
        for lane in range(LANES):
            dots[lane] = 0.0
        for i in range(j):
            for lane in range(LANES):
                vecs[j, i, lane] = 0.0
        for i in range(j, k):
            for lane in range(LANES):
                vecs[j, i, lane] = at[j, i, lane]
                dots[lane] += at[j, i, lane] * at[j, i, lane]
        for lane in range(LANES):
            xnorm2 = dots[lane]
            betas[j, lane] = 0.0
            if xnorm2 != 0.0:
                xnorm = math.sqrt(xnorm2)
                alpha = -xnorm if at[j, j, lane] >= 0.0 else xnorm
                vecs[j, j, lane] -= alpha
                betas[j, lane] = 2.0 / (xnorm2 - 2.0 * alpha * at[j, j, lane] + alpha * alpha)
        for c in range(j, 6):
            for lane in range(LANES):
                dots[lane] = 0.0
            for i in range(j, k):
                for lane in range(LANES):
                    dots[lane] += vecs[j, i, lane] * at[c, i, lane]
            for lane in range(LANES):
                dots[lane] *= betas[j, lane]
            for i in range(j, k):
                for lane in range(LANES):
                    at[c, i, lane] -= dots[lane] * vecs[j, i, lane]
        for c in range(j + 1, 6):
            for lane in range(LANES):
                norms[c, lane] = 0.0
            for i in range(j + 1, k):
                for lane in range(LANES):
                    norms[c, lane] += at[c, i, lane] * at[c, i, lane]
    return steps


def _apply_q_lanes(vecs, betas, steps, x, dots):  # pragma: no cover - compiled
    """:func:`_apply_q` for LANES grasps: x (3n x LANES) <- Q x, grasp by grasp."""
    k = x.shape[0]
    for j in range(steps - 1, -1, -1):
        for lane in range(LANES):
            dots[lane] = 0.0
        for i in range(j, k):
            for lane in range(LANES):
                dots[lane] += vecs[j, i, lane] * x[i, lane]
        for lane in range(LANES):
            dots[lane] *= betas[j, lane]
        for i in range(j, k):
            for lane in range(LANES):
                x[i, lane] -= dots[lane] * vecs[j, i, lane]


def _particular_and_basis_lanes(w_all, first, at, vecs, betas, perm, steps, x, dots, f_p, basis_t):  # pragma: no cover
    """:func:`_particular_and_basis` for LANES grasps of full rank ``steps``: f_p (LANES x 3n) and
    N^T (LANES x (3n - steps) x 3n) per grasp, through the scratch x (3n x LANES)."""
    k = x.shape[0]
    for i in range(k):
        for lane in range(LANES):
            x[i, lane] = 0.0
    for i in range(steps):  # forward substitution R_11^T y = -(P^T w)_{1..r}, all grasps at once
        for lane in range(LANES):
            s = -w_all[first + lane, perm[i, lane]]
            for c in range(i):
                s -= at[i, c, lane] * x[c, lane]
            x[i, lane] = s / at[i, i, lane]
    _apply_q_lanes(vecs, betas, steps, x, dots)
    for i in range(k):
        for lane in range(LANES):
            f_p[lane, i] = x[i, lane]
    for c in range(k - steps):
        for i in range(k):
            for lane in range(LANES):
                x[i, lane] = 0.0
        for lane in range(LANES):
            x[steps + c, lane] = 1.0
        _apply_q_lanes(vecs, betas, steps, x, dots)
        for lane in range(LANES):
            for i in range(k):
                basis_t[lane, c, i] = x[i, lane]


def _full_rank_lanes(at, steps, tol):  # pragma: no cover - compiled
    """Whether every one of the LANES grasps has rank ``steps`` (then the lane path applies)."""
    for lane in range(LANES):
        lead = abs(at[0, 0, lane])
        for j in range(steps):
            if not abs(at[j, j, lane]) > tol * lead:
                return False
    return True


def _packed_ends(k, rank, rows):
    """Where each part of :func:`_null_space_setup`'s packed array ends, in order: N (3n x d),
    pinv(G) (3n x 6), E (rank x 3n), T (rank x 6), f_p (3n), R (rows x d), b (rows); d = 3n - rank.
    The kernel (compiled) and :func:`unpack_setup` (Python) share this one layout."""
    d = k - rank
    e_basis = k * d
    e_pinv = e_basis + k * 6
    e_eq = e_pinv + rank * k
    e_map = e_eq + rank * 6
    e_fp = e_map + k
    e_reduced = e_fp + rows * d
    return e_basis, e_pinv, e_eq, e_map, e_fp, e_reduced, e_reduced + rows


def _null_space_setup(g, w, faces, tol):  # pragma: no cover - compiled
    """(rank, packed, range residual, ||G||_F) for G (6 x 3n), w (6) and face blocks (n x m x 3);
    ``packed`` holds N, pinv(G), E, T, f_p, R, b one after another (:func:`unpack_setup`)."""
    k = g.shape[1]
    rows = faces.shape[0] * faces.shape[1]
    at, vecs, betas, norms, rhs, perm = _factor_workspace(k)
    steps = _factor(g, at, vecs, betas, perm, norms)
    rank = _rank(at, steps, tol)
    d = k - rank
    e_basis, e_pinv, e_eq, e_map, e_fp, e_reduced, total = _packed_ends(k, rank, rows)
    packed = np.zeros(total)
    basis = packed[:e_basis].reshape((k, d))
    pinv = packed[e_basis:e_pinv].reshape((k, 6))
    eq_matrix = packed[e_pinv:e_eq].reshape((rank, k))
    eq_map = packed[e_eq:e_map].reshape((rank, 6))
    f_p = packed[e_map:e_fp]
    reduced = packed[e_fp:e_reduced].reshape((rows, d))
    offset = packed[e_reduced:]
    basis_t = np.empty((d, k))
    _particular_and_basis(w, at, vecs, betas, perm, steps, rank, rhs, f_p, basis_t)
    for i in range(k):
        for c in range(d):
            basis[i, c] = basis_t[c, i]
    column = np.empty(k)
    for r in range(rank):
        # pinv(G)[:, perm[r]] = Q [R_11^{-T} e_r; 0]; E and T pick the independent rows of G f = -w.
        for i in range(6):
            rhs[i] = 0.0
        rhs[r] = 1.0
        _lower_solve(at, rank, rhs, column)
        _apply_q(vecs, betas, steps, column)
        for i in range(k):
            pinv[i, perm[r]] = column[i]
            eq_matrix[r, i] = g[perm[r], i]
        eq_map[r, perm[r]] = 1.0
    _reduce(faces, basis_t, f_p, reduced, offset)
    residual, g_norm = _range_residual(g, w, f_p)
    return rank, packed, residual, g_norm


def unpack_setup(packed: np.ndarray, k: int, rank: int, rows: int) -> tuple[np.ndarray, ...]:
    """(N, maps, f_p, R, b) as views of ``packed`` (read-only if it is); ``maps`` holds pinv(G), E
    and T raveled, as ``problems.formulation.NullSpace`` keeps them."""
    e_basis, _, _, e_map, e_fp, e_reduced, _ = _packed_ends(k, rank, rows)
    return (
        packed[:e_basis].reshape(k, k - rank),
        packed[e_basis:e_map],
        packed[e_map:e_fp],
        packed[e_fp:e_reduced].reshape(rows, k - rank),
        packed[e_reduced:],
    )


# Every function above, in call order; compiled together so that they call each other compiled.
KERNEL_FUNCTIONS = (
    "_factor_workspace",
    "_factor",
    "_rank",
    "_apply_q",
    "_lower_solve",
    "_particular_and_basis",
    "_reduce",
    "_range_residual",
    "_packed_ends",
    "_null_space_setup",
    "_factor_lanes",
    "_apply_q_lanes",
    "_particular_and_basis_lanes",
    "_full_rank_lanes",
)


def python_null_space_setup(g: np.ndarray, w: np.ndarray, faces: np.ndarray, tol: float) -> tuple[Any, ...]:
    """The same code, interpreted (for tests)."""
    return _null_space_setup(g, w, faces, tol)


@cache
def compiled_namespace() -> dict[str, Callable] | None:
    """The functions of :data:`KERNEL_FUNCTIONS` compiled (numba, cached on disk), by name; None
    without numba. numba is imported here, on first use: call :func:`warm_up` before timing."""
    try:
        from numba import njit
    except ImportError:  # numba is the optional extra "fast"
        return None
    namespace = dict(globals())
    for name in KERNEL_FUNCTIONS:
        func = globals()[name]
        twin = types.FunctionType(func.__code__, namespace, name, func.__defaults__)
        twin.__qualname__ = func.__qualname__
        twin.__module__ = func.__module__
        namespace[name] = njit(cache=True, nogil=True)(twin)
    return {name: namespace[name] for name in KERNEL_FUNCTIONS}


def compiled_setup() -> Callable | None:
    """The compiled one-grasp setup, or None without numba."""
    namespace = compiled_namespace()
    return None if namespace is None else namespace["_null_space_setup"]


def warm_up() -> bool:
    """Compile (or load from numba's cache) the setup kernels now; True when they are available."""
    namespace = compiled_namespace()
    if namespace is None:
        return False
    # The same array types as real calls (read-only, C-contiguous), so nothing compiles later.
    g, w, blocks = np.eye(6), np.zeros(6), np.zeros((2, 3, 3))
    for arr in (g, w, blocks):
        arr.setflags(write=False)
    namespace["_null_space_setup"](g, w, blocks, QR_RANK_RTOL)
    namespace["_range_residual"](g, w, w)  # a trajectory step's (Formulation.with_wrench)
    return True
