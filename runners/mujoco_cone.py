"""The least-norm optimum on MuJoCo's pyramidal soft cone, a reference beside the exact one.

MuJoCo's ``cone="pyramidal"`` approximates a contact's friction by the cone of its edges
``fn e_n +- mu_i e_i`` (``problems.soft_cone.mujoco_soft_faces``; 4 edges for a point contact, 6 for
a soft one): an inner approximation with fixed faces, what simulator users compare with. This
solves ``min ||W f||`` on it (with the problem's limits) by Clarabel in the null space of G, and
certifies the optimum by the runner's own dual bound (``certify.lower_bound`` on the same
polyhedra), as every reference is.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from graspbench.problems import GraspProblem, build_formulation
from graspbench.problems.contract import REFERENCE_GAP_FLOOR, Status
from graspbench.problems.soft_cone import mujoco_point_faces, mujoco_soft_faces

from . import certify


def mujoco_faces(problem: GraspProblem) -> np.ndarray:
    """Block-diagonal faces of MuJoCo's pyramidal cones, in the scaled variables x = W f."""
    grasp = problem.grasp
    blocks = [mujoco_soft_faces(float(m), float(t)) if t > 0 else mujoco_point_faces(float(m))
              for m, t in zip(grasp.mu, grasp.torsion, strict=True)]  # fmt: skip
    out = np.zeros((sum(b.shape[0] for b in blocks), grasp.n_vars))
    r = 0
    for b, start in zip(blocks, grasp.offsets[:-1], strict=True):
        out[r : r + b.shape[0], start : start + b.shape[1]] = b
        r += b.shape[0]
    return out / grasp.weights  # A f <= 0 is (A / W) x <= 0


def mujoco_reference(problem: GraspProblem) -> dict[str, Any]:
    """{status, objective, message}: ``optimal`` only when the runner's dual bound certifies it."""
    import clarabel
    from scipy import sparse

    f = build_formulation(problem, 4)
    if not f.equilibrium_feasible:
        return {"status": str(Status.INFEASIBLE), "objective": None, "message": "the wrench is outside range(G)"}
    faces = mujoco_faces(problem)
    rows = np.vstack([faces, f.limit_matrix])
    upper = np.concatenate([np.zeros(faces.shape[0]), f.limit_upper])
    basis, particular = f.null_space.basis, f.particular
    a, b = rows @ basis, upper - rows @ particular
    k = basis.shape[1]
    if k == 0:
        h = np.zeros(0)
        if np.any(b < -1e-9 * max(1.0, float(np.linalg.norm(particular)))):
            why = "G has no null space; f_p leaves the cone"
            return {"status": str(Status.INFEASIBLE), "objective": None, "message": why}
    else:
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        for name in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
            setattr(settings, name, 1e-10)
        solution = clarabel.DefaultSolver(sparse.identity(k, format="csc") * 2.0, np.zeros(k), sparse.csc_matrix(a), b,
                                          [clarabel.NonnegativeConeT(len(b))], settings).solve()  # fmt: skip
        if solution.status in (clarabel.SolverStatus.PrimalInfeasible, clarabel.SolverStatus.AlmostPrimalInfeasible):
            return {"status": str(Status.INFEASIBLE), "objective": None, "message": f"clarabel: {solution.status}"}
        if solution.status != clarabel.SolverStatus.Solved:
            return {"status": str(Status.NUMERICAL_ERROR), "objective": None, "message": f"clarabel: {solution.status}"}
        h = np.asarray(solution.x)
    x = particular + basis @ h
    objective = float(np.linalg.norm(x))
    limits = certify.Limits.of(f.limit_matrix, f.limit_upper)
    dims = tuple(int(d) for d in problem.grasp.dims)
    lower = certify.lower_bound(x, f.grasp_matrix, f.wrench, f.mu, faces, REFERENCE_GAP_FLOOR, dims, limits).lower
    gap = (objective - lower) / objective if objective > 0 else 0.0
    if not (math.isfinite(gap) and gap <= REFERENCE_GAP_FLOOR):
        return {"status": str(Status.UNVERIFIED), "objective": None,
                "message": f"uncertified: {objective:.9g}, the runner's dual bound {lower:.9g}"}  # fmt: skip
    return {"status": str(Status.OPTIMAL), "objective": objective, "message": "clarabel on MuJoCo's pyramidal cone"}
