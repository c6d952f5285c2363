"""Compiled setup of the null-space reduction (numba, optional): one pivoted Householder QR of G^T.

``G^T P = Q R`` gives the rank (R's diagonal), an orthonormal basis of null(G) (Q's last columns)
and the minimum-norm particular solution f_p = Q_1 y with R_11^T y = -(P^T w)_{1..r}, all from one
decomposition; then R = F N and b = F f_p blockwise, contact by contact. For n <= 5 this costs a few
microseconds where numpy's SVD alone costs 10-25 (mostly call overhead), which keeps the setup
below a fast solver's solve. Without numba, ``problems.formulation`` uses numpy's SVD instead.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache

import numpy as np

# |R_jj| below this times |R_00| counts as zero (the SVD path uses the same relative rule).
QR_RANK_RTOL = 1e-12


def _null_space_setup(g, w, faces, tol):  # pragma: no cover - compiled
    """(rank, N, M, E, T, f_p, R, b, range residual, ||G||_F) for G (6 x 3n), w (6) and face
    blocks (n x m x 3)."""
    k = g.shape[1]
    a = np.ascontiguousarray(g.T)  # k x 6, reduced in place to R
    q = np.eye(k)
    perm = np.arange(6)
    norms = np.zeros(6)
    for c in range(6):
        s = 0.0
        for i in range(k):
            s += a[i, c] * a[i, c]
        norms[c] = np.sqrt(s)
    steps = min(k, 6)
    v = np.zeros(k)
    for j in range(steps):
        p = j
        for c in range(j + 1, 6):
            if norms[c] > norms[p]:
                p = c
        if p != j:
            for i in range(k):
                tmp = a[i, j]
                a[i, j] = a[i, p]
                a[i, p] = tmp
            perm[j], perm[p] = perm[p], perm[j]
            norms[j], norms[p] = norms[p], norms[j]
        xnorm = 0.0
        for i in range(j, k):
            xnorm += a[i, j] ** 2
        xnorm = np.sqrt(xnorm)
        if xnorm == 0.0:
            continue
        alpha = -xnorm if a[j, j] >= 0.0 else xnorm
        vnorm2 = 0.0
        for i in range(j, k):
            v[i] = a[i, j]
        v[j] -= alpha
        for i in range(j, k):
            vnorm2 += v[i] ** 2
        if vnorm2 == 0.0:
            continue
        scale = 2.0 / vnorm2
        for c in range(j, 6):  # a <- (I - scale v v^T) a
            dot = 0.0
            for i in range(j, k):
                dot += v[i] * a[i, c]
            dot *= scale
            for i in range(j, k):
                a[i, c] -= dot * v[i]
        for r in range(k):  # q <- q (I - scale v v^T)
            dot = 0.0
            for i in range(j, k):
                dot += q[r, i] * v[i]
            dot *= scale
            for i in range(j, k):
                q[r, i] -= dot * v[i]
        for c in range(j + 1, 6):
            s = 0.0
            for i in range(j + 1, k):
                s += a[i, c] ** 2
            norms[c] = np.sqrt(s)
    lead = abs(a[0, 0]) if steps > 0 else 0.0
    rank = 0
    for j in range(steps):
        if abs(a[j, j]) > tol * lead:
            rank += 1
        else:
            break
    # Z = R_11^{-T} by forward substitution (R_11^T is lower triangular); then the particular map
    # M = Q_1 Z S P^T (f_p = -M w), the equality rows E = R_11^T Q_1^T and their map T = S P^T.
    z = np.zeros((rank, rank))
    for col in range(rank):
        for i in range(col, rank):
            s = 1.0 if i == col else 0.0
            for c in range(col, i):
                s -= a[c, i] * z[c, col]
            z[i, col] = s / a[i, i]
    pinv = np.zeros((k, 6))
    for col in range(rank):
        for i in range(k):
            s = 0.0
            for c in range(col, rank):
                s += q[i, c] * z[c, col]
            pinv[i, perm[col]] = s
    eq_matrix = np.zeros((rank, k))
    eq_map = np.zeros((rank, 6))
    for r in range(rank):
        eq_map[r, perm[r]] = 1.0
        for i in range(k):
            s = 0.0
            for c in range(r + 1):
                s += a[c, r] * q[i, c]
            eq_matrix[r, i] = s
    f_p = np.zeros(k)
    for i in range(k):
        s = 0.0
        for c in range(6):
            s -= pinv[i, c] * w[c]
        f_p[i] = s
    basis = np.ascontiguousarray(q[:, rank:])
    n, m = faces.shape[0], faces.shape[1]
    d = k - rank
    reduced = np.zeros((n * m, d))
    offset = np.zeros(n * m)
    for ci in range(n):
        for fj in range(m):
            row = ci * m + fj
            s = 0.0
            for t in range(3):
                coef = faces[ci, fj, t]
                s += coef * f_p[3 * ci + t]
                for c in range(d):
                    reduced[row, c] += coef * basis[3 * ci + t, c]
            offset[row] = s
    # ||G f_p + w|| / max(1, ||w||, ||G||_F ||f_p||): zero (to round-off) when w lies in range(G).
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
    residual = np.sqrt(res2) / max(1.0, np.sqrt(w2), np.sqrt(g2 * fp2))
    return rank, basis, pinv, eq_matrix, eq_map, f_p, reduced, offset, residual, np.sqrt(g2)


python_null_space_setup = _null_space_setup  # the same code, interpreted (for tests)


@cache
def compiled_setup() -> Callable | None:
    """The compiled kernel, or None without numba. numba is imported here, on first use, so that
    importing ``problems`` stays light; call :func:`warm_up` before timing anything."""
    try:
        from numba import njit
    except ImportError:  # numba is the optional extra "fast"
        return None
    return njit(cache=True, nogil=True)(_null_space_setup)


def warm_up() -> bool:
    """Compile (or load from numba's cache) the setup kernel now; True when it is available."""
    kernel = compiled_setup()
    if kernel is None:
        return False
    # The same array types as real calls (read-only, C-contiguous), so nothing compiles later.
    g, w, blocks = np.eye(6), np.zeros(6), np.zeros((2, 3, 3))
    for arr in (g, w, blocks):
        arr.setflags(write=False)
    kernel(g, w, blocks, QR_RANK_RTOL)
    return True
