"""The real-time solver of ``dual-active-set`` and ``dual-exact-newton`` (``methods.realtime``): one
compiled call from (G, w, mu) to the forces, the batches' per-grasp code on one grasp
(``methods.compiled.realtime_kernel``), in buffers made by the constructor.

The call goes through the kernel's compiled entry point for one signature, without numba's type
dispatch; so the arguments are checked here first (type, dtype and shape: a few comparisons), and
anything else (lists, other dtypes, a mu given as a number) is converted once on a slow path. G and
w may have any strides (the kernel copies G into its buffer). The statuses are those of the batch
(``methods.native.batched``'s and ``batched_exact``'s), with the same settings as the methods'
defaults (``accuracy``, the cycle guard, the Newton step cap and socp-ipm behind it).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from graspbench.problems.formulation import RANGE_TOLERANCE, RANK_RTOL
from graspbench.problems.pyramid import pyramid_faces

from ..base import Status
from ..compiled.codes import REALTIME_BAD_DATA, REALTIME_BAD_MU
from ..realtime import _F64, _W_SHAPE, RealtimeSolver
from .batched import STATUS_OF_CODE, BatchResult
from .dual_active_set import DEPENDENCE_TOLERANCE, DualActiveSet
from .dual_exact_newton import DualExactNewton
from .reduced_dual import CERTIFICATE_RADIUS
from .socp_ipm import SocpIpm

SIGNATURE = (
    "int64(float64[:, :], float64[:], float64[:], float64[::1], int64[::1], boolean[::1], float64[:, ::1], boolean)"
)
BAD_INPUT = {
    REALTIME_BAD_DATA: "G and w must be finite (a NaN or an infinity was given)",
    REALTIME_BAD_MU: "mu must be finite and positive at every contact",
}


def statuses(ray: Status) -> list[Status]:
    """The batch's status of each code, as a list (indexing is the cheapest lookup a call can make),
    read through the batch's own mapping: a certified dual ray is ``ray`` (``infeasible`` on the
    pyramids; on the exact cones ``forces_unbounded``, as the exact batch and dual-exact-newton
    answer it: no balancing forces below a radius)."""
    codes = np.array(sorted(STATUS_OF_CODE), dtype=np.int64)
    return BatchResult(np.empty((codes.size, 0)), codes, np.zeros_like(codes), ray_status=ray).statuses


def entry_point(kernel: Any) -> Any:
    """The kernel's compiled entry point for :data:`SIGNATURE` (compiled or loaded from numba's cache)."""
    return kernel.compile(SIGNATURE)


class CompiledRealtime(RealtimeSolver):
    """``dual-active-set`` (pyramid) or ``dual-exact-newton`` (exact cones) in compiled code."""

    def __init__(
        self, method: str, n: int, faces: int | None = None, pyramid: str = "outer", accuracy: str = "high"
    ) -> None:
        super().__init__(method, n, faces, pyramid, accuracy)
        try:
            from ..compiled import realtime_kernel as rk
        except ImportError:
            raise ValueError(f"RealtimeSolver({method!r}) needs numba (the optional extra 'fast')") from None
        if self.faces is not None:
            floats, ints, flags = rk.pyramid_sizes(self.n, self.faces)
            kernel = rk.pyramid_call
            self._statuses = statuses(Status.INFEASIBLE)
        else:
            floats, ints, flags = rk.exact_sizes(self.n)
            kernel = rk.exact_call
            self._statuses = statuses(Status.FORCES_UNBOUNDED)
        self._fwork = np.zeros(floats)
        self._iwork = np.zeros(ints, dtype=np.int64)
        self._flags = np.zeros(flags, dtype=np.bool_)
        fw, iw = self._fwork, self._iwork
        fw[rk.F_ACCURACY], fw[rk.F_DEP_TOL], fw[rk.F_RANGE_TOL] = self.tol, DEPENDENCE_TOLERANCE, RANGE_TOLERANCE
        fw[rk.F_CERTIFICATE], fw[rk.F_RANK_TOL] = CERTIFICATE_RADIUS, RANK_RTOL
        iw[rk.I_CONTACTS], iw[rk.I_FACES] = self.n, self.faces or 0
        if self.faces is not None:
            iw[rk.I_MAX_ITER] = DualActiveSet.options["max_iter"]
            unit = pyramid_faces(self.faces, 1.0, self.pyramid)  # each face [-mu_eff, cos, sin]: linear in mu
            start = rk.FLOAT_HEADER
            fw[start : start + unit.size] = unit.ravel()
        else:
            iw[rk.I_MAX_ITER] = SocpIpm.options["max_iter"]
            iw[rk.I_NEWTON_STEPS] = DualExactNewton.options["max_iter"]
            iw[rk.I_FALLBACK] = DualExactNewton.options["fallback"] == "ipm"
        self._iterations_at = rk.I_ITERATIONS
        self._call = entry_point(kernel)
        self._mu_one = np.ones(1)
        self._mu_value = 1.0
        self._mu_shapes = ((self.n,), (1,))
        self._no_grasp = np.zeros((6, 0))  # a step's G argument: the kernel keeps the last solve's
        self._warm_up()

    def _warm_up(self) -> None:
        """Solve and step a sample grasp of n contacts, so that everything the calls touch is
        compiled and loaded; the buffers are then as a fresh solver's."""
        g, w = self._sample()
        self.solve(g, w, 0.7)
        self.step(0.9 * w)
        self.solve(g, w, np.full(self.n, 0.7))
        self._iwork[self._iterations_at] = 0
        self._ready = False
        self.forces[:] = np.nan

    def solve(self, G: Any, w: Any, mu: Any, out: np.ndarray | None = None) -> tuple[Status, np.ndarray]:
        """The forces for grasp matrix G (6 x 3n), wrench w (6) and friction mu (a number or n)."""
        if type(G) is not np.ndarray or G.dtype is not _F64 or G.shape != self._g_shape:
            G = self._as_grasp(G)
        if type(w) is not np.ndarray or w.dtype is not _F64 or w.shape != _W_SHAPE:
            w = self._as_wrench(w)
        if type(mu) is float:
            if mu != self._mu_value:
                self._mu_one[0] = self._mu_value = mu
            mu = self._mu_one
        elif type(mu) is not np.ndarray or mu.dtype is not _F64 or mu.shape not in self._mu_shapes:
            mu = self._as_mu(mu)
        out = self.forces if out is None else self._check_out(out)
        code = self._call(G, w, mu, self._fwork, self._iwork, self._flags, out, False)
        if code in BAD_INPUT:
            self._ready = False
            raise ValueError(BAD_INPUT[code])
        self._ready = True
        return self._statuses[code], out

    def step(self, w: Any, out: np.ndarray | None = None) -> tuple[Status, np.ndarray]:
        """A new wrench on the last solve's G and mu, warm-started from its answer."""
        if not self._ready:
            self._need_solve()
        if type(w) is not np.ndarray or w.dtype is not _F64 or w.shape != _W_SHAPE:
            w = self._as_wrench(w)
        out = self.forces if out is None else self._check_out(out)
        code = self._call(self._no_grasp, w, self._mu_one, self._fwork, self._iwork, self._flags, out, True)
        if code in BAD_INPUT:
            raise ValueError(BAD_INPUT[code])
        return self._statuses[code], out

    @property
    def iterations(self) -> int:
        """The last call's iterations (active-set changes, or Newton steps plus interior-point ones)."""
        return int(self._iwork[self._iterations_at])
