"""A sufficient test of feasibility, for generators that must yield grasps that hold their wrench.

``robustly_feasible(grasp, wrench)``: some forces balance the wrench inside a cone smaller than every
cone a benchmark solves on. Each contact's force is asked to lie in the octagonal pyramid inscribed in
the cone of friction mu / 2: every m-face pyramid (m >= 3) contains the cone of friction
mu cos(pi / m) >= mu / 2 (the outer pyramid and the exact cone contain more), so forces found here are
feasible for the exact cone and for both pyramids at every m. One LP (scipy's HiGHS), no objective.

Contact models: a soft contact's force is asked to lie in the octahedron
``|ft1| / mu + |ft2| / mu + |tn| / mu_t <= SOFT_SHARE fn`` (MuJoCo's pyramidal soft cone, shrunk). In
``u = (ft1, ft2, mu tn / mu_t)`` that is ``|u|_1 <= SOFT_SHARE mu fn``, inside the ball
``||u|| <= SOFT_SHARE mu fn``, which every inner soft linearization contains (its faces lie at
``mu / R`` from the axis, R <= 2.18 the largest circumradius, at m = 3: ``problems/soft_cone.py``,
checked by a test), and so the outer one and the exact cone. The normal bounds and torque rows are
exact in every formulation: they are asked as they are, ``L f <= u``.
"""

from __future__ import annotations

import numpy as np
from scipy import optimize

from .model import Grasp

OCTAGON = 8
FRICTION_SHARE = 0.5  # of mu: the inscribed disk of every pyramid with m >= 3
# Of mu: below 1 / R for the largest circumradius R = 2.179 of the soft directions (m = 3).
SOFT_SHARE = 0.45


def _octagon(mu: float) -> np.ndarray:
    """The 8 x 3 face rows A (A [fn, ft1, ft2] <= 0) of the octagon with vertices on ||ft|| = share mu fn."""
    theta = 2.0 * np.pi * np.arange(OCTAGON) / OCTAGON
    inscribed = FRICTION_SHARE * mu * np.cos(np.pi / OCTAGON)  # the face distance of a vertex-inscribed octagon
    return np.column_stack([np.full(OCTAGON, -inscribed), np.cos(theta), np.sin(theta)])


def robustly_feasible(grasp: Grasp, wrench: np.ndarray) -> bool:
    """True when forces inside every friction cone and pyramid a sweep uses balance ``wrench``."""
    g = np.asarray(grasp.grasp_matrix, dtype=float)
    if grasp.features:
        faces, upper = _model_rows(grasp)
    else:
        n = g.shape[1] // 3
        faces = np.zeros((n * OCTAGON, 3 * n))
        for i, mu in enumerate(np.asarray(grasp.mu, dtype=float)):
            faces[i * OCTAGON : (i + 1) * OCTAGON, 3 * i : 3 * i + 3] = _octagon(float(mu))
        upper = np.zeros(n * OCTAGON)
    found = optimize.linprog(
        np.zeros(g.shape[1]), A_ub=faces, b_ub=upper, A_eq=g, b_eq=-np.asarray(wrench, dtype=float),
        bounds=(None, None), method="highs",
    )
    if found.status != 0:
        return False
    forces = np.asarray(found.x, dtype=float)
    # The LP's own tolerance (1e-7) is not ours to trust: the forces must hold with a margin.
    scale = max(1.0, float(np.linalg.norm(forces)))
    balanced = float(np.linalg.norm(g @ forces + wrench)) <= 1e-9 * scale * max(1.0, float(np.linalg.norm(g)))
    return balanced and bool(np.all(faces @ forces <= upper + 1e-9 * scale))


def _soft_octahedron(mu: float, torsion: float) -> np.ndarray:
    signs = np.array([[a, b, c] for a in (1, -1) for b in (1, -1) for c in (1, -1)], dtype=float)
    return np.column_stack([np.full(8, -SOFT_SHARE), signs[:, 0] / mu, signs[:, 1] / mu, signs[:, 2] / torsion])


def _model_rows(grasp: Grasp) -> tuple[np.ndarray, np.ndarray]:
    """The robust cones of every contact (octagons, soft octahedra) and the limits, as A f <= b.
    The limits are asked with a margin of 1e-6 of their bound, so that round-off cannot make a
    grasp feasible here and infeasible in a solver's formulation."""
    blocks = []
    for mu, torsion in zip(grasp.mu, grasp.torsion, strict=True):
        blocks.append(_soft_octahedron(float(mu), float(torsion)) if torsion > 0 else _octagon(float(mu)))
    rows = sum(b.shape[0] for b in blocks)
    faces = np.zeros((rows, grasp.n_vars))
    r = 0
    for b, start in zip(blocks, grasp.offsets[:-1], strict=True):
        faces[r : r + b.shape[0], start : start + b.shape[1]] = b
        r += b.shape[0]
    limits, bound = grasp.limit_rows()
    margin = 1e-6 * np.maximum(np.abs(bound), 1e-9)
    return np.vstack([faces, limits]), np.concatenate([np.zeros(rows), bound - margin])
