"""The friction margin of the robust objective (issue 26): a normal preload every contact carries.

The margin objective solves ``min ||f - c||`` subject to ``G f = -w`` and ``f - c`` in the cones,
where ``c`` puts ``c_n = MARGIN_SHARE * s / n`` along every contact's normal (``s`` the wrench's load,
``max(||w_force||, ||w_moment|| / lever arm)``, the lever arm the largest contact distance). Writing
``f = c + g``, it is the least-norm problem of the wrench ``w + G c`` in ``g``: every method and the
runner's check of a least-norm answer apply unchanged to ``g``. Every answer lies in the cone with a
margin: the ball of radius ``c_n mu / sqrt(1 + mu^2)`` about ``c`` is inside the cone and adding ``g``
(in the cone) keeps it there (a cone is closed under addition), so each contact's force stays at
least that far (N) from its cone's boundary; on a pyramid, ``c`` has the same margin to every face
of an outer pyramid and ``c_n mu cos(pi/m) / sqrt(1 + mu^2 cos^2(pi/m))`` to an inner one's.
"""

from __future__ import annotations

import numpy as np

# The preload's share of the load, spread evenly over the contacts: 0.25 keeps every contact about a
# quarter of the load / n off the cone boundary (on the Shadow block, 0.03-0.05 N per contact).
MARGIN_SHARE = 0.25


def load_scale(grasp_matrix: np.ndarray, wrench: np.ndarray) -> float:
    """max(||w_force||, ||w_moment|| / lever arm): the load the forces carry (runners.scoring's)."""
    g = np.asarray(grasp_matrix, dtype=float)
    w = np.asarray(wrench, dtype=float)
    lever = float(np.linalg.norm(g[3:], axis=0).max()) if g.size else 0.0
    force, moment = float(np.linalg.norm(w[:3])), float(np.linalg.norm(w[3:]))
    return max(force, moment / lever) if lever > 0 else force


def margin_preload(
    grasp_matrix: np.ndarray, wrench: np.ndarray, normal_index: np.ndarray | None = None, share: float = MARGIN_SHARE
) -> np.ndarray:
    """The stacked preload ``c``: ``share * load / n`` on every contact's normal force (``normal_index``:
    each fn's index in f, every third without it; a soft contact's fn column is unscaled in the
    formulation's x = W f, so ``c`` and ``G c`` are the same in f and x)."""
    n_vars = np.asarray(grasp_matrix).shape[1]
    index = np.arange(0, n_vars, 3) if normal_index is None else np.asarray(normal_index, dtype=int)
    c = np.zeros(n_vars)
    if index.size:
        c[index] = share * load_scale(grasp_matrix, wrench) / index.size
    return c


def shifted_wrench(grasp_matrix: np.ndarray, wrench: np.ndarray, preload: np.ndarray) -> np.ndarray:
    """The wrench ``w + G c`` whose least-norm answer ``g`` gives the margin answer ``f = c + g``."""
    return np.asarray(wrench, dtype=float) + np.asarray(grasp_matrix, dtype=float) @ preload


__all__ = ["MARGIN_SHARE", "load_scale", "margin_preload", "shifted_wrench"]
