"""``dual-active-set``: a compiled Goldfarb-Idnani dual active-set method on the reduced pyramid QP.

It solves min ||h||^2 s.t. R h + b <= 0 (the primal of the paper's dual QP max lam^T S lam + b^T lam,
lam >= 0) by moving through dual feasible points: from the unconstrained minimum h = 0 (or a
warm active set) a violated face enters the active set; a step that would make an active
multiplier negative drops that face instead. Only the range of the active normals is kept
(orthonormal rows by Gram-Schmidt with a second pass where needed, a triangle T; a dropped face
is Givens rotations on T), O(k dim h) per change, on R for small grasps (the face violated most
relative to its normal's length enters: ``methods.compiled.kernels.dense_core``) and on the grasp's own
faces above them (``active_set_core``), so a solve of n <= 5 contacts is one or two microseconds
of compiled code (``methods.compiled.kernels.solve_prepared``).

At the end h and the multipliers are recomputed from the final active set (the exact solution
of a finite active set, to rounding) and the KKT conditions are checked: no face violated by more
than tol * max(1, ||w||) and no multiplier below -tol (tol from ``accuracy``, default high).

- ``infeasible``: a face that must enter is a nonnegative combination of the active ones with no
  room left, which gives a Farkas certificate v >= 0, R^T v = 0, b.v > 0 (checked with
  ``reduced_dual.farkas_radius`` before it is reported).
- ``iteration_limit``: the cycle guard ``max_iter`` (active-set changes) was reached.
- Warm start: the previous solve's active set (its ``warm_state``), or a dual vector lam of any
  dual method (its support is the active set); trajectories re-solve in a step or two.
- null_dim == 0 (f = f_p is the only balancing force) and rank-deficient G need no special case.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from graspbench.problems import Formulation

from ..base import ACCURACY, Cone, Method, MethodResult, Option, Status, accuracy_option, unbalanceable
from ..compiled.codes import AS_CAPPED, AS_INFEASIBLE, AS_OPTIMAL
from .backend import backend_option, resolve_backend
from .limit_rows import StackedRows, has_limit_rows, prepare_rows, rows_farkas_radius, rows_wrench, stacked_rows
from .reduced_dual import CERTIFICATE_RADIUS, farkas_radius, force_scale

# A face whose normal is within this relative distance of the span of the active ones is
# treated as dependent (it cannot enter; a partial step or the certificate follows).
DEPENDENCE_TOLERANCE = 1e-10
NO_ACTIVE_SET = np.zeros(0, dtype=np.int64)


def warm_active_set(formulation: Formulation, warm_start: Any, rows: int | None = None) -> np.ndarray:
    """An active set (int64 row indices) from a warm start: an index array, or a dual vector lam
    of the formulation's length (its support, largest multipliers first); ``rows``: the QP's row
    count where limit rows follow the faces (``limit_rows``)."""
    if warm_start is None:
        return NO_ACTIVE_SET
    arr = np.asarray(warm_start)
    rows = formulation.reduced_matrix.shape[0] if rows is None else rows
    if arr.ndim != 1:
        return NO_ACTIVE_SET
    if arr.dtype.kind in "iu":
        return np.ascontiguousarray(arr[(arr >= 0) & (arr < rows)], dtype=np.int64)
    if arr.dtype.kind == "f" and arr.shape == (rows,) and np.all(np.isfinite(arr)):
        support = np.flatnonzero(arr > 0.0)
        return np.ascontiguousarray(support[np.argsort(-arr[support], kind="stable")], dtype=np.int64)
    return NO_ACTIVE_SET


def _readonly_view(arr: np.ndarray) -> np.ndarray:
    out = np.ascontiguousarray(arr, dtype=np.float64).view()
    out.setflags(write=False)
    return out


def formulation_arrays(formulation: Formulation, readonly_arrays: bool = False) -> tuple[np.ndarray, ...]:
    """What the compiled kernels take: R, b, N, f_p, w (as read-only views if asked)."""
    arrays = (
        formulation.reduced_matrix,
        formulation.reduced_offset,
        formulation.null_space.basis,
        formulation.particular,
        formulation.wrench,
    )
    return tuple(_readonly_view(a) for a in arrays) if readonly_arrays else arrays


def compile_for_formulations(kernel: Callable[..., tuple], *extra: Any) -> None:
    """Compile (or load from numba's cache) ``kernel(R, b, N, f_p, w, *extra)`` for the array types
    of a built formulation and for all-read-only arrays, then forbid compiling, so that no timed
    solve ever compiles (other array types raise TypeError: :func:`call_kernel` retries read-only)."""
    from graspbench.problems import build_formulation
    from graspbench.problems.paper import paper_example

    built = build_formulation(paper_example(1), 4)
    for readonly_arrays in (False, True):
        kernel(*formulation_arrays(built, readonly_arrays), *extra)
    if hasattr(kernel, "disable_compile"):
        kernel.disable_compile()


def call_kernel(kernel: Callable[..., tuple], formulation: Formulation, *extra: Any) -> tuple:
    """``kernel(R, b, N, f_p, w, *extra)``; arrays of types it was not compiled for go as
    read-only views (no copy)."""
    try:
        return kernel(*formulation_arrays(formulation), *extra)
    except TypeError:
        return kernel(*formulation_arrays(formulation, True), *extra)


@dataclass(eq=False, slots=True)
class BuiltDualActiveSet:
    """A problem made ready for the kernel once, so that the solve phase is one kernel call: the
    prepared arrays of ``kernels.prepare_grasp`` (the grasp's G, faces, R^T, N and R's inverse
    row lengths; the wrench's b, f_p and w; a workspace the solves of this grasp reuse, which holds
    the settings and the results too) and ``solve_prepared``: its compiled entry point (numba), or
    the same code interpreted (backend numpy)."""

    formulation: Formulation
    prepared: tuple[np.ndarray, ...]  # grasp, wrench, work, iwork
    kernel: Callable[..., int]
    max_iter: int
    results: tuple[np.ndarray, np.ndarray, np.ndarray]  # views of work/iwork: forces, dual, active rows
    rows: StackedRows | None = None  # the faces and the limit rows (``limit_rows``); None: the faces alone


@functools.cache
def prepared_solver(backend: str) -> Callable[..., int]:
    """solve_prepared's compiled entry point (numba), or its interpreted code (backend numpy),
    looked up once per backend (a build must not pay for the lookup)."""
    from ..compiled import kernels

    if resolve_backend(backend) == "numba":
        return kernels.prepared_entry()  # compiles (or loads) it for the arrays a build makes
    return kernels.interpreted(kernels.solve_prepared)


@functools.cache
def _header_fields() -> tuple[int, int]:
    from ..compiled.kernels import HEADER_ITERATIONS, HEADER_K

    return HEADER_K, HEADER_ITERATIONS


class DualActiveSet(Method):
    name = "dual-active-set"
    description = "Goldfarb-Idnani dual active set on the paper's dual QP, compiled (numba), exact KKT"
    family = "active-set"
    cone = Cone.PYRAMID
    supports_warm_start = True
    # bounds and torque rows are faces, a soft cone's linearization is faces (``limit_rows``)
    supports = frozenset({"soft", "normal_bounds", "torque_limits"})
    options = {"accuracy": accuracy_option("high"), "max_iter": Option(10_000, above=0), "backend": backend_option()}

    @staticmethod
    def kernel(options: Mapping[str, Any]) -> Callable[..., int]:
        """solve_prepared's compiled entry point, or its interpreted code (backend numpy)."""
        return prepared_solver(options["backend"])

    def prepare(self, options: Mapping[str, Any]) -> None:
        from graspbench.problems import build_formulation
        from graspbench.problems.paper import paper_example

        from ..compiled.kernels import prepare_grasp, warm_up_prepare

        solve = self.kernel(options)
        formulation = build_formulation(paper_example(1), 4)
        warm_up_prepare(formulation)
        for structured in (False, True):  # both cores
            prepared = prepare_grasp(formulation, 1e-9, 10, DEPENDENCE_TOLERANCE, structured=structured)
            solve(*prepared, NO_ACTIVE_SET)

    def build(self, formulation: Formulation, options: Mapping[str, Any]) -> Any:
        early = unbalanceable(formulation)
        if early is not None:
            return early
        from ..compiled.kernels import prepare_grasp, prepared_results

        accuracy, max_iter = ACCURACY[options["accuracy"]], int(options["max_iter"])
        rows = stacked_rows(formulation) if has_limit_rows(formulation) else None
        if rows is None:
            prepared = prepare_grasp(formulation, accuracy, max_iter, DEPENDENCE_TOLERANCE)
        else:
            prepared = prepare_rows(formulation, rows, accuracy, max_iter, DEPENDENCE_TOLERANCE)
        results = prepared_results(prepared[2], prepared[3])  # the layout is fixed for the build's life
        return BuiltDualActiveSet(formulation, prepared, self.kernel(options), max_iter, results, rows)

    def update(self, built: Any, formulation: Formulation, options: Mapping[str, Any]) -> bool:
        """A trajectory step of the same grasp: only the wrench's arrays change; the workspace (E's
        basis, the last active set's factorization) stays for the warm start."""
        if not isinstance(built, BuiltDualActiveSet) or unbalanceable(formulation):
            return False
        from ..compiled.kernels import prepared_wrench

        grasp, _, work, iwork = built.prepared
        wrench = prepared_wrench(formulation) if built.rows is None else rows_wrench(formulation)
        built.prepared = (grasp, wrench, work, iwork)
        built.formulation = formulation
        return True

    def solve_built(self, built: BuiltDualActiveSet, options: Mapping[str, Any], warm_start: Any = None) -> Any:
        if warm_start is None:
            warm = NO_ACTIVE_SET
        elif (
            isinstance(warm_start, np.ndarray)
            and warm_start.dtype == np.int64
            and warm_start.ndim == 1
            and warm_start.flags.c_contiguous
        ):
            warm = warm_start  # an active set (the kernel skips indices out of range), as the entry point reads it
        else:
            rows = None if built.rows is None else built.rows.matrix.shape[0]
            warm = np.ascontiguousarray(warm_active_set(built.formulation, warm_start, rows))
        return built.kernel(*built.prepared, warm)

    def to_result(self, built: BuiltDualActiveSet, raw: Any, options: Mapping[str, Any]) -> MethodResult:
        code, iwork = int(raw), built.prepared[3]
        k_at, iterations_at = _header_fields()
        k, iterations = int(iwork[k_at]), int(iwork[iterations_at])
        forces, dual, active = built.results
        forces, dual, active = forces.copy(), dual.copy(), active[:k].copy()  # the workspace is reused
        if built.rows is not None:
            forces = built.formulation.to_forces(forces)  # the kernel's x = W f
        if code == AS_OPTIMAL:
            return MethodResult(
                Status.OPTIMAL,
                forces,
                iterations,
                f"KKT verified on an active set of {active.size} faces",
                active,
                {"dual": dual},
                multipliers=dual,
            )
        if code == AS_CAPPED:
            return MethodResult(
                Status.ITERATION_LIMIT, None, iterations, f"cycle guard: max_iter={built.max_iter} reached", active
            )
        formulation = built.formulation
        if code == AS_INFEASIBLE:
            if built.rows is None:
                radius = farkas_radius(formulation, dual)
            else:
                rows_count = built.rows.matrix.shape[0]
                radius = rows_farkas_radius(built.rows, built.prepared[1][:rows_count], dual)
            if radius > CERTIFICATE_RADIUS * force_scale(formulation):
                within = "the pyramids" if built.rows is None else "the pyramids and the limits"
                return MethodResult.failure(
                    Status.INFEASIBLE, f"Farkas certificate: no forces inside {within} balance the wrench", iterations
                )
            return MethodResult.failure(
                Status.NUMERICAL_ERROR,
                f"a face could not enter the active set, but its certificate is weak (radius {radius:.3g})",
                iterations,
            )
        return MethodResult.failure(
            Status.NUMERICAL_ERROR, "the KKT check failed after recomputing the active set's solution", iterations
        )
