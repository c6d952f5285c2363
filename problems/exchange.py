"""Exchange formats: GFO problems for the QP and conic benchmarks, and back.

- **qpbenchmark's Parquet problem list**: one row per problem, columns ``P, q, G, h, A, b, lb, ub,
  name``; matrices flattened row-major (a reader recovers the rows from ``len(q)``), absent ones null.
  The QP is ``min 1/2 x^T P x + q^T x`` s.t. ``G x <= h``, ``A x = b``, ``lb <= x <= ub``. A grasp's
  pyramid QP in the contact forces f (3n): ``P = 2 I`` (so the optimal cost is ||f||^2), ``q = 0``,
  ``G = F`` (the n m pyramid faces), ``h = 0``, ``A`` the grasp matrix, ``b = -w``, no bounds.
- **The Conic Benchmark Format** (CBF, CBLIB's text format), the exact-cone SOCP: variables
  ``x = (t, f)`` (one free block of 1 + 3n), ``min t`` s.t. ``G f + w = 0`` (an ``L=`` block of 6
  rows), ``(t, f)`` in a quadratic cone ``Q`` of 1 + 3n (so t = ||f|| at the optimum), and for each
  contact ``(mu_i fn_i, ft1_i, ft2_i)`` in ``Q`` of 3 (the friction cone). Indices are 0-based;
  numbers are written with 17 significant digits, so reading back is exact.

Both read back to the arrays they hold and, for files written here, to the grasp problem itself
(:func:`problem_from_qp`, :func:`problem_from_cbf`), so any method can solve them again.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .model import Grasp, GraspProblem, ProblemError
from .pyramid import PyramidKind, check_pyramid, pyramid_matrix

QP_KEYS = ("P", "q", "G", "h", "A", "b", "lb", "ub", "name")
PARQUET_MARK = b"graspbench-export"
QP_NAME = re.compile(r"-m(?P<faces>\d+)-(?P<pyramid>outer|inner)$")
CBF_VERSION = 3


class ExchangeError(ProblemError):
    """A file that is not in the expected exchange format (one line, naming the file and place)."""


# --- qpbenchmark Parquet ---------------------------------------------------------------------------


def point_contacts_only(problem: GraspProblem, fmt: str) -> None:
    """The exchange formats hold point-contact problems: their readers recover a grasp from the
    pyramid's or the cones' shape, which soft cones and limit rows would not round-trip."""
    if problem.grasp.features:
        models = ", ".join(sorted(problem.grasp.features))
        raise ProblemError(problem.name, f"the {fmt} export holds point-contact problems only, not {models}")


def qp_name(label: str, faces: int, pyramid: str) -> str:
    """A problem-list name that says the pyramid, so the grasp can be read back from the row."""
    return f"{label}-m{int(faces)}-{check_pyramid(pyramid)}"


def pyramid_qp(problem: GraspProblem, faces: int, pyramid: str, label: str | None = None) -> dict[str, Any]:
    """The pyramid QP of a grasp as a qpbenchmark problem (dense arrays, not yet flattened)."""
    point_contacts_only(problem, "qpbenchmark")
    n_vars = 3 * problem.n_contacts
    face_matrix = pyramid_matrix(faces, problem.grasp.mu, pyramid)
    return {
        "P": 2.0 * np.eye(n_vars),
        "q": np.zeros(n_vars),
        "G": face_matrix,
        "h": np.zeros(face_matrix.shape[0]),
        "A": np.array(problem.grasp.grasp_matrix, dtype=float),
        "b": -np.asarray(problem.wrench, dtype=float),
        "lb": None,
        "ub": None,
        "name": qp_name(label or problem.name, faces, pyramid),
    }


def write_qp_parquet(problems: list[dict[str, Any]], path: str | Path) -> Path:
    """Write qpbenchmark's problem list: one row per problem, arrays flattened (needs pyarrow)."""
    import pandas as pd

    columns: dict[str, list[Any]] = {key: [] for key in QP_KEYS}
    for qp in problems:
        for key in QP_KEYS:
            value = qp[key]
            columns[key].append(np.asarray(value, dtype=float).ravel() if isinstance(value, np.ndarray) else value)
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(pd.DataFrame(columns), preserve_index=False)
    # The mark ``export-problems`` recognises its own file by (it replaces no other Parquet file).
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), PARQUET_MARK: b"qpbenchmark"})
    pq.write_table(table, path)
    return Path(path)


def is_own_qp_parquet(path: str | Path) -> bool:
    """A problem list ``write_qp_parquet`` wrote (its schema carries the mark)."""
    try:
        import pyarrow.parquet as pq

        return PARQUET_MARK in (pq.read_schema(path).metadata or {})
    except (OSError, ValueError, ImportError):
        return False


def read_qp_parquet(path: str | Path) -> list[dict[str, Any]]:
    """Read a problem list back: matrices reshaped to ``(size / len(q), len(q))``, nulls as None."""
    import pandas as pd

    try:
        frame = pd.read_parquet(path, engine="pyarrow")
    except (OSError, ValueError) as err:
        raise ExchangeError(str(path), f"not a readable Parquet file: {err}") from None
    missing = [key for key in QP_KEYS if key not in frame.columns]
    if missing:
        raise ExchangeError(str(path), f"not a qpbenchmark problem list: no column {missing[0]!r}")
    out = []
    for index, row in enumerate(frame.itertuples(index=False)):
        record = row._asdict()
        n_vars = np.asarray(record["q"]).size
        qp: dict[str, Any] = {"name": str(record["name"])}
        for key in QP_KEYS[:-1]:
            value = record[key]
            if value is None or (isinstance(value, float) and np.isnan(value)):
                qp[key] = None
                continue
            arr = np.array(value, dtype=float)
            if key in ("P", "G", "A"):
                if n_vars == 0 or arr.size % n_vars:
                    raise ExchangeError(f"{path}: row {index}: {key}", f"{arr.size} entries for {n_vars} variables")
                arr = arr.reshape(arr.size // n_vars, n_vars)
            qp[key] = arr
        out.append(qp)
    return out


def problem_from_qp(qp: dict[str, Any]) -> GraspProblem:
    """The grasp of a pyramid QP written by :func:`pyramid_qp`: G and w from the equalities, each
    contact's mu from its first face row ``[-mu_eff, 1, 0]`` and the pyramid in the row's name."""
    match = QP_NAME.search(qp["name"])
    if match is None or qp["A"] is None or qp["G"] is None:
        raise ExchangeError(str(qp["name"]), "not a graspbench pyramid QP (name without -m<faces>-<pyramid>)")
    faces, pyramid = int(match["faces"]), check_pyramid(match["pyramid"])
    n = qp["A"].shape[1] // 3
    mu_eff = -qp["G"][np.arange(n) * faces, 3 * np.arange(n)]
    mu = mu_eff if pyramid is PyramidKind.OUTER else mu_eff / np.cos(np.pi / faces)
    grasp = Grasp.from_matrix(qp["A"], [float(v) for v in mu])
    return GraspProblem.create(grasp, -qp["b"], qp["name"][: match.start()])


# --- CBF -------------------------------------------------------------------------------------------


def _num(value: float) -> str:
    return repr(float(value))


def exact_socp_cbf(problem: GraspProblem, label: str | None = None) -> str:
    """The exact-cone problem ``min ||f||`` as a CBF file (see the module docstring)."""
    point_contacts_only(problem, "cbf")
    g = np.asarray(problem.grasp.grasp_matrix, dtype=float)
    w = np.asarray(problem.wrench, dtype=float)
    mu = np.asarray(problem.grasp.mu, dtype=float)
    n = problem.n_contacts
    n_vars = 1 + 3 * n
    entries: list[tuple[int, int, float]] = []
    for i, j in zip(*np.nonzero(g), strict=True):
        entries.append((int(i), 1 + int(j), float(g[i, j])))  # rows 0-5: G f + w = 0
    for k in range(n_vars):
        entries.append((6 + k, k, 1.0))  # rows 6..6+3n: (t, f) in Q
    base = 6 + n_vars
    for i in range(n):
        entries.append((base + 3 * i, 1 + 3 * i, float(mu[i])))  # mu_i fn_i
        entries.append((base + 3 * i + 1, 2 + 3 * i, 1.0))  # ft1_i
        entries.append((base + 3 * i + 2, 3 + 3 * i, 1.0))  # ft2_i
    rows = base + 3 * n
    b_entries = [(i, float(w[i])) for i in range(6) if w[i] != 0.0]
    lines = [
        f"# graspbench: exact-cone grasping-force problem {label or problem.name}",
        f"# {n} contacts; x = (t, f); min t s.t. G f + w = 0, (t, f) in Q, (mu_i fn_i, ft1_i, ft2_i) in Q",
        "VER",
        str(CBF_VERSION),
        "",
        "OBJSENSE",
        "MIN",
        "",
        "VAR",
        f"{n_vars} 1",
        f"F {n_vars}",
        "",
        "CON",
        f"{rows} {2 + n}",
        "L= 6",
        f"Q {n_vars}",
        *(["Q 3"] * n),
        "",
        "OBJACOORD",
        "1",
        "0 1.0",
        "",
        "ACOORD",
        str(len(entries)),
        *(f"{i} {j} {_num(v)}" for i, j, v in entries),
        "",
        "BCOORD",
        str(len(b_entries)),
        *(f"{i} {_num(v)}" for i, v in b_entries),
        "",
    ]
    return "\n".join(lines)


@dataclass(frozen=True)
class ConicData:
    """A CBF instance: ``min/max c^T x + c0`` s.t. ``x`` in ``var_cones``, ``A x + b`` in ``con_cones``
    (each cone a (name, dimension) pair, in order)."""

    sense: str
    c: np.ndarray
    c0: float
    var_cones: tuple[tuple[str, int], ...]
    con_cones: tuple[tuple[str, int], ...]
    a: np.ndarray
    b: np.ndarray


SUPPORTED_CONES = ("F", "L+", "L-", "L=", "Q")


def read_cbf(text: str, where: str = "cbf") -> ConicData:
    """Parse the CBF subset of linear and quadratic cones (keywords VER, OBJSENSE, VAR, CON,
    OBJACOORD, OBJBCOORD, ACOORD, BCOORD); anything else is a one-line :class:`ExchangeError`."""
    lines = [line.strip() for line in text.splitlines()]
    lines = [line for line in lines if line and not line.startswith("#")]
    pos = 0

    def take(what: str) -> str:
        nonlocal pos
        if pos >= len(lines):
            raise ExchangeError(where, f"ends early: expected {what}")
        pos += 1
        return lines[pos - 1]

    def ints(line: str, count: int, what: str) -> list[int]:
        parts = line.split()
        try:
            values = [int(p) for p in parts]
        except ValueError:
            raise ExchangeError(where, f"{what}: expected {count} integers, got {line!r}") from None
        if len(values) != count or any(v < 0 for v in values):
            raise ExchangeError(where, f"{what}: expected {count} non-negative integers, got {line!r}")
        return values

    def cones(count: int, total: int, what: str) -> tuple[tuple[str, int], ...]:
        out = []
        for _ in range(count):
            parts = take(f"a {what} cone").split()
            if len(parts) != 2 or parts[0] not in SUPPORTED_CONES:
                raise ExchangeError(
                    where, f"{what}: unsupported cone line {' '.join(parts)!r} (supported: F, L+, L-, L=, Q)"
                )
            out.append((parts[0], ints(parts[1], 1, what)[0]))
        if sum(d for _, d in out) != total:
            raise ExchangeError(where, f"{what}: cone dimensions add up to {sum(d for _, d in out)}, not {total}")
        return tuple(out)

    def coords(width: int, what: str) -> list[tuple[list[int], float]]:
        count = ints(take(f"the {what} count"), 1, what)[0]
        out = []
        for _ in range(count):
            parts = take(f"a {what} entry").split()
            if len(parts) != width + 1:
                raise ExchangeError(where, f"{what}: expected {width} indices and a value, got {' '.join(parts)!r}")
            index = ints(" ".join(parts[:width]), width, what)
            try:
                value = float(parts[width])
            except ValueError:
                raise ExchangeError(where, f"{what}: {parts[width]!r} is not a number") from None
            if not np.isfinite(value):
                raise ExchangeError(where, f"{what}: values must be finite")
            out.append((index, value))
        return out

    sense, n_vars, n_cons = "MIN", None, None
    var_cones: tuple = ()
    con_cones: tuple = ()
    obj: list = []
    c0 = 0.0
    a_entries: list = []
    b_entries: list = []
    version = None
    while pos < len(lines):
        keyword = take("a keyword")
        if keyword == "VER":
            version = ints(take("the version"), 1, "VER")[0]
        elif keyword == "OBJSENSE":
            sense = take("MIN or MAX")
            if sense not in ("MIN", "MAX"):
                raise ExchangeError(where, f"OBJSENSE must be MIN or MAX, got {sense!r}")
        elif keyword == "VAR":
            n_vars, k = ints(take("VAR's sizes"), 2, "VAR")
            var_cones = cones(k, n_vars, "VAR")
        elif keyword == "CON":
            n_cons, k = ints(take("CON's sizes"), 2, "CON")
            con_cones = cones(k, n_cons, "CON")
        elif keyword == "OBJACOORD":
            obj = coords(1, "OBJACOORD")
        elif keyword == "OBJBCOORD":
            try:
                c0 = float(take("the objective constant"))
            except ValueError:
                raise ExchangeError(where, "OBJBCOORD: not a number") from None
        elif keyword == "ACOORD":
            a_entries = coords(2, "ACOORD")
        elif keyword == "BCOORD":
            b_entries = coords(1, "BCOORD")
        else:
            raise ExchangeError(where, f"unsupported keyword {keyword!r} (this reader takes linear and Q cones only)")
    if version is None:
        raise ExchangeError(where, "no VER block (not a CBF file?)")
    if n_vars is None:
        raise ExchangeError(where, "no VAR block")
    n_cons = n_cons or 0
    c = np.zeros(n_vars)
    a = np.zeros((n_cons, n_vars))
    b = np.zeros(n_cons)
    for (j,), value in obj:
        if j >= n_vars:
            raise ExchangeError(where, f"OBJACOORD: variable {j} out of range")
        c[j] += value
    for (i, j), value in a_entries:
        if i >= n_cons or j >= n_vars:
            raise ExchangeError(where, f"ACOORD: entry ({i}, {j}) out of range")
        a[i, j] += value
    for (i,), value in b_entries:
        if i >= n_cons:
            raise ExchangeError(where, f"BCOORD: row {i} out of range")
        b[i] += value
    return ConicData(sense, c, c0, var_cones, con_cones, a, b)


def load_cbf(path: str | Path) -> ConicData:
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ExchangeError(str(path), f"cannot read: {err}") from None
    return read_cbf(text, str(path))


def problem_from_cbf(data: ConicData, name: str = "problem") -> GraspProblem:
    """The grasp of a CBF file written by :func:`exact_socp_cbf` (G and w from the L= rows, mu from
    each contact's friction-cone row)."""
    n_vars = data.c.size
    n = (n_vars - 1) // 3
    expected = (("L=", 6), ("Q", n_vars), *([("Q", 3)] * n))
    if data.var_cones != (("F", n_vars),) or data.con_cones != expected or n_vars != 1 + 3 * n:
        raise ExchangeError(name, "not a graspbench exact-cone grasp problem (unexpected cone structure)")
    base = 6 + n_vars
    mu = [float(data.a[base + 3 * i, 1 + 3 * i]) for i in range(n)]
    grasp = Grasp.from_matrix(data.a[:6, 1:], mu)
    return GraspProblem.create(grasp, data.b[:6], name)


__all__ = [
    "ConicData",
    "ExchangeError",
    "exact_socp_cbf",
    "load_cbf",
    "problem_from_cbf",
    "problem_from_qp",
    "pyramid_qp",
    "qp_name",
    "read_cbf",
    "read_qp_parquet",
    "write_qp_parquet",
]
