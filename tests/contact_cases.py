"""Random soft-finger, bounded and torque-limited problems, and an independent model of each in cvxpy
(Clarabel), written from the problem's raw data (G, mu, torsion, bounds, T) and none of the
project's formulation code: the tests of our methods on the contact models compare against it."""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np
from graspbench.problems.model import Contact, Grasp, GraspProblem


def random_problem(
    rng: np.random.Generator,
    n: int,
    soft: float = 0.7,
    bounds: bool = True,
    torque: bool = False,
    load: float = 1.0,
) -> GraspProblem:
    """n contacts on a sphere of radius 5 cm pointing inwards, mu in [0.3, 1], a share ``soft`` of
    them soft (mu_t 5-30 mm), random bounds (min <= 0.5 N, max 1-4 N), optionally 3 torque rows."""
    contacts = []
    for i in range(n):
        p = rng.normal(size=3)
        p *= 0.05 / np.linalg.norm(p)
        lo = float(rng.uniform(0.0, 0.5)) if bounds and rng.uniform() < 0.4 else None
        hi = float(rng.uniform(1.0, 4.0)) if bounds and rng.uniform() < 0.7 else None
        torsion = float(rng.uniform(0.005, 0.03)) if rng.uniform() < soft else None
        contacts.append(Contact.create(p, -p / 0.05, float(rng.uniform(0.3, 1.0)), None, f"c{i}", torsion, lo, hi))
    rows = limits = None
    if torque:
        dims = [4 if c.torsion else 3 for c in contacts]
        rows = rng.normal(size=(3, sum(dims))) * 0.05
        limits = rng.uniform(0.05, 0.2, size=3)
    grasp = Grasp.from_contacts(contacts, rows, limits)
    wrench = rng.normal(size=6) * load
    wrench[3:] *= 0.03
    return GraspProblem.create(grasp, wrench)


def reference(problem: GraspProblem, pyramid: np.ndarray | None = None) -> tuple[str, np.ndarray | None, float]:
    """(status, f, ||W f||^2) of min fn^2 + ft^2 + (mu tn / mu_t)^2 s.t. G f = -w, the exact cones
    (or ``pyramid``: rows P f <= 0 of the contacts' own forces), the bounds and |T f| <= max_torque."""
    g = problem.grasp
    f = cp.Variable(g.grasp_matrix.shape[1])
    cons = [g.grasp_matrix @ f == -problem.wrench]
    objective = 0
    at = 0
    for i in range(len(g.mu)):
        mu, mu_t = float(g.mu[i]), float(g.torsion[i])
        dim = 4 if mu_t > 0.0 else 3
        fn, ft = f[at], f[at + 1 : at + 3]
        objective += cp.sum_squares(f[at : at + 3])
        if dim == 4:
            objective += cp.square(mu * f[at + 3] / mu_t)
            if pyramid is None:  # (ft1^2 + ft2^2) / mu^2 + tn^2 / mu_t^2 <= fn^2
                cons.append(cp.norm(cp.hstack([ft / mu, f[at + 3] / mu_t])) <= fn)
        elif pyramid is None:
            cons.append(cp.norm(ft) <= mu * fn)
        if g.min_normal[i] > 0.0:
            cons.append(fn >= float(g.min_normal[i]))
        if math.isfinite(g.max_normal[i]):
            cons.append(fn <= float(g.max_normal[i]))
        at += dim
    if pyramid is not None:
        cons.append(pyramid @ f <= 0)
    if g.torque_rows.shape[0]:
        cons.append(cp.abs(g.torque_rows @ f) <= g.max_torque)
    prob = cp.Problem(cp.Minimize(objective), cons)
    try:
        prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    except cp.error.SolverError:  # tight tolerances it cannot reach: its defaults, else no verdict
        try:
            prob.solve(solver=cp.CLARABEL)
        except cp.error.SolverError:
            return "solver_error", None, math.nan
    value = float(prob.value) if prob.status == "optimal" else math.nan
    return prob.status, f.value, value


def objective(problem: GraspProblem, forces: np.ndarray) -> float:
    return float(problem.grasp.objective(forces)) ** 2
