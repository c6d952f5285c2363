"""Compiled kernels of ``dual-exact-newton``: a semismooth Newton method on the exact-cone
problem's dual in the wrench's six multipliers (numba, ``cache=True``; plain Python without it).

    min 1/2 ||f||^2   s.t.   G f = -w,   f in K   (K: the friction cones, mu_i fn_i >= ||ft_i||)

Its Lagrange dual over the equalities alone is unconstrained and has six variables whatever n is:

    min_lam  phi(lam) = 1/2 ||P_K(G^T lam)||^2 + w.lam,     grad phi = G f + w,  f = P_K(G^T lam)

(Moreau: the gradient of 1/2 ||P_K(u)||^2 is P_K(u)). phi is convex with a Lipschitz gradient,
piecewise smooth; its generalized Hessian is G J G^T with J block diagonal, J_i the Jacobian of
the projection onto cone i: I inside the cone, 0 in its polar cone, between them a a^T + c b b^T
(a the unit ray through the projection, b the circle's tangent, c = mu t / ||ft input|| in (0, 1)).
So a Newton step costs two rank-one updates per sliding contact and one 6 x 6 L D L^T
factorization (no square roots: at n = 4 a Cholesky's six made the step a fifth slower); a
backtracking (Armijo) line search on phi with quadratic interpolation globalizes it, its first
trial bounded by a remembered reach (a contact that carries no force leaves G J G^T nearly
singular, and the full step then overshoots by orders of magnitude, step after step). At the answer f lies on
the cones by construction (a projection) and G f + w is the gradient, driven to round-off.

The stopping test (in units of the wrench, ||w|| = 1 inside the kernel: the problem is
homogeneous): ||G f + w|| <= tol / 10 and the duality gap lam.(G f + w) = 1/2 ||f||^2 - (-phi)
within tol max(1, ||f||^2). Infeasibility is a certificate, not a cap: for any v, every f in K
with G f = -w has ||f|| >= -v.w / ||P_K(G^T v)|| (since v.G f = -v.w and (G^T v).f <= P_K(G^T v).f);
v = lam, or v = a step longer than a quarter of lam while ||G f + w|| stalls (the dual runs away
along a ray: there the regularization is cut a hundredfold a step, so the runaway speeds up rather
than creeping at the regularized step's length), and a radius
beyond ``radius`` times the force scale (max(1, ||f_p||), f_p the least-norm balancing force)
answers ``NEWTON_INFEASIBLE`` with v kept for the driver's check. ``NEWTON_GAVE_UP`` after
``max_steps`` steps, ``NEWTON_NUMERICAL`` at a failed factorization or a non-finite phi: the
driver falls back to the interior point (near-infeasible grasps, whose dual is far out, need it).

Every kernel here works in the caller's buffer and allocates nothing (``_nrt=False``, as
``cone_kernels``)."""

from __future__ import annotations

import math

import numpy as np

from .codes import NEWTON_GAVE_UP, NEWTON_INFEASIBLE, NEWTON_NUMERICAL, NEWTON_OPTIMAL
from .jit import interpreter, njit

interpreted = interpreter(globals())

# Reassociation, fused multiply-adds, reciprocals for divisions and no signed zeros (1.5% on the
# batch at n = 4); IEEE NaN/inf semantics kept (the driver tests finiteness).
FAST = {"reassoc", "contract", "arcp", "nsz"}
# The buffer: a header, then G (6 x 3n), w, mu, G's blocks (``grams``), and the outputs lam, f and
# the certificate's v.
HEADER = 9
H_CONTACTS, H_TOL, H_MAX_STEPS, H_RADIUS, H_STEPS, H_RESIDUAL, H_GAP, H_NORM, H_SCALE = range(HEADER)
# Levenberg-Marquardt regularization of the Newton matrix: G J G^T is singular where contacts
# carry no force (J = 0) or too few constrain the wrench; delta (1 + H_pp) on its diagonal, with
# delta = damping min(REGULARIZATION_CAP, ||G f + w||) + DELTA_FLOOR, vanishes at the answer
# (superlinear convergence kept). damping starts at REGULARIZATION and is cut by DAMPING_CUT at
# every step whose residual did not fall below STALL times the last one's. Measured on 60 sphere
# grasps per n = 3, 4, 5, 8: the median steps are the same from 1e-4 to 1e-2; on 10 000 sphere
# grasps at n = 4 the cut took the grasps handed to the interior point (infeasible ones whose
# dual crept out) from 3.1% to 1.3%.
REGULARIZATION = 1e-4
REGULARIZATION_CAP = 1e-3
DELTA_FLOOR = 1e-12
STALL = 0.9
DAMPING_CUT = 1e-2
# A step longer than this times ||lam|| while the residual stalls is tested as a Farkas ray.
RAY_TEST_STEP = 0.25
ARMIJO = 1e-4
LINE_SEARCH_HALVINGS = 30


def outputs_offset(contacts: int) -> int:
    """Where the outputs start (plain Python, for the driver): lam (6), f (3n), the certificate's v (6),
    after the header, G, w, mu, G's blocks and the cold start."""
    return HEADER + 18 * contacts + 6 + contacts + 21 * contacts + 6


def newton_work_size(contacts: int) -> int:
    """Floats in a buffer for n contacts: the header, the data, the outputs and the scratch."""
    k = 3 * contacts
    data = 6 * k + 6 + contacts + 21 * contacts + 6
    outputs = 6 + k + 6
    scratch = k + 3 * contacts + 36 + 8 * 6
    return HEADER + data + outputs + scratch


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _views(work: np.ndarray, contacts: int) -> tuple:
    k = 3 * contacts
    at = HEADER
    g = work[at : at + 6 * k].reshape((6, k))
    at += 6 * k
    w = work[at : at + 6]
    at += 6
    mu = work[at : at + contacts]
    at += contacts
    gram = work[at : at + 21 * contacts]
    at += 21 * contacts
    start = work[at : at + 6]
    at += 6
    lam = work[at : at + 6]
    at += 6
    f = work[at : at + k]
    at += k
    ray = work[at : at + 6]
    at += 6
    return g, w, mu, gram, start, lam, f, ray, work[at:]


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def newton_setup(
    grasp: np.ndarray,
    wrench: np.ndarray,
    mu: np.ndarray,
    pinv: np.ndarray,
    particular: np.ndarray,
    tol: float,
    max_steps: int,
    radius: float,
    work: np.ndarray,
) -> None:
    """The build phase: G, mu and the settings copied into ``work`` (``newton_work_size(n)`` long),
    G's blocks formed (:func:`grams`) and the wrench's part written (:func:`newton_set_wrench`)."""
    contacts = mu.shape[0]
    work[H_CONTACTS] = contacts
    work[H_TOL] = tol
    work[H_MAX_STEPS] = max_steps
    work[H_RADIUS] = radius
    g, _, mu_copy, gram, _, _, _, _, _ = _views(work, contacts)
    for r in range(6):
        for j in range(3 * contacts):
            g[r, j] = grasp[r, j]
    for i in range(contacts):
        mu_copy[i] = mu[i]
    grams(g, gram)
    newton_set_wrench(wrench, pinv, particular, work)


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def newton_set_wrench(wrench: np.ndarray, pinv: np.ndarray, particular: np.ndarray, work: np.ndarray) -> None:
    """What depends on the wrench (a build, or a trajectory step of the same grasp): w; the cold
    start lam_p = pinv(G)^T f_p, the dual of the least-norm balancing force f_p (G^T lam_p = f_p,
    where the first Newton step from 0 would arrive); and the certificate's force scale
    max(||w||, ||f_p||), the driver's too."""
    contacts = int(work[H_CONTACTS])
    _, w, _, _, start, _, _, _, _ = _views(work, contacts)
    w2 = 0.0
    fp2 = 0.0
    for r in range(6):
        w[r] = wrench[r]
        w2 += wrench[r] * wrench[r]
        acc = 0.0
        for j in range(3 * contacts):
            acc += pinv[j, r] * particular[j]
        start[r] = acc
    for j in range(3 * contacts):
        fp2 += particular[j] * particular[j]
    work[H_SCALE] = math.sqrt(max(w2, fp2))


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def grams(g: np.ndarray, gram: np.ndarray) -> None:
    """G_i G_i^T per contact (the Newton matrix's block of a contact inside its cone), packed lower
    triangles, 21 floats a contact: it depends on the grasp alone, so it is part of the build."""
    packed = 0
    for i in range(g.shape[1] // 3):
        j = 3 * i
        for p in range(6):
            for q in range(p + 1):
                gram[packed] = g[p, j] * g[q, j] + g[p, j + 1] * g[q, j + 1] + g[p, j + 2] * g[q, j + 2]
                packed += 1


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def newton_solve(work: np.ndarray) -> int:
    """The solve phase, cold (from the build's start): the code back; steps, the residual and the gap in the
    header, lam, f (and for a certificate v) in the buffer."""
    return _solve(work, work[:0], False)


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def newton_solve_warm(work: np.ndarray, warm: np.ndarray) -> int:
    """The same from ``warm``, a previous answer's lam (in the wrench's units)."""
    return _solve(work, warm, True)


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _solve(work: np.ndarray, warm: np.ndarray, from_warm: bool) -> int:
    contacts = int(work[H_CONTACTS])
    g, w, mu, gram, start, lam, f, ray, scratch = _views(work, contacts)
    source = warm if from_warm else start
    for r in range(6):
        lam[r] = source[r]
    code, steps, residual, gap, norm = dual_newton(
        g, gram, w, mu, work[H_TOL], int(work[H_MAX_STEPS]), work[H_RADIUS], work[H_SCALE], lam, f, ray, scratch
    )
    work[H_STEPS] = steps
    work[H_RESIDUAL] = residual
    work[H_GAP] = gap
    work[H_NORM] = norm
    return code


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _contact_input(g: np.ndarray, v: np.ndarray, j: int) -> tuple[float, float, float]:
    """(G^T v) at columns j, j + 1, j + 2: one contact's force before its projection."""
    a = 0.0
    b1 = 0.0
    b2 = 0.0
    for r in range(6):
        a += g[r, j] * v[r]
        b1 += g[r, j + 1] * v[r]
        b2 += g[r, j + 2] * v[r]
    return a, b1, b2


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _project(
    g: np.ndarray, mu: np.ndarray, share: np.ndarray, lam: np.ndarray, f: np.ndarray, state: np.ndarray
) -> float:
    """f = P_K(G^T lam) per contact, and ||f||^2; state[i] = 0 (in the polar cone: f_i = 0),
    1 (inside: f_i = u_i) or -c (projected onto the boundary, c in (0, 1) as in the module text:
    negative, so that a tiny c, of a tiny mu, stays apart from the other two states);
    share[i] = 1 / (1 + mu_i^2)."""
    total = 0.0
    for i in range(mu.shape[0]):
        j = 3 * i
        a, b1, b2 = _contact_input(g, lam, j)
        m = mu[i]
        radial = math.sqrt(b1 * b1 + b2 * b2)
        if radial <= m * a:
            f[j] = a
            f[j + 1] = b1
            f[j + 2] = b2
            state[i] = 1.0
        elif m * radial <= -a:
            f[j] = 0.0
            f[j + 1] = 0.0
            f[j + 2] = 0.0
            state[i] = 0.0
        else:
            t = (a + m * radial) * share[i]
            ratio = m * t / radial
            f[j] = t
            f[j + 1] = ratio * b1
            f[j + 2] = ratio * b2
            state[i] = -max(ratio, 1e-300)
        total += f[j] * f[j] + f[j + 1] * f[j + 1] + f[j + 2] * f[j + 2]
    return total


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def _cone_norm(g: np.ndarray, mu: np.ndarray, v: np.ndarray) -> float:
    """||P_K(G^T v)||, stored nowhere."""
    total = 0.0
    for i in range(mu.shape[0]):
        j = 3 * i
        a, b1, b2 = _contact_input(g, v, j)
        m = mu[i]
        radial = math.sqrt(b1 * b1 + b2 * b2)
        if radial <= m * a:
            total += a * a + b1 * b1 + b2 * b2
        elif m * radial > -a:
            t = (a + m * radial) / (1.0 + m * m)
            total += t * t * (1.0 + m * m)
    return math.sqrt(total)


@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", _nrt=False)
def dual_newton(
    g: np.ndarray,
    gram: np.ndarray,
    w_given: np.ndarray,
    mu: np.ndarray,
    tol: float,
    max_steps: int,
    radius: float,
    force_scale: float,
    lam: np.ndarray,
    f: np.ndarray,
    ray: np.ndarray,
    scratch: np.ndarray,
) -> tuple[int, int, float, float, float]:
    """The method (module text) from ``lam`` (in the wrench's units; zeros for a cold start).
    Returns (code, steps, ||G f + w|| / ||w||, the gap / max(1, ||f||^2), ||w||), with lam and f
    (and ray, for ``NEWTON_INFEASIBLE``) written in the wrench's units. Allocates nothing:
    ``gram`` is :func:`grams` of G; ``scratch`` has at least 6 n + 84 floats. ``force_scale``:
    the certificate's force scale max(||w||, ||f_p||) in the wrench's units, or 0 for a start from
    lam = 0 (the batch), whose first, least-squares step finds ||f_p||."""
    contacts = mu.shape[0]
    k = 3 * contacts
    trial_f = scratch[0:k]
    state = scratch[k : k + contacts]
    trial_state = scratch[k + contacts : k + 2 * contacts]
    at = k + 2 * contacts
    h = scratch[at : at + 36].reshape((6, 6))
    at += 36
    w = scratch[at : at + 6]
    res = scratch[at + 6 : at + 12]
    d = scratch[at + 12 : at + 18]
    trial = scratch[at + 18 : at + 24]
    va = scratch[at + 24 : at + 30]
    vb = scratch[at + 30 : at + 36]
    diag_inv = scratch[at + 36 : at + 42]
    row = scratch[at + 42 : at + 48]
    share = scratch[at + 48 : at + 48 + contacts]
    # The problem is homogeneous (f(s w) = s f(w), lam likewise): solve it at ||w|| = 1.
    norm_w = 0.0
    for r in range(6):
        norm_w += w_given[r] * w_given[r]
    norm_w = math.sqrt(norm_w)
    if norm_w == 0.0:  # f = 0 is the answer
        for j in range(k):
            f[j] = 0.0
        for r in range(6):
            lam[r] = 0.0
        return NEWTON_OPTIMAL, 0, 0.0, 0.0, 0.0
    inv_w = 1.0 / norm_w
    zero_start = True
    for r in range(6):
        w[r] = w_given[r] * inv_w
        lam[r] *= inv_w
        if lam[r] != 0.0:
            zero_start = False
    for i in range(contacts):
        share[i] = 1.0 / (1.0 + mu[i] * mu[i])
    if zero_start:  # P_K(0) = 0, every contact at the apex counted as inside: no projection to compute
        for j in range(k):
            f[j] = 0.0
        for i in range(contacts):
            state[i] = 1.0
        f2 = 0.0
    else:
        f2 = _project(g, mu, share, lam, f, state)
    phi = 0.5 * f2
    for r in range(6):
        phi += w[r] * lam[r]
    # the certificate's force scale, max(1, ||f_p||) at ||w|| = 1: the driver's (force_scale, in the
    # wrench's units) or, without it (a start from 0: the batch), the first step's f_p
    scale = max(1.0, force_scale * inv_w)
    scale_from_first_step = not force_scale > 0.0
    code = NEWTON_GAVE_UP
    steps = 0
    reach = math.inf  # the longest first trial of the line search (in lam)
    damping = REGULARIZATION
    last_rn = math.inf
    residual = 0.0
    gap = 0.0
    for step in range(max_steps + 1):
        steps = step
        # the gradient G f + w, the stopping test and the certificate at lam
        rn = 0.0
        lr = 0.0
        lw = 0.0
        for r in range(6):
            acc = w[r]
            for j in range(k):
                acc += g[r, j] * f[j]
            res[r] = acc
            rn += acc * acc
            lr += lam[r] * acc
            lw += lam[r] * w[r]
        rn = math.sqrt(rn)
        residual = rn
        gap = abs(lr) / max(1.0, f2)
        if not (rn <= 1e300 and abs(phi) <= 1e300):
            code = NEWTON_NUMERICAL
            break
        if rn <= 0.1 * tol and gap <= tol:
            code = NEWTON_OPTIMAL
            break
        if lw < 0.0 and -lw > radius * scale * math.sqrt(f2):
            for r in range(6):
                ray[r] = lam[r]
            code = NEWTON_INFEASIBLE
            break
        if step == max_steps:
            break
        # the Newton matrix H = sum_i G_i J_i G_i^T + regularization, lower triangle
        for p in range(6):
            for q in range(p + 1):
                h[p, q] = 0.0
        for i in range(contacts):
            s_i = state[i]
            j = 3 * i
            if s_i == 1.0:
                packed = 21 * i
                for p in range(6):
                    for q in range(p + 1):
                        h[p, q] += gram[packed]
                        packed += 1
            elif s_i < 0.0:
                m = mu[i]
                unit = 1.0 / (m * f[j])  # e = ft / ||ft||, and ||ft|| = mu fn on the boundary
                e1 = f[j + 1] * unit
                e2 = f[j + 2] * unit
                c = -s_i
                ray_weight = share[i]
                for p in range(6):
                    va[p] = g[p, j] + m * (g[p, j + 1] * e1 + g[p, j + 2] * e2)
                    vb[p] = g[p, j + 2] * e1 - g[p, j + 1] * e2
                for p in range(6):
                    for q in range(p + 1):
                        h[p, q] += ray_weight * va[p] * va[q] + c * vb[p] * vb[q]
        stalled = rn > STALL * last_rn
        if stalled:
            damping *= DAMPING_CUT
        last_rn = rn
        delta = damping * min(REGULARIZATION_CAP, rn) + DELTA_FLOOR
        for p in range(6):
            h[p, p] += delta * (1.0 + h[p, p])
        # H = L D L^T in place, no square roots: h[q, p] = L_qp D_p below the diagonal, diag_inv
        # the 1 / D_p; then L D L^T d = -(G f + w)
        for p in range(6):
            pivot = h[p, p]
            for c in range(p):
                row[c] = h[p, c] * diag_inv[c]  # L_pc
                pivot -= h[p, c] * row[c]
            if not pivot > 0.0:
                code = NEWTON_NUMERICAL
                break
            diag_inv[p] = 1.0 / pivot
            for q in range(p + 1, 6):
                t = h[q, p]
                for c in range(p):
                    t -= h[q, c] * row[c]
                h[q, p] = t
        if code == NEWTON_NUMERICAL:
            break
        for p in range(6):
            t = -res[p]
            for c in range(p):
                t -= h[p, c] * diag_inv[c] * d[c]
            d[p] = t
        for p in range(6):
            d[p] *= diag_inv[p]
        for p in range(5, -1, -1):
            t = d[p]
            for c in range(p + 1, 6):
                t -= h[c, p] * diag_inv[p] * d[c]
            d[p] = t
        slope = 0.0
        for r in range(6):
            slope += res[r] * d[r]
        # Armijo backtracking on phi; a decrease below phi's rounding (eps |phi|) cannot be seen,
        # and there the full step is taken (the residual, not phi, then measures progress)
        step2 = 0.0
        for r in range(6):
            step2 += d[r] * d[r]
        first = min(1.0, reach / math.sqrt(step2)) if step2 > 0.0 else 1.0
        t = first
        new_f2 = f2
        new_phi = phi
        for _ in range(LINE_SEARCH_HALVINGS):
            for r in range(6):
                trial[r] = lam[r] + t * d[r]
            new_f2 = _project(g, mu, share, trial, trial_f, trial_state)
            new_phi = 0.5 * new_f2
            for r in range(6):
                new_phi += w[r] * trial[r]
            if new_phi <= phi + ARMIJO * t * slope or -slope * t <= 1e-13 * (abs(phi) + f2):
                break
            # the minimizer of the quadratic through phi, its slope and the trial, kept within
            # [t / 10, t / 2]: one or two trials where halving took up to eight
            curvature = new_phi - phi - slope * t
            shrink = -slope * t / (2.0 * curvature) if curvature > 0.0 else 0.5
            t *= min(0.5, max(0.1, shrink))
        # the reach: a step that had to be cut back bounds the next first trial (twice its length);
        # one taken whole lets the next go four times as far
        reach = 4.0 * reach if t == first else 2.0 * t * math.sqrt(step2)
        lam2 = 0.0
        for r in range(6):
            lam2 += lam[r] * lam[r]
        if scale_from_first_step and step == 0:
            # from lam = 0 the first step is the least-squares one: G^T d = f_p, the least-norm
            # balancing force, whose size is the force scale of the certificate; there
            # H = G G^T (every contact at the apex counts as inside), so ||G^T d||^2 = d.H d = -w.d,
            # the slope, up to the regularization's 1e-7
            scale = max(1.0, t * math.sqrt(max(-slope, 0.0)))
        elif stalled and t * t * step2 > RAY_TEST_STEP**2 * lam2:
            # a long step while the residual stalls: is it a ray?
            dw = 0.0
            for r in range(6):
                dw += d[r] * w[r]
            if dw < 0.0 and -dw > radius * scale * _cone_norm(g, mu, d):
                for r in range(6):
                    ray[r] = d[r]
                code = NEWTON_INFEASIBLE
                steps = step + 1
                break
        for r in range(6):
            lam[r] = trial[r]
        for j in range(k):
            f[j] = trial_f[j]
        for i in range(contacts):
            state[i] = trial_state[i]
        f2 = new_f2
        phi = new_phi
    # back to the wrench's units
    for r in range(6):
        lam[r] *= norm_w
        ray[r] *= norm_w
    for j in range(k):
        f[j] *= norm_w
    return code, steps, residual, gap, norm_w
