"""The real-time solver of ``dual-exact-newton`` on soft-finger contacts and normal bounds
(``methods.realtime``): ``contact_newton``'s kernel on one grasp per call, in a buffer made by the
constructor, as the exact batch on these models runs it (``contact_batch_kernel``: lam = 0 starts
for a new G, the certificate's force scale ||w||); ``step`` starts from the last answer's lam.

The contact layout (which contacts are soft, the bounds) is fixed by the constructor; each call
gives G (6 x cols in the contacts' own coordinates, cols = 3n + the soft contacts), w and mu. The
statuses: ``optimal``; ``infeasible`` (a Farkas certificate: the bounded contacts cannot reach the
wrench); ``forces_unbounded`` (a dual ray of the cones: no balancing forces below a radius);
``iteration_limit`` (``CONTACT_FALLBACK_STEPS`` Newton steps: no interior point on these models);
``numerical_error``. NaN or infinite data raise ValueError."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from graspbench.problems.contract import Status

from ..compiled.codes import NEWTON_GAVE_UP, NEWTON_INFEASIBLE, NEWTON_NUMERICAL, NEWTON_OPTIMAL
from ..realtime import _F64, _W_SHAPE, RealtimeSolver
from .contact_newton import contact_kernels, contact_layout
from .dual_exact_newton import CONTACT_FALLBACK_STEPS
from .reduced_dual import CERTIFICATE_RADIUS


def _per_contact(value: Any, n: int, name: str) -> list[float | None]:
    if value is None:
        return [None] * n
    items = [value] * n if np.ndim(value) == 0 else list(value)
    if len(items) != n:
        raise ValueError(f"{name} must be a number or {n} values (None for none), got {len(items)}")
    out = []
    for v in items:
        if v is None:
            out.append(None)
            continue
        x = float(v)
        if not math.isfinite(x) or x < 0.0 or (name == "torsion" and x == 0.0):
            raise ValueError(
                f"{name} must be {'positive' if name == 'torsion' else 'nonnegative'} and finite, got {v!r}"
            )
        out.append(x)
    return out


class ContactRealtime(RealtimeSolver):
    """``dual-exact-newton`` on soft contacts and normal bounds: see the module text."""

    def __init__(
        self,
        method: str,
        n: int,
        faces: int | None = None,
        pyramid: str = "outer",
        accuracy: str = "high",
        torsion: Any = None,
        min_normal: Any = None,
        max_normal: Any = None,
    ) -> None:
        super().__init__(method, n, faces, pyramid, accuracy)
        torsion_list = _per_contact(torsion, self.n, "torsion")
        lo, hi = _per_contact(min_normal, self.n, "min_normal"), _per_contact(max_normal, self.n, "max_normal")
        for i, (a, b) in enumerate(zip(lo, hi, strict=True)):
            if a is not None and b is not None and a > b:
                raise ValueError(f"min_normal must be <= max_normal at contact {i}, got {a} > {b}")
        self._layout = contact_layout(np.ones(self.n), torsion_list, lo, hi)
        self._kernels = contact_kernels("numba")
        cols = self._layout.cols
        self._g_shape = (6, cols)
        self._f_shape = (cols,)
        self.forces = np.full(cols, np.nan)
        self._scaled = np.empty((6, cols))
        self._mu = np.ones(self.n)
        self._column_scale = np.ones(cols)
        self._soft = self._layout.offsets[:-1][self._layout.torsion > 0.0] + 3  # the tn columns
        self._zero = np.zeros(6)
        self._work = np.empty(self._kernels.work_size(self.n, cols))
        self._at = self._kernels.outputs_at(self.n, cols)
        self._steps = 0
        self._warm_up()

    def _warm_up(self) -> None:
        rng = np.random.default_rng(0)
        g = rng.normal(size=self._g_shape)
        w = rng.normal(size=6)
        self.solve(g, w, 0.7)
        self.step(0.9 * w)
        self._ready = False
        self._steps = 0
        self.forces[:] = np.nan

    def _as_grasp(self, G: Any) -> np.ndarray:
        try:
            arr = np.asarray(G, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"G must be a 6 x {self._g_shape[1]} array of numbers, got {type(G).__name__}") from None
        if arr.shape != self._g_shape:
            raise ValueError(
                f"G must be 6 x {self._g_shape[1]} (3 columns a contact, 4 for a soft one), got shape {arr.shape}"
            )
        return arr

    def _check_out(self, out: Any) -> np.ndarray:
        if type(out) is not np.ndarray or out.dtype != _F64 or out.shape != self._f_shape or not out.flags.writeable:
            raise ValueError(f"out must be a writable float64 array of shape ({self._f_shape[0]},)")
        return out

    def _result(self, code: int, out: np.ndarray) -> tuple[Status, np.ndarray]:
        from ..compiled.contact_newton import H_REACH, H_STEPS

        self._steps = int(self._work[H_STEPS])
        cols = self._f_shape[0]
        if code == NEWTON_OPTIMAL:
            np.multiply(self._work[self._at + 6 : self._at + 6 + cols], self._column_scale, out=out)
            return Status.OPTIMAL, out
        out[:] = np.nan
        if code == NEWTON_INFEASIBLE:
            return (Status.INFEASIBLE if self._work[H_REACH] == 1.0 else Status.FORCES_UNBOUNDED), out
        if code == NEWTON_GAVE_UP:
            return Status.ITERATION_LIMIT, out
        assert code == NEWTON_NUMERICAL
        return Status.NUMERICAL_ERROR, out

    def solve(self, G: Any, w: Any, mu: Any, out: np.ndarray | None = None) -> tuple[Status, np.ndarray]:
        """The forces for G (6 x cols), w (6) and mu (a number or n), from lam = 0."""
        if type(G) is not np.ndarray or G.dtype is not _F64 or G.shape != self._g_shape:
            G = self._as_grasp(G)
        if type(w) is not np.ndarray or w.dtype is not _F64 or w.shape != _W_SHAPE:
            w = self._as_wrench(w)
        mu = self._as_mu(mu)
        if not (np.all(np.isfinite(G)) and np.all(np.isfinite(w))):
            self._ready = False
            raise ValueError("G and w must be finite (a NaN or an infinity was given)")
        if not (np.all(np.isfinite(mu)) and np.all(mu > 0.0)):
            self._ready = False
            raise ValueError("mu must be finite and positive at every contact")
        self._mu[:] = mu
        # x = W f: a soft contact's tn column times mu_t / mu (methods.native.contact_newton)
        self._column_scale[self._soft] = (
            self._layout.torsion[self._layout.torsion > 0.0] / self._mu[self._layout.torsion > 0.0]
        )
        np.multiply(G, self._column_scale, out=self._scaled)
        lay = self._layout
        self._kernels.setup(
            self._scaled, np.ascontiguousarray(w), self._mu, lay.lo, lay.hi, lay.offsets, self._zero, 0.0,
            self.tol, CONTACT_FALLBACK_STEPS, CERTIFICATE_RADIUS, self._work,
        )  # fmt: skip
        code = self._kernels.solve(self._work)
        self._ready = True
        return self._result(code, self.forces if out is None else self._check_out(out))

    def step(self, w: Any, out: np.ndarray | None = None) -> tuple[Status, np.ndarray]:
        """A new wrench on the last solve's G and mu, from the last answer's lam."""
        if not self._ready:
            self._need_solve()
        if type(w) is not np.ndarray or w.dtype is not _F64 or w.shape != _W_SHAPE:
            w = self._as_wrench(w)
        if not np.all(np.isfinite(w)):
            raise ValueError("G and w must be finite (a NaN or an infinity was given)")
        lam = self._work[self._at : self._at + 6].copy()
        self._kernels.set_wrench(np.ascontiguousarray(w), self._zero, 0.0, self._work)
        code = self._kernels.solve_warm(self._work, lam)
        if code not in (NEWTON_OPTIMAL, NEWTON_INFEASIBLE):
            code = self._kernels.solve(self._work)
        return self._result(code, self.forces if out is None else self._check_out(out))

    @property
    def iterations(self) -> int:
        """The last call's Newton steps."""
        return self._steps
