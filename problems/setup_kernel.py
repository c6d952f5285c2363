"""Compiled setup of the null-space reduction (numba, optional): one pivoted Householder QR of G^T.

``G^T P = Q R`` gives the rank (R's diagonal), an orthonormal basis of null(G) (Q's last columns)
and the minimum-norm particular solution f_p = Q [y; 0] with R_11^T y = -(P^T w)_{1..r}, all from
one decomposition; then R = F N and b = F f_p blockwise, contact by contact. The independent
equality rows are rows perm[:r] of G itself (R_11 is triangular, so P^T G = R^T Q^T holds row by
row), and pinv(G) = Q_1 R_11^{-T} P_1^T.

The helpers work on preallocated arrays, so that the batched solver
(``methods.compiled.batch_kernel``) runs them grasp after grasp with no allocation; its twins that
set up LANES grasps at once (SIMD across grasps) are ``methods.compiled.setup_lanes``, since only
the batch uses them. :func:`null_space_setup` (one grasp) packs all its outputs into one array,
because each array a compiled function returns costs a few hundred nanoseconds to hand to Python.
For n <= 5 this is a few microseconds where numpy's SVD alone costs 10-25. Without numba,
``problems.formulation`` uses numpy's SVD instead.

The functions here are plain Python; :func:`compiled_kernels` compiles them on first use (and
hands them to the batch by name, as :class:`SetupKernels`), so that importing ``problems`` never
imports numba. This is the one compiled code in ``problems``, with its own compile-on-first-use
rather than ``methods.compiled.jit``: ``build_formulation`` needs it, and ``problems`` imports no
other graspbench package.
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable
from functools import cache
from typing import Any, NamedTuple

import numpy as np

# |R_jj| below this times |R_00| counts as zero (the SVD path uses the same relative rule).
QR_RANK_RTOL = 1e-12


def factor_workspace(k):  # pragma: no cover - compiled
    """(at, vecs, betas, norms, rhs, perm): the arrays :func:`factor` and
    :func:`particular_and_basis` work in, for 3n = k."""
    small = np.empty(18)
    return np.empty((6, k)), np.empty((6, k)), small[:6], small[6:12], small[12:], np.empty(6, np.int64)


def factor(g, at, vecs, betas, perm, norms):  # pragma: no cover - compiled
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


def numerical_rank(at, steps, tol):  # pragma: no cover - compiled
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


def particular_and_basis(w, at, vecs, betas, perm, steps, rank, rhs, f_p, basis_t):  # pragma: no cover
    """f_p = Q [R_11^{-T} (-P^T w)_{1..r}; 0] (the minimum-norm balancing force, ``rhs`` is scratch
    of 6) and N^T = Q[:, r:]^T ((3n - r) x 3n: N's columns as contiguous rows)."""
    k = f_p.shape[0]
    for i in range(rank):
        rhs[i] = -w[perm[i]]
    _lower_solve(at, rank, rhs, f_p)
    _apply_q(vecs, betas, steps, f_p)
    d = k - rank
    for c in range(d):
        for i in range(k):
            basis_t[c, i] = 0.0
        basis_t[c, rank + c] = 1.0
    # Q's reflectors in reverse order on every column at once, as _apply_q on each (the same
    # arithmetic, column by column) but with 2-D indexing: a row view a column costs numba's
    # reference counting, which made this loop 1.5 us of a 2 us setup at n = 4.
    for j in range(steps - 1, -1, -1):
        beta = betas[j]
        if beta == 0.0:
            continue
        for c in range(d):
            dot = 0.0
            for i in range(j, k):
                dot += vecs[j, i] * basis_t[c, i]
            dot *= beta
            for i in range(j, k):
                basis_t[c, i] -= dot * vecs[j, i]


def particular(w, at, vecs, betas, perm, steps, rank, rhs, f_p):  # pragma: no cover - compiled
    """f_p alone, as :func:`particular_and_basis` makes it: a new wrench on a factorized G (a
    trajectory step of the real-time solver, whose N stays)."""
    for i in range(rank):
        rhs[i] = -w[perm[i]]
    _lower_solve(at, rank, rhs, f_p)
    _apply_q(vecs, betas, steps, f_p)


def reduce_faces(faces, basis_t, f_p, reduced, offset):  # pragma: no cover - compiled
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


def range_residual(g, w, f_p):  # pragma: no cover - compiled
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


def _packed_ends(k, rank, rows):
    """Where each part of :func:`null_space_setup`'s packed array ends, in order: N (3n x d),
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


def null_space_setup(g, w, faces, tol):  # pragma: no cover - compiled
    """(rank, packed, range residual, ||G||_F) for G (6 x 3n), w (6) and face blocks (n x m x 3);
    ``packed`` holds N, pinv(G), E, T, f_p, R, b one after another (:func:`unpack_setup`)."""
    k = g.shape[1]
    rows = faces.shape[0] * faces.shape[1]
    at, vecs, betas, norms, rhs, perm = factor_workspace(k)
    steps = factor(g, at, vecs, betas, perm, norms)
    rank = numerical_rank(at, steps, tol)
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
    particular_and_basis(w, at, vecs, betas, perm, steps, rank, rhs, f_p, basis_t)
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
    reduce_faces(faces, basis_t, f_p, reduced, offset)
    residual, g_norm = range_residual(g, w, f_p)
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
    "factor_workspace",
    "factor",
    "numerical_rank",
    "_apply_q",
    "_lower_solve",
    "particular_and_basis",
    "particular",
    "reduce_faces",
    "range_residual",
    "_packed_ends",
    "null_space_setup",
)


class SetupKernels(NamedTuple):
    """The compiled setup (numba dispatchers): one grasp's null space in a single call
    (``null_space_setup``, what ``build_formulation`` runs), its steps on preallocated arrays for
    a batch loop that sets up grasp after grasp (``methods.compiled.batch_kernel``), and the range
    check and f_p of a trajectory step."""

    factor_workspace: Callable
    factor: Callable
    numerical_rank: Callable
    particular_and_basis: Callable
    particular: Callable
    reduce_faces: Callable
    range_residual: Callable
    null_space_setup: Callable


def python_null_space_setup(g: np.ndarray, w: np.ndarray, faces: np.ndarray, tol: float) -> tuple[Any, ...]:
    """The same code, interpreted (for tests)."""
    return null_space_setup(g, w, faces, tol)


@cache
def compiled_kernels() -> SetupKernels | None:
    """The functions of :data:`KERNEL_FUNCTIONS` compiled (numba, cached on disk); None without
    numba. numba is imported here, on first use: call :func:`warm_up` before timing."""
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
    return SetupKernels(**{name: namespace[name] for name in SetupKernels._fields})


def compiled_setup() -> Callable | None:
    """The compiled one-grasp setup, or None without numba."""
    kernels = compiled_kernels()
    return None if kernels is None else kernels.null_space_setup


def warm_up() -> bool:
    """Compile (or load from numba's cache) the setup kernels now; True when they are available."""
    kernels = compiled_kernels()
    if kernels is None:
        return False
    # The same array types as real calls (read-only, C-contiguous), so nothing compiles later.
    g, w, blocks = np.eye(6), np.zeros(6), np.zeros((2, 3, 3))
    for arr in (g, w, blocks):
        arr.setflags(write=False)
    kernels.null_space_setup(g, w, blocks, QR_RANK_RTOL)
    kernels.range_residual(g, w, w)  # a trajectory step's (Formulation.with_wrench)
    return True
