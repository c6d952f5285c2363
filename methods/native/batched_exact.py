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

Soft-finger contacts and normal bounds (grasps of one contact layout): ``contact_newton``'s method
in its own compiled loop (``methods.compiled.contact_batch_kernel``), no interior point behind it
(as ``dual-exact-newton`` on these models: more Newton steps instead); torque rows are not
expressible here (ValueError), as in ``dual-exact-newton``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
from graspbench.problems import GraspProblem
from graspbench.problems.formulation import RANGE_TOLERANCE, RANK_RTOL

from ..base import ACCURACY, Status
from .batched import BatchResult, run_shared
from .dual_exact_newton import CONTACT_FALLBACK_STEPS, DualExactNewton
from .reduced_dual import CERTIFICATE_RADIUS
from .socp_ipm import SocpIpm

NEWTON_MAX_STEPS = DualExactNewton.options["max_iter"]
IPM_MAX_ITER = SocpIpm.options["max_iter"]


def exact_batch_kernels() -> tuple[Callable, Callable]:
    """The compiled loops (numba, cached on disk): (on the calling thread, on numba's threads)."""
    from ..compiled.cone_batch_kernel import run_exact_batch, run_exact_batch_serial

    return run_exact_batch_serial, run_exact_batch


def stack_exact(problems: Sequence[GraspProblem]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(G, w, mu) stacked: K x 6 x 3n, K x 6, K x n; all grasps must have one n and be point
    contacts without limits (the others: :func:`solve_exact_batch`)."""
    if any(p.grasp.features for p in problems):
        raise ValueError("stacked exact batches take point contacts without limits; solve_exact_batch takes the others")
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
    """Solve many grasps of one size on the exact cones; raises ValueError for mixed sizes (or,
    with soft contacts or bounds, mixed contact layouts, and for torque rows)."""
    if any(p.grasp.features for p in problems):
        steps = max(int(max_iter), CONTACT_FALLBACK_STEPS) if fallback else int(max_iter)
        return solve_contact_batch(problems, accuracy, steps, threads)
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


def stack_contacts(problems: Sequence[GraspProblem]) -> tuple[np.ndarray, ...]:
    """(G / W, w, mu, lo, hi, offsets, W) stacked for ``contact_batch_kernel``: K x 6 x cols in the
    scaled variables x = W f, K x 6, K x n (three), the shared offsets (n + 1), K x cols."""
    layouts = {tuple(p.grasp.dims.tolist()) for p in problems}
    if len(layouts) != 1:
        raise ValueError(f"a batch needs grasps of one contact layout, got {len(layouts)} (contact dimensions differ)")
    if any(p.grasp.torque_rows.shape[0] for p in problems):
        raise ValueError("the exact batch cannot express joint-torque rows (as dual-exact-newton)")
    weights = np.stack([p.grasp.weights for p in problems])
    g = np.ascontiguousarray(np.stack([p.grasp.grasp_matrix for p in problems]) / weights[:, None, :])
    w = np.ascontiguousarray(np.stack([p.wrench for p in problems]), dtype=np.float64)
    per = [np.ascontiguousarray(np.stack([getattr(p.grasp, k) for p in problems]), dtype=np.float64)
           for k in ("mu", "min_normal", "max_normal")]  # fmt: skip
    offsets = np.ascontiguousarray(problems[0].grasp.offsets, dtype=np.int64)
    return g, w, *per, offsets, weights


def solve_contact_batch(
    problems: Sequence[GraspProblem], accuracy: str = "high", max_iter: int = 300, threads: int | None = None
) -> BatchResult:
    """Soft or bounded grasps of one layout: ``contact_batch_kernel``'s loop; forces back as the
    contacts' own (f = x / W). A Farkas certificate reads ``infeasible``, a cone ray
    ``forces_unbounded`` (``BatchResult.ray_status``)."""
    from ..compiled.contact_batch_kernel import run_contact_batch, run_contact_batch_serial

    *data, weights = stack_contacts(problems)
    arguments = (*data, ACCURACY[accuracy], int(max_iter), CERTIFICATE_RADIUS)
    result = run_shared(run_contact_batch_serial, run_contact_batch, arguments, len(problems), threads)
    return dataclasses.replace(result, forces=result.forces / weights, ray_status=Status.FORCES_UNBOUNDED)
