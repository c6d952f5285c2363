"""The closed-form projection onto a friction cone cut by normal bounds (methods.compiled.bounded_cone)
against an independent numerical projection (cvxpy with Clarabel), in every piece; its Jacobian
against finite differences; its support function against the projection's optimality."""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np
import pytest
from graspbench.methods.compiled import bounded_cone as bc

PIECES = {bc.INSIDE: "inside", bc.SURFACE: "surface", bc.CAP: "cap", bc.RIM: "rim"}


def numeric_projection(u: np.ndarray, mu: float, lo: float, hi: float) -> np.ndarray:
    p = cp.Variable(u.shape[0])
    cons = [cp.norm(p[1:]) <= mu * p[0], p[0] >= lo]
    if hi < math.inf:
        cons.append(p[0] <= hi)
    cp.Problem(cp.Minimize(cp.sum_squares(p - u)), cons).solve(
        solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12
    )
    return p.value


def random_case(rng: np.random.Generator, dim: int) -> tuple[np.ndarray, float, float, float]:
    mu = float(rng.uniform(0.1, 1.5))
    lo = float(rng.choice([0.0, rng.uniform(0.0, 1.0)]))
    hi = float(rng.choice([math.inf, lo + rng.uniform(0.0, 2.0)]))
    u = rng.normal(size=dim + 1) * rng.choice([0.3, 1.0, 3.0])
    if rng.uniform() < 0.3:  # well inside the cone's direction: the cap's region when beyond hi
        u[0] = abs(u[0]) + 2.0 * np.linalg.norm(u[1:]) / mu
    return u, mu, lo, hi


@pytest.mark.parametrize("dim", [2, 3])
def test_matches_a_numerical_projection_in_every_piece(dim: int) -> None:
    rng = np.random.default_rng(dim)
    seen: dict[str, int] = {}
    for _ in range(300):
        u, mu, lo, hi = random_case(rng, dim)
        got, piece = bc.project_numpy(u, mu, lo, hi)
        want = numeric_projection(u, mu, lo, hi)
        assert np.allclose(got, want, atol=1e-6 * max(1.0, np.linalg.norm(u))), (u, mu, lo, hi, PIECES[piece])
        name = PIECES[piece]
        if piece == bc.CAP:
            name = "cap" if got[0] == hi else "floor"
        elif piece == bc.RIM:
            name = "rim" if got[0] == hi else ("apex" if got[0] == 0.0 else "lower rim")
        seen[name] = seen.get(name, 0) + 1
    assert set(seen) == {"inside", "surface", "cap", "floor", "rim", "lower rim", "apex"}, seen


def test_the_plain_cone_is_the_classical_projection() -> None:
    rng = np.random.default_rng(7)
    for _ in range(100):
        u, mu = rng.normal(size=4), float(rng.uniform(0.1, 1.5))
        a, b = u[0], u[1:]
        r = np.linalg.norm(b)
        if r <= mu * a:
            want = u
        elif mu * r <= -a:
            want = np.zeros(4)
        else:
            t = (a + mu * r) / (1 + mu * mu)
            want = np.concatenate([[t], mu * t * b / r])
        assert np.allclose(bc.project_numpy(u, mu)[0], want, atol=1e-12)


def test_degenerate_bounds_and_the_axis() -> None:
    # lo = hi fixes the normal force; a point on the axis has no tangential direction
    p, _ = bc.project_numpy(np.array([5.0, 3.0, 4.0]), 0.5, 1.0, 1.0)
    assert np.allclose(p, [1.0, 0.3, 0.4])
    p, piece = bc.project_numpy(np.array([-2.0, 0.0, 0.0, 0.0]), 0.5, 0.5, 2.0)
    assert piece == bc.CAP and np.allclose(p, [0.5, 0.0, 0.0, 0.0])
    p, _ = bc.project_numpy(np.array([9.0, 0.0, 0.0]), 0.5, 0.0, 2.0)
    assert np.allclose(p, [2.0, 0.0, 0.0])


@pytest.mark.parametrize("dim", [2, 3])
def test_jacobian_matches_finite_differences(dim: int) -> None:
    rng = np.random.default_rng(10 + dim)
    checked = 0
    for _ in range(400):
        u, mu, lo, hi = random_case(rng, dim)
        jac = bc.jacobian_numpy(u, mu, lo, hi)
        h = 1e-7 * max(1.0, np.linalg.norm(u))
        base_piece = bc.project_numpy(u, mu, lo, hi)[1]
        fd = np.empty_like(jac)
        smooth = True
        for col in range(dim + 1):
            step = np.zeros(dim + 1)
            step[col] = h
            plus, piece_p = bc.project_numpy(u + step, mu, lo, hi)
            minus, piece_m = bc.project_numpy(u - step, mu, lo, hi)
            smooth &= piece_p == piece_m == base_piece
            fd[:, col] = (plus - minus) / (2 * h)
        if smooth:  # away from a piece's border the projection is differentiable
            assert np.allclose(jac, fd, atol=1e-5), (u, mu, lo, hi)
            checked += 1
    assert checked > 300


def test_dual_share_and_support() -> None:
    # max_{f in C} u.f - |f|^2/2 is attained at P_C(u); sigma_C bounds u.f over C
    rng = np.random.default_rng(3)
    sigma = bc.interpreted(bc.support)
    for _ in range(200):
        u, mu, lo, hi = random_case(rng, 3)
        p, _ = bc.project_numpy(u, mu, lo, hi)
        share = u @ p - p @ p / 2
        for _ in range(20):  # random points of C never do better
            t = rng.uniform(lo, hi if hi < math.inf else lo + 5.0)
            x = rng.normal(size=3)
            x *= mu * t * rng.uniform() / max(np.linalg.norm(x), 1e-300)
            f = np.concatenate([[t], x])
            assert u @ f - f @ f / 2 <= share + 1e-9
            assert u @ f <= sigma(u, 0, 3, mu, lo, hi) + 1e-9
