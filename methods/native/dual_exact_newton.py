"""``dual-exact-newton``: a compiled semismooth Newton method on the exact-cone problem's dual in
the wrench's six multipliers, with ``socp-ipm``'s interior point behind it.

    min ||f||^2  s.t.  G f = -w,  f in K      dual:  min_lam 1/2 ||P_K(G^T lam)||^2 + w.lam

The dual has six variables whatever the number of contacts, and each Newton step costs one 6 x 6
L D L^T factorization (``methods.compiled.cone_newton``, where the method is derived): no
null-space reduction is needed, and the forces f = P_K(G^T lam) lie on the cones by construction.
It takes 5-8 steps on most grasps. Where it gives up (``max_iter`` steps, a failed factorization:
grasps close to infeasible, whose dual lies far out) the same solve call runs ``socp-ipm``'s
interior point (option ``fallback``: ipm, the default, or off), whose result is then the answer;
``info["fallback"]`` says which answered.

Three phases (``methods.base``): ``build`` copies G, w, mu and the settings into one buffer, forms
G_i G_i^T per contact (data of the grasp alone) and the start, lam_p = pinv(G)^T f_p, from the
shared setup's pseudo-inverse (no decomposition, no iteration); ``solve_built`` is one call of the
compiled ``newton_solve`` on it (and, where it gives up, the interior point's build and solve);
``to_result`` reads the buffer. A cold solve starts at lam_p (G^T lam_p = f_p), the point the first
Newton step from 0 reaches.

Statuses:
- ``optimal``: ||G f + w|| <= tol / 10 (relative to ||w||) and the duality gap within
  tol max(1, ||f||^2), f inside the cones up to rounding.
- ``infeasible``: a Farkas certificate v (the dual or its runaway step): every balancing force in
  the cones would have ||f|| >= -v.w / ||P_K(G^T v)||, beyond 1e6 times the force scale
  max(||w||, ||f_p||) (the kernel's and this driver's), re-checked here in numpy. A wrench outside
  range(G) is answered by the build, as every method's.
- otherwise the interior point's status (``fallback=ipm``), or (``off``) ``iteration_limit`` at the
  step cap and ``numerical_error`` where the Newton matrix lost definiteness or phi overflowed.
A warm start from which the Newton method finds no answer is retried from the cold start first.

Soft-finger contacts and normal bounds (``supports``): the same dual on the scaled variables x = W f
of the formulation, each contact's projection the closed form onto its cone cut by
``min_normal <= fn <= max_normal`` (``methods.compiled.bounded_cone``; why the dual's structure holds
with the bounds: ``methods.compiled.contact_newton``), built and read by ``methods.native.contact_newton``.
No interior point behind it there (socp-ipm expresses neither model): with ``fallback=ipm`` the
Newton method goes on to ``CONTACT_FALLBACK_STEPS``. ``infeasible`` where a Farkas certificate of the
bounded contacts holds (the wrench is out of their reach), ``forces_unbounded`` for a cone ray with a
finite radius. Joint-torque rows are no part of this dual: ``unsupported``.

tol = ``ACCURACY[accuracy]`` (default high, 1e-9). Warm start: an optimal answer's ``warm_state`` is
its lam (six floats, in the wrench's units); given as ``warm_start`` the Newton method starts there
(along a trajectory a step or two). ``update`` moves a build to a new wrench of the same grasp.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from graspbench.problems import Formulation

from ..base import (
    ACCURACY,
    Cone,
    Method,
    MethodResult,
    Option,
    Status,
    accuracy_option,
    unbalanceable,
)
from ..compiled.codes import NEWTON_GAVE_UP, NEWTON_INFEASIBLE, NEWTON_OPTIMAL
from .backend import backend_option, canonical, resolve_backend
from .contact_newton import (
    BuiltContactNewton,
    build_contact_newton,
    certificate_verdict,
    contact_outputs,
    has_contact_model,
    has_torque_rows,
    update_contact_newton,
)
from .paper_dual_exact import project_dual_cone
from .reduced_dual import CERTIFICATE_RADIUS
from .socp_ipm import SocpIpm, ray_result, trivial_exact

FALLBACK_CHOICES = ("ipm", "off")
# A Newton method that has not converged in this many steps will not (5-8 is typical); the cap keeps
# the count an exact float in the buffer.
MAX_STEPS_LIMIT = 10_000
CONVERGED_MESSAGE = "converged: equilibrium residual and duality gap within tol (forces on the cones by construction)"
# socp-ipm expresses neither soft cones nor bounds: on those models the fallback is the Newton method
# itself, on to this many steps. A dual that runs away along a ray of the cones (a grasp whose
# bounded contacts cannot reach the wrench and whose unbounded ones would need huge forces) creeps
# for ~100 steps before its ray is long enough to certify (measured on random bounded point grasps:
# 110 steps on the slowest of 15 infeasible ones; most certify within 10); a step costs ~1 us.
CONTACT_FALLBACK_STEPS = 300
SOLVE_SIGNATURE = "int64(float64[::1])"
WARM_SIGNATURE = "int64(float64[::1], float64[::1])"


@dataclass(frozen=True, slots=True)
class NewtonKernels:
    """The kernels of one backend and the buffer's layout (``methods.compiled.cone_newton``)."""

    setup: Callable[..., None]
    solve: Callable[[np.ndarray], int]
    solve_warm: Callable[[np.ndarray, np.ndarray], int]
    set_wrench: Callable[..., None]  # update(): w, the cold start and the force scale
    work_size: Callable[[int], int]
    lam_at: Callable[[int], int]  # lam, then f, then the certificate's v, from this offset
    steps_at: int
    residual_at: int
    gap_at: int


@functools.cache
def newton_kernels(backend: str) -> NewtonKernels:
    """The compiled kernels (entered without numba's type dispatch: only this module's own
    buffers reach them), or (numpy backend, or no numba) the same code interpreted."""
    from ..compiled import cone_newton as cn

    if resolve_backend(backend) == "numba" and hasattr(cn.newton_solve, "compile"):
        setup, set_wrench = cn.newton_setup, cn.newton_set_wrench
        solve, warm = cn.newton_solve.compile(SOLVE_SIGNATURE), cn.newton_solve_warm.compile(WARM_SIGNATURE)
    else:
        kernels = (cn.newton_setup, cn.newton_set_wrench, cn.newton_solve, cn.newton_solve_warm)
        setup, set_wrench, solve, warm = (cn.interpreted(k) for k in kernels)
    size, lam_at = functools.cache(cn.newton_work_size), functools.cache(cn.outputs_offset)
    return NewtonKernels(setup, solve, warm, set_wrench, size, lam_at, cn.H_STEPS, cn.H_RESIDUAL, cn.H_GAP)


def newton_arrays(formulation: Formulation) -> tuple[np.ndarray, ...]:
    """G, w, mu, pinv(G) and f_p as the kernels are compiled for them (``backend.canonical``)."""
    pinv = formulation.null_space.pseudo_inverse
    return tuple(
        canonical(a)
        for a in (formulation.grasp_matrix, formulation.wrench, formulation.mu, pinv, formulation.particular)
    )


def plural(count: int, noun: str) -> str:
    return f"{count} {noun}" if count == 1 else f"{count} {noun}s"


def certificate_scale(formulation: Formulation) -> float:
    """max(||w||, ||f_p||): the force scale of a certificate's radius, the kernel's and this driver's."""
    return max(float(np.linalg.norm(formulation.wrench)), float(np.linalg.norm(formulation.particular)))


def newton_buffer(kernels: NewtonKernels, formulation: Formulation, tol: float, max_steps: int) -> np.ndarray:
    """The build phase: one buffer with G, w, mu, the start and the settings (``newton_setup``)."""
    work = np.empty(kernels.work_size(formulation.n_contacts))
    kernels.setup(*newton_arrays(formulation), tol, max_steps, CERTIFICATE_RADIUS, work)
    return work


def cone_projection_norm(formulation: Formulation, v: np.ndarray) -> float:
    """||P_K(G^T v)||, in numpy (the driver's own check of a certificate): K is the dual cone of
    friction 1/mu, so ``paper_dual_exact``'s projection with 1/mu is the projection onto K."""
    return float(np.linalg.norm(project_dual_cone(formulation.grasp_matrix.T @ v, 1.0 / formulation.mu)))


def newton_certificate_radius(formulation: Formulation, v: np.ndarray) -> float:
    """No f in the cones with G f = -w has ||f|| below -v.w / ||P_K(G^T v)|| (0 if v.w >= 0)."""
    vw = float(v @ formulation.wrench)
    if not vw < 0.0:
        return 0.0
    norm = cone_projection_norm(formulation, v)
    return np.inf if norm == 0.0 else -vw / norm


@dataclass(eq=False, slots=True)
class BuiltNewton:
    """A problem in the kernel's buffer; ``fallback`` holds the interior point's build once the
    Newton method has given up on it (``fallback_code`` its code)."""

    formulation: Formulation
    work: np.ndarray
    kernels: NewtonKernels
    max_steps: int
    fallback: Any = None
    fallback_code: Any = None


class DualExactNewton(Method):
    name = "dual-exact-newton"
    description = (
        "Semismooth Newton on the exact cones' dual in the 6 wrench multipliers (6 x 6 LDL^T, Armijo), "
        "compiled; socp-ipm where it gives up (point contacts); soft cones and normal bounds by the bounded "
        "cone's projection"
    )
    family = "newton"
    cone = Cone.EXACT
    supports_warm_start = True
    # soft contacts and normal bounds through ``contact_newton`` (the bounded cone's projection);
    # joint-torque rows are no cone and no bound of one contact: not expressible in this dual
    supports = frozenset({"soft", "normal_bounds"})
    options = {
        "accuracy": accuracy_option("high"),
        "max_iter": Option(20, above=0, maximum=MAX_STEPS_LIMIT),
        "backend": backend_option(),
        "fallback": Option("ipm", choices=FALLBACK_CHOICES),
    }

    def prepare(self, options: Mapping[str, Any]) -> None:
        """Compile (or load from numba's cache) the kernels, the interior point's with them."""
        from graspbench.problems import build_formulation
        from graspbench.problems.paper import paper_example

        kernels = newton_kernels(options["backend"])
        built = build_formulation(paper_example(1), 4)
        work = newton_buffer(kernels, built, 1e-9, 5)
        kernels.solve(work)
        kernels.solve_warm(work, np.zeros(6))
        _, wrench, _, pinv, particular = newton_arrays(built)
        kernels.set_wrench(wrench, pinv, particular, work)
        # every array reaches the build's kernels canonical (read-only, C-contiguous): compiled
        # above, they must never compile inside a timed build
        for kernel in (kernels.setup, kernels.set_wrench):
            if hasattr(kernel, "disable_compile"):
                kernel.disable_compile()
        if options["fallback"] == "ipm":
            SocpIpm().prepare(self._ipm_options(options))
        prepare_contact_newton(kernels_backend=options["backend"])

    @staticmethod
    def _ipm_options(options: Mapping[str, Any]) -> dict[str, Any]:
        return SocpIpm.resolve_options(
            {"accuracy": options["accuracy"], "backend": options["backend"], "newton": "off"}
        )

    def build(self, formulation: Formulation, options: Mapping[str, Any]) -> Any:
        early = unbalanceable(formulation)
        if early is not None:
            return early
        tol = ACCURACY[options["accuracy"]]
        if has_torque_rows(formulation):
            return unsupported_result("joint-torque rows")
        if has_contact_model(formulation):
            steps = int(options["max_iter"])
            if options["fallback"] == "ipm":  # no interior point for these models: more Newton steps instead
                steps = max(steps, CONTACT_FALLBACK_STEPS)
            return build_contact_newton(formulation, options["backend"], tol, steps, CERTIFICATE_RADIUS)
        if formulation.null_dim == 0:
            return trivial_exact(formulation, tol)
        kernels = newton_kernels(options["backend"])
        max_steps = int(options["max_iter"])
        return BuiltNewton(formulation, newton_buffer(kernels, formulation, tol, max_steps), kernels, max_steps)

    def update(self, built: Any, formulation: Formulation, options: Mapping[str, Any]) -> bool:
        """A new wrench for the same grasp: only w changes in the buffer."""
        if type(built) is BuiltContactNewton and unbalanceable(formulation) is None:
            update_contact_newton(built, formulation)
            return True
        if type(built) is not BuiltNewton or unbalanceable(formulation) is not None:
            return False
        _, wrench, _, pinv, particular = newton_arrays(formulation)
        built.kernels.set_wrench(wrench, pinv, particular, built.work)
        built.formulation = formulation
        built.fallback = built.fallback_code = None
        return True

    def solve_built(self, built: BuiltNewton, options: Mapping[str, Any], warm_start: Any = None) -> int:
        if type(built) is BuiltContactNewton:
            return solve_contact(built, warm_start)
        kernels = built.kernels
        if warm_start is None:
            code = kernels.solve(built.work)
        else:
            if type(warm_start) is not np.ndarray or warm_start.shape != (6,) or warm_start.dtype != np.float64:
                warm_start = np.asarray(warm_start, dtype=np.float64) if np.ndim(warm_start) == 1 else None
            if warm_start is None or warm_start.shape != (6,) or not np.all(np.isfinite(warm_start)):
                code = kernels.solve(built.work)  # not a dual of this method: a cold solve
            else:
                code = kernels.solve_warm(built.work, np.ascontiguousarray(warm_start))
                if code not in (NEWTON_OPTIMAL, NEWTON_INFEASIBLE):
                    code = kernels.solve(built.work)  # a start that led nowhere: again from the cold one
        built.fallback = None
        if code not in (NEWTON_OPTIMAL, NEWTON_INFEASIBLE) and options["fallback"] == "ipm":
            ipm = SocpIpm()
            ipm_options = self._ipm_options(options)
            built.fallback = ipm.build(built.formulation, ipm_options)
            built.fallback_code = ipm.solve_built(built.fallback, ipm_options)
        return code

    def to_result(self, built: BuiltNewton, raw: int, options: Mapping[str, Any]) -> MethodResult:
        if type(built) is BuiltContactNewton:
            return contact_result(built, raw)
        work, formulation, kernels = built.work, built.formulation, built.kernels
        steps = int(work[kernels.steps_at])
        if built.fallback is not None:
            ipm_options = self._ipm_options(options)
            result = SocpIpm().to_result(built.fallback, built.fallback_code, ipm_options)
            info = {**(result.info or {}), "fallback": "ipm", "newton_steps": steps}
            message = f"the Newton method gave up after {plural(steps, 'step')}; the interior point: {result.message}"
            return MethodResult(result.status, result.forces, steps + result.iterations, message, None, info)
        start, rows = kernels.lam_at(formulation.n_contacts), formulation.n_vars
        if raw == NEWTON_OPTIMAL:
            answer = work[start : start + 6 + rows].copy()  # lam and f in one copy: the buffer is reused
            info = {"gap": float(work[kernels.gap_at]), "residual": float(work[kernels.residual_at])}
            return MethodResult(Status.OPTIMAL, answer[6:], steps, CONVERGED_MESSAGE, answer[:6], info)
        if raw == NEWTON_INFEASIBLE:
            ray = work[start + 6 + rows : start + 12 + rows]
            radius = newton_certificate_radius(formulation, ray)
            if radius > CERTIFICATE_RADIUS * certificate_scale(formulation):
                return ray_result(radius, steps)
            return MethodResult.failure(
                Status.NUMERICAL_ERROR, f"a dual ray that did not survive the exact check (radius {radius:.3g})", steps
            )
        if raw == NEWTON_GAVE_UP:
            return MethodResult.failure(
                Status.ITERATION_LIMIT,
                f"the Newton method stopped at max_iter={built.max_steps} steps (fallback=off)",
                steps,
            )
        return MethodResult.failure(
            Status.NUMERICAL_ERROR,
            f"the Newton matrix lost definiteness or phi overflowed after {plural(steps, 'step')} (fallback=off)",
            steps,
        )


def unsupported_result(what: str) -> MethodResult:
    """A model this method cannot express (the runner never sends one: ``supports``)."""
    status = getattr(Status, "UNSUPPORTED", Status.ERROR)
    return MethodResult.failure(status, f"dual-exact-newton cannot express {what}")


def prepare_contact_newton(kernels_backend: str) -> None:
    """Compile (or load) the soft/bounded kernel on a small soft, bounded problem."""
    from ..compiled.contact_newton import contact_work_size
    from .contact_newton import contact_buffer, contact_kernels, contact_layout

    kernels = contact_kernels(kernels_backend)
    layout = contact_layout([0.5, 0.5], [0.01, None], [0.1, None], [5.0, None])
    rng = np.random.default_rng(0)
    grasp = rng.normal(size=(6, layout.cols))
    work = contact_buffer(kernels, layout, grasp, rng.normal(size=6), 1e-9, 5, CERTIFICATE_RADIUS)
    assert work.shape[0] == contact_work_size(2, layout.cols)
    kernels.solve(work)
    kernels.solve_warm(work, np.zeros(6))
    kernels.set_wrench(np.zeros(6), np.zeros(6), 1.0, work)


def solve_contact(built: BuiltContactNewton, warm_start: Any) -> int:
    kernels = built.kernels
    if warm_start is not None:
        warm = np.asarray(warm_start, dtype=np.float64) if np.ndim(warm_start) == 1 else None
        if warm is not None and warm.shape == (6,) and np.all(np.isfinite(warm)):
            code = kernels.solve_warm(built.work, np.ascontiguousarray(warm))
            if code in (NEWTON_OPTIMAL, NEWTON_INFEASIBLE):
                return code
    return kernels.solve(built.work)


def contact_result(built: BuiltContactNewton, raw: int) -> MethodResult:
    """The statuses of the module text for a soft or bounded problem. No interior point behind it
    (``socp-ipm`` expresses neither model): where the Newton method gives up, that is the answer."""
    from ..compiled.contact_newton import H_STEPS

    steps = int(built.work[H_STEPS])
    lam, forces, ray = contact_outputs(built.kernels, built.layout, built.work)
    if raw == NEWTON_OPTIMAL:
        from ..compiled.contact_newton import H_GAP, H_RESIDUAL

        info = {"gap": float(built.work[H_GAP]), "residual": float(built.work[H_RESIDUAL])}
        return MethodResult(Status.OPTIMAL, forces, steps, CONVERGED_MESSAGE, lam, info)
    if raw == NEWTON_INFEASIBLE:
        farkas, radius = certificate_verdict(built, ray)
        if farkas:
            return MethodResult.failure(
                Status.INFEASIBLE,
                "Farkas certificate: the wrench lies beyond what forces within the normal bounds can balance",
                steps,
            )
        if radius > CERTIFICATE_RADIUS * certificate_scale(built.formulation):
            return ray_result(radius, steps)
        return MethodResult.failure(
            Status.NUMERICAL_ERROR, f"a dual ray that did not survive the exact check (radius {radius:.3g})", steps
        )
    if raw == NEWTON_GAVE_UP:
        return MethodResult.failure(
            Status.ITERATION_LIMIT,
            f"the Newton method stopped at {built.max_steps} steps (no interior point for this contact model)",
            steps,
        )
    return MethodResult.failure(
        Status.NUMERICAL_ERROR,
        f"the Newton matrix lost definiteness or phi overflowed after {plural(steps, 'step')}",
        steps,
    )
