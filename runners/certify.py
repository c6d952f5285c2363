"""The runner's own bounds on an optimum: what certifies a reference (or an answer) without trusting
the solver that produced it.

Least norm, on either cone. For ``min 1/2 ||f||^2 s.t. G f + w = 0, f in K`` (K the product of the
contacts' cones: Lorentz cones ``||ft|| <= mu fn`` or m-face pyramids ``A f <= 0``) every lam in R^6
gives a lower bound (the Lagrange dual over the six equalities; by Moreau's decomposition
``inf_{f in K} 1/2 ||f||^2 - v.f = -1/2 ||P_K(v)||^2``)::

    d(lam) = -1/2 ||P_K(G^T lam)||^2 - lam.w  <=  1/2 ||f*||^2

Any lam is valid whoever computed it, so an answer f that passes the feasibility check is optimal
within ``(||f|| - sqrt(2 d)) / ||f||`` once some lam brings the bound up to it. The runner recovers
lam from the answer itself: at the optimum ``G^T lam - f`` lies in K's normal cone at f, which is
linear in lam and one coefficient per active face (a contact inside its cone: ``G_i^T lam = f_i``;
on a Lorentz boundary: ``+ c (-mu, u)``, u the tangential direction; on pyramid faces: ``+ A_act^T c``;
a contact at zero: no equation). That least-squares estimate is exact where the active set is read
right; BFGS on the smooth concave dual polishes it where it is not.

LP objectives, pyramid. ``min c.f`` (the sum or the largest of the normal forces) is solved by
scipy's HiGHS, and its optimum trusted only with a dual vector that the runner checks itself: dual
feasibility and the primal-dual gap, both recomputed here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import optimize

# Active-set readings tried for the least-squares multipliers: a face counts as active where the
# answer is within this fraction of the contact's force of it.
ACTIVE_THRESHOLDS = (1e-10, 1e-7, 1e-4)
POLISH_ITERATIONS = 200


def face_blocks(face_matrix: np.ndarray, n: int, dims: Any = None) -> list[np.ndarray]:
    """Each contact's face block of the block-diagonal F: m x 3 (``dims`` None), else the rows
    whose entries fall in contact i's columns (m x 3 for a point contact, 2m x 4 for a soft one)."""
    if dims is None:
        m = face_matrix.shape[0] // n if n else 0
        return [face_matrix[i * m : (i + 1) * m, 3 * i : 3 * i + 3] for i in range(n)]
    out, row = [], 0
    offsets = _offsets(dims)
    for i in range(n):
        a, b = offsets[i], offsets[i + 1]
        end = row
        while end < face_matrix.shape[0] and np.any(face_matrix[end, a:b]) and not np.any(face_matrix[end, b:]):
            end += 1
        out.append(face_matrix[row:end, a:b])
        row = end
    return out


def _offsets(dims: Any) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(np.asarray(dims, dtype=int))])


def _parts(v: np.ndarray, dims: Any) -> list[np.ndarray]:
    """``v`` cut into per-contact pieces: 3 entries each (``dims`` None) or ``dims[i]``."""
    if dims is None:
        return list(np.asarray(v).reshape(-1, 3))
    o = _offsets(dims)
    return [v[o[i] : o[i + 1]] for i in range(len(o) - 1)]


def _uniform(dims: Any) -> bool:
    return dims is None or all(int(d) == 3 for d in dims)


def project(v: np.ndarray, mu: np.ndarray, blocks: list[np.ndarray] | None, dims: Any = None) -> np.ndarray:
    """P_K(v) contact by contact: the Lorentz cones of ``mu`` (``blocks`` None) or the pyramids
    ``A_i x <= 0`` of ``blocks`` (P_K(v) = v - A^T y, y the nonnegative least squares of A^T y = v:
    Moreau, with K's polar the cone of A's rows). ``dims``: each contact's dimension (3, or 4 for a
    soft contact in the scaled variables, where its cone is ``||x[1:4]|| <= mu x[0]``); None: all 3."""
    if not _uniform(dims):
        v = np.asarray(v, dtype=float)
        pieces = []
        for i, x in enumerate(_parts(v, dims)):
            if blocks is None:
                pieces.append(_lorentz(x, float(mu[i])))
            else:
                pieces.append(_polyhedral(blocks[i], x))
        return np.concatenate(pieces) if pieces else np.zeros(0)
    per = np.asarray(v, dtype=float).reshape(-1, 3)
    out = np.empty_like(per)
    if blocks is None:
        fn, t = per[:, 0], np.linalg.norm(per[:, 1:], axis=1)
        inside = t <= mu * fn
        polar = mu * t <= -fn
        scale = (fn + mu * t) / (1.0 + mu * mu)
        with np.errstate(invalid="ignore", divide="ignore"):
            direction = np.where(t[:, None] > 0, per[:, 1:] / np.where(t > 0, t, 1.0)[:, None], 0.0)
        out[:, 0] = scale
        out[:, 1:] = (scale * mu)[:, None] * direction
        out[inside] = per[inside]
        out[polar & ~inside] = 0.0
        return out.reshape(-1)
    for i, (a, x) in enumerate(zip(blocks, per, strict=True)):
        out[i] = _polyhedral(a, x)
    return out.reshape(-1)


def _lorentz(x: np.ndarray, mu: float) -> np.ndarray:
    """The projection of one vector onto ``||x[1:]|| <= mu x[0]`` (any dimension)."""
    fn, t = float(x[0]), float(np.linalg.norm(x[1:]))
    if t <= mu * fn:
        return np.array(x, dtype=float)
    if mu * t <= -fn:
        return np.zeros_like(x, dtype=float)
    scale = (fn + mu * t) / (1.0 + mu * mu)
    out = np.empty_like(x, dtype=float)
    out[0] = scale
    out[1:] = scale * mu * x[1:] / t
    return out


def _polyhedral(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    if np.all(a @ x <= 0.0):
        return np.array(x, dtype=float)
    y, _ = optimize.nnls(a.T, x)
    return x - a.T @ y


def distances(forces: np.ndarray, mu: np.ndarray, blocks: list[np.ndarray] | None, dims: Any = None) -> np.ndarray:
    """Each contact's Euclidean distance to its cone (a pulling contact is as far as its force is
    long, whatever mu)."""
    f = np.asarray(forces, dtype=float)
    diff = f - project(f, mu, blocks, dims)
    if _uniform(dims):
        return np.linalg.norm(diff.reshape(-1, 3), axis=1)
    return np.array([np.linalg.norm(d) for d in _parts(diff, dims)])


@dataclass(frozen=True, eq=False)
class Limits:
    """Linear limits ``L x <= u`` (normal bounds, torque rows) in the same variables as G."""

    matrix: np.ndarray
    upper: np.ndarray

    @classmethod
    def of(cls, matrix: np.ndarray | None, upper: np.ndarray | None) -> Limits | None:
        if matrix is None or upper is None or np.asarray(matrix).shape[0] == 0:
            return None
        return cls(np.asarray(matrix, dtype=float), np.asarray(upper, dtype=float))


def dual_value(
    lam: np.ndarray,
    g: np.ndarray,
    w: np.ndarray,
    mu: np.ndarray,
    blocks: list[np.ndarray] | None,
    dims: Any = None,
    limits: Limits | None = None,
    nu: np.ndarray | None = None,
) -> float:
    """d(lam, nu) = -1/2 ||P_K(G^T lam - L^T nu)||^2 - lam.w - nu.u: a lower bound on 1/2 ||f*||^2
    for every lam and every nu >= 0 (the Lagrange dual with the limits ``L x <= u`` dualized too;
    nu = 0 is the bound of the problem without limits, still valid: limits only raise the optimum)."""
    v = g.T @ lam
    extra = 0.0
    if limits is not None and nu is not None:
        nu = np.maximum(nu, 0.0)
        v = v - limits.matrix.T @ nu
        extra = float(nu @ limits.upper)
    p = project(v, mu, blocks, dims)
    return float(-0.5 * p @ p - lam @ w - extra)


def _least_squares_multipliers(
    forces: np.ndarray,
    g: np.ndarray,
    mu: np.ndarray,
    blocks: list[np.ndarray] | None,
    threshold: float,
    dims: Any = None,
    limits: Limits | None = None,
) -> tuple[np.ndarray, np.ndarray | None] | None:
    """(lam, nu) (with the active faces' normal-cone coefficients) from the KKT system read off
    ``forces``: ``G_i^T lam - (L^T nu)_i - c n_i = f_i`` for each contact away from zero, n_i its
    active faces' normals, nu on the limit rows within ``threshold`` of their bound."""
    parts = _parts(forces, dims)
    offsets = _offsets([len(p) for p in parts])
    size = float(np.linalg.norm(forces))
    active = np.zeros(0, dtype=int)
    if limits is not None:
        slack = limits.upper - limits.matrix @ forces
        scale = np.maximum(np.linalg.norm(limits.matrix, axis=1) * max(size, 1e-300), 1e-300)
        active = np.flatnonzero(slack <= threshold * scale + 1e-12 * np.abs(limits.upper))
    rows = []
    for i, fi in enumerate(parts):
        length = float(np.linalg.norm(fi))
        if length <= threshold * size:
            continue  # at zero: G_i^T lam is anywhere in the polar cone, no equation
        normals: list[np.ndarray] = []
        if blocks is None:
            t = float(np.linalg.norm(fi[1:]))
            if t >= mu[i] * fi[0] - threshold * length * (1.0 + mu[i]):
                d = len(fi)
                normals.append(np.array([-mu[i], *(fi[1:] / t)]) if t > 0 else np.eye(d)[0] * -1.0)
        else:
            a = blocks[i]
            norms = np.linalg.norm(a, axis=1)
            normals.extend(a[j] for j in np.flatnonzero(a @ fi >= -threshold * length * norms))
        rows.append((i, normals))
    if not rows:
        return None
    k = sum(len(normals) for _, normals in rows)
    height = sum(len(parts[i]) for i, _ in rows)
    n_nu = len(active)
    matrix = np.zeros((height, 6 + n_nu + k))
    rhs = np.zeros(height)
    col, r = 6 + n_nu, 0
    for i, normals in rows:
        a, b = offsets[i], offsets[i + 1]
        d = b - a
        matrix[r : r + d, :6] = g[:, a:b].T
        if n_nu:
            matrix[r : r + d, 6 : 6 + n_nu] = -limits.matrix[active][:, a:b].T  # type: ignore[union-attr]
        for normal in normals:
            matrix[r : r + d, col] = -normal
            col += 1
        rhs[r : r + d] = parts[i]
        r += d
    solution, *_ = np.linalg.lstsq(matrix, rhs, rcond=None)
    lam = solution[:6]
    if not np.all(np.isfinite(solution[: 6 + n_nu])):
        return None
    nu = None
    if limits is not None:
        nu = np.zeros(limits.matrix.shape[0])
        nu[active] = np.maximum(solution[6 : 6 + n_nu], 0.0)
    return lam, nu


@dataclass(frozen=True)
class Bound:
    """A certified lower bound on the optimum ``||f*||`` and the multipliers that give it."""

    lower: float
    lam: np.ndarray | None


def lower_bound(
    forces: np.ndarray,
    g: np.ndarray,
    w: np.ndarray,
    mu: np.ndarray,
    face_matrix: np.ndarray | None,
    target: float,
    dims: Any = None,
    limits: Limits | None = None,
) -> Bound:
    """The best lower bound on min ||f|| found from the answer ``forces`` (least-squares multipliers
    under a few active-set readings, then BFGS on the dual where they leave a relative gap above
    ``target``). ``face_matrix`` None: the Lorentz cones. ``dims`` and ``limits``: the contact
    models in the scaled variables (soft cones of dimension 4; ``L x <= u``), None for neither."""
    f = np.asarray(forces, dtype=float)
    mu = np.asarray(mu, dtype=float)
    blocks = None if face_matrix is None else face_blocks(face_matrix, mu.size, None if _uniform(dims) else dims)
    upper = float(np.linalg.norm(f))
    best, best_lam, best_nu = -math.inf, None, None
    k = 0 if limits is None else limits.matrix.shape[0]

    def consider(lam: np.ndarray | None, nu: np.ndarray | None = None) -> None:
        nonlocal best, best_lam, best_nu
        if lam is None or not np.all(np.isfinite(lam)) or (nu is not None and not np.all(np.isfinite(nu))):
            return
        with np.errstate(over="ignore", invalid="ignore"):
            value = dual_value(lam, g, w, mu, blocks, dims, limits, nu)
        if math.isfinite(value) and value > best:
            best, best_lam = value, np.array(lam, dtype=float)
            best_nu = None if nu is None else np.maximum(np.array(nu, dtype=float), 0.0)

    for threshold in ACTIVE_THRESHOLDS:
        found_ls = _least_squares_multipliers(f, g, mu, blocks, threshold, dims, limits)
        if found_ls is not None:
            consider(*found_ls)

    def gap() -> float:
        lower = math.sqrt(2.0 * best) if best > 0 else 0.0
        return (upper - lower) / upper if upper > 0 else 0.0

    if (best_lam is not None or upper > 0) and not gap() <= target:
        start = best_lam if best_lam is not None else np.zeros(6)
        if k == 0:

            def negative(lam: np.ndarray) -> tuple[float, np.ndarray]:
                p = project(g.T @ lam, mu, blocks, dims)
                return float(0.5 * p @ p + lam @ w), g @ p + w

            with np.errstate(over="ignore", invalid="ignore"):
                found = optimize.minimize(
                    negative, start, jac=True, method="BFGS", options={"maxiter": POLISH_ITERATIONS, "gtol": 1e-13}
                )
            consider(found.x)
        else:  # (lam, nu >= 0): L-BFGS-B keeps nu in its bounds
            nu0 = best_nu if best_nu is not None else np.zeros(k)

            def negative_limits(z: np.ndarray) -> tuple[float, np.ndarray]:
                lam, nu = z[:6], z[6:]
                p = project(g.T @ lam - limits.matrix.T @ nu, mu, blocks, dims)  # type: ignore[union-attr]
                value = float(0.5 * p @ p + lam @ w + nu @ limits.upper)  # type: ignore[union-attr]
                return value, np.concatenate([g @ p + w, limits.upper - limits.matrix @ p])  # type: ignore[union-attr]

            bounds = [(None, None)] * 6 + [(0.0, None)] * k
            with np.errstate(over="ignore", invalid="ignore"):
                found = optimize.minimize(
                    negative_limits, np.concatenate([start, nu0]), jac=True, method="L-BFGS-B", bounds=bounds,
                    options={"maxiter": 4 * POLISH_ITERATIONS, "gtol": 1e-13, "ftol": 1e-15},
                )  # fmt: skip
            consider(found.x[:6], found.x[6:])
    lower = math.sqrt(2.0 * best) if best > 0 else 0.0
    return Bound(lower, best_lam)


# --- LP objectives -----------------------------------------------------------------------------------


def linear_lower_bound(forces: np.ndarray, g: np.ndarray, w: np.ndarray, mu: np.ndarray, kind: str) -> float:
    """A lower bound on ``min sum fn`` (``kind`` "sum_normal") or ``min max fn`` ("max_normal") over the
    exact cones, from multipliers read off the answer ``forces`` (whose objective value p bounds the
    optimum from above when they are feasible).

    With lam in R^6 and (max_normal) nu >= 0 summing to 1, z_i = c_i - G_i^T lam (c_i = e_n, or
    nu_i e_n), every feasible f gives ``c.f = sum z_i.f_i - lam.w``. An optimal f* has fn_i <= p, so
    ``||f_i*|| <= sqrt(1 + mu_i^2) p``, and ``z.f >= -dist(z, K*) ||f||`` on K (K* the dual cone):
    ``OPT >= -lam.w - p sum_i sqrt(1 + mu_i^2) dist(z_i, K_i*)``, valid for any lam, nu. lam and nu
    come from the answer's KKT system (z_i = 0 inside the cone; z_i = s_i (1, -u_i / mu_i) on its
    boundary, orthogonal to f_i; nu_i only where fn_i is the largest), by least squares."""
    f = np.asarray(forces, dtype=float)
    per = f.reshape(-1, 3)
    n = per.shape[0]
    normal = per[:, 0]
    p = float(normal.sum() if kind == "sum_normal" else normal.max())
    size = float(np.linalg.norm(f))
    best = -math.inf

    def consider(lam: np.ndarray, nu: np.ndarray) -> None:
        nonlocal best
        c = np.zeros((n, 3))
        c[:, 0] = 1.0 if kind == "sum_normal" else nu
        z = (c.reshape(-1) - g.T @ lam).reshape(-1, 3)
        dual_mu = 1.0 / mu  # K* of ||ft|| <= mu fn is ||zt|| <= zn / mu
        outside = np.linalg.norm((z - project(z.reshape(-1), dual_mu, None).reshape(-1, 3)), axis=1)
        with np.errstate(over="ignore", invalid="ignore"):
            value = float(-lam @ w - p * np.sum(np.sqrt(1.0 + mu * mu) * outside))
        if math.isfinite(value):
            best = max(best, value)

    solved = _dual_socp(g, w, mu, kind)
    if solved is not None:
        consider(*solved)
    for threshold in ACTIVE_THRESHOLDS:
        tops = [i for i in range(n) if kind == "max_normal" and normal[i] >= p - threshold * max(size, 1e-300)]
        columns = 6 + len(tops)
        rows, rhs, extra = [], [], []
        for i in range(n):
            fi = per[i]
            length = float(np.linalg.norm(fi))
            if length <= threshold * size:
                continue
            t = float(np.linalg.norm(fi[1:]))
            block = np.zeros((3, columns))
            block[:, :6] = g[:, 3 * i : 3 * i + 3].T
            target = np.array([1.0, 0.0, 0.0]) if kind == "sum_normal" else np.zeros(3)
            if kind == "max_normal" and i in tops:
                block[0, 6 + tops.index(i)] = -1.0  # G_i^T lam - nu_i e_n + ... = 0
            rows.append(block)
            rhs.append(target)
            if t >= mu[i] * fi[0] - threshold * length * (1.0 + mu[i]) and t > 0:
                extra.append((len(rows) - 1, np.array([1.0, *(-fi[1:] / t / mu[i])])))
        if kind == "max_normal":
            total = np.zeros((1, columns))
            total[0, 6:] = 1.0
            rows.append(total)
            rhs.append(np.array([1.0]))
        if not rows:
            continue
        matrix = np.vstack(rows)
        matrix = np.hstack([matrix, np.zeros((matrix.shape[0], len(extra)))])
        starts = np.cumsum([0] + [r.shape[0] for r in rows])
        for k, (r, direction) in enumerate(extra):
            matrix[starts[r] : starts[r] + 3, columns + k] = direction  # G_i^T lam + s_i d_i = c_i
        solution, *_ = np.linalg.lstsq(matrix, np.concatenate(rhs), rcond=None)
        lam = solution[:6]
        nu = np.zeros(n)
        if kind == "max_normal":
            nu[tops] = np.maximum(solution[6:columns], 0.0)
            if nu.sum() <= 0:
                continue
            nu /= nu.sum()
        consider(lam, nu)
    return best


def _dual_socp(g: np.ndarray, w: np.ndarray, mu: np.ndarray, kind: str) -> tuple[np.ndarray, np.ndarray] | None:
    """The LP objective's dual on the cones, ``max -lam.w s.t. c_i - G_i^T lam in K_i*`` (with nu for
    max_normal), by Clarabel: only a source of multipliers, which ``linear_lower_bound`` validates."""
    import clarabel
    from scipy import sparse

    n = g.shape[1] // 3
    extra = n if kind == "max_normal" else 0
    blocks, rhs, cones = [], [], []
    for i in range(n):
        d = np.diag([1.0, mu[i], mu[i]])  # (a, b) in K* <=> ||mu b|| <= a: a second-order cone
        row = np.zeros((3, 6 + extra))
        row[:, :6] = d @ g[:, 3 * i : 3 * i + 3].T
        target = np.zeros(3)
        if kind == "max_normal":
            row[0, 6 + i] = -1.0
        else:
            target[0] = 1.0
        blocks.append(row)
        rhs.append(target)
        cones.append(clarabel.SecondOrderConeT(3))
    if kind == "max_normal":
        total = np.zeros((1, 6 + extra))
        total[0, 6:] = 1.0
        blocks.insert(0, total)
        rhs.insert(0, np.ones(1))
        cones.insert(0, clarabel.ZeroConeT(1))
        blocks.append(np.hstack([np.zeros((n, 6)), -np.eye(n)]))
        rhs.append(np.zeros(n))
        cones.append(clarabel.NonnegativeConeT(n))
    a = sparse.csc_matrix(np.vstack(blocks))
    q = np.concatenate([w, np.zeros(extra)])  # min w.lam
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    try:
        solver = clarabel.DefaultSolver(sparse.csc_matrix((6 + extra, 6 + extra)), q, a, np.concatenate(rhs), cones,
                                        settings)  # fmt: skip
        found = solver.solve()
    except Exception:  # a source of multipliers only: the least-squares ones remain
        return None
    x = np.asarray(found.x, dtype=float)
    if x.shape != (6 + extra,) or not np.all(np.isfinite(x)):
        return None
    nu = np.maximum(x[6:], 0.0) if extra else np.zeros(n)
    if extra:
        if nu.sum() <= 0:
            return None
        nu = nu / nu.sum()
    return x[:6], nu


@dataclass(frozen=True)
class LinearReference:
    """An LP reference: the optimum and whether the runner's own dual check certified it."""

    status: str  # "optimal", "infeasible" or why it failed
    objective: float | None
    certified: bool
    note: str = ""


def linear_reference(
    g: np.ndarray,
    w: np.ndarray,
    face_matrix: np.ndarray,
    kind: str,
    tol: float,
    normal_index: np.ndarray | None = None,
    limits: Limits | None = None,
) -> LinearReference:
    """``min sum fn`` (``kind`` "sum_normal") or ``min max fn`` ("max_normal", an epigraph variable
    t >= fn_i) over the pyramid, by scipy's HiGHS; certified by its duals, rechecked here.
    ``normal_index``: each contact's fn in the variables (None: every third); ``limits``: rows
    ``L x <= u`` added to the pyramid's."""
    n3 = g.shape[1]
    index = np.arange(0, n3, 3) if normal_index is None else np.asarray(normal_index, dtype=int)
    n = len(index)
    normal = np.zeros((n, n3))
    normal[np.arange(n), index] = 1.0
    rows, upper = face_matrix, np.zeros(face_matrix.shape[0])
    if limits is not None:
        rows, upper = np.vstack([rows, limits.matrix]), np.concatenate([upper, limits.upper])
    if kind == "sum_normal":
        c = normal.sum(axis=0)
        a_ub, b_ub, a_eq = rows, upper, g
    else:  # variables [f, t]: t >= fn_i
        c = np.zeros(n3 + 1)
        c[-1] = 1.0
        a_ub = np.block([[rows, np.zeros((rows.shape[0], 1))], [normal, -np.ones((n, 1))]])
        b_ub = np.concatenate([upper, np.zeros(n)])
        a_eq = np.hstack([g, np.zeros((6, 1))])
    found = optimize.linprog(c, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=-w, bounds=(None, None), method="highs")
    if found.status == 2:
        return LinearReference("infeasible", None, False, "HiGHS: infeasible")
    if found.status != 0:
        return LinearReference(f"failed ({found.message})", None, False)
    y_ub, y_eq = found.ineqlin.marginals, found.eqlin.marginals  # <= 0 and free at a minimum
    # Dual feasibility (c = A_ub^T y_ub + A_eq^T y_eq, y_ub <= 0) and the dual's value b.y, recomputed.
    residual = float(np.linalg.norm(c - a_ub.T @ y_ub - a_eq.T @ y_eq))
    sign = float(max(0.0, y_ub.max())) if y_ub.size else 0.0
    dual = float(b_ub @ y_ub + (-w) @ y_eq)
    primal = float(c @ found.x)
    size = max(1.0, float(np.linalg.norm(c)))
    scale = max(abs(primal), float(np.linalg.norm(w)), 1e-300)
    ok = residual <= tol * size and sign <= tol * size and abs(primal - dual) <= tol * scale
    note = f"dual residual {residual:.2g}, gap {abs(primal - dual) / scale:.2g}"
    return LinearReference("optimal", primal, ok, note)


@dataclass(frozen=True)
class LinearBracket:
    """Certified bounds on an LP objective's optimum (equal on the pyramid; the exact cone's from
    the pyramids inside and around it); None where no certified optimum was found."""

    lower: float | None
    upper: float | None
    note: str = ""


# The exact cone lies between its inner and outer pyramids of this many faces: their LP optima
# bracket its optimum (the outer's feasible set contains the cone's, the inner's is inside it).
BRACKET_FACES = 1024


def linear_bracket(
    g: np.ndarray,
    w: np.ndarray,
    mu: np.ndarray,
    face_matrix: np.ndarray | None,
    kind: str,
    tol: float,
    normal_index: np.ndarray | None = None,
    limits: Limits | None = None,
) -> LinearBracket:
    """The LP optimum of ``kind`` on the pyramid ``face_matrix``, or (None) bracketed on the exact
    cone (point contacts without limits only: no method with an LP objective on the exact cone
    declares the other contact models)."""
    from graspbench.problems.pyramid import pyramid_matrix

    if face_matrix is not None:
        found = linear_reference(g, w, face_matrix, kind, tol, normal_index, limits)
        if found.status == "optimal" and found.certified:
            return LinearBracket(found.objective, found.objective)
        return LinearBracket(None, None, f"the LP reference: {found.status}, {found.note or 'uncertified'}")
    ends = []
    for pyramid in ("outer", "inner"):
        found = linear_reference(g, w, pyramid_matrix(BRACKET_FACES, mu, pyramid), kind, tol)
        if not (found.status == "optimal" and found.certified):
            why = f"the {pyramid} LP reference: {found.status}, {found.note or 'uncertified'}"
            return LinearBracket(None, None, why)
        ends.append(found.objective)
    return LinearBracket(ends[0], ends[1])
