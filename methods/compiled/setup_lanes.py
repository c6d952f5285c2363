"""The null-space setup of ``problems.setup_kernel`` for LANES grasps at once, which only the batch
(``methods.compiled.batch_kernel``) uses: the same steps with the grasp as the innermost,
contiguous index of every array, so that each arithmetic step runs over LANES grasps in SIMD
registers. The one-grasp steps stay in ``problems`` (``build_formulation`` runs them).
"""

from __future__ import annotations

import math

from .jit import njit

# A constant, so that the compiler can unroll the loops over the grasps.
LANES = 8


@njit(cache=True, nogil=True)
def factor_lanes(g_all, first, at, vecs, betas, perm, norms, dots):  # pragma: no cover - compiled
    """``setup_kernel.factor`` of the grasps first..first+LANES-1 of ``g_all`` (K x 6 x 3n) at once, each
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


@njit(cache=True, nogil=True)
def _apply_q_lanes(vecs, betas, steps, x, dots):  # pragma: no cover - compiled
    """``setup_kernel._apply_q`` for LANES grasps: x (3n x LANES) <- Q x, grasp by grasp."""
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


@njit(cache=True, nogil=True)
def particular_and_basis_lanes(w_all, first, at, vecs, betas, perm, steps, x, dots, f_p, basis_t):  # pragma: no cover
    """``setup_kernel.particular_and_basis`` for LANES grasps of full rank ``steps``: f_p (LANES x 3n) and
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


@njit(cache=True, nogil=True)
def full_rank_lanes(at, steps, tol):  # pragma: no cover - compiled
    """Whether every one of the LANES grasps has rank ``steps`` (then the lane path applies)."""
    for lane in range(LANES):
        lead = abs(at[0, 0, lane])
        for j in range(steps):
            if not abs(at[j, j, lane]) > tol * lead:
                return False
    return True
