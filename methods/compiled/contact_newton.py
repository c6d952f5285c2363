"""Compiled kernel of ``dual-exact-newton`` for the contact models beyond the plain point cone:
soft-finger contacts (a 4-vector per contact) and normal-force bounds (numba, ``cache=True``; plain
Python without it). The point-contact problem without bounds keeps ``cone_newton``'s kernel, whose
code is specialized to it (measured there); this one is its generalization.

    min 1/2 ||f||^2   s.t.   G f = -w,   f_i in C_i = {||x_i|| <= mu_i t_i, lo_i <= t_i <= hi_i}

in scaled coordinates: a soft contact's (fn, ft1, ft2, tn) enters as (t, x) = (fn, (ft1, ft2, s)),
s = mu tn / mu_t, its tn column of G multiplied by mu_t / mu (the driver does it), so that its cone
is the Lorentz cone and its share of the objective ||f_i||^2 (the model's fn^2 + ft^2 +
(mu tn / mu_t)^2).

How the bounds enter the dual. The method works on the Lagrange dual over the equalities alone,
    phi(lam) = max_{f in C} [ (G^T lam).f - ||f||^2 / 2 ] + w.lam
             = sum_i [ u_i.p_i - ||p_i||^2 / 2 ] + w.lam,   u = G^T lam,  p_i = P_{C_i}(u_i)
(the inner maximum of a concave quadratic over a closed convex set is attained at the projection of
u onto it, since u.f - ||f||^2 / 2 = ||u||^2 / 2 - ||f - u||^2 / 2). Nothing in this needs C to be a
cone: with bounds C_i is a cone cut by a slab, still closed and convex, and the dual keeps its six
variables, its convexity and its gradient grad phi = G P_C(G^T lam) + w (Danskin / Moreau: the
gradient of ||u||^2 / 2 - dist_C(u)^2 / 2 is P_C(u)), Lipschitz with constant ||G||^2. The
generalized Hessian is G J G^T with J the projection's Jacobian, block diagonal. So the bounds go
exactly where the brief put them: the projection onto each C_i, ``bounded_cone.project_bounded``'s
closed form (derived there), and its Jacobian (``bounded_cone.jacobian_weights``). The only change
to phi itself is its share u.p - ||p||^2 / 2, which on a cone is ||p||^2 / 2 (u.p = ||p||^2 there).
Strong duality: the primal is a convex QP over a product of SOCs and half-spaces with linear
equalities; where a strictly feasible f exists (Slater) the dual optimum is attained and lam gives
f = P_C(G^T lam) with G f = -w at it. The duality gap of a dual point is lam.(G f + w), as on the
cone (1/2 ||f||^2 + phi(lam) = lam.G f + w.lam).

Infeasibility. For any v, and any f in C with G f = -w: -w.v = sum_i u_i.f_i, u = G^T v. A contact
with a finite hi, or with s_i = a_i + mu_i ||b_i|| <= 0, has u_i.f_i <= sigma_i(u_i) (the support
function, ``bounded_cone.support``); any other has u_i.f_i <= ||P_K(u_i)|| ||f_i|| (f_i in the cone
K_i). So every balancing f in C has ||f|| >= N / D, N = -w.v - sum of the sigma_i, D the norm of the
other contacts' P_K(u_i). D = 0 with N > 0 is a Farkas certificate (every force bounded: the
wrench is out of reach; N / ||v|| is then a lower bound on the distance of -w from G C, so N is
required above ``REACH_FLOOR`` ||v|| ||w|| and ``ROUNDING_FLOOR`` times its terms' size against
rounding); else a radius, as ``cone_newton``'s.
v = lam, tested at a step whose residual stalls, and v = a long step while the residual stalls.

The buffer (:func:`contact_work_size`): a header, G (6 x cols), w, mu, lo, hi, the column offsets
(n + 1, as floats), two packed Gram blocks per contact (normal column, tangential columns), the
start, then the outputs lam, f and the certificate's v, then scratch. Nothing is allocated.
"""

from __future__ import annotations

import math

import numpy as np

# every name the bounded cone's kernels read: the interpreted copies (``interpreter``) run in this namespace
from .bounded_cone import CAP, INSIDE, RIM, SURFACE, jacobian_weights, project_bounded, support
from .codes import NEWTON_GAVE_UP, NEWTON_INFEASIBLE, NEWTON_NUMERICAL, NEWTON_OPTIMAL
from .cone_newton import (
    ARMIJO,
    DAMPING_CUT,
    DELTA_FLOOR,
    FAST,
    LINE_SEARCH_HALVINGS,
    RAY_TEST_STEP,
    REGULARIZATION,
    REGULARIZATION_CAP,
    STALL,
)
from .jit import interpreter, njit

interpreted = interpreter(globals())
__all__ = ["CAP", "INSIDE", "RIM", "SURFACE", "contact_newton", "contact_setup", "contact_solve", "project_bounded"]

HEADER = 11
H_CONTACTS, H_COLS, H_TOL, H_MAX_STEPS, H_RADIUS, H_STEPS, H_RESIDUAL, H_GAP, H_NORM, H_SCALE, H_REACH = range(HEADER)
# A Farkas certificate of bounded contacts must miss the reachable wrenches by this fraction of ||w||
# (a lower bound on the distance of -w from G C, far above the rounding of -w.v - sum sigma).
REACH_FLOOR = 1e-7
# ... and N must exceed this fraction of the size of its terms, |w.v| + sum |sigma_i|: a bound far
# above the forces (max_normal = 1e9 N on a 1 N load) makes sigma_i large, and N's rounding with it.
ROUNDING_FLOOR = 1e-10


@njit(cache=True, nogil=True)
def data_size(contacts: int, cols: int) -> int:
    return 6 * cols + 6 + 4 * contacts + 1 + 42 * contacts + 6


@njit(cache=True, nogil=True)
def outputs_offset(contacts: int, cols: int) -> int:
    """Where the outputs lam (6), f (cols), v (6) start."""
    return HEADER + data_size(contacts, cols)


@njit(cache=True, nogil=True)
def contact_work_size(contacts: int, cols: int) -> int:
    scratch = 2 * cols + 8 * contacts + 36 + 8 * 6
    return HEADER + data_size(contacts, cols) + 6 + cols + 6 + scratch


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _views(work: np.ndarray, contacts: int, cols: int) -> tuple:
    at = HEADER
    g = work[at : at + 6 * cols].reshape((6, cols))
    at += 6 * cols
    w = work[at : at + 6]
    at += 6
    mu = work[at : at + contacts]
    lo = work[at + contacts : at + 2 * contacts]
    hi = work[at + 2 * contacts : at + 3 * contacts]
    at += 3 * contacts
    offsets = work[at : at + contacts + 1]
    at += contacts + 1
    gram = work[at : at + 42 * contacts]
    at += 42 * contacts
    start = work[at : at + 6]
    at += 6
    lam = work[at : at + 6]
    at += 6
    f = work[at : at + cols]
    at += cols
    ray = work[at : at + 6]
    at += 6
    return g, w, mu, lo, hi, offsets, gram, start, lam, f, ray, work[at:]


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def contact_setup(
    grasp: np.ndarray,
    wrench: np.ndarray,
    mu: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    offsets: np.ndarray,
    start: np.ndarray,
    scale: float,
    tol: float,
    max_steps: int,
    radius: float,
    work: np.ndarray,
) -> None:
    """The build phase: the scaled G (6 x cols), w, mu, the bounds (hi = inf for none), the column
    offsets (int64, n + 1), the start lam and the certificate's force scale (in the wrench's units)
    copied into ``work``; the Gram blocks formed."""
    contacts = mu.shape[0]
    cols = grasp.shape[1]
    work[H_CONTACTS] = contacts
    work[H_COLS] = cols
    work[H_TOL] = tol
    work[H_MAX_STEPS] = max_steps
    work[H_RADIUS] = radius
    work[H_SCALE] = scale
    g, w, mu_c, lo_c, hi_c, off, gram, st, _, _, _, _ = _views(work, contacts, cols)
    for r in range(6):
        w[r] = wrench[r]
        st[r] = start[r]
        for j in range(cols):
            g[r, j] = grasp[r, j]
    for i in range(contacts):
        mu_c[i] = mu[i]
        lo_c[i] = lo[i]
        hi_c[i] = hi[i]
    for i in range(contacts + 1):
        off[i] = offsets[i]
    # G_i's blocks: the normal column's g g^T, then the tangential columns' X X^T, packed lower
    for i in range(contacts):
        j0 = int(off[i])
        j1 = int(off[i + 1])
        packed = 42 * i
        for p in range(6):
            for q in range(p + 1):
                gram[packed] = g[p, j0] * g[q, j0]
                acc = 0.0
                for j in range(j0 + 1, j1):
                    acc += g[p, j] * g[q, j]
                gram[packed + 21] = acc
                packed += 1


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def contact_set_wrench(wrench: np.ndarray, start: np.ndarray, scale: float, work: np.ndarray) -> None:
    """A new wrench on the same grasp: w, the start and the force scale."""
    contacts = int(work[H_CONTACTS])
    _, w, _, _, _, _, _, st, _, _, _, _ = _views(work, contacts, int(work[H_COLS]))
    for r in range(6):
        w[r] = wrench[r]
        st[r] = start[r]
    work[H_SCALE] = scale


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _project_all(
    g: np.ndarray,
    mu: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    off: np.ndarray,
    lam: np.ndarray,
    u: np.ndarray,
    f: np.ndarray,
    state: np.ndarray,
) -> tuple[float, float]:
    """u = G^T lam, f = P_C(u) per contact; returns (||f||^2, sum of u.f - ||f||^2 / 2);
    state[3 i : 3 i + 3] = (piece, t, r) of contact i."""
    cols = g.shape[1]
    for j in range(cols):
        acc = 0.0
        for r in range(6):
            acc += g[r, j] * lam[r]
        u[j] = acc
    f2 = 0.0
    share = 0.0
    for i in range(mu.shape[0]):
        j0 = int(off[i])
        dim = int(off[i + 1]) - j0 - 1
        piece, t, rr = project_bounded(u, j0, dim, mu[i], lo[i], hi[i], f, j0)
        state[3 * i] = piece
        state[3 * i + 1] = t
        state[3 * i + 2] = rr
        for j in range(j0, j0 + dim + 1):
            f2 += f[j] * f[j]
            share += u[j] * f[j]
    return f2, share - 0.5 * f2


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def certificate(
    g: np.ndarray,
    w: np.ndarray,
    mu: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    off: np.ndarray,
    v: np.ndarray,
    u: np.ndarray,
) -> tuple[float, float]:
    """(N, D, M) of the module text for the direction v, M = |w.v| + sum |sigma_i| the size of N's
    terms (u: scratch of cols floats)."""
    cols = g.shape[1]
    for j in range(cols):
        acc = 0.0
        for r in range(6):
            acc += g[r, j] * v[r]
        u[j] = acc
    numerator = 0.0
    for r in range(6):
        numerator -= w[r] * v[r]
    size = abs(numerator)
    d2 = 0.0
    for i in range(mu.shape[0]):
        j0 = int(off[i])
        dim = int(off[i + 1]) - j0 - 1
        m = mu[i]
        r2 = 0.0
        for j in range(j0 + 1, j0 + dim + 1):
            r2 += u[j] * u[j]
        s = u[j0] + m * math.sqrt(r2)
        if hi[i] < math.inf or s <= 0.0:
            sigma = support(u, j0, dim, m, lo[i], hi[i])
            numerator -= sigma
            size += abs(sigma)
        else:  # ||P_K(u_i)|| = s / sqrt(1 + mu^2)
            d2 += s * s / (1.0 + m * m)
    return numerator, math.sqrt(d2), size


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _is_ray(numerator: float, denominator: float, size: float, v: np.ndarray, radius: float, scale: float) -> bool:
    v2 = 0.0
    for r in range(6):
        v2 += v[r] * v[r]
    return (
        numerator > REACH_FLOOR * math.sqrt(v2)
        and numerator > ROUNDING_FLOOR * size
        and numerator > radius * scale * denominator
    )


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def contact_solve(work: np.ndarray) -> int:
    """The solve phase from the build's start: the code back; steps, the residual and the gap in
    the header (H_REACH: 1 where a certificate's D was 0, a Farkas certificate), lam, f (and v)."""
    return _solve(work, work[:0], False)


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def contact_solve_warm(work: np.ndarray, warm: np.ndarray) -> int:
    """The same from ``warm``, a previous answer's lam (in the wrench's units)."""
    return _solve(work, warm, True)


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _solve(work: np.ndarray, warm: np.ndarray, from_warm: bool) -> int:
    contacts = int(work[H_CONTACTS])
    cols = int(work[H_COLS])
    g, w_given, mu, lo, hi, off, gram, start, lam, f, ray, scratch = _views(work, contacts, cols)
    source = warm if from_warm else start
    for r in range(6):
        lam[r] = source[r]
    code, steps, residual, gap, norm, farkas = contact_newton(
        g, gram, w_given, mu, lo, hi, off, work[H_TOL], int(work[H_MAX_STEPS]), work[H_RADIUS], work[H_SCALE],
        lam, f, ray, scratch,
    )  # fmt: skip
    work[H_STEPS] = steps
    work[H_RESIDUAL] = residual
    work[H_GAP] = gap
    work[H_NORM] = norm
    work[H_REACH] = farkas
    return code


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def contact_newton(
    g: np.ndarray,
    gram: np.ndarray,
    w_given: np.ndarray,
    mu: np.ndarray,
    lo_given: np.ndarray,
    hi_given: np.ndarray,
    off: np.ndarray,
    tol: float,
    max_steps: int,
    radius: float,
    force_scale: float,
    lam: np.ndarray,
    f: np.ndarray,
    ray: np.ndarray,
    scratch: np.ndarray,
) -> tuple[int, int, float, float, float, float]:
    """``cone_newton.dual_newton``'s method on the bounded cones (module text), from ``lam``.
    Returns (code, steps, ||G f + w|| / ||w||, gap / max(1, ||f||^2), ||w||, 1.0 for a Farkas
    certificate else 0.0); lam, f, ray in the wrench's units. The bounds are scaled with w inside
    (the problem is homogeneous in (w, lo, hi)): scratch holds them."""
    contacts = mu.shape[0]
    cols = g.shape[1]
    trial_f = scratch[0:cols]
    state = scratch[cols : cols + 3 * contacts]
    trial_state = scratch[cols + 3 * contacts : cols + 6 * contacts]
    at = cols + 6 * contacts
    h = scratch[at : at + 36].reshape((6, 6))
    at += 36
    w = scratch[at : at + 6]
    res = scratch[at + 6 : at + 12]
    d = scratch[at + 12 : at + 18]
    trial = scratch[at + 18 : at + 24]
    va = scratch[at + 24 : at + 30]
    q = scratch[at + 30 : at + 36]
    diag_inv = scratch[at + 36 : at + 42]
    row = scratch[at + 42 : at + 48]
    lo = scratch[at + 48 : at + 48 + contacts]
    hi = scratch[at + 48 + contacts : at + 48 + 2 * contacts]
    u = scratch[at + 48 + 2 * contacts : at + 48 + 2 * contacts + cols]
    norm_w = 0.0
    for r in range(6):
        norm_w += w_given[r] * w_given[r]
    norm_w = math.sqrt(norm_w)
    lo_max = 0.0
    for i in range(contacts):
        lo_max = max(lo_max, lo_given[i])
    if norm_w == 0.0 and lo_max == 0.0:  # f = 0 is the answer
        for j in range(cols):
            f[j] = 0.0
        for r in range(6):
            lam[r] = 0.0
        return NEWTON_OPTIMAL, 0, 0.0, 0.0, 0.0, 0.0
    unit = norm_w if norm_w > 0.0 else lo_max  # the problem's scale: w, lo, hi and f scale with it
    inv = 1.0 / unit
    for r in range(6):
        w[r] = w_given[r] * inv
        lam[r] *= inv
    for i in range(contacts):
        lo[i] = lo_given[i] * inv
        hi[i] = hi_given[i] * inv
    f2, share = _project_all(g, mu, lo, hi, off, lam, u, f, state)
    phi = share
    for r in range(6):
        phi += w[r] * lam[r]
    scale = max(1.0, force_scale * inv)
    code = NEWTON_GAVE_UP
    steps = 0
    reach = math.inf
    damping = REGULARIZATION
    last_rn = math.inf
    residual = 0.0
    gap = 0.0
    farkas = 0.0
    for step in range(max_steps + 1):
        steps = step
        rn = 0.0
        lr = 0.0
        for r in range(6):
            acc = w[r]
            for j in range(cols):
                acc += g[r, j] * f[j]
            res[r] = acc
            rn += acc * acc
            lr += lam[r] * acc
        rn = math.sqrt(rn)
        residual = rn
        gap = abs(lr) / max(1.0, f2)
        if not (rn <= 1e300 and abs(phi) <= 1e300):
            code = NEWTON_NUMERICAL
            break
        if rn <= 0.1 * tol and gap <= tol:
            code = NEWTON_OPTIMAL
            break
        stalled = rn > STALL * last_rn
        if stalled or step == max_steps:  # does lam itself prove that no f in C balances?
            numerator, denominator, size = certificate(g, w, mu, lo, hi, off, lam, u)
            if _is_ray(numerator, denominator, size, lam, radius, scale):
                for r in range(6):
                    ray[r] = lam[r]
                farkas = 1.0 if denominator == 0.0 else 0.0
                code = NEWTON_INFEASIBLE
                break
        if step == max_steps:
            break
        # H = sum_i G_i J_i G_i^T (bounded_cone's module text) + regularization, lower triangle
        for p in range(6):
            for c in range(p + 1):
                h[p, c] = 0.0
        for i in range(contacts):
            piece = int(state[3 * i])
            t = state[3 * i + 1]
            m = mu[i]
            z, w1, cc, _ = jacobian_weights(piece, t, state[3 * i + 2], m)
            j0 = int(off[i])
            j1 = int(off[i + 1])
            packed = 42 * i
            if piece in (INSIDE, CAP):
                for p in range(6):
                    for c in range(p + 1):
                        h[p, c] += z * gram[packed] + gram[packed + 21]
                        packed += 1
                continue
            # e = x / ||x||, ||x|| = mu t on the surface and a rim (t = 0: the apex, J = 0)
            if not t > 0.0:
                continue
            unit_e = 1.0 / (m * t)
            for p in range(6):
                acc = 0.0
                for j in range(j0 + 1, j1):
                    acc += g[p, j] * f[j]
                q[p] = acc * unit_e
                va[p] = g[p, j0] + m * q[p]
            for p in range(6):
                for c in range(p + 1):
                    h[p, c] += cc * (gram[packed + 21] - q[p] * q[c])
                    packed += 1
            if piece == SURFACE:
                for p in range(6):
                    for c in range(p + 1):
                        h[p, c] += w1 * va[p] * va[c]
        if stalled:
            damping *= DAMPING_CUT
        last_rn = rn
        delta = damping * min(REGULARIZATION_CAP, rn) + DELTA_FLOOR
        for p in range(6):
            h[p, p] += delta * (1.0 + h[p, p])
        for p in range(6):
            pivot = h[p, p]
            for c in range(p):
                row[c] = h[p, c] * diag_inv[c]
                pivot -= h[p, c] * row[c]
            if not pivot > 0.0:
                code = NEWTON_NUMERICAL
                break
            diag_inv[p] = 1.0 / pivot
            for r in range(p + 1, 6):
                acc = h[r, p]
                for c in range(p):
                    acc -= h[r, c] * row[c]
                h[r, p] = acc
        if code == NEWTON_NUMERICAL:
            break
        for p in range(6):
            acc = -res[p]
            for c in range(p):
                acc -= h[p, c] * diag_inv[c] * d[c]
            d[p] = acc
        for p in range(6):
            d[p] *= diag_inv[p]
        for p in range(5, -1, -1):
            acc = d[p]
            for c in range(p + 1, 6):
                acc -= h[c, p] * diag_inv[p] * d[c]
            d[p] = acc
        slope = 0.0
        step2 = 0.0
        for r in range(6):
            slope += res[r] * d[r]
            step2 += d[r] * d[r]
        first = min(1.0, reach / math.sqrt(step2)) if step2 > 0.0 else 1.0
        tt = first
        new_f2 = f2
        new_phi = phi
        for _ in range(LINE_SEARCH_HALVINGS):
            for r in range(6):
                trial[r] = lam[r] + tt * d[r]
            new_f2, new_share = _project_all(g, mu, lo, hi, off, trial, u, trial_f, trial_state)
            new_phi = new_share
            for r in range(6):
                new_phi += w[r] * trial[r]
            if new_phi <= phi + ARMIJO * tt * slope or -slope * tt <= 1e-13 * (abs(phi) + f2):
                break
            curvature = new_phi - phi - slope * tt
            shrink = -slope * tt / (2.0 * curvature) if curvature > 0.0 else 0.5
            tt *= min(0.5, max(0.1, shrink))
        reach = 4.0 * reach if tt == first else 2.0 * tt * math.sqrt(step2)
        lam2 = 0.0
        for r in range(6):
            lam2 += lam[r] * lam[r]
        if stalled and tt * tt * step2 > RAY_TEST_STEP**2 * lam2:  # a long step while stalling: a ray?
            numerator, denominator, size = certificate(g, w, mu, lo, hi, off, d, u)
            if _is_ray(numerator, denominator, size, d, radius, scale):
                for r in range(6):
                    ray[r] = d[r]
                farkas = 1.0 if denominator == 0.0 else 0.0
                code = NEWTON_INFEASIBLE
                steps = step + 1
                break
        for r in range(6):
            lam[r] = trial[r]
        for j in range(cols):
            f[j] = trial_f[j]
        for i in range(3 * contacts):
            state[i] = trial_state[i]
        f2 = new_f2
        phi = new_phi
    for r in range(6):
        lam[r] *= unit
        ray[r] *= unit
    for j in range(cols):
        f[j] *= unit
    return code, steps, residual, gap, unit, farkas
