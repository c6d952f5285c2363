"""The dual of the null-space reduction, as our dual methods share it: its force scale, Farkas
certificates (a dual ray proves that no forces inside the pyramids balance the wrench), what a
dual that runs away means, and the starting point of a (warm-started) dual iteration.

    max_lam  -||R^T lam||^2 / 4 + b.lam,  lam >= 0;   h = -R^T lam / 2,  f = f_p + N h
"""

from __future__ import annotations

from typing import Any

import numpy as np
from graspbench.problems import Formulation

from ..base import MethodResult, Status

# A dual increment v >= 0 with b.v > 0 proves that no feasible h has ||h|| < b.v / ||R^T v||;
# beyond this many times the problem's force scale we call the grasp infeasible.
CERTIFICATE_RADIUS = 1e6
# ||lam|| beyond this many times the force scale is a blow-up, not progress.
BLOWUP_FACTOR = 1e12
# How often (iterations) the first-order kernels test the dual's growth for a Farkas ray and a blow-up.
RAY_CHECK_EVERY = 16


def dual_lipschitz(formulation: Formulation) -> float:
    """L = lambda_max(R R^T) / 2, the Lipschitz constant of the dual gradient."""
    r = formulation.reduced_matrix
    if r.size == 0:
        return 0.0
    return float(np.linalg.norm(r, 2) ** 2 / 2.0)


def force_scale(formulation: Formulation) -> float:
    return max(1.0, float(np.linalg.norm(formulation.particular)), float(np.linalg.norm(formulation.reduced_offset)))


def farkas_radius(formulation: Formulation, direction: np.ndarray) -> float:
    """For v >= 0 with b.v > 0: no h with R h + b <= 0 has ||h|| below the returned radius."""
    v = np.maximum(direction, 0.0)
    bv = float(formulation.reduced_offset @ v)
    if bv <= 0.0:
        return 0.0
    rv = float(np.linalg.norm(formulation.reduced_matrix.T @ v))
    return np.inf if rv == 0.0 else bv / rv


def classify_divergence(formulation: Formulation, lam: np.ndarray, step: np.ndarray, alpha: float) -> MethodResult:
    """Status for a dual that ran away: infeasible if it left a Farkas certificate, else a blow-up."""
    scale = force_scale(formulation)
    for direction in (step, lam):
        if np.all(np.isfinite(direction)) and farkas_radius(formulation, direction) > CERTIFICATE_RADIUS * scale:
            return MethodResult.failure(
                Status.INFEASIBLE,
                "the dual is unbounded along a Farkas ray: no forces inside the pyramids balance the wrench",
            )
    lip = dual_lipschitz(formulation)
    return MethodResult.failure(
        Status.NUMERICAL_ERROR,
        f"diverged: the fixed step alpha={alpha:g} exceeds 2/L={2.0 / lip:.4g} (L = lambda_max(R R^T)/2 = {lip:.4g})"
        if alpha * lip > 2.0
        else "diverged without a certificate of infeasibility",
    )


def initial_dual(formulation: Formulation, warm_start: Any) -> np.ndarray:
    """A previous lam of the right size (of any dual method), clipped to lam >= 0; else zero."""
    rows = formulation.reduced_matrix.shape[0]
    if warm_start is not None:
        lam = np.asarray(warm_start, dtype=float)
        if lam.shape == (rows,) and np.all(np.isfinite(lam)):
            return np.maximum(lam, 0.0)
    return np.zeros(rows)
