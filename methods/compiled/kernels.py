"""Compiled kernels of the dual methods (numba, ``cache=True``); a helper module, not a method.

Importing this module imports numba when it is installed; every method imports it lazily (inside
``prepare``/``solve``), so ``paper-dual --option backend=numpy`` never imports numba. Without numba
the decorator is the identity and the kernels run as plain Python (slow, but the same code).

Every kernel works on the reduced problem min ||h||^2 s.t. R h + b <= 0 and its dual
max q(lam) = -||R^T lam||^2 / 4 + b.lam, lam >= 0, with h = -R^T lam / 2. The dual gradient is
g = b - R (R^T lam) / 2 = R h + b: the pyramid constraint values of the recovered forces.

Kernels return small integer codes that the Python drivers interpret (one description of each
method's logic; the codes are listed per kernel).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from .codes import (
    AS_CAPPED,
    AS_INFEASIBLE,
    AS_NUMERICAL,
    AS_OPTIMAL,
    BLOWUP,
    CAPPED,
    CONVERGED,
    KKT_BUDGET,
    KKT_FOUND,
    KKT_NONE,
    RAY,
    STALLED,
)
from .jit import interpreter, njit

# The plain-Python version of a kernel (the numpy fallback): see ``methods.compiled.jit.interpreter``.
interpreted = interpreter(globals(), lambda: NUMPY_HELPERS)


# Kernel return codes: methods/compiled/codes.py.

# The prepared solve's call tree (solve_prepared, both cores and their helpers; givens_core's too,
# for the batch) allocates nothing,
# so it is compiled without numba's reference counting (``_nrt=False``, numba's switch for its
# runtime): every array view and every array passed to a helper otherwise costs an atomic
# increment and decrement of its parent's count, which a perf profile measured at 35-45% of a
# small grasp's solve (n = 3 m = 4: 1.9 us with the counts, 0.8 us without).
MAX_REFINEMENTS = 8  # re-entries of the main loop after the exact recomputation


# ---------------------------------------------------------------------------------------------
# The paper's fixed-step iteration (the same arithmetic as paper_dual.paper_iterations, in loops).


@njit(cache=True, nogil=True)
def paper_steps(
    r: np.ndarray,
    b: np.ndarray,
    lam0: np.ndarray,
    alpha: float,
    eps: float,
    max_iter: int,
    blowup: float,
    check_every: int,
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Steps 2-3 of the paper from ``lam0``; codes as ``paper_iterations``: 0 converged (||dlam|| <
    eps), 1 iteration cap, 2 blow-up, 3 a nonnegative gaining step that may be a dual ray."""
    rows, dim = r.shape
    lam = lam0.copy()
    new = np.empty(rows)
    step = np.zeros(rows)
    u = np.empty(dim)
    for t in range(1, max_iter + 1):
        for j in range(dim):
            u[j] = 0.0
        for i in range(rows):
            li = lam[i]
            if li != 0.0:  # lam is sparse near the optimum: skip the zero rows of R^T lam
                for j in range(dim):
                    u[j] += r[i, j] * li
        delta2 = 0.0
        gain = 0.0
        nonnegative = True
        for i in range(rows):
            ru = 0.0
            for j in range(dim):
                ru += r[i, j] * u[j]
            grad = b[i] - ru * 0.5
            value = lam[i] + alpha * grad
            if value < 0.0:
                value = 0.0
            s = value - lam[i]
            step[i] = s
            new[i] = value
            delta2 += s * s
            gain += b[i] * s
            if s < 0.0:
                nonnegative = False
        lam, new = new, lam
        delta = np.sqrt(delta2)
        if delta < eps:
            return lam, step, t, CONVERGED
        if not delta <= blowup:  # also catches NaN
            return lam, step, t, BLOWUP
        if t % check_every == 0 and gain > 0.0 and nonnegative:
            return lam, step, t, RAY
    return lam, step, max_iter, CAPPED


# ---------------------------------------------------------------------------------------------
# First-order dual methods. Written with array operations so that the same function runs in numba
# and, interpreted, as the numpy fallback; the two products with R are loops in numba (no BLAS
# call overhead at these sizes) and numpy products in the fallback (NUMPY_HELPERS).


@njit(cache=True, nogil=True)
def _times_rt(r: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """u = R^T lam (skipping the zero entries of lam)."""
    rows, dim = r.shape
    u = np.zeros(dim)
    for i in range(rows):
        li = lam[i]
        if li != 0.0:
            for j in range(dim):
                u[j] += r[i, j] * li
    return u


@njit(cache=True, nogil=True)
def _gradient(r: np.ndarray, b: np.ndarray, u: np.ndarray) -> np.ndarray:
    """g = b - R u / 2, the dual gradient at lam with u = R^T lam (= R h + b)."""
    rows, dim = r.shape
    g = np.empty(rows)
    for i in range(rows):
        s = 0.0
        for j in range(dim):
            s += r[i, j] * u[j]
        g[i] = b[i] - 0.5 * s
    return g


def _times_rt_numpy(r: np.ndarray, lam: np.ndarray) -> np.ndarray:
    return r.T @ lam


def _gradient_numpy(r: np.ndarray, b: np.ndarray, u: np.ndarray) -> np.ndarray:
    return b - (r @ u) * 0.5


NUMPY_HELPERS = {"_times_rt": _times_rt_numpy, "_gradient": _gradient_numpy}


@njit(cache=True, nogil=True)
def dual_stop(lam: np.ndarray, g: np.ndarray, u: np.ndarray, tol_viol: float, tol_gap: float, fp2: float) -> bool:
    """The physical stopping rule: the forces of h = -u/2 (u = R^T lam) violate no pyramid face by
    more than tol_viol (max(R h + b) = max g), and the duality gap ||h||^2 - q(lam) = -lam.g is at
    most tol_gap * max(1, ||f||^2), ||f||^2 = ||f_p||^2 + ||h||^2. Equilibrium holds by construction."""
    violation = np.max(g)
    gap = -np.dot(lam, g)
    norm_f2 = fp2 + np.dot(u, u) * 0.25
    return violation <= tol_viol and gap <= tol_gap * max(1.0, norm_f2)


@njit(cache=True, nogil=True)
def ray_radius(r: np.ndarray, b: np.ndarray, direction: np.ndarray) -> float:
    """Farkas radius of v = max(direction, 0): b.v / ||R^T v|| (0 when b.v <= 0). No feasible h is
    shorter; the driver certifies with ``reduced_dual.farkas_radius``."""
    v = np.maximum(direction, 0.0)
    bv = np.dot(b, v)
    if not bv > 0.0:
        return 0.0
    rv = np.sqrt(np.sum(_times_rt(r, v) ** 2))
    if rv == 0.0:
        return np.inf
    return bv / rv


GOING_ON = -1  # a check window that found neither a blow-up nor a ray


@njit(cache=True, nogil=True)
def _window_check(
    r: np.ndarray, b: np.ndarray, lam: np.ndarray, anchor: np.ndarray, blowup: float, certify_radius: float
) -> tuple[int, float]:
    """At the end of a check window of the first-order kernels: (BLOWUP, 0) when lam ran away,
    (RAY, radius) when its growth since ``anchor`` may be a Farkas ray, else (GOING_ON, radius)."""
    if not np.sqrt(np.dot(lam, lam)) <= blowup:
        return BLOWUP, 0.0
    radius = ray_radius(r, b, lam - anchor)
    return (RAY if radius > certify_radius else GOING_ON), radius


@njit(cache=True, nogil=True)
def dual_projected_gradient(
    r: np.ndarray,
    b: np.ndarray,
    lam0: np.ndarray,
    step: float,
    tol_viol: float,
    tol_gap: float,
    fp2: float,
    max_iter: int,
    check_every: int,
    certify_radius: float,
    blowup: float,
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Projected gradient ascent lam <- max(0, lam + step g). Returns (lam, direction, iterations,
    code): codes CONVERGED, CAPPED, BLOWUP, RAY (direction = lam's growth over the last window)."""
    lam = np.maximum(lam0, 0.0)
    u = _times_rt(r, lam)
    g = _gradient(r, b, u)
    anchor = lam.copy()
    if dual_stop(lam, g, u, tol_viol, tol_gap, fp2):
        return lam, lam - anchor, 0, CONVERGED
    for t in range(1, max_iter + 1):
        lam = np.maximum(lam + step * g, 0.0)
        u = _times_rt(r, lam)
        g = _gradient(r, b, u)
        if dual_stop(lam, g, u, tol_viol, tol_gap, fp2):
            return lam, lam - anchor, t, CONVERGED
        if t % check_every == 0:
            code, _ = _window_check(r, b, lam, anchor, blowup, certify_radius)
            if code != GOING_ON:
                return lam, lam - anchor, t, code
            anchor = lam.copy()
    return lam, lam - anchor, max_iter, CAPPED


@njit(cache=True, nogil=True)
def dual_fista(
    r: np.ndarray,
    b: np.ndarray,
    lam0: np.ndarray,
    step: float,
    tol_viol: float,
    tol_gap: float,
    fp2: float,
    max_iter: int,
    check_every: int,
    certify_radius: float,
    blowup: float,
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """FISTA on the dual with the gradient-based adaptive restart (O'Donoghue-Candes): the momentum
    is reset when the step from the extrapolated point y turns back, (y - lam+).(lam+ - lam) > 0.
    g is affine in lam, so g(y) comes from g at the last two iterates without a product with R.
    Codes as ``dual_projected_gradient``."""
    lam = np.maximum(lam0, 0.0)
    u = _times_rt(r, lam)
    g = _gradient(r, b, u)
    anchor = lam.copy()
    if dual_stop(lam, g, u, tol_viol, tol_gap, fp2):
        return lam, lam - anchor, 0, CONVERGED
    y = lam.copy()
    gy = g.copy()
    theta = 1.0
    for t in range(1, max_iter + 1):
        new = np.maximum(y + step * gy, 0.0)
        unew = _times_rt(r, new)
        gnew = _gradient(r, b, unew)
        if dual_stop(new, gnew, unew, tol_viol, tol_gap, fp2):
            return new, new - anchor, t, CONVERGED
        moved = new - lam
        if np.dot(y - new, moved) > 0.0:
            theta = 1.0  # restart: drop the momentum
            y = new.copy()
            gy = gnew.copy()
        else:
            theta_next = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * theta * theta))
            beta = (theta - 1.0) / theta_next
            y = new + beta * moved
            gy = gnew + beta * (gnew - g)
            theta = theta_next
        lam = new
        g = gnew
        if t % check_every == 0:
            code, _ = _window_check(r, b, lam, anchor, blowup, certify_radius)
            if code != GOING_ON:
                return lam, lam - anchor, t, code
            anchor = lam.copy()
    return lam, lam - anchor, max_iter, CAPPED


BB_MEMORY = 10  # nonmonotone line search: compare with the worst of the last BB_MEMORY values
BB_ARMIJO = 1e-4
BB_STEP_RANGE = (1e-6, 1e6)  # the BB step is clamped to this range times 1/L
BB_SUSPECT = 1e-4  # a window's Farkas radius above this fraction of the certifying one: safe steps


@njit(cache=True, nogil=True)
def dual_barzilai_borwein(
    r: np.ndarray,
    b: np.ndarray,
    lam0: np.ndarray,
    step: float,
    tol_viol: float,
    tol_gap: float,
    fp2: float,
    max_iter: int,
    check_every: int,
    certify_radius: float,
    blowup: float,
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Spectral projected gradient (Birgin-Martinez-Raydan) on phi = -q: the BB1 step s.s / s.y
    clamped to [1e-6, 1e6] / L (``step`` = 1/L), a nonmonotone Armijo test against the worst of
    the last BB_MEMORY values, and on failure the exact minimizer of the quadratic along the
    projected direction (which always passes). Once the dual grows along a likely Farkas ray it
    falls back to the safe step 1/L, so that the ray can be certified. Codes as
    ``dual_projected_gradient``, plus STALLED."""
    lam = np.maximum(lam0, 0.0)
    u = _times_rt(r, lam)
    g = _gradient(r, b, u)
    anchor = lam.copy()
    if dual_stop(lam, g, u, tol_viol, tol_gap, fp2):
        return lam, lam - anchor, 0, CONVERGED
    phi = 0.25 * np.dot(u, u) - np.dot(b, lam)
    history = np.full(BB_MEMORY, phi)
    a_min, a_max = BB_STEP_RANGE[0] * step, BB_STEP_RANGE[1] * step
    a = step
    safe_steps = False
    for t in range(1, max_iter + 1):
        d = np.maximum(lam + a * g, 0.0) - lam
        ud = _times_rt(r, d)
        ascent = np.dot(g, d)  # = -grad(phi).d
        curvature = 0.5 * np.dot(ud, ud)  # d^T (R R^T / 2) d
        if not ascent > 0.0:
            return lam, lam - anchor, t, STALLED
        s = 1.0
        if curvature > 0.0 and phi - ascent + 0.5 * curvature > np.max(history) - BB_ARMIJO * ascent:
            s = min(1.0, ascent / curvature)
        lam = lam + s * d
        u = u + s * ud
        g = _gradient(r, b, u)
        phi = 0.25 * np.dot(u, u) - np.dot(b, lam)
        history[t % BB_MEMORY] = phi
        if dual_stop(lam, g, u, tol_viol, tol_gap, fp2):
            return lam, lam - anchor, t, CONVERGED
        if safe_steps:
            a = step
        else:
            a = a_max if curvature <= 0.0 else np.dot(d, d) / curvature
            a = min(a_max, max(a_min, a))
        if t % check_every == 0:
            code, radius = _window_check(r, b, lam, anchor, blowup, certify_radius)
            if code != GOING_ON:
                return lam, lam - anchor, t, code
            if radius > BB_SUSPECT * certify_radius:
                # The dual grows along a likely ray: the BB steps keep h from settling, so the
                # ray would never show; fall back to the safe step, whose h converges (the ray
                # appears to rounding). On a feasible grasp this only slows convergence down.
                safe_steps = True
            anchor = lam.copy()
    return lam, lam - anchor, max_iter, CAPPED


# ---------------------------------------------------------------------------------------------
# Dual active set (Goldfarb-Idnani) for min 1/2 ||x||^2 s.t. x orthogonal to E, a_i.x + b_i <= 0.
#
# The rows a_i come in blocks: ``faces`` is (blocks, m, s), and row i = blk * m + j has the
# coefficients faces[blk, j] at the coordinates blk * s ... blk * s + s - 1 of x. A grasp is n
# blocks of its m pyramid faces on the 3 force coordinates of a contact, with x = f - f_p the
# forces' part in null(G) (E = range(G^T), b = F f_p): each row then touches 3 coordinates, so a
# constraint value costs 3 products instead of the null-space dimension. One dense block
# (1, rows, dim) and no E is the reduced problem on R itself (x = h).
#
# E's orthonormal basis is kept in qt's first n_eq rows; under it the active normals projected
# off E, N_A = Q_I^T T (Q_I: qt's next k rows, orthonormal; T upper triangular). Only range(N_A)
# is stored: the step direction z (a_p's part orthogonal to E and to N_A) comes from one
# Gram-Schmidt pass over those n_eq + k rows (a second pass where the first cancelled most of
# a_p), so adding or dropping a face costs O((n_eq + k) * size), and nothing is refactorized.
# The multipliers u of 1/2||x||^2 are half the paper's lam. Hot loops index 2-D arrays directly
# instead of taking row views (a view is a reference-count increment and decrement).

REORTHOGONALIZE = 0.5  # a second Gram-Schmidt pass when ||z||^2 < this * ||a||^2 (DGKS)
ROUNDING_FLOOR = 1e-24  # ||z||^2 below this * ||a||^2 is the rounding of a's projection: z = 0


@njit(cache=True, nogil=True, _nrt=False)
def _row_value(faces: np.ndarray, offset: np.ndarray, x: np.ndarray, i: int) -> float:
    """a_i.x + b_i."""
    m, s = faces.shape[1], faces.shape[2]
    block = i // m
    face = i - block * m
    col = block * s
    value = offset[i]
    for e in range(s):
        value += faces[block, face, e] * x[col + e]
    return value


@njit(cache=True, nogil=True, _nrt=False)
def _row_values(faces: np.ndarray, offset: np.ndarray, x: np.ndarray, c: np.ndarray) -> int:
    """c = A x + b for every row; returns the index of the largest value (the first of ties)."""
    blocks, m, s = faces.shape
    for block in range(blocks):
        col = block * s
        if s == 3:  # a grasp: the three force coordinates of a contact, spelt out
            x0, x1, x2 = x[col], x[col + 1], x[col + 2]
            for face in range(m):
                i = block * m + face
                c[i] = offset[i] + faces[block, face, 0] * x0 + faces[block, face, 1] * x1 + faces[block, face, 2] * x2
        else:
            for face in range(m):
                i = block * m + face
                value = offset[i]
                for e in range(s):
                    value += faces[block, face, e] * x[col + e]
                c[i] = value
    worst = 0
    best = -np.inf
    for i in range(blocks * m):
        if c[i] > best:
            best = c[i]
            worst = i
    return worst


@njit(cache=True, nogil=True, _nrt=False)
def _project(
    faces: np.ndarray, i: int, qt: np.ndarray, basis_rows: int, n_eq: int, v: np.ndarray, z: np.ndarray
) -> tuple[float, float]:
    """z = a_i minus its components along qt's first ``basis_rows`` (orthonormal) rows, which go
    to v[:basis_rows] (one classical Gram-Schmidt pass: as accurate as the step direction of a
    full orthogonal factorization, Q_2 Q_2^T a). Returns (||z||^2, the squared norm of a_i off E:
    ||z||^2 plus its squared components along the active rows); ||z||^2 is 0 where it is below
    the pass's rounding, ROUNDING_FLOOR ||a_i||^2 (a_i in the span of E and the rows: with E
    taken off, its norm off E is rounding too, and no relative test could tell)."""
    m, s = faces.shape[1], faces.shape[2]
    size = qt.shape[1]
    block = i // m
    face = i - block * m
    col = block * s
    for e in range(size):
        z[e] = 0.0
    a2 = 0.0
    for e in range(s):
        z[col + e] = faces[block, face, e]
        a2 += faces[block, face, e] * faces[block, face, e]
    if s == 3:  # a_i has 3 nonzeros: each component is 3 products
        f0, f1, f2 = faces[block, face, 0], faces[block, face, 1], faces[block, face, 2]
        for row in range(basis_rows):
            v[row] = qt[row, col] * f0 + qt[row, col + 1] * f1 + qt[row, col + 2] * f2
    else:
        for row in range(basis_rows):
            total = 0.0
            for e in range(s):
                total += qt[row, col + e] * faces[block, face, e]
            v[row] = total
    for row in range(basis_rows):
        coef = v[row]
        for e in range(size):
            z[e] -= coef * qt[row, e]
    z2 = 0.0
    for e in range(size):
        z2 += z[e] * z[e]
    anorm2 = z2
    for row in range(n_eq, basis_rows):
        anorm2 += v[row] * v[row]
    if not z2 > ROUNDING_FLOOR * a2:  # z is the pass's rounding (a_i lies in E and the rows)
        z2 = 0.0
    return z2, anorm2


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"}, _nrt=False)
def _row_dot(qt: np.ndarray, row: int, z: np.ndarray) -> float:
    """qt[row].z, summed in whatever order vectorizes (a correction term: its rounding is below
    the pass it corrects)."""
    total = 0.0
    for e in range(qt.shape[1]):
        total += qt[row, e] * z[e]
    return total


@njit(cache=True, nogil=True, _nrt=False)
def _reorthogonalize(
    faces: np.ndarray, i: int, qt: np.ndarray, basis_rows: int, v: np.ndarray, z: np.ndarray, z2: float
) -> float:
    """Before z becomes a basis row: a second pass (modified Gram-Schmidt) where the first one
    cancelled more than half of ||a_i||^2 (DGKS), so that the rows stay orthonormal to rounding;
    returns the new ||z||^2."""
    m, s = faces.shape[1], faces.shape[2]
    block = i // m
    face = i - block * m
    a2 = 0.0
    for e in range(s):
        a2 += faces[block, face, e] * faces[block, face, e]
    if not z2 < REORTHOGONALIZE * a2:
        return z2
    size = qt.shape[1]
    for row in range(basis_rows):
        total = _row_dot(qt, row, z)
        v[row] += total
        for e in range(size):
            z[e] -= total * qt[row, e]
    z2 = 0.0
    for e in range(size):
        z2 += z[e] * z[e]
    return z2


@njit(cache=True, nogil=True, _nrt=False)
def _rotate_rows(qt: np.ndarray, first: int, cs: float, sn: float) -> None:
    """Rows ``first`` and ``first + 1`` of qt through the Givens rotation (cs, sn)."""
    for i in range(qt.shape[1]):
        qa = qt[first, i]
        qb = qt[first + 1, i]
        qt[first, i] = cs * qa + sn * qb
        qt[first + 1, i] = -sn * qa + cs * qb


@njit(cache=True, nogil=True, _nrt=False)
def _append_active(qt: np.ndarray, t: np.ndarray, n_eq: int, k: int, v: np.ndarray, z: np.ndarray, z2: float) -> None:
    """Column k of N_A = Q_I^T T from _project's v and z: q_k = z / ||z||, T[:k, k] = v's active
    part, T[k, k] = ||z||."""
    norm = math.sqrt(z2)
    row = n_eq + k
    for e in range(qt.shape[1]):
        qt[row, e] = z[e] / norm
    for i in range(k):
        t[i, k] = v[n_eq + i]
    t[k, k] = norm
    for i in range(k + 1, t.shape[0]):  # the strict lower triangle stays zero (see _drop_active)
        t[i, k] = 0.0


@njit(cache=True, nogil=True, _nrt=False)
def _drop_active(
    qt: np.ndarray,
    t: np.ndarray,
    n_eq: int,
    k: int,
    position: int,
    active: np.ndarray,
    u: np.ndarray,
    is_active: np.ndarray,
) -> int:
    """Remove the active row at ``position`` (and its multiplier): T's later columns shift left
    and Givens rotations restore its triangle (rotating Q_I's rows with it); returns k - 1."""
    is_active[active[position]] = False
    for c in range(position, k - 1):
        for i in range(k):
            t[i, c] = t[i, c + 1]
    for i in range(t.shape[0]):
        t[i, k - 1] = 0.0
    for c in range(position, k - 1):
        x = t[c, c]
        y = t[c + 1, c]
        if y != 0.0:
            rad = math.sqrt(x * x + y * y)  # rows are at most ~mu <= 1e12: squares cannot overflow
            cs = x / rad
            sn = y / rad
            for col in range(c, k - 1):
                ta = t[c, col]
                tb = t[c + 1, col]
                t[c, col] = cs * ta + sn * tb
                t[c + 1, col] = -sn * ta + cs * tb
            t[c + 1, c] = 0.0
            _rotate_rows(qt, n_eq + c, cs, sn)
    for j in range(position, k - 1):
        active[j] = active[j + 1]
        u[j] = u[j + 1]
    return k - 1


@njit(cache=True, nogil=True, _nrt=False)
def _most_negative(u: np.ndarray, k: int) -> int:
    worst = 0
    for j in range(k):
        if u[j] < u[worst]:
            worst = j
    return worst


@njit(cache=True, nogil=True, _nrt=False)
def _exact_solution(
    qt: np.ndarray,
    t: np.ndarray,
    n_eq: int,
    k: int,
    offset: np.ndarray,
    active: np.ndarray,
    x: np.ndarray,
    u: np.ndarray,
    y: np.ndarray,
) -> None:
    """The exact solution of the active set: min 1/2||x||^2 s.t. a_A.x = -b_A, x orthogonal to E,
    i.e. x = Q_I^T y with T^T y = -b_A, and its multipliers u = -T^{-1} y (x + N_A u = 0);
    ``y`` is scratch (>= k). x = 0 for an empty set."""
    for i in range(k):
        s = -offset[active[i]]
        for j in range(i):
            s -= t[j, i] * y[j]
        y[i] = s / t[i, i]
    for e in range(x.shape[0]):
        x[e] = 0.0
    for j in range(k):
        yj = y[j]
        row = n_eq + j
        for e in range(x.shape[0]):
            x[e] += yj * qt[row, e]
    for i in range(k - 1, -1, -1):
        s = -y[i]
        for j in range(i + 1, k):
            s -= t[i, j] * u[j]
        u[i] = s / t[i, i]


@njit(cache=True, nogil=True)
def active_set_workspace(rows: int, size: int) -> tuple[np.ndarray, ...]:
    """The arrays :func:`active_set_core` works in, for ``rows`` constraints on x of ``size``
    coordinates: (qt, t, vectors, c, dual, active, is_active). t has at least 6 rows, so that
    :func:`equality_basis` can use it as scratch. The batched solver allocates them once for
    all its grasps."""
    width = max(size, 1)
    return (
        np.empty((width, width)),
        np.empty((max(width, 6), width)),
        np.empty((6, width)),
        np.empty(rows),
        np.empty(rows),
        np.empty(width, np.int64),
        np.empty(rows, np.bool_),
    )


@njit(cache=True, nogil=True, _nrt=False)
def equality_basis(g: np.ndarray, rank: int, qt: np.ndarray, work: np.ndarray) -> int:
    """An orthonormal basis of range(G^T) in qt's first rows: Gram-Schmidt over G's rows, the
    largest remaining row first (the setup's pivoting), ``rank`` of them (the setup's rank),
    each orthogonalized twice. ``work`` (>= G's shape) is scratch. Returns the rows made
    (``rank``, fewer only if a chosen row vanished)."""
    count, size = g.shape
    for r in range(count):
        for e in range(size):
            work[r, e] = g[r, e]
    chosen = 0
    for step in range(min(rank, count, size)):
        best = -1.0
        pivot = -1
        for r in range(count):
            if not (chosen >> r) & 1:
                norm2 = 0.0
                for e in range(size):
                    norm2 += work[r, e] * work[r, e]
                if norm2 > best:
                    best = norm2
                    pivot = r
        chosen |= 1 << pivot
        for j in range(step):  # the second pass against the rows made so far
            d = 0.0
            for e in range(size):
                d += qt[j, e] * work[pivot, e]
            for e in range(size):
                work[pivot, e] -= d * qt[j, e]
        norm2 = 0.0
        for e in range(size):
            norm2 += work[pivot, e] * work[pivot, e]
        if not norm2 > 0.0:
            return step
        norm = math.sqrt(norm2)
        for e in range(size):
            qt[step, e] = work[pivot, e] / norm
        for r in range(count):
            if not (chosen >> r) & 1:
                d = 0.0
                for e in range(size):
                    d += qt[step, e] * work[r, e]
                for e in range(size):
                    work[r, e] -= d * qt[step, e]
    return min(rank, count, size)


@njit(cache=True, nogil=True, _nrt=False)
def active_set_core(
    faces: np.ndarray,
    offset: np.ndarray,
    n_eq: int,
    warm: np.ndarray,
    kept: int,
    tol: float,
    max_iter: int,
    dep_tol: float,
    qt: np.ndarray,
    t: np.ndarray,
    vectors: np.ndarray,
    c: np.ndarray,
    dual: np.ndarray,
    active: np.ndarray,
    is_active: np.ndarray,
) -> tuple[int, int, int]:
    """Goldfarb-Idnani on min 1/2||x||^2 s.t. A x + b <= 0, x orthogonal to E (A in ``faces``
    blocks, b = ``offset``, E's orthonormal basis in qt's first ``n_eq`` rows), in the arrays of
    :func:`active_set_workspace` (nothing allocated: the batch calls it grasp after grasp).
    ``kept`` > 0: the first ``kept`` active rows are already factorized there (the last solve's,
    on the same rows; ``warm`` is then not read).

    The warm set is reduced to linearly independent rows whose least-norm solution has u >= 0
    (the most negative multiplier is dropped until none is), which is a dual feasible start.
    Then the most violated constraint p (a_p.x + b_p > tol) enters: along the step that keeps the
    active constraints at equality, either p's violation reaches 0 (full step: p joins) or an
    active multiplier reaches 0 first (partial step: it leaves). At the end x and u are recomputed
    from the final active set (exact to rounding) and the KKT conditions are checked, with ``tol``
    for both the faces and the multipliers.

    Returns (k, iterations, code): the active rows are active[:k]; x = vectors[1] for AS_OPTIMAL;
    ``dual`` holds lam = 2u (AS_OPTIMAL), the Farkas certificate (AS_INFEASIBLE) or zeros.
    """
    blocks, m, _ = faces.shape
    rows = blocks * m
    size = qt.shape[1]
    dim = qt.shape[1] - n_eq  # at most this many independent active rows
    u, x, v, rr, y, z = vectors[0], vectors[1], vectors[2], vectors[3], vectors[4], vectors[5]
    for i in range(size):
        x[i] = 0.0
    for i in range(rows):
        dual[i] = 0.0
        is_active[i] = False
    iterations = 0
    threshold = dep_tol * dep_tol

    # Warm start: independent rows of the given set (or the ``kept`` rows already factorized in
    # qt, t and active), then drop negative multipliers.
    for j in range(kept):
        is_active[active[j]] = True
    k = kept
    if kept == 0:
        for idx in warm:
            if 0 <= idx < rows and not is_active[idx] and k < dim:
                z2, anorm2 = _project(faces, idx, qt, n_eq + k, n_eq, v, z)
                if z2 > threshold * anorm2 and z2 > 0.0:
                    z2 = _reorthogonalize(faces, idx, qt, n_eq + k, v, z, z2)
                    _append_active(qt, t, n_eq, k, v, z, z2)
                    active[k] = idx
                    is_active[idx] = True
                    k += 1
    while k > 0:
        _exact_solution(qt, t, n_eq, k, offset, active, x, u, y)
        worst = _most_negative(u, k)
        if u[worst] >= 0.0:
            break
        iterations += 1
        k = _drop_active(qt, t, n_eq, k, worst, active, u, is_active)
    if k == 0:
        for i in range(size):
            x[i] = 0.0

    refinements = 0
    exact = True  # x and u are the exact solution of the active set (no step since it was made)
    while True:
        p = _row_values(faces, offset, x, c)
        if rows == 0 or c[p] <= tol:
            # Recompute the exact solution of the active set (unless no step was taken since it
            # was made, as on a trajectory step whose active set stays) and verify the KKT conditions.
            if not exact:
                _exact_solution(qt, t, n_eq, k, offset, active, x, u, y)
                p = _row_values(faces, offset, x, c)
                exact = True
            worst = _most_negative(u, k)
            dual_ok = k == 0 or u[worst] >= -tol
            if (rows == 0 or c[p] <= tol) and dual_ok:
                for j in range(k):
                    dual[active[j]] = 2.0 * max(u[j], 0.0)
                return k, iterations, AS_OPTIMAL
            refinements += 1
            if refinements > MAX_REFINEMENTS:
                return k, iterations, AS_NUMERICAL
            if not dual_ok:
                # Rounding left a negative multiplier: drop it, as in the warm start, and go on.
                k = _drop_active(qt, t, n_eq, k, worst, active, u, is_active)
                _exact_solution(qt, t, n_eq, k, offset, active, x, u, y)
                for j in range(k):
                    u[j] = max(u[j], 0.0)
                exact = False
                continue
        u_p = 0.0
        while True:  # partial steps until p joins the active set
            iterations += 1
            if iterations > max_iter:
                return k, iterations - 1, AS_CAPPED
            # z = a_p's part off E and range(N_A); rr = T^{-1} (its components along Q_I)
            z2, anorm2 = _project(faces, p, qt, n_eq + k, n_eq, v, z)
            for i in range(k - 1, -1, -1):
                s = v[n_eq + i]
                for j in range(i + 1, k):
                    s -= t[i, j] * rr[j]
                rr[i] = s / t[i, i]
            violation = _row_value(faces, offset, x, p)
            full = np.inf
            independent = k < dim and z2 > threshold * anorm2 and z2 > 0.0
            if independent:
                full = max(violation, 0.0) / z2
            partial = np.inf
            leave = -1
            for j in range(k):
                if rr[j] > 0.0:
                    ratio = max(u[j], 0.0) / rr[j]
                    if ratio < partial:
                        partial = ratio
                        leave = j
            if full == np.inf and partial == np.inf:
                # a_p = N_A r with r <= 0: v = e_p - r on the active rows is a Farkas ray.
                dual[p] = 1.0
                for j in range(k):
                    dual[active[j]] = max(-rr[j], 0.0)
                return k, iterations, AS_INFEASIBLE
            step = min(full, partial)
            exact = False
            if step > 0.0:
                for e in range(size):
                    x[e] -= step * z[e]
                for j in range(k):
                    u[j] -= step * rr[j]
                u_p += step
            if full <= partial:
                if independent:  # v and z are a_p's still: Q_I has not changed
                    z2 = _reorthogonalize(faces, p, qt, n_eq + k, v, z, z2)
                    _append_active(qt, t, n_eq, k, v, z, z2)
                    active[k] = p
                    is_active[p] = True
                    u[k] = u_p
                    k += 1
                break
            k = _drop_active(qt, t, n_eq, k, leave, active, u, is_active)


# ---------------------------------------------------------------------------------------------
# Dual active set on R itself, with the full orthogonal Q (the small grasps' path).
# Goldfarb-Idnani for min 1/2 ||h||^2 s.t. a_i.h + b_i <= 0 (a_i = row i of R). Active normals
# N = [a_A] = Q[:, :k] T with Q orthogonal (dim x dim) and T upper triangular, updated by Givens
# rotations; the multipliers u of 1/2||h||^2 are half the paper's lam. Q is kept transposed
# (``q[j]`` is Q's column j), so that every update runs along contiguous rows. For dim h of a
# few (n <= 5 or so) this beats the faces' path below: its per-iteration work is dim^2 and the
# constraint values run along a C-ordered R^T (SIMD).


@njit(cache=True, nogil=True, _nrt=False)
def _times_qt(qt: np.ndarray, a: np.ndarray, v: np.ndarray) -> float:
    """v = Q^T a; returns ||a||^2."""
    dim = qt.shape[1]
    anorm2 = 0.0
    for i in range(qt.shape[0]):
        s = 0.0
        for j in range(dim):
            s += qt[i, j] * a[j]
        v[i] = s
    for j in range(dim):
        anorm2 += a[j] * a[j]
    return anorm2


@njit(cache=True, nogil=True, _nrt=False)
def _qr_append(qt: np.ndarray, t: np.ndarray, k: int, v: np.ndarray, anorm2: float, dep_tol: float) -> bool:
    """Append column a to N = Q T (k columns so far), given v = Q^T a and ||a||^2; False,
    unchanged, if a is in range(N)."""
    dim = qt.shape[0]
    tail2 = 0.0
    for i in range(k, dim):
        tail2 += v[i] * v[i]
    if tail2 <= dep_tol * dep_tol * anorm2 or tail2 == 0.0:
        return False
    for j in range(dim - 1, k, -1):
        x = v[j - 1]
        y = v[j]
        if y != 0.0:
            rad = math.sqrt(x * x + y * y)  # rows of R are at most ~mu <= 1e12: squares cannot overflow
            v[j - 1] = rad
            v[j] = 0.0
            _rotate_rows(qt, j - 1, x / rad, y / rad)
    for i in range(k + 1):
        t[i, k] = v[i]
    for i in range(k + 1, dim):
        t[i, k] = 0.0
    return True


@njit(cache=True, nogil=True)
def _qr_add(qt: np.ndarray, t: np.ndarray, k: int, a: np.ndarray, v: np.ndarray, dep_tol: float) -> bool:
    """Append column ``a`` to N = Q T (k columns so far); False, unchanged, if a is in range(N)."""
    return _qr_append(qt, t, k, v, _times_qt(qt, a, v), dep_tol)


@njit(cache=True, nogil=True, _nrt=False)
def _qr_delete(qt: np.ndarray, t: np.ndarray, k: int, position: int) -> None:
    """Remove column ``position`` of N = Q T (k columns) and restore T's triangle."""
    dim = qt.shape[0]
    for c in range(position, k - 1):
        for i in range(k):
            t[i, c] = t[i, c + 1]
    for i in range(dim):
        t[i, k - 1] = 0.0
    for c in range(position, k - 1):
        x = t[c, c]
        y = t[c + 1, c]
        if y != 0.0:
            rad = math.sqrt(x * x + y * y)
            cs = x / rad
            sn = y / rad
            for col in range(c, k - 1):
                ta = t[c, col]
                tb = t[c + 1, col]
                t[c, col] = cs * ta + sn * tb
                t[c + 1, col] = -sn * ta + cs * tb
            t[c + 1, c] = 0.0
            _rotate_rows(qt, c, cs, sn)


@njit(cache=True, nogil=True, _nrt=False)
def _constraint_values(rt: np.ndarray, b: np.ndarray, h: np.ndarray, c: np.ndarray) -> int:
    """c = R h + b from R^T (dim x rows); returns the index of the largest value. Column by column,
    so that the inner loop runs along R^T's rows: contiguous (SIMD) where R^T is C-ordered."""
    dim, rows = rt.shape
    for i in range(rows):
        c[i] = b[i]
    for j in range(dim):
        hj = h[j]
        for i in range(rows):
            c[i] += rt[j, i] * hj
    worst = 0
    best = -np.inf
    for i in range(rows):
        if c[i] > best:
            best = c[i]
            worst = i
    return worst


@njit(cache=True, nogil=True, _nrt=False)
def _scaled_worst(c: np.ndarray, scale: np.ndarray, tol: float) -> int:
    """The row whose value c_i > tol is largest relative to its normal's length (c_i * scale_i), or -1
    (none above tol); a zero row (scale 0) comes last but still comes (its face gives the certificate)."""
    worst = -1
    best = -1.0
    for i in range(c.shape[0]):
        if c[i] > tol:
            s = c[i] * scale[i]
            if s > best:
                best = s
                worst = i
    return worst


@njit(cache=True, nogil=True)
def dual_active_set(
    r: np.ndarray,
    b: np.ndarray,
    basis: np.ndarray,
    particular: np.ndarray,
    wrench: np.ndarray,
    warm: np.ndarray,
    accuracy: float,
    max_iter: int,
    dep_tol: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """Goldfarb-Idnani dual active set from the active set ``warm`` (row indices; empty: cold), with
    tol = accuracy * max(1, ||w||) (see :func:`active_set_core`).

    Returns (forces, dual, active, iterations, code): forces f = f_p + N h (f_p unless optimal);
    active = the active rows in order; dual = lam = 2u on the active rows (the paper's dual) for
    AS_OPTIMAL, the certificate v >= 0 with R^T v = 0, b.v > 0 for AS_INFEASIBLE, zero otherwise.
    Everything is computed here, so that a solve is one call (a few microseconds for n <= 5).
    """
    rows, dim = r.shape
    q, t, vectors, c, dual, active, is_active = givens_workspace(rows, dim)
    tol = accuracy * max(1.0, np.sqrt(np.dot(wrench, wrench)))
    k, iterations, code = givens_core(
        np.ascontiguousarray(r.T), b, warm, 0, tol, max_iter, dep_tol, q, t, vectors, c, dual, active, is_active
    )
    forces = _forces(basis, particular, vectors[1]) if code == AS_OPTIMAL else particular.copy()
    return forces, dual, active[:k].copy(), iterations, code


@njit(cache=True, nogil=True)
def givens_workspace(rows: int, dim: int) -> tuple[np.ndarray, ...]:
    """The arrays :func:`givens_core` works in, for R of ``rows`` x ``dim``: (q, t, vectors,
    c, dual, active, is_active). The batched solver allocates them once for all its grasps."""
    size = max(dim, 1)
    return (
        np.empty((dim, dim)),
        np.empty((dim, dim)),
        np.empty((5, size)),
        np.empty(rows),
        np.empty(rows),
        np.empty(size, np.int64),
        np.empty(rows, np.bool_),
    )


@njit(cache=True, nogil=True, _nrt=False)
def _givens_drop(
    q: np.ndarray, t: np.ndarray, k: int, position: int, active: np.ndarray, u: np.ndarray, is_active: np.ndarray
) -> int:
    """Remove the active row at ``position`` (and its multiplier); returns the new size k - 1."""
    is_active[active[position]] = False
    _qr_delete(q, t, k, position)
    for j in range(position, k - 1):
        active[j] = active[j + 1]
        u[j] = u[j + 1]
    return k - 1


@njit(cache=True, nogil=True, _nrt=False)
def givens_core(
    rt: np.ndarray,
    b: np.ndarray,
    warm: np.ndarray,
    kept: int,
    tol: float,
    max_iter: int,
    dep_tol: float,
    q: np.ndarray,
    t: np.ndarray,
    vectors: np.ndarray,
    c: np.ndarray,
    dual: np.ndarray,
    active: np.ndarray,
    is_active: np.ndarray,
) -> tuple[int, int, int]:
    """Goldfarb-Idnani on min 1/2||h||^2 s.t. R h + b <= 0, in the arrays of
    :func:`givens_workspace` (nothing allocated: the batch calls it grasp after grasp). It
    takes R^T: a transposed view of R for one grasp, C-ordered in the batch, where the constraint
    values then run along contiguous memory (SIMD); R's rows are read through ``rt.T``.

    The warm set is reduced to linearly independent rows whose least-norm solution has u >= 0
    (the most negative multiplier is dropped until none is), which is a dual feasible start.
    Then the most violated constraint p (a_p.h + b_p > tol) enters: along the step that keeps the
    active constraints at equality, either p's violation reaches 0 (full step: p joins) or an
    active multiplier reaches 0 first (partial step: it leaves). At the end h and u are recomputed
    from the final active set (exact to rounding) and the KKT conditions are checked, with ``tol``
    for both the faces and the multipliers.

    ``kept`` > 0: the first ``kept`` active rows are already factorized there (the last solve's).

    Returns (k, iterations, code): the active rows are active[:k]; h = vectors[1] for AS_OPTIMAL;
    ``dual`` holds lam = 2u (AS_OPTIMAL), the Farkas certificate (AS_INFEASIBLE) or zeros.
    """
    r = rt.T
    rows, dim = r.shape
    u, h, v, rr, w = vectors[0], vectors[1], vectors[2], vectors[3], vectors[4]
    if kept == 0:
        for i in range(dim):
            for j in range(dim):
                q[i, j] = 1.0 if i == j else 0.0
                t[i, j] = 0.0
    for i in range(dim):
        u[i] = 0.0
        h[i] = 0.0
    for i in range(rows):
        dual[i] = 0.0
        is_active[i] = False
    for j in range(kept):
        is_active[active[j]] = True
    k = kept
    iterations = 0

    # Warm start: independent rows of the given set (or the ``kept`` rows already factorized in
    # q, t and active), then drop negative multipliers.
    if kept == 0:
        for idx in warm:
            if 0 <= idx < rows and not is_active[idx] and k < dim and _qr_add(q, t, k, r[idx], v, dep_tol):
                active[k] = idx
                is_active[idx] = True
                k += 1
    while k > 0:
        _exact_solution(q, t, 0, k, b, active, h, u, w)
        worst = _most_negative(u, k)
        if u[worst] >= 0.0:
            break
        iterations += 1
        k = _givens_drop(q, t, k, worst, active, u, is_active)
    if k == 0:
        for i in range(dim):
            h[i] = 0.0

    refinements = 0
    while True:
        p = _constraint_values(rt, b, h, c)
        if rows == 0 or c[p] <= tol:
            # Recompute the exact solution of the active set and verify the KKT conditions.
            _exact_solution(q, t, 0, k, b, active, h, u, w)
            p = _constraint_values(rt, b, h, c)
            worst = _most_negative(u, k)
            dual_ok = k == 0 or u[worst] >= -tol
            if (rows == 0 or c[p] <= tol) and dual_ok:
                for j in range(k):
                    dual[active[j]] = 2.0 * max(u[j], 0.0)
                return k, iterations, AS_OPTIMAL
            refinements += 1
            if refinements > MAX_REFINEMENTS:
                return k, iterations, AS_NUMERICAL
            if not dual_ok:
                # Rounding left a negative multiplier: drop it, as in the warm start, and go on.
                k = _givens_drop(q, t, k, worst, active, u, is_active)
                _exact_solution(q, t, 0, k, b, active, h, u, w)
                for j in range(k):
                    u[j] = max(u[j], 0.0)
                continue
        a = r[p]
        u_p = 0.0
        while True:  # partial steps until p joins the active set
            iterations += 1
            if iterations > max_iter:
                return k, iterations - 1, AS_CAPPED
            # v = Q^T a; r = T^{-1} v[:k]; z = Q[:, k:] v[k:] (a's part outside range(N))
            anorm2 = _times_qt(q, a, v)
            for i in range(k - 1, -1, -1):
                s = v[i]
                for j in range(i + 1, k):
                    s -= t[i, j] * rr[j]
                rr[i] = s / t[i, i]
            z2 = 0.0
            for i in range(k, dim):
                z2 += v[i] * v[i]
            violation = b[p]
            for j in range(dim):
                violation += a[j] * h[j]
            full = np.inf
            if z2 > dep_tol * dep_tol * anorm2 and z2 > 0.0:
                full = max(violation, 0.0) / z2
            partial = np.inf
            leave = -1
            for j in range(k):
                if rr[j] > 0.0:
                    ratio = max(u[j], 0.0) / rr[j]
                    if ratio < partial:
                        partial = ratio
                        leave = j
            if full == np.inf and partial == np.inf:
                # a_p = N r with r <= 0: v = e_p - r on the active rows is a Farkas ray.
                dual[p] = 1.0
                for j in range(k):
                    dual[active[j]] = max(-rr[j], 0.0)
                return k, iterations, AS_INFEASIBLE
            step = min(full, partial)
            if step > 0.0:
                for j in range(k, dim):
                    coef = step * v[j]
                    for i in range(dim):
                        h[i] -= coef * q[j, i]
                for j in range(k):
                    u[j] -= step * rr[j]
                u_p += step
            if full <= partial:
                if _qr_append(q, t, k, v, anorm2, dep_tol):  # v = Q^T a still: Q has not changed
                    active[k] = p
                    is_active[p] = True
                    u[k] = u_p
                    k += 1
                break
            k = _givens_drop(q, t, k, leave, active, u, is_active)


# ---------------------------------------------------------------------------------------------
# Dual active set on R with only range(N_A) stored (Gram-Schmidt, as on the faces, no E): the
# small grasps' path. Against the full Q of givens_core, a face's entry costs two passes over the
# k active rows (2 k dim) instead of Q^T a and dim - k rotations of Q's rows (about 8 dim^2 flops
# at small k), which is most of an iteration's work while few faces are active.


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"}, _nrt=False)
def _dense_dot(qt: np.ndarray, row: int, z: np.ndarray) -> float:
    """qt[row].z, summed in whatever order vectorizes."""
    total = 0.0
    for e in range(z.shape[0]):
        total += qt[row, e] * z[e]
    return total


@njit(cache=True, nogil=True, _nrt=False)
def _dense_project(rt: np.ndarray, p: int, qt: np.ndarray, k: int, v: np.ndarray, z: np.ndarray) -> tuple[float, float]:
    """z = a_p minus its components along qt's first k (orthonormal) rows, which go to v[:k], and
    a second pass where the first cancelled more than half of ||a_p||^2 (DGKS), so that z can
    become a basis row as it is. Returns (||z||^2, ||a_p||^2); ||z||^2 is 0 below the passes'
    rounding (ROUNDING_FLOOR ||a_p||^2: a_p in the rows' span)."""
    dim = z.shape[0]
    a2 = 0.0
    for e in range(dim):
        z[e] = rt[e, p]
        a2 += z[e] * z[e]
    for row in range(k):
        v[row] = _dense_dot(qt, row, z)
    for row in range(k):
        coef = v[row]
        for e in range(dim):
            z[e] -= coef * qt[row, e]
    z2 = 0.0
    for e in range(dim):
        z2 += z[e] * z[e]
    if z2 < REORTHOGONALIZE * a2:
        for row in range(k):
            total = _dense_dot(qt, row, z)
            v[row] += total
            for e in range(dim):
                z[e] -= total * qt[row, e]
        z2 = 0.0
        for e in range(dim):
            z2 += z[e] * z[e]
    if not z2 > ROUNDING_FLOOR * a2:
        z2 = 0.0
    return z2, a2


@njit(cache=True, nogil=True, _nrt=False)
def dense_core(
    rt: np.ndarray,
    b: np.ndarray,
    scale: np.ndarray,
    warm: np.ndarray,
    kept: int,
    tol: float,
    max_iter: int,
    dep_tol: float,
    qt: np.ndarray,
    t: np.ndarray,
    vectors: np.ndarray,
    c: np.ndarray,
    dual: np.ndarray,
    active: np.ndarray,
    is_active: np.ndarray,
) -> tuple[int, int, int]:
    """Goldfarb-Idnani on min 1/2||h||^2 s.t. R h + b <= 0 from R^T (dim x rows, C-ordered), the
    same iterations and returns as :func:`givens_core` except that the face that enters is the
    one violated most relative to its normal's length (c_i ||a_i||^-1, ``scale`` = those inverse
    lengths: the distance of h to the face's plane), and that only range(N_A) is stored (qt's
    first k rows, orthonormal, N_A = Q_A^T T). ``vectors`` has 6 rows (u, h, v, rr, y, z)."""
    dim, rows = rt.shape
    u, h, v, rr, y, z = vectors[0], vectors[1], vectors[2], vectors[3], vectors[4], vectors[5]
    for i in range(dim):
        h[i] = 0.0
    for i in range(rows):
        dual[i] = 0.0
        is_active[i] = False
    for j in range(kept):
        is_active[active[j]] = True
    k = kept
    iterations = 0
    threshold = dep_tol * dep_tol

    # Warm start: independent rows of the given set (or the ``kept`` rows already factorized),
    # then drop negative multipliers.
    if kept == 0:
        for idx in warm:
            if 0 <= idx < rows and not is_active[idx] and k < dim:
                z2, a2 = _dense_project(rt, idx, qt, k, v, z)
                if z2 > threshold * a2 and z2 > 0.0:
                    _append_active(qt, t, 0, k, v, z, z2)
                    active[k] = idx
                    is_active[idx] = True
                    k += 1
    while k > 0:
        _exact_solution(qt, t, 0, k, b, active, h, u, y)
        worst = _most_negative(u, k)
        if u[worst] >= 0.0:
            break
        iterations += 1
        k = _drop_active(qt, t, 0, k, worst, active, u, is_active)
    if k == 0:
        for i in range(dim):
            h[i] = 0.0

    refinements = 0
    exact = True  # x and u are the exact solution of the active set (no step since it was made)
    while True:
        p = _constraint_values(rt, b, h, c)
        if rows > 0 and c[p] > tol:
            p = _scaled_worst(c, scale, tol)
        if rows == 0 or c[p] <= tol:
            # Recompute the exact solution of the active set (unless no step was taken since it
            # was made, as on a trajectory step whose active set stays) and verify the KKT conditions.
            if not exact:
                _exact_solution(qt, t, 0, k, b, active, h, u, y)
                p = _constraint_values(rt, b, h, c)
                exact = True
            worst = _most_negative(u, k)
            dual_ok = k == 0 or u[worst] >= -tol
            if (rows == 0 or c[p] <= tol) and dual_ok:
                for j in range(k):
                    dual[active[j]] = 2.0 * max(u[j], 0.0)
                return k, iterations, AS_OPTIMAL
            refinements += 1
            if refinements > MAX_REFINEMENTS:
                return k, iterations, AS_NUMERICAL
            if not dual_ok:
                # Rounding left a negative multiplier: drop it, as in the warm start, and go on.
                k = _drop_active(qt, t, 0, k, worst, active, u, is_active)
                _exact_solution(qt, t, 0, k, b, active, h, u, y)
                for j in range(k):
                    u[j] = max(u[j], 0.0)
                exact = False
                continue
        u_p = 0.0
        while True:  # partial steps until p joins the active set
            iterations += 1
            if iterations > max_iter:
                return k, iterations - 1, AS_CAPPED
            # z = a_p's part off range(N_A); rr = T^{-1} (its components along Q_A)
            z2, a2 = _dense_project(rt, p, qt, k, v, z)
            for i in range(k - 1, -1, -1):
                s = v[i]
                for j in range(i + 1, k):
                    s -= t[i, j] * rr[j]
                rr[i] = s / t[i, i]
            violation = b[p]
            for e in range(dim):
                violation += rt[e, p] * h[e]
            full = np.inf
            independent = k < dim and z2 > threshold * a2 and z2 > 0.0
            if independent:
                full = max(violation, 0.0) / z2
            partial = np.inf
            leave = -1
            for j in range(k):
                if rr[j] > 0.0:
                    ratio = max(u[j], 0.0) / rr[j]
                    if ratio < partial:
                        partial = ratio
                        leave = j
            if full == np.inf and partial == np.inf:
                # a_p = N_A r with r <= 0: v = e_p - r on the active rows is a Farkas ray.
                dual[p] = 1.0
                for j in range(k):
                    dual[active[j]] = max(-rr[j], 0.0)
                return k, iterations, AS_INFEASIBLE
            step = min(full, partial)
            exact = False
            if step > 0.0:
                for e in range(dim):
                    h[e] -= step * z[e]
                for j in range(k):
                    u[j] -= step * rr[j]
                u_p += step
            if full <= partial:
                if independent:  # v and z are a_p's still: Q_A has not changed
                    _append_active(qt, t, 0, k, v, z, z2)
                    active[k] = p
                    is_active[p] = True
                    u[k] = u_p
                    k += 1
                break
            k = _drop_active(qt, t, 0, k, leave, active, u, is_active)


STRUCTURE_GAIN = 2.1  # the faces where the model below says R costs this many times more (measured)


@njit(cache=True, nogil=True)
def uses_structure(rows: int, dim: int, size: int) -> bool:
    """Whether :func:`dual_active_set_grasp` and a prepared solve work on the faces
    (:func:`active_set_core`, x = f - f_p) or on R (:func:`givens_core`, h), from a model of an
    iteration's work with half of h's dimensions active: on R, the full Q (3 dim^2: Q^T a, the
    step, the rotations) and every constraint value (rows dim); on the faces, one or two passes
    over E's and the active rows ((6 + dim / 2) (size + 3) each) and 3 products a value. The
    threshold is where the two measured the same (n = 8 m = 4 and n = 7 m = 8: equal; R is
    1.2x faster at n = 6 m = 16, the faces 2x faster at n = 12 m = 4). The model and threshold
    were measured with givens_core; a prepared solve on R runs :func:`dense_core`, cheaper per
    iteration, and against it (interleaved, 3-5 sphere grasps, faces / R) the faces measure
    1.4x at n = 8 m = 4, 1.2x at n = 6 m = 16 and n = 7 m = 8 (R chosen: right), 1.15x at
    n = 8 m = 8 and 1.3x at n = 6 m = 32 (the faces chosen: R would be faster), 1.0x at
    n = 10 m = 8 and n = 11, 12 m = 4, 0.87x at n = 8 m = 16, 0.75x at n = 16 m = 4."""
    if dim == 0:  # f = f_p or nothing: no R to work on (and nothing to gain from it)
        return True
    dense = 3 * dim * dim + rows * dim
    structured = 2 * (size - dim + dim // 2) * (size + 3) + 3 * rows
    return dense > STRUCTURE_GAIN * structured


@njit(cache=True, nogil=True)
def dual_active_set_grasp(
    r: np.ndarray,
    b: np.ndarray,
    basis: np.ndarray,
    particular: np.ndarray,
    wrench: np.ndarray,
    warm: np.ndarray,
    accuracy: float,
    max_iter: int,
    dep_tol: float,
    grasp_matrix: np.ndarray,
    faces: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """:func:`dual_active_set` with the grasp's structure as well: G (6 x 3n, of the rank that
    N's shape gives) and the pyramid faces (n x m x 3, row i of F on contact i // m), which
    :func:`grasp_arrays` prepares. Where :func:`uses_structure` says so (all but the smallest
    grasps) it solves for x = f - f_p, kept orthogonal to E = range(G^T): a face touches 3
    coordinates, so a constraint value costs 3 products and the entering face's components along
    the basis 3 a row, against dim h with a row of R. The same iterates as on R (to rounding: the
    problems are the same, x = N h); the same returns as :func:`dual_active_set`."""
    rows, dim = r.shape
    size = particular.shape[0]
    if not uses_structure(rows, dim, size):
        return dual_active_set(r, b, basis, particular, wrench, warm, accuracy, max_iter, dep_tol)
    qt, t, vectors, c, dual, active, is_active = active_set_workspace(rows, size)
    n_eq = equality_basis(grasp_matrix, size - dim, qt, t)
    tol = accuracy * max(1.0, np.sqrt(np.dot(wrench, wrench)))
    k, iterations, code = active_set_core(
        faces, b, n_eq, warm, 0, tol, max_iter, dep_tol, qt, t, vectors, c, dual, active, is_active
    )
    forces = particular.copy()
    if code == AS_OPTIMAL:
        for e in range(size):
            forces[e] += vectors[1, e]
    return forces, dual, active[:k].copy(), iterations, code


def grasp_arrays(formulation: Any) -> tuple[np.ndarray, ...]:
    """The arrays :func:`dual_active_set_grasp` takes from a built formulation, C-ordered: R, b,
    N, f_p, w (as :func:`dual_active_set`), then G and the face blocks (n x m x 3, from the block
    diagonal F). For a method's build phase: a few microseconds, once per formulation."""
    n, m = formulation.n_contacts, formulation.faces
    blocks = np.asarray(formulation.face_matrix).reshape(n, m, n, 3)[np.arange(n), :, np.arange(n), :]
    arrays = (
        formulation.reduced_matrix,
        formulation.reduced_offset,
        formulation.null_space.basis,
        formulation.particular,
        formulation.wrench,
        formulation.grasp_matrix,
        blocks,
    )
    return tuple(np.ascontiguousarray(a, dtype=np.float64) for a in arrays)


# A prepared solve: the arrays built once per grasp (a method's build phase), a workspace that
# every solve of the grasp reuses, and results left in it (no array is allocated or returned,
# each of which would cost a few hundred ns of a few-microsecond solve; the call returns its code
# alone, an int, and takes its settings from the workspace: a tuple return or one argument more
# costs numba's dispatch ~150 ns or ~20 ns).
#   grasp  (float): G (6 x size) | faces (rows x 3) | R^T (dim x rows, C-ordered) | N (size x dim)
#                   | the inverse lengths of R's rows (rows)
#   wrench (float): b (rows) | f_p (size) | w (6): a trajectory step with a fixed G changes only these
#   work   (float): qt | t | vectors | c | dual | forces | the G and faces its basis was made from
#                   | accuracy, dependence tolerance
#   iwork  (int):   PREPARED_HEADER entries | active (width) | is_active (rows)
# width = size on the faces (active_set_core), dim on R (dense_core). A solve reuses E's basis
# when G and the faces are those the workspace's basis was made from, and, when ``warm`` is the
# last optimal solve's active set, that set's factorization as well (a trajectory step then costs
# the exact solution and one check).
HEADER_ROWS, HEADER_DIM, HEADER_SIZE, HEADER_CONTACTS, HEADER_FACES = 0, 1, 2, 3, 4
HEADER_STRUCTURED, HEADER_STATE, HEADER_N_EQ, HEADER_KEPT = 5, 6, 7, 8
HEADER_MAX_ITER, HEADER_REUSE, HEADER_K, HEADER_ITERATIONS = 9, 10, 11, 12  # settings and results
PREPARED_HEADER = 16
STATE_NONE, STATE_BASIS, STATE_FACTORED = 0, 1, 2
WORK_SETTINGS = 2  # accuracy, dependence tolerance: the last entries of ``work``


@njit(cache=True, nogil=True, _nrt=False)
def prepared_layout(rows: int, dim: int, size: int, structured: bool) -> tuple[int, ...]:
    """Ends of the parts of ``work`` (qt, t, vectors, c, dual, forces, G copy, faces copy,
    settings) and the workspace width."""
    width = max(size if structured else dim, 1)
    e_qt = width * width
    e_t = e_qt + max(width, 6) * width
    e_vec = e_t + 6 * width
    e_c = e_vec + rows
    e_dual = e_c + rows
    e_f = e_dual + size
    e_g = e_f + 6 * size
    e_faces = e_g + 3 * rows
    return e_qt, e_t, e_vec, e_c, e_dual, e_f, e_g, e_faces, e_faces + WORK_SETTINGS, width


@njit(cache=True, nogil=True)
def _wrench_part(offset: np.ndarray, particular: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """The ``wrench`` array of a prepared solve: b | f_p | w."""
    rows, size = offset.shape[0], particular.shape[0]
    joined = np.empty(rows + size + 6)
    joined[:rows] = offset
    joined[rows : rows + size] = particular
    joined[rows + size :] = wrench
    return joined


@njit(cache=True, nogil=True)
def _prepared_arrays(
    r: np.ndarray,
    basis: np.ndarray,
    g: np.ndarray,
    face_matrix: np.ndarray,
    offset: np.ndarray,
    particular: np.ndarray,
    wrench: np.ndarray,
    faces_per: int,
    structured: bool,
    max_iter: int,
    reuse: bool,
    accuracy: float,
    dep_tol: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(grasp, wrench, work, iwork) of :func:`prepare_grasp`, filled in one compiled pass (numpy's
    conversions of the same arrays cost 15-20 us at n = 3, ten times the solve)."""
    rows, dim = r.shape
    size = g.shape[1]
    joined = _wrench_part(offset, particular, wrench)
    contacts = size // 3
    grasp = np.empty(6 * size + 3 * rows + rows * dim + size * dim + rows)
    p = 0
    for i in range(6):  # G, C-ordered
        for j in range(size):
            grasp[p] = g[i, j]
            p += 1
    for c in range(contacts):  # the diagonal blocks of the block-diagonal F: contact c's faces
        for face in range(faces_per):
            for e in range(3):
                grasp[p] = face_matrix[c * faces_per + face, 3 * c + e]
                p += 1
    for j in range(dim):  # R^T
        for i in range(rows):
            grasp[p] = r[i, j]
            p += 1
    for i in range(size):  # N
        for j in range(dim):
            grasp[p] = basis[i, j]
            p += 1
    for i in range(rows):  # the inverse lengths of R's rows (0 for a zero row)
        square = 0.0
        for j in range(dim):
            square += r[i, j] * r[i, j]
        grasp[p] = 1.0 / math.sqrt(square) if square > 0.0 else 0.0
        p += 1
    ends = prepared_layout(rows, dim, size, structured)
    iwork = np.zeros(PREPARED_HEADER + ends[-1] + rows, dtype=np.int64)
    iwork[HEADER_ROWS], iwork[HEADER_DIM], iwork[HEADER_SIZE] = rows, dim, size
    iwork[HEADER_CONTACTS], iwork[HEADER_FACES], iwork[HEADER_STRUCTURED] = contacts, faces_per, int(structured)
    iwork[HEADER_MAX_ITER], iwork[HEADER_REUSE] = max_iter, int(reuse)
    work = np.zeros(ends[-2])
    work[ends[-2] - 2] = accuracy
    work[ends[-2] - 1] = dep_tol
    return grasp, joined, work, iwork


def prepare_grasp(
    formulation: Any,
    accuracy: float,
    max_iter: int,
    dep_tol: float,
    reuse: bool = True,
    structured: bool | None = None,
) -> tuple[np.ndarray, ...]:
    """(grasp, wrench, work, iwork) for :func:`solve_prepared` from a built formulation (see the
    layout above), with its settings: tol = ``accuracy`` * max(1, ||w||), the cycle guard
    ``max_iter``, the dependence tolerance, and ``reuse=False`` to recompute everything on every
    solve (a cold solve as a new grasp would cost). ``structured`` forces the faces (True) or R
    (False), default :func:`uses_structure`. A built formulation's arrays go to the compiled fill
    as they are (read-only, C-contiguous: the types ``warm_up_prepare`` compiles); others as
    C-contiguous float64 copies."""
    arrays = (
        formulation.reduced_matrix,
        formulation.null_space.basis,
        formulation.grasp_matrix,
        formulation.face_matrix,
        formulation.reduced_offset,
        formulation.particular,
        formulation.wrench,
    )
    rows, dim = arrays[0].shape
    size = arrays[2].shape[1]
    if structured is None or dim == 0:  # R with no columns: the faces
        structured = bool(getattr(uses_structure, "py_func", uses_structure)(rows, dim, size))  # compiles nothing
    if not all(type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous for a in arrays):
        arrays = tuple(np.ascontiguousarray(a, dtype=np.float64) for a in arrays)
    settings = (int(formulation.faces), structured, int(max_iter), bool(reuse), float(accuracy), float(dep_tol))
    return _prepared_arrays(*arrays, *settings)


def warm_up_prepare(formulation: Any) -> None:
    """Compile (or load) the compiled fill of :func:`prepare_grasp` for read-only and for writable
    arrays, so that no build ever compiles."""
    for structured in (False, True):
        prepare_grasp(formulation, 1e-9, 10, 1e-10, structured=structured)
    writable = [
        np.array(a, dtype=np.float64)
        for a in (
            formulation.reduced_matrix,
            formulation.null_space.basis,
            formulation.grasp_matrix,
            formulation.face_matrix,
            formulation.reduced_offset,
            formulation.particular,
            formulation.wrench,
        )
    ]
    _prepared_arrays(*writable, int(formulation.faces), False, 10, True, 1e-9, 1e-10)
    prepared_wrench(formulation)
    _wrench_part(*writable[4:])


def prepared_wrench(formulation: Any) -> np.ndarray:
    """The ``wrench`` part of :func:`prepare_grasp` for another wrench on the same grasp (a
    trajectory step), by the same compiled fill."""
    arrays = (formulation.reduced_offset, formulation.particular, formulation.wrench)
    if not all(type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous for a in arrays):
        arrays = tuple(np.ascontiguousarray(a, dtype=np.float64) for a in arrays)
    return _wrench_part(*arrays)


def prepared_results(work: np.ndarray, iwork: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Views of a prepared solve's results: forces, dual (as :func:`dual_active_set`) and the
    active rows' buffer (the first k of them, k = ``iwork[HEADER_K]``; the iterations are
    ``iwork[HEADER_ITERATIONS]``)."""
    rows, dim, size = (int(iwork[i]) for i in (HEADER_ROWS, HEADER_DIM, HEADER_SIZE))
    layout = getattr(prepared_layout, "py_func", prepared_layout)  # plain arithmetic: no dispatch
    ends = layout(rows, dim, size, bool(iwork[HEADER_STRUCTURED]))
    return work[ends[4] : ends[5]], work[ends[3] : ends[4]], iwork[PREPARED_HEADER : PREPARED_HEADER + ends[-1]]


PREPARED_SIGNATURE = "int64(float64[::1], float64[::1], float64[::1], int64[::1], int64[::1])"


@njit(cache=True, nogil=True, _nrt=False)
def solve_prepared(grasp: np.ndarray, wrench: np.ndarray, work: np.ndarray, iwork: np.ndarray, warm: np.ndarray) -> int:
    """:func:`dual_active_set_grasp` in the arrays of :func:`prepare_grasp`, with its settings:
    the same codes, the results in ``work`` and ``iwork`` (:func:`prepared_results`; k and the
    iterations at HEADER_K and HEADER_ITERATIONS). Returns the code. On R it runs
    :func:`dense_core` (the most violated face relative to its length enters), on the faces
    :func:`active_set_core`. Compiled for C-contiguous 1-D arrays only (see
    :func:`prepared_entry`)."""
    rows, dim, size = iwork[HEADER_ROWS], iwork[HEADER_DIM], iwork[HEADER_SIZE]
    contacts, faces_per, structured = iwork[HEADER_CONTACTS], iwork[HEADER_FACES], iwork[HEADER_STRUCTURED] != 0
    e_qt, e_t, e_vec, e_c, e_dual, e_f, e_g, e_faces, _, width = prepared_layout(rows, dim, size, structured)
    qt = work[:e_qt].reshape((width, width))
    t = work[e_qt:e_t].reshape((max(width, 6), width))
    vectors = work[e_t:e_vec].reshape((6, width))
    c, dual, forces = work[e_vec:e_c], work[e_c:e_dual], work[e_dual:e_f]
    g_copy, faces_copy = work[e_f:e_g], work[e_g:e_faces]
    active = iwork[PREPARED_HEADER : PREPARED_HEADER + width]
    is_active = iwork[PREPARED_HEADER + width : PREPARED_HEADER + width + rows]
    e1 = 6 * size
    e2 = e1 + 3 * rows
    e3 = e2 + rows * dim
    e4 = e3 + size * dim
    g, faces, r_t, basis, scale = grasp[:e1], grasp[e1:e2], grasp[e2:e3], grasp[e3:e4], grasp[e4 : e4 + rows]
    b, particular, w = wrench[:rows], wrench[rows : rows + size], wrench[rows + size : rows + size + 6]
    accuracy, dep_tol, max_iter = work[e_faces], work[e_faces + 1], iwork[HEADER_MAX_ITER]

    reuse = iwork[HEADER_REUSE] != 0
    same = reuse and iwork[HEADER_STATE] != STATE_NONE
    if same:
        for i in range(e1):
            if g[i] != g_copy[i]:
                same = False
                break
    if same:
        for i in range(3 * rows):
            if faces[i] != faces_copy[i]:
                same = False
                break
    kept = 0
    if same and iwork[HEADER_STATE] == STATE_FACTORED and warm.shape[0] == iwork[HEADER_KEPT]:
        kept = iwork[HEADER_KEPT]
        for j in range(kept):
            if warm[j] != active[j]:
                kept = 0
                break
    n_eq = 0
    if structured:
        n_eq = iwork[HEADER_N_EQ] if same else equality_basis(g.reshape((6, size)), size - dim, qt, t)
    if reuse and not same:  # loops: numba's slice assignment costs ~100 ns more at these sizes
        for i in range(e1):
            g_copy[i] = g[i]
        for i in range(3 * rows):
            faces_copy[i] = faces[i]
        iwork[HEADER_N_EQ] = n_eq
    iwork[HEADER_STATE] = STATE_BASIS if reuse else STATE_NONE  # the factorization changes from here on
    w2 = 0.0
    for e in range(w.shape[0]):  # a loop: np.dot is a BLAS call, ~100 ns at this size
        w2 += w[e] * w[e]
    tol = accuracy * max(1.0, math.sqrt(w2))
    if structured:
        k, iterations, code = active_set_core(
            faces.reshape((contacts, faces_per, 3)),
            b,
            n_eq,
            warm,
            kept,
            tol,
            max_iter,
            dep_tol,
            qt,
            t,
            vectors,
            c,
            dual,
            active,
            is_active,
        )
    else:
        k, iterations, code = dense_core(
            r_t.reshape((dim, rows)),
            b,
            scale,
            warm,
            kept,
            tol,
            max_iter,
            dep_tol,
            qt,
            t,
            vectors,
            c,
            dual,
            active,
            is_active,
        )
    for e in range(size):
        forces[e] = particular[e]
    if code == AS_OPTIMAL:
        x = vectors[1]
        if structured:
            for e in range(size):
                forces[e] += x[e]
        else:
            for i in range(size):  # f = f_p + N h, N read flat (a reshape costs ~20 ns)
                total = 0.0
                for j in range(dim):
                    total += basis[i * dim + j] * x[j]
                forces[i] += total
        if reuse:  # nothing is kept otherwise
            iwork[HEADER_STATE] = STATE_FACTORED
            iwork[HEADER_KEPT] = k
    iwork[HEADER_K] = k
    iwork[HEADER_ITERATIONS] = iterations
    return code


@functools.cache
def prepared_entry() -> Callable[..., int]:
    """:func:`solve_prepared`'s compiled entry point, called without numba's type dispatch (about
    130 ns less a call). It reads its arguments as the signature's types without checking them:
    only for the arrays of :func:`prepare_grasp` and a C-contiguous int64 ``warm``. Compiles (or
    loads from numba's cache) that one signature."""
    if not hasattr(solve_prepared, "compile"):  # the interpreted fallback (no numba)
        return solve_prepared
    return solve_prepared.compile(PREPARED_SIGNATURE)


@njit(cache=True, nogil=True)
def _forces(basis: np.ndarray, particular: np.ndarray, h: np.ndarray) -> np.ndarray:
    """f = f_p + N h."""
    out = particular.copy()
    for i in range(basis.shape[0]):
        s = 0.0
        for j in range(basis.shape[1]):
            s += basis[i, j] * h[j]
        out[i] += s
    return out


# ---------------------------------------------------------------------------------------------
# The paper's Section 3.2: enumerate active sets by size, solve each least-norm system.


@njit(cache=True, nogil=True)
def _orthogonalize(qt: np.ndarray, t: np.ndarray, p: int, a: np.ndarray, dep_tol: float) -> bool:
    """Column p of the QR of the chosen rows (R_A^T = Q T, Q kept transposed: qt[j] is column j):
    Gram-Schmidt of ``a`` against Q's first p columns, twice (for stability). False if a lies in
    their span (relative ``dep_tol``)."""
    dim = qt.shape[1]
    new = qt[p]
    anorm2 = 0.0
    for i in range(dim):
        new[i] = a[i]
        anorm2 += a[i] * a[i]
    for j in range(p + 1):
        t[j, p] = 0.0
    for _ in range(2):
        for j in range(p):
            row = qt[j]
            s = 0.0
            for i in range(dim):
                s += row[i] * new[i]
            t[j, p] += s
            for i in range(dim):
                new[i] -= s * row[i]
    norm2 = 0.0
    for i in range(dim):
        norm2 += new[i] * new[i]
    if not norm2 > dep_tol * dep_tol * anorm2 or norm2 == 0.0:
        return False
    norm = np.sqrt(norm2)
    t[p, p] = norm
    for i in range(dim):
        new[i] /= norm
    return True


@njit(cache=True, nogil=True)
def _advance(idx: np.ndarray, position: int, rows: int) -> int:
    """The next combination (lexicographic) that differs from ``idx`` at or before ``position``
    (all later positions reset); returns the leftmost changed position, -1 after the last."""
    k = idx.size
    j = position
    while j >= 0 and idx[j] >= rows - k + j:
        j -= 1
    if j < 0:
        return -1
    idx[j] += 1
    for i in range(j + 1, k):
        idx[i] = idx[i - 1] + 1
    return j


@njit(cache=True, nogil=True)
def kkt_enumerate(
    r: np.ndarray,
    b: np.ndarray,
    basis: np.ndarray,
    particular: np.ndarray,
    wrench: np.ndarray,
    accuracy: float,
    budget: int,
    dep_tol: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int, int]:
    """Active sets A of size 0, 1, ..., dim h in lexicographic order; sets with linearly dependent
    rows are skipped (with every set sharing the dependent prefix); each other set's system
    min ||h||^2 s.t. R_A h = -b_A is solved and the first that meets every KKT condition is
    returned: R h + b <= tol and lam_A >= -tol, tol = accuracy * max(1, ||w||).

    The QR of the chosen rows is kept for the unchanged prefix of consecutive combinations.
    Returns (forces, lam, active, solved, skipped, code): codes KKT_FOUND, KKT_BUDGET (more than
    ``budget`` systems solved, or as many dependent skips), KKT_NONE (every set tried: the pyramid
    QP has no feasible point)."""
    tol = accuracy * max(1.0, np.sqrt(np.dot(wrench, wrench)))
    rows, dim = r.shape
    q = np.zeros((max(dim, 1), dim))
    t = np.zeros((max(dim, 1), max(dim, 1)))
    h = np.zeros(dim)
    u = np.zeros(max(dim, 1))
    scratch = np.empty(max(dim, 1))
    lam = np.zeros(rows)
    solved = 0
    skipped = 0
    for k in range(0, min(dim, rows) + 1):
        idx = np.arange(k)
        valid = 0  # QR columns 0..valid-1 are those of idx[0..valid-1]
        while True:
            dependent = -1
            for p in range(valid, k):
                if not _orthogonalize(q, t, p, r[idx[p]], dep_tol):
                    dependent = p
                    break
                valid = p + 1
            if dependent >= 0:
                skipped += 1
                if skipped > budget:
                    return particular.copy(), lam, idx.copy(), solved, skipped, KKT_BUDGET
                changed = _advance(idx, dependent, rows)
            else:
                solved += 1
                if solved > budget:
                    return particular.copy(), lam, idx.copy(), solved - 1, skipped, KKT_BUDGET
                if k > 0:
                    _exact_solution(q, t, 0, k, b, idx, h, u, scratch)
                worst = -np.inf
                for i in range(rows):
                    s = b[i]
                    for j in range(dim):
                        s += r[i, j] * h[j]
                    worst = max(worst, s)
                dual_ok = True
                for j in range(k):
                    if 2.0 * u[j] < -tol:
                        dual_ok = False
                if worst <= tol and dual_ok:
                    for j in range(k):
                        lam[idx[j]] = 2.0 * max(u[j], 0.0)
                    return _forces(basis, particular, h), lam, idx.copy(), solved, skipped, KKT_FOUND
                if k == 0:
                    break
                changed = _advance(idx, k - 1, rows)
            if changed < 0:
                break
            valid = min(valid, changed)
    return particular.copy(), lam, np.zeros(0, np.int64), solved, skipped, KKT_NONE
