"""Shared plumbing of the QP/LP/SOCP adapters: the pyramid QP as plain dense arrays, the common
options, warm-state checks and the trivial zero-dimensional case.

Every adapter solves one of two equivalent forms (``form`` option):

- ``reduced``: x = h, min ||h||^2 s.t. R h <= -b (no equalities); f = f_p + N h. f_p lies in
  range(G^T), orthogonal to null(G), so ||f||^2 = ||f_p||^2 + ||h||^2 and the argmin is the same.
- ``full``: x = f, min ||f||^2 s.t. E f = e, F f <= 0, with E f = e the equilibrium G f = -w.
  When G is rank-deficient (a pinch) the 6 rows of G are linearly dependent, which active-set
  solvers reject; E f = e is then the null space's ``rank`` independent rows
  (``equality_matrix`` E, e = -``equality_map`` w), the same affine set because w lies in
  range(G) (checked before any solve).

The objective is always x^T P x / 2 with P = 2 I (the same scale as ``qp-clarabel``), so
tolerances mean the same thing across solvers.

Contact models: x lives in the formulation's scaled variables (x = W f; problems/formulation.py),
``to_forces`` returns the contacts' own forces. The normal bounds and torque rows (L f <= u) follow
the faces as more inequality rows (``n_faces`` counts the face rows alone).
"""

from __future__ import annotations

import dataclasses
import importlib
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
from graspbench.problems import Formulation

from ..base import (
    MethodResult,
    Status,
    unbalanceable,
)

FORMS = ("reduced", "full")
# A zero-dimensional reduced problem (h empty) is feasible when every face value is below this.
TRIVIAL_FEASIBILITY = 1e-9


@dataclass(frozen=True, eq=False)
class QpData:
    """min ||x||^2 s.t. eq_matrix x = eq_rhs, in_matrix x <= in_upper (dense, C-contiguous)."""

    form: str
    eq_matrix: np.ndarray  # n_eq x n (0 rows in the reduced form)
    eq_rhs: np.ndarray
    in_matrix: np.ndarray  # n_in x n
    in_upper: np.ndarray
    basis: np.ndarray  # forces f = offset + basis x: the identity (full form) or N (reduced)
    offset: np.ndarray  # 0 (full form) or f_p (reduced)
    weights: np.ndarray | None = None  # W of a soft grasp: the forces are (offset + basis x) / W
    n_faces: int = -1  # the face rows of in_matrix (the rest are limits); -1: every row
    normal_index: np.ndarray | None = None  # each contact's fn in f (None: every third entry)

    def to_forces(self, x: np.ndarray) -> np.ndarray:
        f = self.offset + self.basis @ x
        return f if self.weights is None else f / self.weights

    @property
    def n(self) -> int:
        return self.in_matrix.shape[1]

    @property
    def n_eq(self) -> int:
        return self.eq_matrix.shape[0]

    @property
    def n_in(self) -> int:
        return self.in_matrix.shape[0]


def equilibrium_rows(formulation: Formulation) -> tuple[np.ndarray, np.ndarray]:
    """The equality rows (E, e) of E f = e equivalent to G f = -w, full row rank."""
    g = formulation.grasp_matrix
    if formulation.rank == g.shape[0]:
        return np.array(g), -np.array(formulation.wrench)
    ns = formulation.null_space
    return np.array(ns.equality_matrix), -(ns.equality_map @ formulation.wrench)


@dataclass(frozen=True, eq=False)
class ConeData:
    """The exact-cone problems' variables: f = offset + basis x, with x = f (full form, and the
    equalities eq_matrix x = eq_rhs) or x = h (reduced form, no equalities). Contact i's cone is
    diag(mu_i, 1, 1) f_i in SOC(3), i.e. ``scale * f`` in n 3-d cones."""

    form: str
    basis: np.ndarray
    offset: np.ndarray
    eq_matrix: np.ndarray
    eq_rhs: np.ndarray
    scale: np.ndarray  # [mu_1, 1, 1, mu_2, 1, 1, ...] ([mu, 1, 1, 1] for a soft contact)
    dims: tuple[int, ...] = ()  # each contact's cone dimension (3 or 4), in order
    limit_matrix: np.ndarray | None = None  # L x <= limit_upper in the same x (None: no limits)
    limit_upper: np.ndarray | None = None
    weights: np.ndarray | None = None  # W of a soft grasp: the forces are (offset + basis x) / W

    @property
    def dim(self) -> int:
        return self.basis.shape[1]

    def to_forces(self, x: np.ndarray) -> np.ndarray:
        f = self.offset + self.basis @ x
        return f if self.weights is None else f / self.weights


def cone_data(formulation: Formulation, form: str) -> ConeData:
    """The exact-cone parametrization; an empty null space leaves nothing to reduce (full form)."""
    k = formulation.n_vars
    scale = np.ones(k)
    if formulation.scaled:  # soft contacts: fn at each contact's offset, cones of 3 or 4
        grasp = formulation.problem.grasp
        scale[grasp.offsets[:-1]] = formulation.mu
        dims: tuple[int, ...] = tuple(int(d) for d in grasp.dims)
    else:  # as before the contact models: every third entry (no per-call loop on a timed build)
        scale[0::3] = formulation.mu
        dims = ()
    weights = formulation.weights if formulation.scaled else None
    limits = formulation.limit_matrix.shape[0] > 0
    if form == "full" or formulation.null_dim == 0:
        eq, rhs = equilibrium_rows(formulation)
        lm = np.array(formulation.limit_matrix) if limits else None
        lu = np.array(formulation.limit_upper) if limits else None
        return ConeData("full", np.eye(k), np.zeros(k), eq, rhs, scale, dims, lm, lu, weights)
    basis = np.array(formulation.null_space.basis)
    no_rows = np.zeros((0, basis.shape[1]))
    particular = np.array(formulation.particular)
    lm = formulation.limit_matrix @ basis if limits else None
    lu = formulation.limit_upper - formulation.limit_matrix @ particular if limits else None
    return ConeData("reduced", basis, particular, no_rows, np.zeros(0), scale, dims, lm, lu, weights)


def cone_rhs(cd: ConeData) -> np.ndarray:
    """The right-hand side of the exact-cone rows A x + s = rhs: the equalities, then scale * offset,
    then the limits' (``cone_rows``)."""
    if cd.limit_matrix is None:
        return np.concatenate([cd.eq_rhs, cd.scale * cd.offset])
    return np.concatenate([cd.eq_rhs, cd.scale * cd.offset, cd.limit_upper])


def cone_rows(cd: ConeData) -> np.ndarray:
    """The matrix A of the exact-cone rows A x + s = rhs (``cone_rhs``): the equalities (s = 0),
    the cones' slack s = scale * f (one second-order cone of ``cd.dims[i]`` per contact), then the
    limits L x + s = u, s >= 0."""
    blocks = [cd.eq_matrix, -(cd.scale[:, None] * cd.basis)]
    if cd.limit_matrix is not None:
        blocks.append(cd.limit_matrix)
    return np.vstack(blocks)


def cone_sizes(cd: ConeData, n_contacts: int) -> list[int]:
    """Each contact's second-order cone dimension (3, 4 for a soft contact) in order."""
    return list(cd.dims) if cd.dims else [3] * n_contacts


def n_limits(cd: ConeData) -> int:
    return 0 if cd.limit_matrix is None else cd.limit_matrix.shape[0]


def updated_cone_data(cd: ConeData, formulation: Formulation) -> ConeData:
    """``cd`` for a trajectory step of the same grasp: only the wrench's vector changes."""
    if cd.form == "full":
        return dataclasses.replace(cd, eq_rhs=equilibrium_rows(formulation)[1])
    particular = np.array(formulation.particular)
    if cd.limit_matrix is None:
        return dataclasses.replace(cd, offset=particular)
    upper = formulation.limit_upper - formulation.limit_matrix @ particular
    return dataclasses.replace(cd, offset=particular, limit_upper=upper)


def qp_data(formulation: Formulation, form: str) -> QpData:
    """The pyramid QP of ``formulation`` in the requested form (fresh arrays: solvers may not mutate inputs)."""
    weights = formulation.weights if formulation.scaled else None
    n_faces = formulation.face_matrix.shape[0]
    limits = formulation.limit_matrix
    index = formulation.problem.grasp.normal_indices() if formulation.scaled else None
    if form == "full":
        eq, rhs = equilibrium_rows(formulation)
        faces = np.array(formulation.face_matrix)
        upper = np.zeros(n_faces)
        if limits.shape[0]:
            faces, upper = np.vstack([faces, limits]), np.concatenate([upper, formulation.limit_upper])
        k = formulation.n_vars
        return QpData(form, eq, rhs, faces, upper, np.eye(k), np.zeros(k), weights, n_faces, index)
    k = formulation.null_dim
    rows, upper = np.array(formulation.reduced_matrix), -np.array(formulation.reduced_offset)
    if limits.shape[0]:
        basis = formulation.null_space.basis
        rows = np.vstack([rows, limits @ basis])
        upper = np.concatenate([upper, formulation.limit_upper - limits @ formulation.particular])
    return QpData(
        form, np.zeros((0, k)), np.zeros(0), rows, upper, formulation.null_space.basis, formulation.particular,
        weights, n_faces, index,
    )  # fmt: skip


def trivial_reduced(formulation: Formulation) -> MethodResult:
    """The null space is empty (f = f_p is the only balancing force): check it against the pyramid."""
    worst = float(np.max(formulation.reduced_offset, initial=-np.inf))
    if formulation.limit_matrix.shape[0]:
        excess = formulation.limit_matrix @ formulation.particular - formulation.limit_upper
        worst = max(worst, float(np.max(excess)))
    if worst <= TRIVIAL_FEASIBILITY * max(1.0, float(np.linalg.norm(formulation.particular))):
        forces = formulation.to_forces(np.array(formulation.particular))
        return MethodResult(Status.OPTIMAL, forces, 0, "G has no null space: f = f_p")
    return MethodResult.failure(Status.INFEASIBLE, f"G has no null space and f_p leaves the pyramid by {worst:.3g}")


def warm_vectors(warm_start: Any, key: tuple, sizes: tuple[int, ...]) -> tuple[np.ndarray, ...] | None:
    """The vectors of a warm state made by the same method for the same shape, else None.

    A warm state is ``(key, vectors...)``; one from another shape or form is ignored (a cold start),
    never an error, so a runner may pass any previous state along a sequence.
    """
    if not isinstance(warm_start, tuple) or len(warm_start) != len(sizes) + 1 or warm_start[0] != key:
        return None
    vectors = tuple(np.array(v, dtype=float) for v in warm_start[1:])  # copies: solvers may write
    if any(v.shape != (size,) or not np.all(np.isfinite(v)) for v, size in zip(vectors, sizes, strict=True)):
        return None
    return vectors


def qp_vectors(formulation: Formulation, form: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What changes along a trajectory of one grasp: (eq_rhs, in_upper, offset) of :func:`qp_data`."""
    limits = formulation.limit_matrix
    if form == "full":
        _, rhs = equilibrium_rows(formulation)
        upper = np.concatenate([np.zeros(formulation.face_matrix.shape[0]), formulation.limit_upper])
        return rhs, upper, np.zeros(formulation.n_vars)
    upper = -np.array(formulation.reduced_offset)
    if limits.shape[0]:
        upper = np.concatenate([upper, formulation.limit_upper - limits @ formulation.particular])
    return np.zeros(0), upper, formulation.particular


def early_answer(formulation: Formulation, form: str) -> MethodResult | None:
    """The answers that need no solver: a wrench no force balances, or an empty null space."""
    early = unbalanceable(formulation)
    if early is None and form == "reduced" and formulation.null_dim == 0:
        early = trivial_reduced(formulation)
    return early


def stacked_rows(data: QpData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(matrix, lower, upper) of the rows lower <= matrix x <= upper: equalities, then faces."""
    lower, upper = row_bounds(data)
    return (np.vstack([data.eq_matrix, data.in_matrix]) if data.n_eq else data.in_matrix), lower, upper


def row_bounds(data: QpData) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) of :func:`stacked_rows`, for an in-place update."""
    return np.concatenate([data.eq_rhs, np.full(data.n_in, -np.inf)]), np.concatenate([data.eq_rhs, data.in_upper])


def csc_parts(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(indptr, indices, data) of a CSC copy of ``matrix``. A fully dense matrix (the reduced
    form's R, generically) has a formula for its index pattern, several times cheaper than
    scipy's conversion, which cost more than some whole solves. Any exact zero goes through
    scipy instead: stored zeros made Clarabel stall (InsufficientProgress) on an infeasible grasp."""
    rows, cols = matrix.shape
    if np.count_nonzero(matrix) < matrix.size:
        import scipy.sparse as sp

        csc = sp.csc_matrix(matrix)
        return csc.indptr.astype(np.int32), csc.indices.astype(np.int32), csc.data
    indptr = np.arange(0, rows * cols + 1, rows, dtype=np.int32)
    indices = np.tile(np.arange(rows, dtype=np.int32), cols)
    return indptr, indices, np.ascontiguousarray(matrix.T).ravel()


def to_csc(matrix: np.ndarray) -> Any:
    """A scipy CSC matrix of ``matrix`` built from :func:`csc_parts`."""
    import scipy.sparse as sp

    indptr, indices, data = csc_parts(matrix)
    return sp.csc_matrix((data, indices, indptr), shape=matrix.shape)


def diagonal_csc(n: int, value: float) -> Any:
    """value * I (n x n) as CSC, without scipy's generic constructors."""
    import scipy.sparse as sp

    index = np.arange(n, dtype=np.int32)
    return sp.csc_matrix((np.full(n, value), index, np.arange(n + 1, dtype=np.int32)), shape=(n, n))


def import_required(modules: tuple[str, ...]) -> None:
    """Import a method's solver modules ahead of any timed solve (cvxpy alone takes ~1 s)."""
    for module in modules:
        importlib.import_module(module)


def warm_key(method: str, data: QpData) -> tuple:
    return (method, data.form, data.n, data.n_eq, data.n_in)


class QuietStdout:
    """Silence C-level stdout (file descriptor 1) for a block: HiGHS prints a banner once per
    process when its first instance is created, and solvers must print nothing."""

    def __enter__(self) -> None:
        import sys

        self._saved: int | None = None
        try:
            sys.stdout.flush()
            saved = os.dup(1)
        except (OSError, ValueError):  # no usable descriptor 1: nothing to silence
            return
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.close(devnull)
        self._saved = saved

    def __exit__(self, *exc: object) -> None:
        if self._saved is not None:
            os.dup2(self._saved, 1)
            os.close(self._saved)
