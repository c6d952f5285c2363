"""The projection onto a second-order cone cut by normal-force bounds, in closed form, with what a
dual Newton method needs of it: the case (the piece of the boundary it lands on, which fixes the
generalized Jacobian), the dual function's share and the support function (for certificates).

    C = { (t, x) : ||x|| <= mu t,  lo <= t <= hi },   x in R^d,  0 <= lo <= hi <= inf

t is a contact's normal force, x its tangential force (d = 2, a point contact) or, for a
soft-finger contact, (ft1, ft2, s) with s = mu tn / mu_t (d = 3: in these scaled coordinates the
elliptic soft cone is this Lorentz cone and the objective's share is ||(t, x)||^2). lo = 0 and
hi = inf is the plain friction cone.

Derivation of the projection of u = (a, b), r = ||b||. C is invariant under rotations of x, and so
is the distance, so P_C(u) has x parallel to b: x = rho b / r (any unit direction when r = 0, where
rho = 0 below). That reduces the problem to projecting (a, r), r >= 0, onto the plane trapezoid
D = {(t, rho) : |rho| <= mu t, lo <= t <= hi}, whose upper half has three edges (the cone's
surface rho = mu t, the cap t = hi, the floor t = lo) and two vertices (the rim (hi, mu hi) and the
lower rim (lo, mu lo); the apex when lo = 0). A point projects onto a piece exactly when u - P(u)
lies in that piece's normal cone. With t* = (a + mu r) / (1 + mu^2), the foot of the perpendicular
on the line rho = mu t:
- r <= mu a (u in the cone): inside if lo <= a <= hi. If a > hi: the cap (hi, r) when r <= mu hi
  (the residual (a - hi, 0) is the cap's outward normal); else the rim, whose normal cone is spanned
  by (1, 0) and (-mu, 1): (a - hi, r - mu hi) = alpha (1, 0) + beta (-mu, 1) has beta = r - mu hi
  >= 0 and alpha = (1 + mu^2)(t* - hi) >= 0 (a > hi and r > mu hi give a + mu r > (1 + mu^2) hi).
  If a < lo: the floor (lo, r) (residual (a - lo, 0), the floor's outward normal; r <= mu a < mu lo).
- r > mu a (outside the cone): the surface (t*, mu t*) when lo <= t* <= hi (the residual is
  normal to the line; and such a point is not in the cap's region, which needs r <= mu hi < mu a).
  If t* > hi: the rim (alpha = (1 + mu^2)(t* - hi) > 0, beta = r - mu hi > 0 since r > mu a
  turns t* > hi into r (1 + mu^2) / mu > (1 + mu^2) hi). If t* < lo: the lower rim's normal cone is
  spanned by (-1, 0) and (-mu, 1), (a - lo, r - mu lo) = alpha (-1, 0) + beta (-mu, 1) with
  beta = r - mu lo and alpha = (1 + mu^2)(lo - t*) > 0: the lower rim when r >= mu lo, else the
  floor (lo, r) (residual (a - lo, 0) with a < r / mu < lo). With lo = 0 the lower rim is the apex
  0, reached exactly when a + mu r <= 0 (the polar cone), as without bounds.
The regions cover every (a, r >= 0) and the pieces' normal cones do not overlap but on their
shared rays, where both formulas agree: the projection is continuous, as it must be.

Generalized Jacobian, per piece (block [t; x], e = b / r, P_e = e e^T, Q_e = I - e e^T):
- inside: I;  the cap or the floor: 0 (+) I_d  (t fixed, x = b);
- the surface: v v^T / (1 + mu^2) + (mu t* / r) (0 (+) Q_e),  v = (1, mu e)  (t* moves with
  (a + mu e.b), and x = mu t* e turns with e, de = Q_e db / r);
- a rim (at t = hi or t = lo): (mu t / r) (0 (+) Q_e) (t fixed, ||x|| = mu t fixed, x turns);
  the apex: 0.
So G_i J G_i^T = z g g^T + w1 va va^T + c X X^T + (k - c) q q^T with g the normal column, X the
tangential columns, va = g + mu X e, q = X e, and (z, w1, c, k) per piece (:func:`jacobian_weights`).

The dual function's share of a contact: max_{f in C} (u.f - ||f||^2 / 2) = u.p - ||p||^2 / 2,
p = P_C(u) (the minimizer of ||f - u||^2 over C); on a cone u.p = ||p||^2, and it is the familiar
||P_K(u)||^2 / 2. Its gradient is p (the envelope theorem).

The support function sigma_C(u) = max_{f in C} u.f = max over t in [lo, hi] of t (a + mu r) (the
best x is mu t e): hi s when s = a + mu r > 0 (inf if hi is), else lo s."""

from __future__ import annotations

import math

import numpy as np

from .jit import interpreter, njit

interpreted = interpreter(globals())

INSIDE, SURFACE, CAP, RIM = 0, 1, 2, 3  # the pieces (a floor counts as a cap, the lower rim and the apex as a rim)


@njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def project_bounded(
    u: np.ndarray, at: int, dim: int, mu: float, lo: float, hi: float, out: np.ndarray, out_at: int
) -> tuple[int, float, float]:
    """out[out_at : out_at + dim + 1] = P_C(u[at : at + dim + 1]) (module text: t first, then x of
    length ``dim``). Returns (piece, t, r): the projection's normal force and ||x_in||, what
    :func:`jacobian_weights` needs. ``hi`` may be inf; 0 <= lo <= hi."""
    a = u[at]
    r2 = 0.0
    for e in range(1, dim + 1):
        r2 += u[at + e] * u[at + e]
    r = math.sqrt(r2)
    if r <= mu * a:  # inside the cone
        if a > hi:
            if r <= mu * hi:
                piece, t, rho = CAP, hi, r
            else:
                piece, t, rho = RIM, hi, mu * hi
        elif a < lo:
            piece, t, rho = CAP, lo, r
        else:
            piece, t, rho = INSIDE, a, r
    else:
        foot = (a + mu * r) / (1.0 + mu * mu)
        if foot > hi:
            piece, t, rho = RIM, hi, mu * hi
        elif foot >= lo:
            piece, t, rho = SURFACE, foot, mu * foot
        elif r <= mu * lo:
            piece, t, rho = CAP, lo, r
        else:
            piece, t, rho = RIM, lo, mu * lo
    out[out_at] = t
    ratio = rho / r if r > 0.0 else 0.0  # r = 0: rho = 0 in every piece reached (x = 0)
    for e in range(1, dim + 1):
        out[out_at + e] = ratio * u[at + e]
    return piece, t, r


@njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def jacobian_weights(piece: int, t: float, r: float, mu: float) -> tuple[float, float, float, float]:
    """(z, w1, c, k) of the piece's Jacobian (module text): J = z e_t e_t^T + w1 v v^T
    + c (0 (+) Q_e) + k (0 (+) P_e)."""
    if piece == INSIDE:
        return 1.0, 0.0, 1.0, 1.0
    if piece == CAP:
        return 0.0, 0.0, 1.0, 1.0
    # the surface and a rim turn x with e: mu t / r, in (0, 1] (the apex, t = 0, gives 0)
    c = mu * t / r if r > 0.0 and t > 0.0 else 0.0
    if piece == SURFACE:
        return 0.0, 1.0 / (1.0 + mu * mu), c, 0.0
    return 0.0, 0.0, c, 0.0


@njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def support(u: np.ndarray, at: int, dim: int, mu: float, lo: float, hi: float) -> float:
    """sigma_C(u) = max_{f in C} u.f (module text): inf where hi is and a + mu r > 0."""
    r2 = 0.0
    for e in range(1, dim + 1):
        r2 += u[at + e] * u[at + e]
    s = u[at] + mu * math.sqrt(r2)
    if s > 0.0:
        return hi * s if hi < math.inf else math.inf
    return lo * s


def project_numpy(u: np.ndarray, mu: float, lo: float = 0.0, hi: float = math.inf) -> tuple[np.ndarray, int]:
    """P_C(u) and its piece, for one contact (plain Python: tests and drivers' checks)."""
    u = np.ascontiguousarray(u, dtype=np.float64)
    out = np.empty_like(u)
    piece, _, _ = interpreted(project_bounded)(u, 0, u.shape[0] - 1, float(mu), float(lo), float(hi), out, 0)
    return out, piece


def jacobian_numpy(u: np.ndarray, mu: float, lo: float = 0.0, hi: float = math.inf) -> np.ndarray:
    """The generalized Jacobian of P_C at u as a matrix (module text), for tests."""
    u = np.ascontiguousarray(u, dtype=np.float64)
    dim = u.shape[0] - 1
    out = np.empty_like(u)
    piece, t, r = interpreted(project_bounded)(u, 0, dim, float(mu), float(lo), float(hi), out, 0)
    z, w1, c, k = interpreted(jacobian_weights)(piece, t, r, float(mu))
    e = u[1:] / r if r > 0.0 else np.zeros(dim)
    jac = np.zeros((dim + 1, dim + 1))
    jac[0, 0] = z
    v = np.concatenate([[1.0], mu * e])
    jac += w1 * np.outer(v, v)
    jac[1:, 1:] += c * (np.eye(dim) - np.outer(e, e)) + k * np.outer(e, e)
    return jac


__all__ = [
    "CAP",
    "INSIDE",
    "RIM",
    "SURFACE",
    "jacobian_numpy",
    "jacobian_weights",
    "project_bounded",
    "project_numpy",
    "support",
]
