"""Scoring: every metric is computed here from the forces a method returned, never by the method.
These are the quantities the runner's check bounds (``runners.checking.verify``): one definition.

The force scale S of an answer (``force_scale``) is the largest of the wrench's force, its moment
over the largest lever arm, the answer's own size ||f|| and a trusted reference optimum: residuals
are relative to the forces actually in play. (It once divided the wrench by min(1, mu), so that at
mu = 1e-5 a 0.5 N friction violation on a 1 N load read 5e-6 and passed.) Cone violations are
Euclidean distances to the cone, contact by contact: a contact that pulls is as far from its cone as
its force is long, whatever mu (``||ft|| - mu fn`` barely registers a pull at small mu).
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


def score(data: Any, forces: np.ndarray, reference: float | None = None) -> Metrics:
    """The answer's metrics on ``data`` (a ``ProblemCopy`` or a ``Formulation``: G, w, mu, F)."""
    f = np.asarray(forces, dtype=float)
    scale = force_scale(data, f, reference)
    with np.errstate(over="ignore", invalid="ignore"):
        residual = data.grasp_matrix @ f + data.wrench
        lever = lever_arm(data.grasp_matrix) or 1.0
        equilibrium = math.hypot(float(np.linalg.norm(residual[:3])), float(np.linalg.norm(residual[3:])) / lever)
        mu = np.asarray(data.mu, dtype=float)
        if np.all(np.isfinite(f)):
            cone = float(certify.distances(f, mu, None).max(initial=0.0))
            blocks = certify.face_blocks(np.asarray(data.face_matrix), mu.size)
            pyramid = float(certify.distances(f, mu, blocks).max(initial=0.0))
        else:
            cone = pyramid = math.inf
    return Metrics(
        objective=float(np.linalg.norm(f)),
        equilibrium_residual=_finite(equilibrium / scale),
        cone_violation=_finite(cone / scale),
        pyramid_violation=_finite(pyramid / scale),
    )


def _finite(value: float) -> float:
    return value if math.isfinite(value) else math.inf


def relative_gap(objective: float, reference: float | None) -> float | None:
    """(objective - reference) / reference; None where no reference is known."""
    if reference is None or not np.isfinite(reference) or reference <= 0.0:
        return None
    return (objective - reference) / reference
