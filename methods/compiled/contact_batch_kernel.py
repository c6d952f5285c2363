"""The compiled loop of the exact batch on soft-finger contacts and normal bounds
(``methods.native.batched_exact``): ``contact_newton``'s method on K grasps of one contact layout,
in one buffer per share of the grasps, with no Python between grasps.

Each grasp starts from lam = 0 (the batch has no shared setup to give it the least-squares start;
where no lower bound binds the first Newton step from 0 is that least-squares step) and its
certificate's force scale is ||w|| (the one-problem driver's max(||w||, ||f_p||) needs f_p). A
Farkas certificate (the bounded contacts cannot reach the wrench) is ``BATCH_UNBALANCEABLE``: like
a wrench outside range(G) it proves that no forces exist (``infeasible``); a ray of the cones with
a finite radius is ``BATCH_INFEASIBLE`` (the exact batch's ``forces_unbounded``)."""

from __future__ import annotations

import numpy as np
from numba import prange

from .codes import BATCH_INFEASIBLE, BATCH_UNBALANCEABLE, NEWTON_INFEASIBLE, NEWTON_OPTIMAL
from .contact_newton import (  # every name the kernels read, for their interpreted copies
    CAP,
    H_REACH,
    H_STEPS,
    INSIDE,
    RIM,
    SURFACE,
    contact_setup,
    contact_solve,
    contact_work_size,
    outputs_offset,
    project_bounded,
)
from .jit import njit

__all__ = ["CAP", "INSIDE", "RIM", "SURFACE", "project_bounded", "run_contact_batch", "run_contact_batch_serial"]


@njit(cache=True, nogil=True)
def _run_range(g_all, w_all, mu_all, lo_all, hi_all, offsets, settings, first, last, forces, codes, iterations):
    tol, max_steps, radius = settings
    contacts = mu_all.shape[1]
    cols = g_all.shape[2]
    work = np.empty(contact_work_size(contacts, cols))
    start = np.zeros(6)
    at = outputs_offset(contacts, cols) + 6
    for j in range(first, last):
        contact_setup(
            g_all[j], w_all[j], mu_all[j], lo_all[j], hi_all[j], offsets, start, 0.0, tol, max_steps, radius, work
        )
        code = contact_solve(work)
        iterations[j] = int(work[H_STEPS])
        if code == NEWTON_OPTIMAL:
            for c in range(cols):
                forces[j, c] = work[at + c]
        if code == NEWTON_INFEASIBLE:
            code = BATCH_UNBALANCEABLE if work[H_REACH] == 1.0 else BATCH_INFEASIBLE
        codes[j] = code


@njit(cache=True, nogil=True)
def _outputs(count, cols):
    return np.full((count, cols), np.nan), np.zeros(count, dtype=np.int64), np.zeros(count, dtype=np.int64)


@njit(cache=True, nogil=True)
def run_contact_batch_serial(g_all, w_all, mu_all, lo_all, hi_all, offsets, tol, max_steps, radius):
    """Every grasp on the calling thread: (forces in x = W f, codes, Newton steps)."""
    forces, codes, iterations = _outputs(g_all.shape[0], g_all.shape[2])
    settings = (tol, max_steps, radius)
    _run_range(g_all, w_all, mu_all, lo_all, hi_all, offsets, settings, 0, g_all.shape[0], forces, codes, iterations)
    return forces, codes, iterations


@njit(cache=True, nogil=True, parallel=True)
def run_contact_batch(g_all, w_all, mu_all, lo_all, hi_all, offsets, tol, max_steps, radius, chunks):
    """The same in ``chunks`` contiguous shares run in parallel."""
    count = g_all.shape[0]
    forces, codes, iterations = _outputs(count, g_all.shape[2])
    settings = (tol, max_steps, radius)
    for chunk in prange(chunks):
        first = chunk * count // chunks
        last = (chunk + 1) * count // chunks
        _run_range(g_all, w_all, mu_all, lo_all, hi_all, offsets, settings, first, last, forces, codes, iterations)
    return forces, codes, iterations
