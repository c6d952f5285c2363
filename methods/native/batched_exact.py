"""Batched exact-cone solving: K grasps of the same n, ``dual-exact-newton`` in one compiled loop.

For each grasp the loop runs ``dual-exact-newton``'s method (``methods.compiled.cone_newton``: the
semismooth Newton method on the six-dimensional dual, from lam = 0) and, where it gives up, its
fallback: the compiled null-space setup of one grasp (``problems.setup_kernel``), the range check
and ``socp-ipm``'s interior point (``methods.compiled.cone_kernels.socp_ipm_core``), in work buffers
allocated once per share of the grasps, with no Python between grasps. Statuses as
``dual-exact-newton``: ``optimal`` only when a stopping test held (the Newton method's residual and
duality gap, or the interior point's cone slack and gap, within tol), ``forces_unbounded`` with a
dual ray (no balancing forces below a radius), ``infeasible`` for a wrench outside range(G),
``iteration_limit`` and ``numerical_error`` otherwise.
``graspbench solve --batch --cone exact`` and ``graspbench bench`` use it; the pyramid's batch is
``methods.batched``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
from graspbench.problems import GraspProblem
from graspbench.problems.formulation import RANGE_TOLERANCE, RANK_RTOL

from ..base import ACCURACY, Status
from .batched import BatchResult, run_shared
from .dual_exact_newton import DualExactNewton
from .reduced_dual import CERTIFICATE_RADIUS
from .socp_ipm import SocpIpm

NEWTON_MAX_STEPS = DualExactNewton.options["max_iter"]
IPM_MAX_ITER = SocpIpm.options["max_iter"]


def exact_batch_kernels() -> tuple[Callable, Callable]:
    """The compiled loops (numba, cached on disk): (on the calling thread, on numba's threads)."""
    from ..compiled.cone_batch_kernel import run_exact_batch, run_exact_batch_serial

    return run_exact_batch_serial, run_exact_batch


def stack_exact(problems: Sequence[GraspProblem]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(G, w, mu) stacked: K x 6 x 3n, K x 6, K x n; all grasps must have one n."""
    sizes = {p.n_contacts for p in problems}
    if len(sizes) != 1:
        raise ValueError(f"a batch needs grasps of one size, got n = {sorted(sizes)}")
    g = np.ascontiguousarray(np.stack([p.grasp.grasp_matrix for p in problems]), dtype=np.float64)
    w = np.ascontiguousarray(np.stack([p.wrench for p in problems]), dtype=np.float64)
    mu = np.ascontiguousarray(np.stack([p.grasp.mu for p in problems]), dtype=np.float64)
    return g, w, mu


def solve_exact_stacked(
    g: np.ndarray,
    w: np.ndarray,
    mu: np.ndarray,
    accuracy: str = "high",
    max_iter: int = NEWTON_MAX_STEPS,
    threads: int | None = None,
    fallback: bool = True,
) -> BatchResult:
    """Solve stacked data (see :func:`stack_exact`) on ``threads`` threads (default: every core;
    fewer for a small batch), in contiguous shares handed out as threads come free. ``max_iter`` and
    ``fallback`` are ``dual-exact-newton``'s options (the Newton method's step cap; the interior point
    where it gives up, with socp-ipm's cap, or ``iteration_limit`` / ``numerical_error``)."""
    serial, parallel = exact_batch_kernels()
    steps = (int(max_iter), bool(fallback), IPM_MAX_ITER)
    arguments = (g, w, mu, ACCURACY[accuracy], *steps, RANK_RTOL, RANGE_TOLERANCE, CERTIFICATE_RADIUS)
    result = run_shared(serial, parallel, arguments, len(g), threads)
    return dataclasses.replace(result, ray_status=Status.FORCES_UNBOUNDED)


def solve_exact_batch(
    problems: Sequence[GraspProblem],
    accuracy: str = "high",
    max_iter: int = NEWTON_MAX_STEPS,
    threads: int | None = None,
    fallback: bool = True,
) -> BatchResult:
    """Solve many grasps of one size on the exact cones; raises ValueError for mixed sizes."""
    data = stack_exact(problems)
    return solve_exact_stacked(*data, accuracy=accuracy, max_iter=max_iter, threads=threads, fallback=fallback)


def prepare_exact_batch() -> None:
    """Compile both loops with a tiny batch (outside any timing) and start numba's thread pool."""
    from graspbench.problems.paper import paper_example

    serial, parallel = exact_batch_kernels()
    arguments = (
        *stack_exact([paper_example(1)] * 2),
        1e-9,
        5,
        True,
        10,
        RANK_RTOL,
        RANGE_TOLERANCE,
        CERTIFICATE_RADIUS,
    )
    serial(*arguments)
    parallel(*arguments, 2)
