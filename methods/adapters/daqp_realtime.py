"""The real-time baseline (``RealtimeSolver("qp-daqp", n, faces)``): DAQP as a controller would call
it, from the same numpy G, w and mu as ours, in its natural form and through its fastest call.

The pyramid QP min ||f||^2 s.t. G f = -w (six equality rows, DAQP's sense 5) and F f <= 0, with
f itself as the variable (no null-space setup: that would cost numpy an SVD a call). Its arrays are
made once; each ``solve`` writes what a new grasp changes (G's rows of A, the equalities' bounds
-w, the faces' mu column) and calls the one-call ``daqp.solve`` (a new grasp each call: faster
than setting up a ``daqp.Model``, as the bench measures). ``step`` is DAQP's own warm step: a
``daqp.Model`` set up on the last solve's arrays at the first step, warm from that answer's working
set, then per step its bounds updated (``Model.update``) and solved, keeping its working set.
DAQP's own C solve time of the last call is ``solve_time_s`` (its ``info["solve_time"]``).
"""

from __future__ import annotations

import math
from ctypes import c_int
from typing import Any

import numpy as np
from graspbench.problems.pyramid import pyramid_faces

from ..base import Status
from ..realtime import _F64, _W_SHAPE, RealtimeSolver
from .daqp_solver import ACTIVE_SENSE, EQUALITY_SENSE, EXITFLAGS, NO_BOUND

ITER_LIMIT = 10_000


class DaqpRealtime(RealtimeSolver):
    def __init__(
        self, method: str, n: int, faces: int | None = None, pyramid: str = "outer", accuracy: str = "high"
    ) -> None:
        super().__init__(method, n, faces, pyramid, accuracy)
        try:
            import daqp
        except ImportError:
            raise ValueError("RealtimeSolver('qp-daqp') needs daqp (pip install daqp)") from None
        self._daqp = daqp
        m, k = int(self.faces), 3 * self.n
        rows = 6 + self.n * m
        unit = pyramid_faces(m, 1.0, str(self.pyramid))  # [-mu_eff, cos, sin]: mu scales column 0
        self._a = np.zeros((rows, k))
        for i in range(self.n):
            self._a[6 + i * m : 6 + (i + 1) * m, 3 * i : 3 * i + 3] = unit
        # A's mu entries, A[6 + i m + j, 3 i] for contact i and face j, as one strided (n, m) view
        item = self._a.itemsize
        self._mu_block = np.lib.stride_tricks.as_strided(
            self._a.ravel()[6 * k :], shape=(self.n, m), strides=((m * k + 3) * item, k * item), writeable=True
        )
        self._mu_unit = unit[:, 0].copy()
        self._h, self._q = 2.0 * np.eye(k), np.zeros(k)
        self._upper = np.zeros(rows)
        self._lower = np.full(rows, -NO_BOUND)
        self._upper6, self._lower6 = self._upper[:6], self._lower[:6]
        self._flat = self.forces.reshape(-1)
        self._cold = np.zeros(rows, dtype=c_int)
        self._cold[:6] = EQUALITY_SENSE
        self._settings = {"primal_tol": self.tol, "iter_limit": ITER_LIMIT}
        self._mu_value: Any = None
        self._model: Any = None
        self._lam: np.ndarray | None = None
        self._info: dict[str, Any] = {}
        g, w = self._sample()  # DAQP's first calls, outside any timing
        self.solve(g, w, 0.7)
        self.step(w)
        self._ready, self._model = False, None

    @property
    def iterations(self) -> int:
        return int(self._info.get("iterations", 0))

    @property
    def solve_time_s(self) -> float:
        """DAQP's own C solve time of the last call (its ``info["solve_time"]``; setup not included)."""
        return float(self._info.get("solve_time", np.nan))

    def _write_mu(self, mu: Any) -> None:
        if type(mu) is float:
            if mu == self._mu_value:
                return
            if not (mu > 0.0 and math.isfinite(mu)):
                raise ValueError("mu must be finite and positive at every contact")
            np.multiply(self._mu_unit, mu, out=self._mu_block)
        else:
            values = self._as_mu(mu)
            if not (np.all(np.isfinite(values)) and np.all(values > 0.0)):
                raise ValueError("mu must be finite and positive at every contact")
            np.multiply(self._mu_unit, values[:, None], out=self._mu_block)
        self._mu_value = mu if type(mu) is float else None

    def _answer(self, raw: tuple, out: np.ndarray, arrays: tuple) -> tuple[Status, np.ndarray]:
        x, _, exitflag, info = raw
        self._info = info
        if exitflag == 1 and np.dot(x, x) == np.dot(x, x):  # optimal, and no NaN came in
            (self._flat if out is self.forces else out.reshape(-1))[:] = x
            self._lam = info["lam"]
            return Status.OPTIMAL, out
        if not all(np.isfinite(a).all() for a in arrays):
            self._ready = False
            raise ValueError("G and w must be finite (a NaN or an infinity was given)")
        out[:] = np.nan
        self._lam = None
        return EXITFLAGS.get(int(exitflag), (Status.NUMERICAL_ERROR, ""))[0], out

    def solve(self, G: Any, w: Any, mu: Any, out: np.ndarray | None = None) -> tuple[Status, np.ndarray]:
        if type(G) is not np.ndarray or G.dtype is not _F64 or G.shape != self._g_shape:
            G = self._as_grasp(G)
        if type(w) is not np.ndarray or w.dtype is not _F64 or w.shape != _W_SHAPE:
            w = self._as_wrench(w)
        self._write_mu(mu)
        out = self.forces if out is None else self._check_out(out)
        self._a[:6] = G
        np.negative(w, out=self._upper6)
        self._lower6[:] = self._upper6
        self._model = None  # a new grasp: the next step sets up a model on it
        raw = self._daqp.solve(self._h, self._q, self._a, self._upper, self._lower, self._cold, **self._settings)
        self._ready = True
        return self._answer(raw, out, (G, w))

    def step(self, w: Any, out: np.ndarray | None = None) -> tuple[Status, np.ndarray]:
        if not self._ready:
            self._need_solve()
        if type(w) is not np.ndarray or w.dtype is not _F64 or w.shape != _W_SHAPE:
            w = self._as_wrench(w)
        out = self.forces if out is None else self._check_out(out)
        np.negative(w, out=self._upper6)
        self._lower6[:] = self._upper6
        if self._model is None:  # set up once per grasp, warm from the last solve's working set
            sense = self._cold.copy()
            if self._lam is not None:
                sense[self._lam != 0.0] |= ACTIVE_SENSE
            self._model = self._daqp.Model()
            self._model.settings = self._settings
            self._model.setup(self._h, self._q, self._a, self._upper, self._lower, sense)
        else:
            self._model.update(bupper=self._upper, blower=self._lower)
        return self._answer(self._model.solve(), out, (w,))
