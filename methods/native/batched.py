"""Batched solving: K grasps of the same n and m at once, setup and solve in one compiled loop.

For each grasp the loop runs the compiled null-space setup (``problems.setup_kernel``: one
pivoted QR of G^T, R = F N, b = F f_p) and the compiled dual active set of ``dual-active-set``
(``methods.compiled.kernels.dual_active_set``), with no Python between grasps. The statuses follow
``dual-active-set``: ``optimal`` only with a verified KKT point; ``infeasible`` with a Farkas
certificate (or a wrench outside range(G)); ``iteration_limit`` and ``numerical_error`` otherwise.

This is the throughput path for many independent grasps (a grasp planner scoring candidates);
``graspbench solve --batch`` and ``graspbench bench`` use it. The grasps are split into
contiguous shares that the threads take as they come free (numba's ``prange``; by default every
core), each solved in a workspace allocated once, so that a grasp costs its arithmetic and nothing
else.

Grasps with soft-finger contacts, normal bounds or torque rows (one contact layout) take
``dual-active-set``'s one-problem path grasp after grasp (:func:`solve_contact_batch`: its numpy
setup, the dense core on the faces and limit rows, ``methods.native.limit_rows``), a loop in Python:
the compiled setup of this loop takes 3-entry pyramid blocks alone. Not a throughput path yet.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from graspbench.problems import GraspProblem, check_faces, check_pyramid
from graspbench.problems.formulation import RANGE_TOLERANCE, RANK_RTOL
from graspbench.problems.pyramid import pyramid_faces

from ..base import ACCURACY, Status
from ..compiled.codes import BATCH_CAPPED, BATCH_INFEASIBLE, BATCH_NUMERICAL, BATCH_OPTIMAL, BATCH_UNBALANCEABLE
from .dual_active_set import DEPENDENCE_TOLERANCE
from .reduced_dual import CERTIFICATE_RADIUS

# Grasps are split into this many shares per thread (see solve_stacked); a batch uses no more
# threads than it has MIN_GRASPS_PER_THREAD grasps per thread (waking a thread costs more than a
# few grasps).
SHARES_PER_THREAD = 16
MIN_GRASPS_PER_THREAD = 256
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
    threads: int = 1  # threads that solved the batch
    # What a certified dual ray means: infeasible on the pyramids (a polyhedral Farkas certificate);
    # on the exact cones only that no forces below a radius balance the wrench (forces_unbounded).
    ray_status: Status = Status.INFEASIBLE

    @property
    def statuses(self) -> list[Status]:
        return [self.ray_status if int(c) == BATCH_INFEASIBLE else STATUS_OF_CODE[int(c)] for c in self.codes]


def batch_kernels() -> tuple[Callable, Callable]:
    """The compiled batch loops (numba, cached on disk): (on the calling thread, on numba's
    threads); :func:`prepare_batch` loads or compiles them outside any timing."""
    from ..compiled.batch_kernel import run_batch, run_batch_serial

    return run_batch_serial, run_batch


def _kernel_arguments(g: np.ndarray, w: np.ndarray, blocks: np.ndarray, accuracy: str, max_iter: int) -> tuple:
    return (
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


def stack_problems(problems: Sequence[GraspProblem], faces: int, pyramid: str) -> tuple[np.ndarray, ...]:
    """(G, w, face blocks) stacked: K x 6 x 3n, K x 6, K x n x m x 3; all grasps must have one n
    and be point contacts without limits (the others: :func:`solve_batch`)."""
    if any(p.grasp.features for p in problems):
        raise ValueError("stacked batches take point contacts without limits; solve_batch takes the others")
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


def max_threads() -> int:
    """The most threads a batch may use: numba's thread pool (every core, unless NUMBA_NUM_THREADS
    says fewer)."""
    from numba import config

    return int(config.NUMBA_NUM_THREADS)


def check_threads(threads: int) -> int:
    """``threads`` as an int in 1..max_threads(); ValueError (one line) otherwise."""
    most = max_threads()
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or not 1 <= threads <= most:
        raise ValueError(f"threads must be an integer in [1, {most}] (the cores numba may use), got {threads!r}")
    return int(threads)


def solve_stacked(
    g: np.ndarray,
    w: np.ndarray,
    blocks: np.ndarray,
    accuracy: str = "high",
    max_iter: int = 10_000,
    threads: int | None = None,
) -> BatchResult:
    """Solve stacked data (see :func:`stack_problems`) in one compiled loop; ``threads`` (default:
    :func:`max_threads`; fewer for a small batch) solve contiguous shares of the grasps, each in a
    workspace of its own."""
    serial, parallel = batch_kernels()
    return run_shared(serial, parallel, _kernel_arguments(g, w, blocks, accuracy, max_iter), len(g), threads)


def run_shared(
    serial: Callable[..., tuple], parallel: Callable[..., tuple], arguments: tuple, count: int, threads: int | None
) -> BatchResult:
    """A batch kernel over ``count`` grasps: the serial one on one thread (a small batch, or
    ``threads=1``), else the parallel one on ``threads`` (default :func:`max_threads`) threads."""
    import numba

    threads = max_threads() if threads is None else check_threads(threads)
    threads = min(threads, max(1, count // MIN_GRASPS_PER_THREAD))
    if threads == 1:
        return BatchResult(*serial(*arguments), threads)
    # Many more shares than threads, handed out one at a time as threads come free: a core slowed
    # by something else then takes fewer shares instead of holding up the whole batch.
    shares = min(count, threads * SHARES_PER_THREAD)
    previous = numba.get_num_threads()
    numba.set_num_threads(threads)
    previous_chunk = numba.set_parallel_chunksize(1)
    try:
        forces, codes, iterations = parallel(*arguments, shares)
    finally:
        numba.set_parallel_chunksize(previous_chunk)
        numba.set_num_threads(previous)
    return BatchResult(forces, codes, iterations, threads)


def solve_batch(
    problems: Sequence[GraspProblem],
    faces: int,
    pyramid: str = "outer",
    accuracy: str = "high",
    max_iter: int = 10_000,
    threads: int | None = None,
) -> BatchResult:
    """Solve many grasps of one size; raises ValueError for mixed sizes (mixed contact layouts
    where a grasp has soft contacts or limits)."""
    if any(p.grasp.features for p in problems):
        return solve_contact_batch(problems, faces, pyramid, accuracy, max_iter)
    data = stack_problems(problems, faces, pyramid)
    return solve_stacked(*data, accuracy=accuracy, max_iter=max_iter, threads=threads)


def prepare_batch() -> None:
    """Compile both batch loops for their array types with a tiny batch (outside any timing), and
    start numba's thread pool."""
    from graspbench.problems.paper import paper_example

    serial, parallel = batch_kernels()
    arguments = _kernel_arguments(*stack_problems([paper_example(1)] * 2, 4, "outer"), "high", 10)
    serial(*arguments)
    parallel(*arguments, 2)


def solve_contact_batch(
    problems: Sequence[GraspProblem], faces: int, pyramid: str = "outer", accuracy: str = "high", max_iter: int = 10_000
) -> BatchResult:
    """Soft, bounded or torque-limited grasps of one contact layout: ``dual-active-set`` on each
    (module text); the same batch codes, forces as the contacts' own."""
    from graspbench.problems import build_formulation

    from ..compiled.codes import AS_CAPPED, AS_INFEASIBLE, AS_OPTIMAL
    from .dual_active_set import DualActiveSet

    layouts = {tuple(p.grasp.dims.tolist()) for p in problems}
    if len(layouts) != 1:
        raise ValueError(f"a batch needs grasps of one contact layout, got {len(layouts)} (contact dimensions differ)")
    method = DualActiveSet()
    options = DualActiveSet.resolve_options({"accuracy": accuracy, "max_iter": max_iter})
    cols = problems[0].n_vars
    forces = np.full((len(problems), cols), np.nan)
    codes = np.zeros(len(problems), dtype=np.int64)
    iterations = np.zeros(len(problems), dtype=np.int64)
    code_of = {
        Status.OPTIMAL: AS_OPTIMAL,
        Status.ITERATION_LIMIT: AS_CAPPED,
        Status.INFEASIBLE: AS_INFEASIBLE,
    }
    for k, problem in enumerate(problems):
        result = method.solve(build_formulation(problem, faces, pyramid), options)
        codes[k] = code_of.get(result.status, BATCH_NUMERICAL)
        iterations[k] = result.iterations
        if result.status is Status.OPTIMAL:
            forces[k] = result.forces
    return BatchResult(forces, codes, iterations, 1)
