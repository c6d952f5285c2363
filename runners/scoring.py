"""Scoring: every metric is computed here from the forces a method returned, never by the method.
These are the quantities the runner's check bounds (``runners.checking.verify``): one definition.

The force scale S of an answer (``force_scale``) is the largest of the wrench's force, its moment
over the largest lever arm, the answer's own size ||f|| and a trusted reference optimum: residuals
are relative to the forces actually in play. (It once divided the wrench by min(1, mu), so that at
mu = 1e-5 a 0.5 N friction violation on a 1 N load read 5e-6 and passed.) Cone violations are
Euclidean distances to the cone, contact by contact: a contact that pulls is as far from its cone as
its force is long, whatever mu (``||ft|| - mu fn`` barely registers a pull at small mu).

Contact models (problems/model.py): everything is measured in the scaled variables ``x = W f``
(W = 1 except ``mu / mu_t`` at a soft contact's tn), where a soft cone is the Lorentz cone
``||(ft1, ft2, mu tn / mu_t)|| <= mu fn`` and the objective ``||W f||`` is ``||x||``: the distance to a
soft cone is the distance in x. The limits ``L f <= u`` (normal bounds, torque rows) are measured as
``limit_violation``: the largest excess ``(L_j x - u_j)+ / ||L_j||`` (a force for a normal bound, a
torque over its row's norm for a torque row) over S.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from . import certify


@dataclass(frozen=True)
class Metrics:
    objective: float  # ||f||
    equilibrium_residual: float  # ||(force rows, moment rows / lever arm) of G f + w|| / S
    cone_violation: float  # largest distance of a contact force to its friction cone / S
    pyramid_violation: float  # largest distance of a contact force to its pyramid / S
    limit_violation: float = 0.0  # largest excess of a normal bound or torque row (over its row norm) / S

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def lever_arm(grasp_matrix: np.ndarray) -> float:
    """The largest moment-row column norm of G: a contact's distance from the origin."""
    g = np.asarray(grasp_matrix, dtype=float)
    return float(np.linalg.norm(g[3:], axis=0).max()) if g.size else 0.0


def wrench_scale(data: Any) -> float:
    """max(||w_force||, ||w_moment|| / lever arm): the load the forces carry."""
    w = np.asarray(data.wrench, dtype=float)
    lever = lever_arm(data.grasp_matrix)
    force, moment = float(np.linalg.norm(w[:3])), float(np.linalg.norm(w[3:]))
    return max(force, moment / lever if lever > 0 else moment)


def force_scale(data: Any, forces: np.ndarray | None = None, reference: float | None = None) -> float:
    """S: the wrench's scale, the answer's size and a trusted reference optimum, the largest. At a zero
    wrench there is no load to be relative to: S is at least 1 (the problem's unit of force), as the
    check of its objective (f = 0 within the tolerance) is absolute."""
    scale = wrench_scale(data)
    if scale == 0.0:
        scale = 1.0
    if forces is not None:
        with np.errstate(over="ignore"):
            scale = max(scale, float(np.linalg.norm(forces)))
    if reference is not None and math.isfinite(reference):
        scale = max(scale, float(reference))
    return scale if scale > 0 and math.isfinite(scale) else (1.0 if scale == 0 else math.inf)


def scaled_forces(data: Any, forces: np.ndarray) -> np.ndarray:
    """x = W f on ``data`` (a ``ProblemCopy`` or a ``Formulation``); f itself for point grasps."""
    f = np.asarray(forces, dtype=float)
    return f * data.weights if getattr(data, "scaled", False) else f


def cone_dims(data: Any) -> tuple[int, ...] | None:
    """The contacts' cone dimensions in x (None: every contact a point contact)."""
    dims = getattr(data, "cone_dims", None)
    return dims() if callable(dims) else dims


def limit_excess(data: Any, x: np.ndarray) -> float:
    """The largest ``(L_j x - u_j)+ / ||L_j||`` of ``data``'s limits (0 without limits)."""
    matrix = getattr(data, "limit_matrix", None)
    if matrix is None or matrix.shape[0] == 0:
        return 0.0
    with np.errstate(over="ignore", invalid="ignore"):
        excess = (matrix @ x - data.limit_upper) / np.linalg.norm(matrix, axis=1)
    return float(np.max(np.maximum(excess, 0.0), initial=0.0))


def score(data: Any, forces: np.ndarray, reference: float | None = None) -> Metrics:
    """The answer's metrics on ``data`` (a ``ProblemCopy`` or a ``Formulation``: G, w, mu, F, in the
    scaled variables x = W f for a soft grasp); ``forces`` are the contacts' own f."""
    f = scaled_forces(data, forces)
    dims = cone_dims(data)
    scale = force_scale(data, f, reference)
    with np.errstate(over="ignore", invalid="ignore"):
        residual = data.grasp_matrix @ f + data.wrench
        lever = lever_arm(data.grasp_matrix) or 1.0
        equilibrium = math.hypot(float(np.linalg.norm(residual[:3])), float(np.linalg.norm(residual[3:])) / lever)
        mu = np.asarray(data.mu, dtype=float)
        if np.all(np.isfinite(f)):
            cone = float(certify.distances(f, mu, None, dims).max(initial=0.0))
            blocks = certify.face_blocks(np.asarray(data.face_matrix), mu.size, dims)
            pyramid = float(certify.distances(f, mu, blocks, dims).max(initial=0.0))
            limit = limit_excess(data, f)
        else:
            cone = pyramid = limit = math.inf
    return Metrics(
        objective=float(np.linalg.norm(f)),
        equilibrium_residual=_finite(equilibrium / scale),
        cone_violation=_finite(cone / scale),
        pyramid_violation=_finite(pyramid / scale),
        limit_violation=_finite(limit / scale),
    )


def _finite(value: float) -> float:
    return value if math.isfinite(value) else math.inf


def relative_gap(objective: float, reference: float | None) -> float | None:
    """(objective - reference) / reference; None where no reference is known."""
    if reference is None or not np.isfinite(reference) or reference <= 0.0:
        return None
    return (objective - reference) / reference
