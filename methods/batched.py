"""Batched solving: K grasps of the same n and m at once, setup and solve in one compiled loop.

For each grasp the loop runs the compiled null-space setup (``problems._setup_kernel``: one
pivoted QR of G^T, R = F N, b = F f_p) and the compiled dual active set of ``dual-active-set``
(``methods._kernels.dual_active_set``), with no Python between grasps. The statuses follow
``dual-active-set``: ``optimal`` only with a verified KKT point; ``infeasible`` with a Farkas
certificate (or a wrench outside range(G)); ``iteration_limit`` and ``numerical_error`` otherwise.

This is the throughput path for many independent grasps (a grasp planner scoring candidates);
``graspbench solve --batch`` and ``graspbench bench`` use it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from problems import GraspProblem, check_faces, check_pyramid
from problems.formulation import RANGE_TOLERANCE, RANK_RTOL
from problems.pyramid import pyramid_faces

from .base import ACCURACY, Status
from .dual_active_set import DEPENDENCE_TOLERANCE
from .paper_dual import CERTIFICATE_RADIUS

# Per-grasp codes of the batch kernel.
BATCH_OPTIMAL, BATCH_CAPPED, BATCH_INFEASIBLE, BATCH_NUMERICAL, BATCH_UNBALANCEABLE = 0, 1, 2, 3, 4
STATUS_OF_CODE = {
    BATCH_OPTIMAL: Status.OPTIMAL,
    BATCH_CAPPED: Status.ITERATION_LIMIT,
    BATCH_INFEASIBLE: Status.INFEASIBLE,
    BATCH_NUMERICAL: Status.NUMERICAL_ERROR,
    BATCH_UNBALANCEABLE: Status.INFEASIBLE,
}


@dataclass(frozen=True, eq=False)
class BatchResult:
    forces: np.ndarray  # K x 3n, NaN rows where there is no answer
    codes: np.ndarray  # K batch codes
    iterations: np.ndarray  # K active-set changes

    @property
    def statuses(self) -> list[Status]:
        return [STATUS_OF_CODE[int(c)] for c in self.codes]


def batch_kernel() -> Callable:
    """The compiled batch loop (numba, cached on disk); :func:`prepare_batch` loads or compiles it
    outside any timing."""
    from ._batch_kernel import run_batch

    return run_batch


def stack_problems(problems: Sequence[GraspProblem], faces: int, pyramid: str) -> tuple[np.ndarray, ...]:
    """(G, w, face blocks) stacked: K x 6 x 3n, K x 6, K x n x m x 3; all grasps must have one n."""
    faces = check_faces(faces)
    kind = check_pyramid(pyramid)
    sizes = {p.n_contacts for p in problems}
    if len(sizes) != 1:
        raise ValueError(f"a batch needs grasps of one size, got n = {sorted(sizes)}")
    g = np.stack([p.grasp.grasp_matrix for p in problems])
    w = np.stack([p.wrench for p in problems])
    per_mu: dict[float, np.ndarray] = {}
    mus = np.stack([p.grasp.mu for p in problems])
    for mu in np.unique(mus):
        per_mu[float(mu)] = pyramid_faces(faces, float(mu), kind)
    blocks = np.empty((len(problems), mus.shape[1], faces, 3))
    for i, row in enumerate(mus):
        for j, mu in enumerate(row):
            blocks[i, j] = per_mu[float(mu)]
    return g, w, blocks


def solve_stacked(
    g: np.ndarray, w: np.ndarray, blocks: np.ndarray, accuracy: str = "high", max_iter: int = 10_000
) -> BatchResult:
    """Solve stacked data (see :func:`stack_problems`) in one compiled loop."""
    forces, codes, iterations = batch_kernel()(
        np.ascontiguousarray(g, dtype=np.float64),
        np.ascontiguousarray(w, dtype=np.float64),
        np.ascontiguousarray(blocks, dtype=np.float64),
        ACCURACY[accuracy],
        int(max_iter),
        DEPENDENCE_TOLERANCE,
        RANK_RTOL,
        RANGE_TOLERANCE,
        CERTIFICATE_RADIUS,
    )
    return BatchResult(forces, codes, iterations)


def solve_batch(
    problems: Sequence[GraspProblem], faces: int, pyramid: str = "outer", accuracy: str = "high", max_iter: int = 10_000
) -> BatchResult:
    """Solve many grasps of one size; raises ValueError for mixed sizes."""
    return solve_stacked(*stack_problems(problems, faces, pyramid), accuracy=accuracy, max_iter=max_iter)


def prepare_batch() -> None:
    """Compile the batch loop for its array types with a tiny batch (outside any timing)."""
    from problems.paper import paper_example

    solve_batch([paper_example(1)], 4)
