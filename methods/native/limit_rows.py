"""``dual-active-set`` on the contact models: normal bounds and joint-torque rows as faces, and the
soft-finger pyramids, through the kernel's dense core (``methods.compiled.kernels.dense_core``).

A face of the reduced QP is any row a.x <= c of the formulation's variables x (x = W f: the
contacts' own forces, with a soft contact's tn scaled by mu / mu_t, ``problems.formulation``):
with x = x_p + N h it is (a N) h + (a x_p - c) <= 0, a row of R and an entry of b. The pyramid's
faces have c = 0 (R = F N, b = F x_p, the formulation's); a normal bound is one row touching one
contact's fn, a torque row is dense, both with their limit as c (``limit_matrix`` L, ``limit_upper``
u). So the QP keeps its form, min ||h||^2 s.t. R' h + b' <= 0 with R' = [F N; L N] and b' =
[F x_p; L x_p - u], and the Goldfarb-Idnani method with it (its optimality conditions are those
of any strictly convex QP with linear inequalities; nothing in it uses that a row is a face of a
cone). The structured core (``active_set_core``) assumes 3-entry faces of one contact each; rows
that touch 4 entries or many contacts go to the dense core on R' (which at n <= 5 is the one
these grasps use anyway: ``kernels.uses_structure``).

Farkas certificates: a v >= 0 with R'^T v = 0 and b'.v > 0 proves that no h meets the rows
(``reduced_dual.farkas_radius``'s argument with R', b'); with bounds or torque limits the wrench can
be out of reach, so this is the infeasible answer of such grasps. The multipliers come back in the
rows' order: the face rows, then the limit rows in the formulation's order."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from graspbench.problems import Formulation


def has_limit_rows(formulation: Formulation) -> bool:
    """Rows beyond the point pyramid's (bounds, torque rows) or a soft contact's 4-entry faces."""
    limits = getattr(formulation, "limit_matrix", None)
    return bool(getattr(formulation, "scaled", False) or (limits is not None and limits.shape[0] > 0))


@dataclass(frozen=True, eq=False, slots=True)
class StackedRows:
    """R' and b' of the module text (C-ordered float64), and how many of R's rows are faces."""

    matrix: np.ndarray
    offset: np.ndarray
    face_rows: int


def stacked_rows(formulation: Formulation) -> StackedRows:
    basis, particular = formulation.null_space.basis, formulation.particular
    limits = formulation.limit_matrix
    matrix = np.vstack([formulation.reduced_matrix, limits @ basis])
    offset = np.concatenate([formulation.reduced_offset, limits @ particular - formulation.limit_upper])
    return StackedRows(
        np.ascontiguousarray(matrix, dtype=np.float64),
        np.ascontiguousarray(offset, dtype=np.float64),
        formulation.reduced_matrix.shape[0],
    )


def stacked_offset(formulation: Formulation) -> np.ndarray:
    """b' alone (a new wrench on the same grasp: R' does not change)."""
    limits = formulation.limit_matrix
    return np.ascontiguousarray(
        np.concatenate([formulation.reduced_offset, limits @ formulation.particular - formulation.limit_upper])
    )


def prepare_rows(
    formulation: Formulation, rows: StackedRows, accuracy: float, max_iter: int, dep_tol: float
) -> tuple[np.ndarray, ...]:
    """(grasp, wrench, work, iwork) of ``kernels.prepare_grasp``'s layout for R', b' on the dense
    core: no pyramid blocks (their part of ``grasp`` zero; the workspace's reuse of a factorization
    then compares G alone, and R' is a function of G and the grasp's rows)."""
    from ..compiled.kernels import _prepared_arrays

    # writable copies: the array types ``kernels.warm_up_prepare`` compiles the fill for (no build compiles)
    g, basis, particular, wrench = (
        np.array(a, dtype=np.float64, order="C")
        for a in (formulation.grasp_matrix, formulation.null_space.basis, formulation.particular, formulation.wrench)
    )
    no_faces = np.zeros((rows.matrix.shape[0], g.shape[1]))
    grasp, joined, work, iwork = _prepared_arrays(
        rows.matrix, basis, g, no_faces, rows.offset, particular, wrench, 0, False, int(max_iter), True,
        float(accuracy), float(dep_tol),
    )  # fmt: skip
    # the fill writes the parts one after another and, with no pyramid blocks, leaves out theirs:
    # the layout again, with that part zero: G | blocks (3 rows) | R'^T | N | 1 / ||row of R'||
    lengths = np.linalg.norm(rows.matrix, axis=1)
    inverse = np.divide(1.0, lengths, out=np.zeros_like(lengths), where=lengths > 0.0)
    parts = (g.ravel(), np.zeros(3 * rows.matrix.shape[0]), rows.matrix.T.ravel(), basis.ravel(), inverse)
    grasp = np.ascontiguousarray(np.concatenate(parts))
    return grasp, joined, work, iwork


def rows_wrench(formulation: Formulation) -> np.ndarray:
    """The ``wrench`` part (b' | x_p | w) for a new wrench on the same grasp."""
    return np.ascontiguousarray(
        np.concatenate([stacked_offset(formulation), formulation.particular, formulation.wrench]), dtype=np.float64
    )


def rows_farkas_radius(rows: StackedRows, offset: np.ndarray, direction: np.ndarray) -> float:
    """For v >= 0 with b'.v > 0: no h with R' h + b' <= 0 has ||h|| below the returned radius (inf:
    R'^T v = 0, no h at all)."""
    v = np.maximum(direction, 0.0)
    bv = float(offset @ v)
    if bv <= 0.0:
        return 0.0
    rv = float(np.linalg.norm(rows.matrix.T @ v))
    return np.inf if rv == 0.0 else bv / rv
