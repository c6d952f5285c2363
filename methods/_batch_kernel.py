"""The compiled batch loop of ``methods.batched`` (imported only when a batch is solved: it imports
numba at import time). numba's cache does not see edits to the kernels it calls
(``problems._setup_kernel``, ``methods._kernels``): clear ``__pycache__`` after changing them."""

from __future__ import annotations

import numpy as np
from numba import njit

from problems._setup_kernel import compiled_setup

from . import _kernels

_setup = compiled_setup()
_active_set = _kernels.dual_active_set
_ray_radius = _kernels.ray_radius


@njit(cache=True, nogil=True)
def run_batch(g_all, w_all, blocks_all, accuracy, max_iter, dep_tol, rank_tol, range_tol, certificate):
    """Setup and dual active set for each grasp; codes as in ``methods.batched``."""
    count, k = g_all.shape[0], g_all.shape[2]
    forces = np.full((count, k), np.nan)
    codes = np.zeros(count, dtype=np.int64)
    iterations = np.zeros(count, dtype=np.int64)
    empty = np.zeros(0, dtype=np.int64)
    for i in range(count):
        g, w = g_all[i], w_all[i]
        _, basis, _, _, _, f_p, r, b, residual, _ = _setup(g, w, blocks_all[i], rank_tol)
        if residual > range_tol:
            codes[i] = 4
            continue
        f, dual, _, its, code = _active_set(r, b, basis, f_p, w, empty, accuracy, max_iter, dep_tol)
        iterations[i] = its
        if code == 0:
            forces[i] = f
        elif code == 2:
            scale = max(1.0, np.sqrt(np.sum(f_p**2)), np.sqrt(np.sum(b**2)))
            code = 2 if _ray_radius(r, b, dual) > certificate * scale else 3
        codes[i] = code
    return forces, codes, iterations
