"""Compiled kernels of the exact-cone methods (numba, ``cache=True``); a helper module, not a method.

Like ``methods.compiled.kernels``: importing it imports numba when installed, else the decorator is the
identity and the kernels run as plain Python (slow, the same code). The methods import it lazily.

The reduced exact-cone problem: with D = diag(mu_i, 1, 1) per contact, A = D N and c = D f_p,

    min ||h||^2   s.t.   s = c + A h in K = SOC(3) x ... x SOC(3)   (mu fn >= ||ft|| per contact)

Its conic dual (K is self-dual): max_z -||A^T z||^2 / 4 - c.z, z in K, with h = A^T z / 2; the
duality gap of a pair is s.z. A z in K with A^T z = 0 and c.z < 0 is a Farkas certificate: every
feasible h has ||h|| >= -c.z / ||A^T z|| (from z.s >= 0), so a tiny ||A^T z|| / (-c.z) proves the
grasp cannot hold the wrench.
"""

from __future__ import annotations

import math

import numpy as np

from .codes import (
    EXACT_BLOWUP,
    EXACT_CAPPED,
    EXACT_CONVERGED,
    EXACT_RAY,
    IPM_CAPPED,
    IPM_INFEASIBLE,
    IPM_NUMERICAL,
    IPM_OPTIMAL,
)
from .jit import interpreter, njit

# The plain-Python version of a kernel (the numpy fallback): see ``methods.compiled.jit.interpreter``.
interpreted = interpreter(globals())


# Reassociation (vectorized reductions) and fused multiply-adds, but IEEE NaN/inf semantics kept.
FAST = {"reassoc", "contract"}
# The interior point's call tree (setup, solve, the Newton stage and their helpers, down to
# ``project_dual_cone``) works in the caller's buffer and allocates nothing, so it is compiled
# without numba's reference counting (``_nrt=False``, as the active set's prepared solve in
# ``kernels``): each view of the buffer and each array handed to a helper otherwise costs an
# atomic increment and decrement. Measured at n = 3 (4 sphere grasps, bench's interleaved
# rounds): solve phase 5.9 -> 4.8 us. A kernel that allocates does not compile this way.

# Fraction of the step to the cone's boundary taken by the interior-point method.
STEP_FRACTION = 0.99
ROOT_HALF = math.sqrt(0.5)
# Iterative refinement of the corrector only once the gap per cone is this small (relative to the
# force scale): before that the normal matrix is well-conditioned and refinement changes nothing.
REFINE_BELOW = 1e-8


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _max_step(x0: float, x1: float, x2: float, d0: float, d1: float, d2: float) -> float:
    """The largest a with x + a d in SOC(3), for x in its interior (inf when d never leaves it).

    x + a d leaves the cone where q(a) = (x0 + a d0)^2 - ||x1 + a d1||^2 = c + 2 b a + a_ a^2 first
    reaches zero (its smaller eigenvalue x0 + a d0 - ||x1 + a d1|| is concave in a)."""
    qa = d0 * d0 - d1 * d1 - d2 * d2
    qb = x0 * d0 - x1 * d1 - x2 * d2
    qc = x0 * x0 - x1 * x1 - x2 * x2
    if qc <= 0.0:
        return 0.0
    if qa > 0.0:  # d in K or in -K
        if d0 >= 0.0:
            return math.inf
        disc = qb * qb - qa * qc
        root = math.sqrt(disc) if disc > 0.0 else 0.0
        return qc / (-qb + root)  # the smaller positive root, in the stable form
    if qa == 0.0:
        if qb >= 0.0:
            return math.inf if d0 >= 0.0 or x0 + d0 * 1e300 >= 0.0 else -x0 / d0
        return -qc / (2.0 * qb)
    # qa < 0: one positive root
    disc = qb * qb - qa * qc
    root = math.sqrt(disc) if disc > 0.0 else 0.0
    if qb >= 0.0:
        return (qb + root) / (-qa)
    return qc / (root - qb)


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _cholesky(m: np.ndarray, dim: int) -> bool:
    """In-place lower Cholesky factor L of the symmetric positive definite m (lower triangle read),
    with 1 / L_jj on the diagonal: the factorization and the solves multiply, never divide."""
    for j in range(dim):
        s = m[j, j]
        for k in range(j):
            s -= m[j, k] * m[j, k]
        if not s > 0.0:
            return False
        inv = 1.0 / math.sqrt(s)
        m[j, j] = inv
        for i in range(j + 1, dim):
            t = m[i, j]
            for k in range(j):
                t -= m[i, k] * m[j, k]
            m[i, j] = t * inv
    return True


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _cholesky_solve(low: np.ndarray, dim: int, x: np.ndarray) -> None:
    """x <- (L L^T)^{-1} x, L = low's strict lower triangle and 1 / diag (see :func:`_cholesky`)."""
    for i in range(dim):
        t = x[i]
        for k in range(i):
            t -= low[i, k] * x[k]
        x[i] = t * low[i, i]
    for i in range(dim - 1, -1, -1):
        t = x[i]
        for k in range(i + 1, dim):
            t -= low[k, i] * x[k]
        x[i] = t * low[i, i]


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _scale_apply(w: np.ndarray, eta: float, i: int, v0: float, v1: float, v2: float, inverse: bool) -> tuple:
    """W v (or W^{-1} v) for cone i: W = eta Wbar, Wbar = [w0 w1^T; w1 I + w1 w1^T / (1 + w0)],
    Wbar^{-1} = J Wbar J (J = diag(1, -1, -1))."""
    w0, w1, w2 = w[i, 0], w[i, 1], w[i, 2]
    sign = -1.0 if inverse else 1.0
    f = eta if not inverse else 1.0 / eta
    dot = w1 * v1 + w2 * v2
    o0 = w0 * v0 + sign * dot
    k = sign * v0 + dot / (1.0 + w0)
    return f * o0, f * (v1 + k * w1), f * (v2 + k * w2)


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _winv2_apply(ev: np.ndarray, ew: np.ndarray, k: int, v0: float, v1: float, v2: float) -> tuple:
    """W^{-2} v for cone k from its eigen-decomposition (weights ew[k], unit vectors ev[k] as rows):
    a sum of nonnegative terms, so the tiny eigenvalues survive (the matrix entries would cancel)."""
    o0 = 0.0
    o1 = 0.0
    o2 = 0.0
    for j in range(3):
        e0, e1, e2 = ev[k, j, 0], ev[k, j, 1], ev[k, j, 2]
        c = ew[k, j] * (e0 * v0 + e1 * v1 + e2 * v2)
        o0 += c * e0
        o1 += c * e1
        o2 += c * e2
    return o0, o1, o2


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _refine(
    a: np.ndarray,
    at: np.ndarray,
    ev: np.ndarray,
    ew: np.ndarray,
    t: np.ndarray,
    rx: np.ndarray,
    dx: np.ndarray,
    work: np.ndarray,
    dz: np.ndarray,
    chol: np.ndarray,
    dim: int,
    cones: int,
) -> None:
    """dx <- dx - M^{-1} e with e = 2 dx - A^T dz + r_x, dz = t - W^{-2} A dx (``dz`` is scratch)."""
    for k in range(cones):
        ad0 = 0.0
        ad1 = 0.0
        ad2 = 0.0
        for j in range(dim):
            ad0 += a[3 * k, j] * dx[j]
            ad1 += a[3 * k + 1, j] * dx[j]
            ad2 += a[3 * k + 2, j] * dx[j]
        o0, o1, o2 = _winv2_apply(ev, ew, k, ad0, ad1, ad2)
        dz[3 * k] = t[3 * k] - o0
        dz[3 * k + 1] = t[3 * k + 1] - o1
        dz[3 * k + 2] = t[3 * k + 2] - o2
    for j in range(dim):
        acc = 2.0 * dx[j] + rx[j]
        for i in range(3 * cones):
            acc -= at[j, i] * dz[i]
        work[j] = acc
    _cholesky_solve(chol, dim, work)
    for j in range(dim):
        dx[j] -= work[j]


# The buffer of one interior-point solve (``ipm_setup`` writes it, ``ipm_solve`` iterates in it):
# a header of scalars, then forces and z (the outputs), the copied data, the scaled data, scratch.
HEADER = 12
H_ROWS, H_DIM, H_TOL, H_MAX_ITER, H_RADIUS, H_SIGMA, H_FP2, H_ITERATIONS, H_GAP = 0, 1, 2, 3, 4, 5, 6, 7, 8
H_NEWTON, H_NEWTON_ITERATIONS = 9, 10  # in: run the Newton stage first (1) or not (0); out: its steps
H_WARM = 11  # set by ipm_solve_warm for one solve: the Newton stage starts from the buffer's z
# The semismooth Newton stage (see ``_newton``) is tried first from this many contacts on; it gives up
# for the interior point after NEWTON_MAX_STEPS steps, at a singular Jacobian, or once |z| passes
# NEWTON_DIVERGED (the scaled problem's multipliers are O(1): a z that large runs along a Farkas ray,
# which the interior point then certifies). Its line search halves the step down to NEWTON_MIN_STEP.
# Chosen by measurement (solve phase; 120 random sphere grasps per n and the bench's grasps): with
# these caps, Newton first against the interior point alone is 1.4x (n = 4), 1.7x (n = 5) and 1.5x
# (n = 8) faster in median, 1.1-1.2x at n = 3 (where 11 of 25 grasps fall back; mean even), and
# 1.4x slower on infeasible grasps (the wasted steps before the certificate). Caps of 25 steps or
# 30 halvings only added to the slow tail; 8 steps lost more than they saved.
NEWTON_FROM_CONTACTS = 3
NEWTON_MAX_STEPS = 12
NEWTON_MIN_STEP = 0.5**3
NEWTON_DIVERGED = 1e3


@njit(cache=True, nogil=True, _nrt=False)
def _ipm_size(rows: int, dim: int) -> int:
    return HEADER + rows * (4 * dim + 16) + dim * (dim + 6) + (rows // 3) * 29


@njit(cache=True, nogil=True, _nrt=False)
def ipm_work_size(rows: int, dim: int) -> int:
    """The length of the buffer of :func:`ipm_setup` / :func:`ipm_solve` for 3n = rows, dim h = dim
    (the interior point's part, then the Newton stage's)."""
    return _ipm_size(rows, dim) + 2 * rows * rows + 7 * rows + 18 * (rows // 3)


@njit(cache=True, nogil=True, _nrt=False)
def _data_views(work: np.ndarray, rows: int, dim: int) -> tuple:
    """(forces, z, basis N, f_p, A = D N, A^T, c = D f_p / sigma, a dim x rows scratch matrix, the
    offset after them): the buffer's data part."""
    used = HEADER
    forces = work[used : used + rows]
    used += rows
    z = work[used : used + rows]
    used += rows
    particular = work[used : used + rows]
    used += rows
    c = work[used : used + rows]
    used += rows
    # one reshape per shape (each costs tens of ns in numba; a plane of a C-contiguous stack is free)
    tall = work[used : used + 2 * rows * dim].reshape((2, rows, dim))
    used += 2 * rows * dim
    wide = work[used : used + 2 * rows * dim].reshape((2, dim, rows))
    used += 2 * rows * dim
    basis, a = tall[0], tall[1]
    at = wide[0]  # A^T, for products along contiguous rows
    return forces, z, basis, particular, a, at, c, wide[1], used


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def ipm_setup(
    basis: np.ndarray,
    particular: np.ndarray,
    mu: np.ndarray,
    tol: float,
    max_iter: int,
    certificate_radius: float,
    newton: int,
    work: np.ndarray,
) -> None:
    """The build phase of :func:`ipm_solve` (see :func:`_setup`). ``socp-ipm`` disables compiling of
    this entry point after its ``prepare``; compiled callers (the batch) call ``_setup``."""
    _setup(basis, particular, mu, tol, max_iter, certificate_radius, newton, work)


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _setup(
    basis: np.ndarray,
    particular: np.ndarray,
    mu: np.ndarray,
    tol: float,
    max_iter: int,
    certificate_radius: float,
    newton: int,
    work: np.ndarray,
) -> None:
    """The build phase of :func:`ipm_solve`: the data in the solver's form, in ``work`` (at least
    ``ipm_work_size(rows, dim)`` long): the settings, N and f_p copied, A = D N and A^T, sigma =
    max |D f_p| and c = D f_p / sigma (the problem is solved at the force scale). Data conversion
    only, no iteration work (a conic solver's setup does the same: copy and scale its matrices)."""
    rows, dim = basis.shape
    work[H_ROWS] = rows
    work[H_DIM] = dim
    work[H_TOL] = tol
    work[H_MAX_ITER] = max_iter
    work[H_RADIUS] = certificate_radius
    work[H_NEWTON] = newton
    work[H_WARM] = 0.0
    _, _, basis_copy, particular_copy, a, at, c, _, _ = _data_views(work, rows, dim)
    sigma = 0.0
    for i in range(rows):
        d = mu[i // 3] if i % 3 == 0 else 1.0
        particular_copy[i] = particular[i]
        c[i] = d * particular[i]
        for j in range(dim):
            basis_copy[i, j] = basis[i, j]
            a[i, j] = d * basis[i, j]
            at[j, i] = a[i, j]
        sigma = max(sigma, abs(c[i]))
    fp2 = 0.0
    if sigma > 0.0:
        for i in range(rows):
            c[i] /= sigma
            fp2 += (particular[i] / sigma) ** 2
    work[H_SIGMA] = sigma
    work[H_FP2] = fp2


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def ipm_solve(work: np.ndarray) -> int:
    """The solve phase: :func:`socp_ipm_core`'s iterations on a buffer made by :func:`ipm_setup`.
    Returns the code; writes iterations and the final gap (or certificate radius) into the header,
    the forces and the dual z into the buffer (see ``ipm_outputs``). Allocates nothing."""
    iterations, code, gap = _ipm_run(work)
    work[H_ITERATIONS] = iterations
    work[H_GAP] = gap
    return code


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def ipm_solve_warm(work: np.ndarray, dual: np.ndarray) -> int:
    """:func:`ipm_solve` warm-started: the Newton stage (whatever the buffer's choice) starts from
    ``dual``, a previous answer's z in force units (D-scaled, as ``ipm_solve`` leaves it), instead of
    0; the interior point, if it runs, starts from its own point as always."""
    rows = int(work[H_ROWS])
    sigma = work[H_SIGMA]
    inv = 1.0 / sigma if sigma > 0.0 else 0.0
    for i in range(rows):
        work[HEADER + rows + i] = dual[i] * inv
    work[H_WARM] = 1.0
    iterations, code, gap = _ipm_run(work)
    work[H_WARM] = 0.0
    work[H_ITERATIONS] = iterations
    work[H_GAP] = gap
    return code


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def socp_ipm_core(
    basis: np.ndarray,
    particular: np.ndarray,
    mu: np.ndarray,
    tol: float,
    max_iter: int,
    certificate_radius: float,
    work: np.ndarray,
    forces: np.ndarray,
    z: np.ndarray,
    newton: int,
) -> tuple[int, int, float]:
    """Setup and solve in one call (the batch's per-grasp fallback, with the Newton stage first
    where ``newton`` is 1): returns (iterations, code, measure) and copies the forces (f_p unless
    optimal) and the dual z out of the buffer."""
    rows = basis.shape[0]
    _setup(basis, particular, mu, tol, max_iter, certificate_radius, newton, work)
    iterations, code, gap = _ipm_run(work)
    for i in range(rows):
        forces[i] = work[HEADER + i]
        z[i] = work[HEADER + rows + i]
    return iterations, code, gap


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _ipm_run(work: np.ndarray) -> tuple[int, int, float]:
    """Primal-dual interior-point method (Nesterov-Todd scaling, Mehrotra predictor-corrector) for
    min ||h||^2 s.t. D (f_p + N h) in K, on a buffer made by :func:`ipm_setup`. The problem is
    solved scaled by sigma = max |D f_p| (the cones are homogeneous), so the tolerances are
    relative to the force scale.

    Stops with IPM_OPTIMAL when, in the scaled problem, c + A h leaves K by at most tol and the true
    duality gap ||h||^2 - d(z) (d the dual objective, z always inside K) is at most
    tol * max(1, ||f||^2): a bound on the objective's error that holds whatever the residuals;
    IPM_INFEASIBLE when the dual iterate is a Farkas certificate of radius above
    ``certificate_radius`` (in units of sigma); IPM_NUMERICAL when the normal matrix loses
    definiteness or the steps stall; IPM_CAPPED at ``max_iter``.

    Writes the forces f = f_p + N h into the buffer's ``forces`` (f_p unless optimal) and the dual
    into ``z`` (D-scaled; optimal: in force units, else at the force scale; for IPM_INFEASIBLE the
    certificate, whose radius does not depend on the scale); returns (iterations,
    code, measure), measure the certificate's radius (infeasible) or the final gap. Every work
    array is a view of ``work``: no allocation at all.
    """
    rows, dim = int(work[H_ROWS]), int(work[H_DIM])
    tol, max_iter, certificate_radius = work[H_TOL], int(work[H_MAX_ITER]), work[H_RADIUS]
    sigma, fp2 = work[H_SIGMA], work[H_FP2]
    cones = rows // 3
    forces, z, basis, particular, a, at, c, bt, used = _data_views(work, rows, dim)  # bt: B^T, see below
    warm = work[H_WARM] > 0.0
    for i in range(rows):
        forces[i] = particular[i]
        if not warm:
            z[i] = 0.0
    m = work[used : used + dim * dim].reshape((dim, dim))
    used += dim * dim
    per_cone = work[used : used + 18 * cones].reshape((2, cones, 3, 3))
    used += 18 * cones
    ev = per_cone[0]  # eigenvectors of W^{-2} per cone (rows)
    sev = per_cone[1]  # the eigenvectors times ew^(1/2)
    triples = work[used : used + 9 * cones].reshape((3, cones, 3))
    used += 9 * cones
    ew, wbar, lam = triples[0], triples[1], triples[2]  # ew: the eigenvalues of W^{-2}
    eta = work[used : used + cones]
    used += cones
    det_lam = work[used : used + cones]
    used += cones
    vectors = work[used : used + 12 * rows].reshape((12, rows))
    used += 12 * rows
    s, rz, t = vectors[1], vectors[2], vectors[3]
    ds_a, dz_a, ds, dz = vectors[4], vectors[5], vectors[6], vectors[7]
    scratch, scaled_ds, scaled_dz = vectors[8], vectors[9], vectors[10]  # scaled: W^{-1} ds_a, W dz_a
    small = work[used : used + 6 * dim].reshape((6, dim))
    x, rx, rhs, dx_a, dx, refine = small[0], small[1], small[2], small[3], small[4], small[5]
    work[H_NEWTON_ITERATIONS] = 0.0
    if sigma == 0.0:  # w = 0: f = 0 is optimal
        return 0, IPM_OPTIMAL, 0.0
    if work[H_NEWTON] > 0.0 or warm:
        steps, gap = _newton(work, a, at, c, z, x, tol, fp2, _ipm_size(rows, dim), warm)
        work[H_NEWTON_ITERATIONS] = steps
        if gap >= 0.0:
            for i in range(rows):
                acc = 0.0
                for j in range(dim):
                    acc += basis[i, j] * x[j]
                forces[i] += sigma * acc
                z[i] *= sigma  # an optimal answer's dual in force units (the warm state)
            return steps, IPM_OPTIMAL, gap
        for i in range(rows):
            z[i] = 0.0
    for j in range(dim):
        x[j] = 0.0

    # Start (as CVXOPT's coneqp): the solution of the KKT system with W = I, shifted into K.
    for p in range(dim):
        for q in range(p + 1):
            acc = 0.0
            for i in range(rows):
                acc += at[p, i] * at[q, i]
            m[p, q] = acc + (2.0 if p == q else 0.0)
        acc = 0.0
        for i in range(rows):
            acc -= at[p, i] * c[i]
        x[p] = acc
    if dim > 0:
        if not _cholesky(m, dim):
            return 0, IPM_NUMERICAL, 0.0
        _cholesky_solve(m, dim, x)
    for k in range(cones):
        for r in range(3):
            i = 3 * k + r
            acc = c[i]
            for j in range(dim):
                acc += a[i, j] * x[j]
            s[i] = acc
            z[i] = -acc
    # s and z = -s shifted along e = (1, 0, 0) into the interior of K when they are not in it
    shift_s = -math.inf
    shift_z = -math.inf
    for k in range(cones):
        nt = math.sqrt(s[3 * k + 1] ** 2 + s[3 * k + 2] ** 2)
        shift_s = max(shift_s, nt - s[3 * k])
        shift_z = max(shift_z, nt - z[3 * k])
    if shift_s >= -1e-8:
        for k in range(cones):
            s[3 * k] += 1.0 + shift_s
    if shift_z >= -1e-8:
        for k in range(cones):
            z[3 * k] += 1.0 + shift_z

    code = IPM_CAPPED
    iterations = 0
    gap = 0.0
    for iterations in range(max_iter + 1):
        # Residuals and the stopping tests.
        gap = 0.0
        for i in range(rows):
            gap += s[i] * z[i]
        cz = 0.0
        for i in range(rows):
            acc = s[i] - c[i]
            for j in range(dim):
                acc -= a[i, j] * x[j]
            rz[i] = acc
            cz += c[i] * z[i]
        aty2 = 0.0
        xx = 0.0
        for j in range(dim):
            acc = 0.0
            for i in range(rows):
                acc += at[j, i] * z[i]
            aty2 += acc * acc
            rx[j] = 2.0 * x[j] - acc
            xx += x[j] * x[j]
        objective = fp2 + xx
        # The stopping test bounds the objective's error rigorously, whatever the residuals: z is in
        # K, so d(z) = -||A^T z||^2 / 4 - c.z is a lower bound on the optimum, and ||h||^2 - d(z) is
        # the true gap of a primal point x whose slack c + A x = s - r_z leaves K by at most tol.
        true_gap = xx + 0.25 * aty2 + cz
        violation = 0.0
        for k in range(cones):
            p0 = s[3 * k] - rz[3 * k]
            p1 = s[3 * k + 1] - rz[3 * k + 1]
            p2 = s[3 * k + 2] - rz[3 * k + 2]
            violation = max(violation, math.sqrt(p1 * p1 + p2 * p2) - p0)
        if violation <= tol and true_gap <= tol * max(1.0, objective):
            code = IPM_OPTIMAL
            gap = true_gap
            break
        if cz < 0.0 and math.sqrt(aty2) * certificate_radius < -cz:
            code = IPM_INFEASIBLE
            gap = -cz / math.sqrt(aty2) if aty2 > 0.0 else math.inf
            break
        if iterations == max_iter:
            break
        mu_gap = gap / cones

        # Nesterov-Todd scaling point of each cone: W z = W^{-1} s = lam.
        for k in range(cones):
            s0, s1, s2 = s[3 * k], s[3 * k + 1], s[3 * k + 2]
            z0, z1, z2 = z[3 * k], z[3 * k + 1], z[3 * k + 2]
            # s0^2 - ||s1||^2 as (s0 - ||s1||)(s0 + ||s1||): no cancellation of the squares
            ns, nz = math.sqrt(s1 * s1 + s2 * s2), math.sqrt(z1 * z1 + z2 * z2)
            sn = (s0 - ns) * (s0 + ns)
            zn = (z0 - nz) * (z0 + nz)
            if not (sn > 0.0 and zn > 0.0 and s0 > 0.0 and z0 > 0.0):
                return iterations, IPM_NUMERICAL, gap
            sq_s, sq_z = math.sqrt(sn), math.sqrt(zn)
            det_lam[k] = 1.0 / (sq_s * sq_z)  # 1 / (lam0^2 - ||lam1||^2), exactly (W keeps the J-norm up to eta)
            inv_s, inv_z = 1.0 / sq_s, 1.0 / sq_z
            s0, s1, s2 = s0 * inv_s, s1 * inv_s, s2 * inv_s
            z0, z1, z2 = z0 * inv_z, z1 * inv_z, z2 * inv_z
            gamma = math.sqrt(max(0.5 * (1.0 + s0 * z0 + s1 * z1 + s2 * z2), 0.0))
            half = 0.5 / gamma
            w0, w1, w2 = (s0 + z0) * half, (s1 - z1) * half, (s2 - z2) * half
            wbar[k, 0], wbar[k, 1], wbar[k, 2] = w0, w1, w2
            e = math.sqrt(sq_s * inv_z)
            eta[k] = e
            # lam = W z = eta sqrt(zJz) Wbar zbar = sqrt(sJs zJz)^(1/2) [gamma; ...] (CVXOPT's closed form)
            scale_l = math.sqrt(sq_s * sq_z)
            scale_d = scale_l / (s0 + z0 + 2.0 * gamma)
            l0 = scale_l * gamma
            l1 = scale_d * ((gamma + z0) * s1 + (gamma + s0) * z1)
            l2 = scale_d * ((gamma + z0) * s2 + (gamma + s0) * z2)
            lam[k, 0], lam[k, 1], lam[k, 2] = l0, l1, l2
            # W^{-2} = eta^{-2} J Wbar^2 J: eigenvalues (w0 + r)^2, 1, (w0 - r)^2 = 1 / (w0 + r)^2 (w0^2 - r^2 = 1)
            # over eta^2, on (1, -w1/r) / sqrt 2, (0, w1-perp / r), (1, w1/r) / sqrt 2.
            r = math.sqrt(w1 * w1 + w2 * w2)
            if r > 0.0:
                inv_r = 1.0 / r
                h1, h2 = w1 * inv_r, w2 * inv_r
            else:
                h1, h2 = 1.0, 0.0
            root_big = w0 + r
            inv_e = 1.0 / e
            root_small = 1.0 / root_big
            inv = inv_e * inv_e
            ew[k, 0] = inv * root_big * root_big
            ew[k, 1] = inv
            ew[k, 2] = inv * root_small * root_small
            ev[k, 0, 0], ev[k, 0, 1], ev[k, 0, 2] = ROOT_HALF, -ROOT_HALF * h1, -ROOT_HALF * h2
            ev[k, 1, 0], ev[k, 1, 1], ev[k, 1, 2] = 0.0, -h2, h1
            ev[k, 2, 0], ev[k, 2, 1], ev[k, 2, 2] = ROOT_HALF, ROOT_HALF * h1, ROOT_HALF * h2
            # the eigenvectors times the square roots of the eigenvalues: B = ew^(1/2) ev A
            r0, r1, r2 = inv_e * root_big, inv_e, inv_e * root_small
            sev[k, 0, 0], sev[k, 0, 1], sev[k, 0, 2] = r0 * ROOT_HALF, -r0 * ROOT_HALF * h1, -r0 * ROOT_HALF * h2
            sev[k, 1, 0], sev[k, 1, 1], sev[k, 1, 2] = 0.0, -r1 * h2, r1 * h1
            sev[k, 2, 0], sev[k, 2, 1], sev[k, 2, 2] = r2 * ROOT_HALF, r2 * ROOT_HALF * h1, r2 * ROOT_HALF * h2

        # Normal matrix 2 I + A^T W^{-2} A = 2 I + B^T B (lower triangle), factored once for both steps.
        for p in range(dim):
            for k in range(cones):
                a0, a1, a2 = at[p, 3 * k], at[p, 3 * k + 1], at[p, 3 * k + 2]
                for j in range(3):
                    bt[p, 3 * k + j] = sev[k, j, 0] * a0 + sev[k, j, 1] * a1 + sev[k, j, 2] * a2
        for p in range(dim):
            for q in range(p, dim):
                acc = 2.0 if p == q else 0.0
                for i in range(rows):
                    acc += bt[p, i] * bt[q, i]
                m[q, p] = acc
        if dim > 0 and not _cholesky(m, dim):
            return iterations, IPM_NUMERICAL, gap

        sigma_c = 0.0
        for phase in range(2):
            # lam o (W dz + W^{-1} ds) = r_c with r_c = -lam o lam (predictor), and minus
            # (W^{-1} ds_a) o (W dz_a) plus sigma mu e (corrector). Its solution u = -lam + u', with
            # lam o u' = sigma mu e - (W^{-1} ds_a) o (W dz_a), and W^{-1} lam = z exactly: so
            # t = W^{-1} u + W^{-2} r_z = -z + W^{-1} u' + W^{-2} r_z (no cancellation in W^{-1} lam).
            for k in range(cones):
                o0, o1, o2 = _winv2_apply(ev, ew, k, rz[3 * k], rz[3 * k + 1], rz[3 * k + 2])
                t[3 * k] = o0 - z[3 * k]
                t[3 * k + 1] = o1 - z[3 * k + 1]
                t[3 * k + 2] = o2 - z[3 * k + 2]
                if phase == 0:
                    continue
                l0, l1, l2 = lam[k, 0], lam[k, 1], lam[k, 2]
                p0, p1, p2 = scaled_ds[3 * k], scaled_ds[3 * k + 1], scaled_ds[3 * k + 2]
                q0, q1, q2 = scaled_dz[3 * k], scaled_dz[3 * k + 1], scaled_dz[3 * k + 2]
                r0 = sigma_c * mu_gap - (p0 * q0 + p1 * q1 + p2 * q2)
                r1 = -(p0 * q1 + q0 * p1)
                r2 = -(p0 * q2 + q0 * p2)
                u0 = (l0 * r0 - l1 * r1 - l2 * r2) * det_lam[k]
                inv_l0 = 1.0 / l0
                u1 = (r1 - u0 * l1) * inv_l0
                u2 = (r2 - u0 * l2) * inv_l0
                v0, v1, v2 = _scale_apply(wbar, eta[k], k, u0, u1, u2, True)
                t[3 * k] += v0
                t[3 * k + 1] += v1
                t[3 * k + 2] += v2
            # (2 I + A^T W^{-2} A) dx = -r_x + A^T t
            step_x = dx_a if phase == 0 else dx
            step_s = ds_a if phase == 0 else ds
            step_z = dz_a if phase == 0 else dz
            for j in range(dim):
                acc = -rx[j]
                for i in range(rows):
                    acc += at[j, i] * t[i]
                rhs[j] = acc
            if dim > 0:
                _cholesky_solve(m, dim, rhs)
                if phase == 1 and mu_gap < REFINE_BELOW:
                    # One step of iterative refinement on 2 dx - A^T dz = -r_x, dz = t - W^{-2} A dx
                    # (the normal matrix is ill-conditioned near the end, the unreduced residual is
                    # not); the predictor only sets sigma and the second-order term.
                    _refine(a, at, ev, ew, t, rx, rhs, refine, scratch, m, dim, cones)
            for j in range(dim):
                step_x[j] = rhs[j]
            # ds = A dx - r_z;  dz = t - W^{-2} A dx
            for k in range(cones):
                ad0 = 0.0
                ad1 = 0.0
                ad2 = 0.0
                for j in range(dim):
                    ad0 += a[3 * k, j] * rhs[j]
                    ad1 += a[3 * k + 1, j] * rhs[j]
                    ad2 += a[3 * k + 2, j] * rhs[j]
                step_s[3 * k] = ad0 - rz[3 * k]
                step_s[3 * k + 1] = ad1 - rz[3 * k + 1]
                step_s[3 * k + 2] = ad2 - rz[3 * k + 2]
                o0, o1, o2 = _winv2_apply(ev, ew, k, ad0, ad1, ad2)
                step_z[3 * k] = t[3 * k] - o0
                step_z[3 * k + 1] = t[3 * k + 1] - o1
                step_z[3 * k + 2] = t[3 * k + 2] - o2
            alpha = math.inf
            for k in range(cones):
                i = 3 * k
                alpha = min(alpha, _max_step(s[i], s[i + 1], s[i + 2], step_s[i], step_s[i + 1], step_s[i + 2]))
                alpha = min(alpha, _max_step(z[i], z[i + 1], z[i + 2], step_z[i], step_z[i + 1], step_z[i + 2]))
            if phase == 0:
                alpha = min(1.0, alpha)
                gap_a = 0.0
                for i in range(rows):
                    gap_a += (s[i] + alpha * ds_a[i]) * (z[i] + alpha * dz_a[i])
                ratio = max(0.0, min(1.0, gap_a / gap))
                sigma_c = ratio * ratio * ratio
                for k in range(cones):
                    p0, p1, p2 = _scale_apply(wbar, eta[k], k, ds_a[3 * k], ds_a[3 * k + 1], ds_a[3 * k + 2], True)
                    scaled_ds[3 * k], scaled_ds[3 * k + 1], scaled_ds[3 * k + 2] = p0, p1, p2
                    q0, q1, q2 = _scale_apply(wbar, eta[k], k, dz_a[3 * k], dz_a[3 * k + 1], dz_a[3 * k + 2], False)
                    scaled_dz[3 * k], scaled_dz[3 * k + 1], scaled_dz[3 * k + 2] = q0, q1, q2
            else:
                alpha = min(1.0, STEP_FRACTION * alpha)
                if not alpha > 1e-14:
                    return iterations, IPM_NUMERICAL, gap
                for j in range(dim):
                    x[j] += alpha * dx[j]
                for i in range(rows):
                    s[i] += alpha * ds[i]
                    z[i] += alpha * dz[i]

    if code == IPM_OPTIMAL:
        for i in range(rows):
            acc = 0.0
            for j in range(dim):
                acc += basis[i, j] * x[j]
            forces[i] += sigma * acc
            z[i] *= sigma  # an optimal answer's dual in force units (the warm state)
    return iterations + int(work[H_NEWTON_ITERATIONS]), code, gap


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _project_cone(y0: float, y1: float, y2: float, v: np.ndarray) -> tuple:
    """The projection of y onto SOC(3), and its (Clarke) Jacobian written into the 3 x 3 ``v``:
    I inside, 0 in the polar cone, else 1/2 [1 w^T; w (1 + q) I - q w w^T], w = y1 / |y1|, q = y0 / |y1|."""
    r = math.sqrt(y1 * y1 + y2 * y2)
    if r <= y0:
        for i in range(3):
            for j in range(3):
                v[i, j] = 1.0 if i == j else 0.0
        return y0, y1, y2
    if r <= -y0:
        for i in range(3):
            for j in range(3):
                v[i, j] = 0.0
        return 0.0, 0.0, 0.0
    inv_r = 1.0 / r
    w1, w2 = y1 * inv_r, y2 * inv_r
    q = y0 * inv_r
    v[0, 0] = 0.5
    v[0, 1] = v[1, 0] = 0.5 * w1
    v[0, 2] = v[2, 0] = 0.5 * w2
    v[1, 1] = 0.5 * (1.0 + q) - 0.5 * q * w1 * w1
    v[2, 2] = 0.5 * (1.0 + q) - 0.5 * q * w2 * w2
    v[1, 2] = v[2, 1] = -0.5 * q * w1 * w2
    half = 0.5 * (y0 + r)
    return half, half * w1, half * w2


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _natural_residual(
    c: np.ndarray, q: np.ndarray, z: np.ndarray, s: np.ndarray, p: np.ndarray, v: np.ndarray
) -> float:
    """s = c + Q z, p = P_K(z - s) (its Jacobians into v); returns ||z - p||^2."""
    rows = z.shape[0]
    for i in range(rows):
        acc = c[i]
        for j in range(rows):
            acc += q[i, j] * z[j]
        s[i] = acc
    total = 0.0
    for k in range(rows // 3):
        i = 3 * k
        p0, p1, p2 = _project_cone(z[i] - s[i], z[i + 1] - s[i + 1], z[i + 2] - s[i + 2], v[k])
        p[i], p[i + 1], p[i + 2] = p0, p1, p2
        d0, d1, d2 = z[i] - p0, z[i + 1] - p1, z[i + 2] - p2
        total += d0 * d0 + d1 * d1 + d2 * d2
    return total


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _lu_solve(m: np.ndarray, b: np.ndarray) -> bool:
    """b <- m^{-1} b by Gaussian elimination with partial pivoting (m overwritten); False if singular."""
    n = b.shape[0]
    for k in range(n):
        best = k
        size = abs(m[k, k])
        for i in range(k + 1, n):
            if abs(m[i, k]) > size:
                best = i
                size = abs(m[i, k])
        if not size > 0.0:
            return False
        if best != k:
            for j in range(k, n):
                m[k, j], m[best, j] = m[best, j], m[k, j]
            b[k], b[best] = b[best], b[k]
        inv = 1.0 / m[k, k]
        for i in range(k + 1, n):
            factor = m[i, k] * inv
            if factor != 0.0:
                for j in range(k + 1, n):
                    m[i, j] -= factor * m[k, j]
                b[i] -= factor * b[k]
    for i in range(n - 1, -1, -1):
        t = b[i]
        for j in range(i + 1, n):
            t -= m[i, j] * b[j]
        b[i] = t / m[i, i]
    return True


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _newton(
    work: np.ndarray,
    a: np.ndarray,
    at: np.ndarray,
    c: np.ndarray,
    z_out: np.ndarray,
    x: np.ndarray,
    tol: float,
    fp2: float,
    offset: int,
    from_z: bool,
) -> tuple[int, float]:
    """A semismooth Newton method on the dual's optimality conditions, tried before the interior
    point. With Q = A A^T / 2 and s(z) = c + Q z (the slack of h = A^T z / 2), z is optimal iff
    z = P_K(z - s(z)) (z in K, s in K, z.s = 0; K is self-dual). Newton steps on F(z) = z - P_K(z - s(z))
    with the Jacobian I - V (I - Q), V the projections' Jacobians, and a backtracking line search on
    ||F||^2, from z = 0 (or, ``from_z``, from ``z_out``: a warm start).

    The answer is accepted only by the interior point's own stopping test, applied to p = P_K(z - s)
    (in K by construction) and h = A^T p / 2: the slack c + A h = s(p) leaves K by at most tol and
    the true duality gap p.s(p) is at most tol * max(1, ||f||^2). Then h goes into ``x``, p into
    ``z_out``, and the gap is returned with the steps taken; a negative gap means it gave up (after
    ``NEWTON_MAX_STEPS`` steps or at a singular Jacobian) and
    the interior point runs (infeasible grasps always end there, with its certificate)."""
    rows, dim = a.shape
    cones = rows // 3
    used = offset
    squares = work[used : used + 2 * rows * rows].reshape((2, rows, rows))
    used += 2 * rows * rows
    q, jac = squares[0], squares[1]
    vectors = work[used : used + 7 * rows].reshape((7, rows))
    used += 7 * rows
    z, s, p, sp, trial, dz, p_trial = vectors[0], vectors[1], vectors[2], vectors[3], vectors[4], vectors[5], vectors[6]
    jacobians = work[used : used + 18 * cones].reshape((2, cones, 3, 3))
    v, v_trial = jacobians[0], jacobians[1]
    for i in range(rows):
        for j in range(i + 1):
            acc = 0.0
            for k in range(dim):
                acc += a[i, k] * a[j, k]
            q[i, j] = 0.5 * acc
            q[j, i] = 0.5 * acc
        z[i] = z_out[i] if from_z else 0.0
    merit = _natural_residual(c, q, z, s, p, v)
    for steps in range(NEWTON_MAX_STEPS + 1):
        # The stopping test at p: sp = s(p), ||h||^2 = p.Q p / 2.
        gap = 0.0
        pqp = 0.0
        for i in range(rows):
            acc = c[i]
            for j in range(rows):
                acc += q[i, j] * p[j]
            sp[i] = acc
            gap += p[i] * acc
            pqp += p[i] * (acc - c[i])
        violation = 0.0
        for k in range(cones):
            i = 3 * k
            violation = max(violation, math.sqrt(sp[i + 1] * sp[i + 1] + sp[i + 2] * sp[i + 2]) - sp[i])
        if violation <= tol and gap <= tol * max(1.0, fp2 + 0.5 * pqp):
            for i in range(rows):
                z_out[i] = p[i]
            for j in range(dim):
                acc = 0.0
                for i in range(rows):
                    acc += at[j, i] * p[i]
                x[j] = 0.5 * acc
            return steps, max(gap, 0.0)
        if steps == NEWTON_MAX_STEPS:
            break
        # J dz = -F, J = I - V + V Q (row block k: V_k times Q's rows of cone k)
        for k in range(cones):
            for r in range(3):
                i = 3 * k + r
                v0, v1, v2 = v[k, r, 0], v[k, r, 1], v[k, r, 2]
                for j in range(rows):
                    jac[i, j] = v0 * q[3 * k, j] + v1 * q[3 * k + 1, j] + v2 * q[3 * k + 2, j]
                jac[i, 3 * k] -= v0
                jac[i, 3 * k + 1] -= v1
                jac[i, 3 * k + 2] -= v2
                jac[i, i] += 1.0
                dz[i] = p[i] - z[i]
        if not _lu_solve(jac, dz):
            break
        # Backtracking on ||F||^2; where it finds no decrease the shortest step is taken anyway:
        # at a kink of P_K it moves the iterate onto another piece, whose Jacobian then leads on.
        step = 1.0
        while True:
            for i in range(rows):
                trial[i] = z[i] + step * dz[i]
            trial_merit = _natural_residual(c, q, trial, s, p_trial, v_trial)
            if trial_merit <= (1.0 - 1e-4 * step) * merit or step <= NEWTON_MIN_STEP:
                break
            step *= 0.5
        largest = 0.0
        for i in range(rows):
            z[i] = trial[i]
            p[i] = p_trial[i]
            largest = max(largest, abs(z[i]))
        if largest > NEWTON_DIVERGED:  # z runs off along a ray: most likely no optimum (the IPM certifies)
            break
        for k in range(cones):
            for r in range(3):
                for t in range(3):
                    v[k, r, t] = v_trial[k, r, t]
        merit = trial_merit
    return NEWTON_MAX_STEPS, -1.0


# ---------------------------------------------------------------------------------------------
# First-order methods on the exact cone's dual in the multipliers of f: with lam_i in C_i^* (the
# cone of friction 1/mu_i, the dual of mu_i fn >= ||ft||), the dual function is
#   q(lam) = -||N^T lam||^2 / 4 - f_p.lam,   h = N^T lam / 2,   grad q = -(f_p + N h) = -f(lam),
# Lipschitz with L = 1/2 (N has orthonormal columns), and the duality gap of (h, lam) is lam.f.
# A lam in C^* with N^T lam ~ 0 and f_p.lam < 0 is a Farkas ray: ||h|| >= -f_p.lam / ||N^T lam||.


@njit(cache=True, nogil=True, _nrt=False)
def project_dual_cone(lam: np.ndarray, mu: np.ndarray) -> None:
    """lam <- its projection onto C_1^* x ... x C_n^*, C_i^* = {y : ||y_t|| <= y_n / mu_i}, in place
    (closed form: inside, the polar cone's 0, or the nearest point of the boundary ray)."""
    for i in range(mu.shape[0]):
        a = 1.0 / mu[i]
        t = lam[3 * i]
        r = math.sqrt(lam[3 * i + 1] * lam[3 * i + 1] + lam[3 * i + 2] * lam[3 * i + 2])
        if r <= a * t:
            continue
        if a * r <= -t:
            lam[3 * i] = 0.0
            lam[3 * i + 1] = 0.0
            lam[3 * i + 2] = 0.0
            continue
        coef = (t + a * r) / (1.0 + a * a)
        lam[3 * i] = coef
        lam[3 * i + 1] *= coef * a / r
        lam[3 * i + 2] *= coef * a / r


@njit(cache=True, nogil=True)
def _exact_forces(basis: np.ndarray, particular: np.ndarray, lam: np.ndarray, u: np.ndarray, f: np.ndarray) -> None:
    """u = N^T lam, f = f_p + N u / 2 (the forces of the multipliers lam)."""
    rows, dim = basis.shape
    for j in range(dim):
        u[j] = 0.0
    for i in range(rows):
        li = lam[i]
        if li != 0.0:
            for j in range(dim):
                u[j] += basis[i, j] * li
    for i in range(rows):
        acc = 0.0
        for j in range(dim):
            acc += basis[i, j] * u[j]
        f[i] = particular[i] + 0.5 * acc


@njit(cache=True, nogil=True)
def exact_ray_radius(basis: np.ndarray, particular: np.ndarray, v: np.ndarray) -> float:
    """-f_p.v / ||N^T v|| for v in C^* with f_p.v < 0 (no feasible h is shorter), else 0."""
    rows, dim = basis.shape
    fv = 0.0
    for i in range(rows):
        fv += particular[i] * v[i]
    if not fv < 0.0:
        return 0.0
    nv2 = 0.0
    for j in range(dim):
        acc = 0.0
        for i in range(rows):
            acc += basis[i, j] * v[i]
        nv2 += acc * acc
    return math.inf if nv2 == 0.0 else -fv / math.sqrt(nv2)


@njit(cache=True, nogil=True)
def paper_exact_steps(
    basis: np.ndarray,
    particular: np.ndarray,
    mu: np.ndarray,
    lam0: np.ndarray,
    alpha: float,
    eps: float,
    max_iter: int,
    blowup: float,
    check_every: int,
    certify_radius: float,
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """The paper's Steps 2-3 on the exact cone from ``lam0``: lam <- P_{C^*}(lam - alpha f(lam)),
    stop at ||dlam|| < eps. Returns (lam, last step, steps, code): EXACT_CONVERGED, EXACT_CAPPED,
    EXACT_BLOWUP, or EXACT_RAY (every ``check_every`` steps: a step whose projection onto C^* has a
    Farkas radius above ``certify_radius``; the driver re-checks it). The same arithmetic as
    ``paper_dual_exact.exact_iterations``."""
    rows, dim = basis.shape
    lam = lam0.copy()
    new = np.empty(rows)
    step = np.zeros(rows)
    u = np.empty(dim)
    f = np.empty(rows)
    probe = np.empty(rows)
    for t in range(1, max_iter + 1):
        _exact_forces(basis, particular, lam, u, f)
        for i in range(rows):
            new[i] = lam[i] - alpha * f[i]
        project_dual_cone(new, mu)
        delta2 = 0.0
        gain = 0.0
        for i in range(rows):
            s = new[i] - lam[i]
            step[i] = s
            delta2 += s * s
            gain -= particular[i] * s
        lam, new = new, lam
        delta = math.sqrt(delta2)
        if delta < eps:
            return lam, step, t, EXACT_CONVERGED
        if not delta <= blowup:  # also catches NaN
            return lam, step, t, EXACT_BLOWUP
        if t % check_every == 0 and gain > 0.0:
            for i in range(rows):
                probe[i] = step[i]
            project_dual_cone(probe, mu)
            if exact_ray_radius(basis, particular, probe) > certify_radius:
                return lam, step, t, EXACT_RAY
    return lam, step, max_iter, EXACT_CAPPED


@njit(cache=True, nogil=True)
def _exact_stop(lam: np.ndarray, f: np.ndarray, mu: np.ndarray, tol_viol: float, tol_gap: float) -> bool:
    """Cone violation of f(lam) <= tol_viol and duality gap lam.f <= tol_gap max(1, ||f||^2)."""
    gap = 0.0
    ff = 0.0
    for i in range(f.shape[0]):
        gap += lam[i] * f[i]
        ff += f[i] * f[i]
    if gap > tol_gap * max(1.0, ff):
        return False
    for i in range(mu.shape[0]):
        if math.sqrt(f[3 * i + 1] * f[3 * i + 1] + f[3 * i + 2] * f[3 * i + 2]) - mu[i] * f[3 * i] > tol_viol:
            return False
    return True


@njit(cache=True, nogil=True)
def dual_exact_fista(
    basis: np.ndarray,
    particular: np.ndarray,
    mu: np.ndarray,
    lam0: np.ndarray,
    step: float,
    tol_viol: float,
    tol_gap: float,
    max_iter: int,
    check_every: int,
    certify_radius: float,
    blowup: float,
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """FISTA on the exact cone's dual, projected on C^* per contact, with the gradient-based adaptive
    restart (O'Donoghue-Candes: reset the momentum when the step from the extrapolated point turns
    back). Stops when the forces of the last iterate leave the cones by at most tol_viol and the
    duality gap lam.f is at most tol_gap max(1, ||f||^2). Returns (lam, direction, iterations, code):
    EXACT_CONVERGED, EXACT_CAPPED, EXACT_BLOWUP, EXACT_RAY (direction = lam's growth over the last
    check window, projected onto C^*: the candidate ray)."""
    rows, dim = basis.shape
    lam = lam0.copy()
    project_dual_cone(lam, mu)
    u = np.empty(dim)
    f = np.empty(rows)  # forces of lam
    fnew = np.empty(rows)  # of the new iterate
    fy = np.empty(rows)  # of the extrapolated point y (f is affine in lam: no product needed)
    y = lam.copy()
    new = np.empty(rows)
    anchor = lam.copy()  # lam at the start of the check window
    growth = np.empty(rows)
    _exact_forces(basis, particular, lam, u, f)
    if _exact_stop(lam, f, mu, tol_viol, tol_gap):
        return lam, lam, 0, EXACT_CONVERGED
    for i in range(rows):
        fy[i] = f[i]
    theta = 1.0
    for t in range(1, max_iter + 1):
        for i in range(rows):
            new[i] = y[i] - step * fy[i]
        project_dual_cone(new, mu)
        _exact_forces(basis, particular, new, u, fnew)
        if _exact_stop(new, fnew, mu, tol_viol, tol_gap):
            return new, new, t, EXACT_CONVERGED
        turn = 0.0
        for i in range(rows):
            turn += (y[i] - new[i]) * (new[i] - lam[i])
        if turn > 0.0:
            theta = 1.0  # restart: drop the momentum
            for i in range(rows):
                y[i] = new[i]
                fy[i] = fnew[i]
        else:
            theta_next = 0.5 * (1.0 + math.sqrt(1.0 + 4.0 * theta * theta))
            beta = (theta - 1.0) / theta_next
            for i in range(rows):
                y[i] = new[i] + beta * (new[i] - lam[i])
                fy[i] = fnew[i] + beta * (fnew[i] - f[i])
            theta = theta_next
        lam, new = new, lam
        f, fnew = fnew, f
        if t % check_every == 0:
            norm = 0.0
            for i in range(rows):
                norm += lam[i] * lam[i]
            if not math.sqrt(norm) <= blowup:
                return lam, lam, t, EXACT_BLOWUP
            # lam's growth over the window, projected onto C^*: along a Farkas ray it grows
            # linearly while N^T lam stays bounded, so the growth's radius soon certifies it
            for i in range(rows):
                growth[i] = lam[i] - anchor[i]
                anchor[i] = lam[i]
            project_dual_cone(growth, mu)
            if exact_ray_radius(basis, particular, growth) > certify_radius:
                return lam, growth, t, EXACT_RAY
    return lam, lam, max_iter, EXACT_CAPPED
