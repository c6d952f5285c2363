"""The grasp data model: contacts, grasps and problems as frozen dataclasses over numpy arrays.

Conventions (see the README):
- A contact force is expressed in its contact frame as ``[fn, ft1, ft2]``; ``fn`` along the inward
  normal, ``ft1``/``ft2`` along the tangents. Frames may be right- or left-handed.
- The grasp matrix maps stacked contact-frame forces to the object wrench:
  ``G_i = [R_i ; [p_i]x R_i]`` with ``R_i = [n t1 t2]`` (columns).
- Equilibrium is ``G f = -w`` for the external wrench ``w = [fx, fy, fz, tx, ty, tz]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

# Frames given in files are accepted when unit and orthogonal to this tolerance.
FRAME_TOLERANCE = 1e-6
# Positions, wrench components, grasp-matrix entries and mu must not exceed this magnitude: far
# below the overflow of the squares and products the formulations and solvers form, so a huge
# number is a clear error here rather than inf or a false status later.
MAX_MAGNITUDE = 1e12
# A field whose largest magnitude is below this (but not 0) is refused: its squares would underflow
# (norms of 1e-160 vectors are 0, an SVD of 1e-155 lever arms returns NaN). Tiny entries beside
# larger ones, such as 6e-17 for cos(pi/2) in a normal, are ordinary round-off and allowed.
MIN_MAGNITUDE = 1e-100
# A grasp's formulations hold dense (3n)^2 and (n m) x 3n matrices: beyond this, memory blows up.
MAX_CONTACTS = 1000


def one_line(text: str) -> str:
    """``text`` with newlines and other control characters escaped, so a message stays one line."""
    if text.isprintable():
        return text
    return "".join(ch if ch.isprintable() else ascii(ch)[1:-1] for ch in text)


class ProblemError(ValueError):
    """Invalid problem data. ``str(err)`` is a one-line message naming the field."""

    def __init__(self, field_name: str, message: str) -> None:
        self.field = one_line(field_name)
        super().__init__(f"{self.field}: {one_line(message)}")

    @property
    def message(self) -> str:
        """The message without the field name."""
        return str(self)[len(self.field) + 2 :]


def _only_numbers(value: Any, depth: int) -> bool:
    """True for numbers and lists of numbers nested at most ``depth`` deep (iterative: hostile
    documents nest deeply); strings and booleans are not numbers."""
    pending = [(value, 0)]
    while pending:
        item, level = pending.pop()
        if isinstance(item, np.ndarray):
            if item.dtype.kind not in "iuf" or level + item.ndim > depth:
                return False
        elif isinstance(item, (list, tuple)):
            if level >= depth:
                return False
            pending.extend((v, level + 1) for v in item)
        elif isinstance(item, (bool, np.bool_)) or not isinstance(item, (int, float, np.integer, np.floating)):
            return False
    return True


def _check_magnitude(arr: np.ndarray, field_name: str) -> None:
    if not np.all(np.isfinite(arr)):
        raise ProblemError(field_name, "must be finite (no NaN or inf)")
    largest = float(np.max(np.abs(arr), initial=0.0))
    if largest > MAX_MAGNITUDE:
        raise ProblemError(
            field_name, f"magnitude {largest:.3g} is out of range (at most {MAX_MAGNITUDE:g}; rescale the units)"
        )
    if 0.0 < largest < MIN_MAGNITUDE:
        raise ProblemError(
            field_name, f"magnitude {largest:.3g} is out of range (0 or at least {MIN_MAGNITUDE:g}; rescale the units)"
        )


def _frozen_array(value: Any, shape: tuple[int, ...], field_name: str) -> np.ndarray:
    expected = "x".join(str(s) for s in shape)
    if not _only_numbers(value, len(shape)):
        raise ProblemError(field_name, f"expected numbers of shape {expected}")
    try:
        arr = np.array(value, dtype=float)
    except OverflowError:
        raise ProblemError(field_name, f"a number is out of range (at most {MAX_MAGNITUDE:g})") from None
    except (TypeError, ValueError):
        raise ProblemError(field_name, f"expected numbers of shape {expected}") from None
    if arr.shape != shape:
        got = "x".join(str(s) for s in arr.shape) or "a scalar"
        raise ProblemError(field_name, f"expected shape {expected}, got {got}")
    _check_magnitude(arr, field_name)
    arr.setflags(write=False)
    return arr


def check_mu(mu: Any, field_name: str) -> float:
    if not _only_numbers(mu, 0):
        raise ProblemError(field_name, "friction coefficient must be a number")
    try:
        value = float(mu)
    except (TypeError, ValueError, OverflowError):
        raise ProblemError(field_name, f"friction coefficient is out of range (at most {MAX_MAGNITUDE:g})") from None
    if not np.isfinite(value) or value <= 0.0 or not MIN_MAGNITUDE <= value <= MAX_MAGNITUDE:
        raise ProblemError(
            field_name,
            f"friction coefficient must be > 0, in [{MIN_MAGNITUDE:g}, {MAX_MAGNITUDE:g}], got {value:g}",
        )
    return value


def default_tangents(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic right-handed tangents for a unit normal.

    ``t1`` is the coordinate axis least aligned with the normal (lowest index on ties), made
    orthogonal to it and normalized; ``t2 = n x t1``.
    """
    axis = np.zeros(3)
    axis[int(np.argmin(np.abs(normal)))] = 1.0
    t1 = axis - axis.dot(normal) * normal
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(normal, t1)
    return t1, t2


def skew(p: np.ndarray) -> np.ndarray:
    """The cross-product matrix ``[p]x`` with ``[p]x v = p x v``."""
    return np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])


@dataclass(frozen=True, eq=False)
class Contact:
    """A point contact with Coulomb friction; ``frame`` is ``R = [n t1 t2]`` (columns)."""

    position: np.ndarray
    normal: np.ndarray
    t1: np.ndarray
    t2: np.ndarray
    mu: float

    @classmethod
    def create(
        cls,
        position: Any,
        normal: Any,
        mu: Any,
        tangents: Any | None = None,
        field_name: str = "contact",
    ) -> Contact:
        """Validate and build a contact; tangents default to :func:`default_tangents`."""
        p = _frozen_array(position, (3,), f"{field_name}.position")
        n = _frozen_array(normal, (3,), f"{field_name}.normal")
        if abs(np.linalg.norm(n) - 1.0) > FRAME_TOLERANCE:
            raise ProblemError(f"{field_name}.normal", f"must be a unit vector (norm {np.linalg.norm(n):.6g})")
        mu_value = check_mu(mu, f"{field_name}.mu")
        if tangents is None:
            t1, t2 = default_tangents(n)
            t1.setflags(write=False)
            t2.setflags(write=False)
        else:
            t = _frozen_array(tangents, (2, 3), f"{field_name}.tangents")
            t1, t2 = t[0].copy(), t[1].copy()
            frame = np.column_stack([n, t1, t2])
            err = np.max(np.abs(frame.T @ frame - np.eye(3)))
            if err > FRAME_TOLERANCE:
                raise ProblemError(
                    f"{field_name}.tangents", f"normal and tangents must be orthonormal (error {err:.3g})"
                )
            t1.setflags(write=False)
            t2.setflags(write=False)
        return cls(p, n, t1, t2, mu_value)

    @property
    def frame(self) -> np.ndarray:
        return np.column_stack([self.normal, self.t1, self.t2])

    def grasp_block(self) -> np.ndarray:
        """This contact's 6 x 3 block ``[R ; [p]x R]`` of the grasp matrix."""
        frame = self.frame
        return np.vstack([frame, skew(self.position) @ frame])


@dataclass(frozen=True, eq=False)
class Grasp:
    """A grasp: contacts (which define G), or a raw grasp matrix with mu per contact."""

    grasp_matrix: np.ndarray
    mu: np.ndarray
    contacts: tuple[Contact, ...] | None = None

    @classmethod
    def from_contacts(cls, contacts: list[Contact] | tuple[Contact, ...]) -> Grasp:
        contacts = tuple(contacts)
        if not contacts:
            raise ProblemError("contacts", "at least one contact is needed")
        if len(contacts) > MAX_CONTACTS:
            raise ProblemError("contacts", f"at most {MAX_CONTACTS} contacts, got {len(contacts)}")
        g = np.hstack([c.grasp_block() for c in contacts])
        g.setflags(write=False)
        mu = np.array([c.mu for c in contacts])
        mu.setflags(write=False)
        return cls(g, mu, contacts)

    @classmethod
    def from_matrix(cls, grasp_matrix: Any, mu: Any) -> Grasp:
        if not _only_numbers(grasp_matrix, 2):
            raise ProblemError("grasp_matrix", "expected a 6 x 3n matrix of numbers")
        try:
            raw = np.array(grasp_matrix, dtype=float)
        except OverflowError:
            raise ProblemError("grasp_matrix", f"a number is out of range (at most {MAX_MAGNITUDE:g})") from None
        except (TypeError, ValueError):
            raise ProblemError("grasp_matrix", "expected 6 rows of 3n numbers (ragged rows?)") from None
        if raw.ndim != 2 or raw.shape[0] != 6 or raw.shape[1] == 0 or raw.shape[1] % 3:
            shape = "x".join(str(s) for s in raw.shape) or "a scalar"
            raise ProblemError("grasp_matrix", f"expected 6 rows of 3n numbers, got shape {shape}")
        n = raw.shape[1] // 3
        if n > MAX_CONTACTS:
            raise ProblemError("grasp_matrix", f"at most {MAX_CONTACTS} contacts (3n columns), got {n}")
        g = _frozen_array(raw, raw.shape, "grasp_matrix")
        if isinstance(mu, (list, tuple)) or (isinstance(mu, np.ndarray) and mu.ndim > 0):
            if len(mu) != n:
                raise ProblemError("mu", f"expected {n} friction coefficients, got {len(mu)}")
            mus = [check_mu(v, f"mu[{i}]") for i, v in enumerate(mu)]
        else:
            mus = [check_mu(mu, "mu")] * n
        mu_arr = np.array(mus)
        mu_arr.setflags(write=False)
        return cls(g, mu_arr, None)

    @property
    def n_contacts(self) -> int:
        return self.grasp_matrix.shape[1] // 3


@dataclass(frozen=True, eq=False)
class GraspProblem:
    """A grasp and the external wrench it must resist (forces satisfy ``G f = -w``)."""

    grasp: Grasp
    wrench: np.ndarray
    name: str = "problem"
    metadata: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def create(cls, grasp: Grasp, wrench: Any, name: str = "problem", metadata: dict | None = None) -> GraspProblem:
        return cls(grasp, _frozen_array(wrench, (6,), "wrench"), str(name), dict(metadata or {}))

    @property
    def n_contacts(self) -> int:
        return self.grasp.n_contacts

    def with_wrench(self, wrench: Any, name: str | None = None) -> GraspProblem:
        """The same grasp under another wrench (a trajectory step)."""
        return GraspProblem.create(self.grasp, wrench, self.name if name is None else name, self.metadata)
