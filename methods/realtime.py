"""A controller's entry point: a solver made once per grasp size and method, called every cycle.

    s = RealtimeSolver("dual-active-set", n=4, faces=8)     # compiles and warms up here
    status, f = s.solve(G, w, mu)       # G 6 x 3n, w 6, mu a number or n numbers; f n x 3
    status, f = s.step(w2)              # the same G and mu, a new wrench, warm-started

``status`` is a string of ``problems.contract.Status`` (``optimal``, ``infeasible``,
``iteration_limit``, ``numerical_error``): the method's own status, as its batch path gives it
(``optimal`` only with a verified KKT point or the Newton method's stopping test, ``infeasible``
only with a Farkas certificate of the pyramids that passed its check, or a wrench outside range(G);
on the exact cones a dual ray is ``forces_unbounded``: no balancing forces below a radius). ``f`` is the
solver's own n x 3 array (rows [fn, ft1, ft2] per contact in its contact frame; NaN where there is
no answer), overwritten by the next call, or the caller's ``out=`` (float64, C-contiguous, n x 3).

Methods: ``dual-active-set`` (the pyramid, ``faces`` and ``pyramid`` apply) and ``dual-exact-newton``
(the exact cones) run the batches' compiled per-grasp code (``methods.native.realtime``); ``qp-daqp``
is the baseline: DAQP's one-call ``daqp.solve`` on the pyramid QP in its natural form (equalities
G f = -w beside the faces), its arrays written from G, w and mu every call as a DAQP user must
(``methods.adapters.daqp_realtime``). Bad arguments raise ValueError with a one-line message.

Contact models: ``RealtimeSolver("dual-exact-newton", n, torsion=..., min_normal=..., max_normal=...)``
(each a number or n, None for none: a contact with torsion is a soft finger) solves soft-finger
contacts and normal bounds (``methods.native.realtime_contacts``): G is then 6 x (3 + 1 per soft
contact) and f one flat vector ([fn, ft1, ft2(, tn)] per contact in order). The pyramid methods and
torque rows are not offered here.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from graspbench.problems import check_faces, check_pyramid
from graspbench.problems.contract import Status

from .base import ACCURACY

PYRAMID_METHODS = ("dual-active-set", "qp-daqp")
EXACT_METHODS = ("dual-exact-newton",)
REALTIME_METHODS = PYRAMID_METHODS + EXACT_METHODS
MAX_CONTACTS = 1024
_F64 = np.dtype(np.float64)
_W_SHAPE = (6,)


def _one_line(err: Exception) -> str:
    return " ".join(str(err).split())


class RealtimeSolver:
    """``RealtimeSolver(method, n, faces=None, pyramid="outer", accuracy="high")``: see the module text.

    Costs: the constructor compiles (or loads numba's on-disk cache: 1.5 s for the first in a
    process, several seconds on a cold cache, milliseconds for the next) and solves a sample grasp,
    so that no call compiles; every call then writes into
    buffers made there and allocates nothing.
    One solver per thread: the buffers are its state. ``iterations`` is the last call's count."""

    method: str
    n: int
    faces: int | None
    pyramid: str | None

    def __new__(cls, method: str, *args: Any, **kwargs: Any) -> RealtimeSolver:
        if cls is not RealtimeSolver:
            return super().__new__(cls)
        if method == "qp-daqp":
            from .adapters.daqp_realtime import DaqpRealtime

            return super().__new__(DaqpRealtime)
        if method == "dual-exact-newton" and any(
            kwargs.get(k) is not None for k in ("torsion", "min_normal", "max_normal")
        ):
            from .native.realtime_contacts import ContactRealtime

            return super().__new__(ContactRealtime)
        if method in ("dual-active-set", "dual-exact-newton"):
            from .native.realtime import CompiledRealtime

            return super().__new__(CompiledRealtime)
        raise ValueError(f"RealtimeSolver covers {', '.join(REALTIME_METHODS)}, not {method!r}")

    def __init__(
        self, method: str, n: int, faces: int | None = None, pyramid: str = "outer", accuracy: str = "high"
    ) -> None:
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or not 1 <= n <= MAX_CONTACTS:
            raise ValueError(f"n (the number of contacts) must be an integer in [1, {MAX_CONTACTS}], got {n!r}")
        if accuracy not in ACCURACY:
            raise ValueError(f"accuracy must be one of {', '.join(ACCURACY)}, got {accuracy!r}")
        self.method, self.n, self.accuracy, self.tol = method, int(n), accuracy, ACCURACY[accuracy]
        if method in PYRAMID_METHODS:
            if faces is None:
                raise ValueError(f"{method} solves on the m-face pyramid: give faces (an integer, 3 or more)")
            try:
                self.faces, self.pyramid = check_faces(faces), str(check_pyramid(pyramid))
            except ValueError as err:
                raise ValueError(_one_line(err)) from None
        else:
            if faces is not None:
                raise ValueError(f"{method} solves on the exact cones: faces and pyramid are for pyramid methods")
            self.faces, self.pyramid = None, None
        self._g_shape = (6, 3 * self.n)
        self._f_shape = (self.n, 3)
        self.forces = np.full(self._f_shape, np.nan)
        self._ready = False  # a step needs the G and mu of a successful solve

    def solve(
        self, G: Any, w: Any, mu: Any, out: np.ndarray | None = None
    ) -> tuple[Status, np.ndarray]:  # pragma: no cover - each subclass has its own
        raise NotImplementedError

    def step(self, w: Any, out: np.ndarray | None = None) -> tuple[Status, np.ndarray]:  # pragma: no cover
        raise NotImplementedError

    # The slow paths of the argument checks: a call with arrays of the right type, dtype and
    # shape never reaches them.
    def _as_grasp(self, G: Any) -> np.ndarray:
        try:
            arr = np.asarray(G, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"G must be a 6 x {3 * self.n} array of numbers, got {type(G).__name__}") from None
        if arr.shape != self._g_shape:
            raise ValueError(f"G must be 6 x {3 * self.n} (n = {self.n} contacts), got shape {arr.shape}")
        return arr

    @staticmethod
    def _as_wrench(w: Any) -> np.ndarray:
        try:
            arr = np.asarray(w, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"w must be 6 numbers (force, torque), got {type(w).__name__}") from None
        if arr.shape != _W_SHAPE:
            raise ValueError(f"w must be 6 numbers (force, torque), got shape {arr.shape}")
        return arr

    def _as_mu(self, mu: Any) -> np.ndarray:
        try:
            arr = np.asarray(mu, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"mu must be a number or {self.n} numbers, got {type(mu).__name__}") from None
        if arr.ndim == 0:
            arr = arr.reshape(1)
        if arr.shape not in ((1,), (self.n,)):
            raise ValueError(f"mu must be a number or {self.n} numbers (one a contact), got shape {arr.shape}")
        return np.ascontiguousarray(arr)

    def _check_out(self, out: Any) -> np.ndarray:
        if (
            type(out) is not np.ndarray
            or out.dtype != _F64
            or out.shape != self._f_shape
            or not out.flags.c_contiguous
            or not out.flags.writeable
        ):
            raise ValueError(f"out must be a writable C-contiguous float64 array of shape ({self.n}, 3)")
        return out

    def _sample(self) -> tuple[np.ndarray, np.ndarray]:
        """A grasp of n contacts for the constructor's warm-up calls (any finite data compiles the
        same code): contacts on a circle, their frames the world's, pushing up against a weight."""
        angles = 2.0 * np.pi * np.arange(self.n) / self.n
        blocks = []
        for a in angles:
            p = np.array([np.cos(a), np.sin(a), 0.0])
            skew = np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])
            frame = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])  # normal along z
            blocks.append(np.vstack([frame, skew @ frame]))
        return np.hstack(blocks), np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0])

    def _need_solve(self) -> None:
        if not self._ready:
            raise ValueError("step() needs a successful solve(G, w, mu) first: it keeps that call's G and mu")

    def __repr__(self) -> str:
        cone = f"faces={self.faces}, pyramid={self.pyramid!r}" if self.faces else "exact cones"
        return f"RealtimeSolver({self.method!r}, n={self.n}, {cone}, accuracy={self.accuracy!r})"
