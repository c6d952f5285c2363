"""A sufficient test of feasibility, for generators that must yield grasps that hold their wrench.

``robustly_feasible(grasp, wrench)``: some forces balance the wrench inside a cone smaller than every
cone a benchmark solves on. Each contact's force is asked to lie in the octagonal pyramid inscribed in
the cone of friction mu / 2: every m-face pyramid (m >= 3) contains the cone of friction
mu cos(pi / m) >= mu / 2 (the outer pyramid and the exact cone contain more), so forces found here are
feasible for the exact cone and for both pyramids at every m. One LP (scipy's HiGHS), no objective.
"""

from __future__ import annotations

import numpy as np
from scipy import optimize

from .model import Grasp

OCTAGON = 8
FRICTION_SHARE = 0.5  # of mu: the inscribed disk of every pyramid with m >= 3


def _octagon(mu: float) -> np.ndarray:
    """The 8 x 3 face rows A (A [fn, ft1, ft2] <= 0) of the octagon with vertices on ||ft|| = share mu fn."""
    theta = 2.0 * np.pi * np.arange(OCTAGON) / OCTAGON
    inscribed = FRICTION_SHARE * mu * np.cos(np.pi / OCTAGON)  # the face distance of a vertex-inscribed octagon
    return np.column_stack([np.full(OCTAGON, -inscribed), np.cos(theta), np.sin(theta)])


def robustly_feasible(grasp: Grasp, wrench: np.ndarray) -> bool:
    """True when forces inside every friction cone and pyramid a sweep uses balance ``wrench``."""
    g = np.asarray(grasp.grasp_matrix, dtype=float)
    n = g.shape[1] // 3
    faces = np.zeros((n * OCTAGON, 3 * n))
    for i, mu in enumerate(np.asarray(grasp.mu, dtype=float)):
        faces[i * OCTAGON : (i + 1) * OCTAGON, 3 * i : 3 * i + 3] = _octagon(float(mu))
    found = optimize.linprog(
        np.zeros(3 * n), A_ub=faces, b_ub=np.zeros(n * OCTAGON), A_eq=g, b_eq=-np.asarray(wrench, dtype=float),
        bounds=(None, None), method="highs",
    )
    if found.status != 0:
        return False
    forces = np.asarray(found.x, dtype=float)
    # The LP's own tolerance (1e-7) is not ours to trust: the forces must hold with a margin.
    scale = max(1.0, float(np.linalg.norm(forces)))
    balanced = float(np.linalg.norm(g @ forces + wrench)) <= 1e-9 * scale * max(1.0, float(np.linalg.norm(g)))
    return balanced and bool(np.all(faces @ forces <= 1e-9 * scale))
