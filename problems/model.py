"""The grasp data model: contacts, grasps and problems as frozen dataclasses over numpy arrays.

Conventions (see the README):
- A point contact's force is expressed in its contact frame as ``[fn, ft1, ft2]``; ``fn`` along the
  inward normal, ``ft1``/``ft2`` along the tangents. Frames may be right- or left-handed.
- A soft-finger contact (``torsion`` mu_t > 0, metres) adds ``tn``, the moment about the normal:
  ``[fn, ft1, ft2, tn]`` in the elliptic cone ``(ft1^2 + ft2^2) / mu^2 + tn^2 / mu_t^2 <= fn^2``.
  With ``s = mu tn / mu_t`` that is the Lorentz cone ``||(ft1, ft2, s)|| <= mu fn``.
- The grasp matrix maps stacked contact-frame forces to the object wrench:
  ``G_i = [R_i ; [p_i]x R_i]`` with ``R_i = [n t1 t2]`` (columns); a soft contact's fourth column
  is ``[0; n]``. Contact i's force occupies ``f[offsets[i]:offsets[i+1]]`` (3 or 4 entries).
- Optional limits: ``min_normal <= fn <= max_normal`` per contact, and joint-torque rows
  ``|T f| <= max_torque`` (T: k x len(f), in the contacts' own force coordinates).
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


def check_positive(value: Any, field_name: str, what: str, allow_zero: bool = False) -> float:
    """A finite number > 0 (or >= 0 with ``allow_zero``) in the accepted magnitude range."""
    if not _only_numbers(value, 0):
        raise ProblemError(field_name, f"{what} must be a number")
    try:
        out = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ProblemError(field_name, f"{what} is out of range (at most {MAX_MAGNITUDE:g})") from None
    if not np.isfinite(out):
        raise ProblemError(field_name, f"{what} must be finite (no NaN or inf), got {out:g}")
    if out < 0.0 or (out == 0.0 and not allow_zero):
        raise ProblemError(field_name, f"{what} must be {'>= 0' if allow_zero else '> 0'}, got {out:g}")
    if out > MAX_MAGNITUDE or 0.0 < out < MIN_MAGNITUDE:
        raise ProblemError(field_name, f"{what} must be in [{MIN_MAGNITUDE:g}, {MAX_MAGNITUDE:g}], got {out:g}")
    return out


def _check_bounds(min_normal: float | None, max_normal: float | None, field_name: str) -> None:
    if min_normal is not None and max_normal is not None and min_normal > max_normal:
        raise ProblemError(f"{field_name}.min_normal", f"must be <= max_normal ({max_normal:g}), got {min_normal:g}")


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
    """A contact with Coulomb friction; ``frame`` is ``R = [n t1 t2]`` (columns).

    ``torsion`` (mu_t, metres) makes it a soft-finger contact with force ``[fn, ft1, ft2, tn]``;
    None is a point contact ``[fn, ft1, ft2]``. ``min_normal``/``max_normal`` (N) bound fn; None is
    no bound (0 and +inf).
    """

    position: np.ndarray
    normal: np.ndarray
    t1: np.ndarray
    t2: np.ndarray
    mu: float
    torsion: float | None = None
    min_normal: float | None = None
    max_normal: float | None = None

    @classmethod
    def create(
        cls,
        position: Any,
        normal: Any,
        mu: Any,
        tangents: Any | None = None,
        field_name: str = "contact",
        torsion: Any | None = None,
        min_normal: Any | None = None,
        max_normal: Any | None = None,
    ) -> Contact:
        """Validate and build a contact; tangents default to :func:`default_tangents`."""
        mu_t = None if torsion is None else check_positive(torsion, f"{field_name}.torsion", "torsion (m)")
        low = high = None
        if min_normal is not None:
            low = check_positive(min_normal, f"{field_name}.min_normal", "min_normal", True)
        if max_normal is not None:
            high = check_positive(max_normal, f"{field_name}.max_normal", "max_normal", True)
        _check_bounds(low, high, field_name)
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
        return cls(p, n, t1, t2, mu_value, mu_t, low, high)

    @property
    def frame(self) -> np.ndarray:
        return np.column_stack([self.normal, self.t1, self.t2])

    @property
    def soft(self) -> bool:
        return self.torsion is not None

    @property
    def dim(self) -> int:
        """The length of this contact's force: 3 (point) or 4 (soft finger)."""
        return 3 if self.torsion is None else 4

    def grasp_block(self) -> np.ndarray:
        """This contact's 6 x 3 block ``[R ; [p]x R]`` of the grasp matrix; 6 x 4 for a soft
        contact, whose moment about the normal adds the column ``[0; n]``."""
        frame = self.frame
        block = np.vstack([frame, skew(self.position) @ frame])
        if self.torsion is None:
            return block
        return np.column_stack([block, np.concatenate([np.zeros(3), self.normal])])


def _per_contact(value: Any, n: int, field_name: str) -> list:
    """A per-contact optional field of a raw-matrix grasp: a number (every contact), a list of n
    numbers or nulls (null: the contact lacks it), or None (none has it)."""
    if value is None:
        return [None] * n
    if isinstance(value, (list, tuple)) or (isinstance(value, np.ndarray) and value.ndim > 0):
        if len(value) != n:
            raise ProblemError(field_name, f"expected {n} values (one per contact, null for none), got {len(value)}")
        return list(value)
    return [value] * n


def _torque_limits(rows: Any, limits: Any, n_vars: int) -> tuple[np.ndarray, np.ndarray]:
    """T (k x n_vars) and max_torque (k, > 0); both absent is k = 0."""
    if rows is None and limits is None:
        empty_rows, empty = np.zeros((0, n_vars)), np.zeros(0)
        empty_rows.setflags(write=False)
        empty.setflags(write=False)
        return empty_rows, empty
    if rows is None or limits is None:
        missing = "torque_rows" if rows is None else "max_torque"
        raise ProblemError(missing, "missing field (torque_rows and max_torque come together)")
    if not _only_numbers(rows, 2):
        raise ProblemError("torque_rows", f"expected k rows of {n_vars} numbers (the length of f)")
    try:
        raw = np.array(rows, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ProblemError("torque_rows", f"expected k rows of {n_vars} numbers (ragged rows?)") from None
    if raw.ndim != 2 or raw.shape[0] == 0 or raw.shape[1] != n_vars:
        shape = "x".join(str(s) for s in raw.shape) or "a scalar"
        raise ProblemError("torque_rows", f"expected k rows of {n_vars} numbers (the length of f), got shape {shape}")
    t = _frozen_array(raw, raw.shape, "torque_rows")
    k = t.shape[0]
    limit_list = _per_contact(limits, k, "max_torque") if not isinstance(limits, (int, float)) else [limits] * k
    lim = np.array([check_positive(v, f"max_torque[{i}]", "max_torque") for i, v in enumerate(limit_list)])
    lim.setflags(write=False)
    return t, lim


@dataclass(frozen=True, eq=False)
class Grasp:
    """A grasp: contacts (which define G), or a raw grasp matrix with mu per contact.

    Per contact i (arrays of length n): ``mu``, ``torsion`` (0.0 for a point contact),
    ``min_normal`` (0.0 when unbounded) and ``max_normal`` (inf when unbounded); ``dims[i]`` is 3 or
    4 and contact i's force is ``f[offsets[i]:offsets[i+1]]``. ``torque_rows`` T (k x n_vars, k = 0
    when absent) and ``max_torque`` (k) mean ``|T f| <= max_torque``.
    """

    grasp_matrix: np.ndarray
    mu: np.ndarray
    contacts: tuple[Contact, ...] | None = None
    torsion: np.ndarray = None  # type: ignore[assignment]  # filled by __post_init__
    min_normal: np.ndarray = None  # type: ignore[assignment]
    max_normal: np.ndarray = None  # type: ignore[assignment]
    torque_rows: np.ndarray = None  # type: ignore[assignment]
    max_torque: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        n = len(self.mu)
        defaults = {
            "torsion": np.zeros(n),
            "min_normal": np.zeros(n),
            "max_normal": np.full(n, np.inf),
            "torque_rows": np.zeros((0, self.grasp_matrix.shape[1])),
            "max_torque": np.zeros(0),
        }
        for name, value in defaults.items():
            if getattr(self, name) is None:
                value.setflags(write=False)
                object.__setattr__(self, name, value)
        dims = np.where(self.torsion > 0.0, 4, 3)
        offsets = np.concatenate([[0], np.cumsum(dims)])
        for arr in (dims, offsets):
            arr.setflags(write=False)
        object.__setattr__(self, "dims", dims)
        object.__setattr__(self, "offsets", offsets)
        # Read on every formulation's setup (timed against microsecond solves): computed once here.
        soft = bool(offsets[-1] != 3 * n)
        bounds = bool(np.any(self.min_normal > 0.0) or np.any(np.isfinite(self.max_normal)))
        torque = self.torque_rows.shape[0] > 0
        features = frozenset(f for f, on in ((SOFT, soft), (NORMAL_BOUNDS, bounds), (TORQUE_LIMITS, torque)) if on)
        object.__setattr__(self, "_features", features)

    @classmethod
    def from_contacts(
        cls, contacts: list[Contact] | tuple[Contact, ...], torque_rows: Any = None, max_torque: Any = None
    ) -> Grasp:
        contacts = tuple(contacts)
        if not contacts:
            raise ProblemError("contacts", "at least one contact is needed")
        if len(contacts) > MAX_CONTACTS:
            raise ProblemError("contacts", f"at most {MAX_CONTACTS} contacts, got {len(contacts)}")
        g = np.hstack([c.grasp_block() for c in contacts])
        g.setflags(write=False)
        arrays = [
            np.array([c.mu for c in contacts]),
            np.array([c.torsion or 0.0 for c in contacts]),
            np.array([c.min_normal or 0.0 for c in contacts]),
            np.array([np.inf if c.max_normal is None else c.max_normal for c in contacts]),
        ]
        for arr in arrays:
            arr.setflags(write=False)
        t, lim = _torque_limits(torque_rows, max_torque, g.shape[1])
        return cls(g, arrays[0], contacts, arrays[1], arrays[2], arrays[3], t, lim)

    @classmethod
    def from_matrix(
        cls,
        grasp_matrix: Any,
        mu: Any,
        torsion: Any = None,
        min_normal: Any = None,
        max_normal: Any = None,
        torque_rows: Any = None,
        max_torque: Any = None,
    ) -> Grasp:
        """A raw G; ``torsion``/``min_normal``/``max_normal`` are a number or one per contact (null
        for none), and a contact with torsion has 4 columns, the others 3, in order."""
        if not _only_numbers(grasp_matrix, 2):
            raise ProblemError("grasp_matrix", "expected a 6 x 3n matrix of numbers")
        try:
            raw = np.array(grasp_matrix, dtype=float)
        except OverflowError:
            raise ProblemError("grasp_matrix", f"a number is out of range (at most {MAX_MAGNITUDE:g})") from None
        except (TypeError, ValueError):
            raise ProblemError("grasp_matrix", "expected 6 rows of 3n numbers (ragged rows?)") from None
        if raw.ndim != 2 or raw.shape[0] != 6 or raw.shape[1] == 0:
            shape = "x".join(str(s) for s in raw.shape) or "a scalar"
            raise ProblemError("grasp_matrix", f"expected 6 rows of 3n numbers, got shape {shape}")
        if torsion is None:
            if raw.shape[1] % 3:
                shape = "x".join(str(s) for s in raw.shape)
                raise ProblemError("grasp_matrix", f"expected 6 rows of 3n numbers, got shape {shape}")
            n = raw.shape[1] // 3
            mu_t = [None] * n
        else:
            if isinstance(torsion, (list, tuple)):
                n = len(torsion)
            elif isinstance(mu, (list, tuple)):
                n = len(mu)
            else:
                n = raw.shape[1] // 4
            mu_t = [
                None if v is None else check_positive(v, f"torsion[{i}]", "torsion (m)")
                for i, v in enumerate(_per_contact(torsion, n, "torsion"))
            ]
            width = sum(3 if v is None else 4 for v in mu_t)
            if raw.shape[1] != width:
                got = raw.shape[1]
                raise ProblemError(
                    "grasp_matrix", f"expected {width} columns (3 per point, 4 per soft contact), got {got}"
                )
        if n > MAX_CONTACTS:
            raise ProblemError("grasp_matrix", f"at most {MAX_CONTACTS} contacts (3n columns), got {n}")
        g = _frozen_array(raw, raw.shape, "grasp_matrix")
        if isinstance(mu, (list, tuple)) or (isinstance(mu, np.ndarray) and mu.ndim > 0):
            if len(mu) != n:
                raise ProblemError("mu", f"expected {n} friction coefficients, got {len(mu)}")
            mus = [check_mu(v, f"mu[{i}]") for i, v in enumerate(mu)]
        else:
            mus = [check_mu(mu, "mu")] * n
        lows = [
            0.0 if v is None else check_positive(v, f"min_normal[{i}]", "min_normal", True)
            for i, v in enumerate(_per_contact(min_normal, n, "min_normal"))
        ]
        highs = [
            np.inf if v is None else check_positive(v, f"max_normal[{i}]", "max_normal", True)
            for i, v in enumerate(_per_contact(max_normal, n, "max_normal"))
        ]
        for i, (low, high) in enumerate(zip(lows, highs, strict=True)):
            if low > high:
                raise ProblemError(f"min_normal[{i}]", f"must be <= max_normal ({high:g}), got {low:g}")
        arrays = [np.array(mus), np.array([v or 0.0 for v in mu_t]), np.array(lows), np.array(highs)]
        for arr in arrays:
            arr.setflags(write=False)
        t, lim = _torque_limits(torque_rows, max_torque, g.shape[1])
        return cls(g, arrays[0], None, arrays[1], arrays[2], arrays[3], t, lim)

    @property
    def n_contacts(self) -> int:
        return len(self.mu)

    @property
    def n_vars(self) -> int:
        """The length of f: 3 per point contact, 4 per soft one."""
        return self.grasp_matrix.shape[1]

    @property
    def soft(self) -> np.ndarray:
        """Per contact: whether it is a soft-finger contact."""
        return self.dims == 4

    @property
    def has_soft(self) -> bool:
        return SOFT in self._features  # type: ignore[attr-defined]

    @property
    def has_normal_bounds(self) -> bool:
        return NORMAL_BOUNDS in self._features  # type: ignore[attr-defined]

    @property
    def has_torque_limits(self) -> bool:
        return TORQUE_LIMITS in self._features  # type: ignore[attr-defined]

    @property
    def features(self) -> frozenset[str]:
        """The contact-model features this grasp uses (a subset of ``FEATURES``); empty for the
        plain point-contact model every method supports."""
        return self._features  # type: ignore[attr-defined]

    def split_forces(self, forces: Any) -> list[np.ndarray]:
        """Stacked forces as one array per contact (3 or 4 entries each)."""
        f = np.asarray(forces, dtype=float).reshape(-1)
        return [f[a:b] for a, b in zip(self.offsets[:-1], self.offsets[1:], strict=True)]

    @property
    def weights(self) -> np.ndarray:
        """W (n_vars): 1, except ``mu_i / mu_t_i`` at a soft contact's tn. The objective is
        ``||W f||^2`` (torsion weighed like tangential force at equal use of the cone), and in
        ``x = W f`` a soft cone is the Lorentz cone ``||x[1:4]|| <= mu x[0]``."""
        cached = self.__dict__.get("_weights")
        if cached is None:
            cached = np.ones(self.n_vars)
            soft = np.flatnonzero(self.dims == 4)
            cached[self.offsets[soft] + 3] = self.mu[soft] / self.torsion[soft]
            cached.setflags(write=False)
            object.__setattr__(self, "_weights", cached)
        return cached

    def objective(self, forces: Any) -> float:
        """``||W f||``, the least-norm objective of any contact model."""
        x = np.asarray(forces, dtype=float).reshape(-1)
        if self.has_soft:
            x = x * self.weights
        return float(np.sqrt(x @ x))

    def normal_indices(self) -> np.ndarray:
        """The index of each contact's fn in f."""
        return self.offsets[:-1]

    def limit_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The linear limits as rows ``L f <= u`` (read-only; 0 rows without limits), in this
        order: ``fn_i <= max_normal_i`` (finite ones), ``-fn_i <= -min_normal_i`` (positive ones),
        ``T f <= max_torque``, ``-T f <= max_torque``."""
        cached = self.__dict__.get("_limit_rows")
        if cached is not None:
            return cached
        nv, idx = self.n_vars, self.normal_indices()
        upper = np.flatnonzero(np.isfinite(self.max_normal))
        lower = np.flatnonzero(self.min_normal > 0.0)
        rows = np.zeros((len(upper) + len(lower), nv))
        rows[np.arange(len(upper)), idx[upper]] = 1.0
        rows[len(upper) + np.arange(len(lower)), idx[lower]] = -1.0
        t = self.torque_rows
        matrix = np.vstack([rows, t, -t])
        bound = np.concatenate([self.max_normal[upper], -self.min_normal[lower], self.max_torque, self.max_torque])
        for arr in (matrix, bound):
            arr.setflags(write=False)
        object.__setattr__(self, "_limit_rows", (matrix, bound))
        return matrix, bound


# The features of the contact models beyond hard point contacts (``Grasp.features``); a method
# declares the ones it can express (``Method.supports``).
SOFT = "soft"
NORMAL_BOUNDS = "normal_bounds"
TORQUE_LIMITS = "torque_limits"
FEATURES = (SOFT, NORMAL_BOUNDS, TORQUE_LIMITS)


def contact_model(features: frozenset[str] | set[str]) -> str:
    """The report's label of a feature set: ``point``, or the features joined by ``+``."""
    return "+".join(f for f in FEATURES if f in features) or "point"


def split_forces(forces: Any, dims: Any) -> list[list[float]]:
    """Stacked forces as per-contact lists of ``dims[i]`` entries (the ``solve --json`` layout)."""
    f = np.asarray(forces, dtype=float).reshape(-1)
    out, start = [], 0
    for d in dims:
        out.append(f[start : start + int(d)].tolist())
        start += int(d)
    return out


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

    @property
    def n_vars(self) -> int:
        return self.grasp.n_vars

    @property
    def features(self) -> frozenset[str]:
        return self.grasp.features

    @property
    def torque_rows(self) -> np.ndarray:
        return self.grasp.torque_rows

    @property
    def max_torque(self) -> np.ndarray:
        return self.grasp.max_torque

    def with_wrench(self, wrench: Any, name: str | None = None) -> GraspProblem:
        """The same grasp under another wrench (a trajectory step)."""
        return GraspProblem.create(self.grasp, wrench, self.name if name is None else name, self.metadata)
