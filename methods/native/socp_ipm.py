"""``socp-ipm``: a compiled primal-dual interior-point method on the reduced exact-cone problem.

    min ||h||^2   s.t.   D (f_p + N h) in K,   D = diag(mu_i, 1, 1),  K = n copies of SOC(3)

(f = f_p + N h balances the wrench by construction; mu_i fn_i >= ||ft_i|| is the true friction cone).
The kernel (``methods.compiled.cone_kernels.ipm_solve``) is the textbook method for such small dense cone QPs:
Nesterov-Todd scaling per cone, Mehrotra's predictor-corrector, one dense Cholesky factorization of
the normal matrix 2 I + A^T W^{-2} A (dim h square, dim h = 3n - rank G) per iteration, shared by
both steps, with one step of iterative refinement; all work arrays are allocated once per solve.
Near the end W^{-2} has eigenvalues from 1e-10 to 1e10: it is kept as its eigen-decomposition
(the normal matrix is then a Gram matrix, no cancellation), and W^{-1} lam = z is used exactly.

Before the interior point, from n = 3 contacts on (option ``newton``: auto; on, off), a semismooth
Newton stage on the dual's optimality conditions z = P_K(z - s(z)) (``cone_kernels._newton``:
projections onto the cones in closed form, a dense LU of the 3n x 3n generalized Jacobian, a
backtracking line search, from z = 0) answers most grasps in 4-12 steps. Its answer is accepted
only by the interior point's own stopping test (below), applied to a z in K by construction; after
12 steps, a singular Jacobian or a diverging z the interior point runs from its own start, so
infeasible grasps always end with the interior point's certificate. Measured (solve phase, medians
of per-grasp ratios on 25 sphere grasps per n): Newton first is 1.2x faster than the interior point
alone at n = 3, 1.4x at n = 4, 1.7x at n = 5, 1.5x at n = 8; 1.4x slower on infeasible grasps
(see ``cone_kernels.NEWTON_FROM_CONTACTS``).

Three phases (``methods.base``), so that the runner and the bench time the solver's own call as
they do Clarabel's ``solve()`` on a solver object set up beforehand: ``build`` is data conversion
only (``ipm_setup``: one buffer with the settings, N and f_p copied, A = D N, A^T, sigma and
c = D f_p / sigma); ``solve_built`` is one call of ``ipm_solve`` on it (the starting point, every
iteration, the forces; an int code back, everything else written into the buffer); ``to_result``
reads the buffer (and re-checks a certificate). A built problem can be solved any number of times.

Statuses:
- ``optimal``: the primal point leaves the cones by at most tol (relative to the force scale) and
  its objective is within tol * max(1, ||f||^2) (same scale) of a dual lower bound d(z), z in K:
  a bound on the objective's error that holds whatever the iterates' residuals.
- ``infeasible``: the dual iterate is a Farkas certificate, z in K with ||A^T z|| tiny against
  -c.z (every balancing force of the cones would need ||h|| above 1e6 times the force scale),
  re-checked here in numpy before it is reported. Not an iteration cap.
- ``iteration_limit`` at ``max_iter`` of the interior point (its count of iterations adds the
  Newton stage's steps; ``info["newton_steps"]`` has those alone; the cap was never reached on the
  suite's grasps: 7-20 interior-point iterations, up to 32 at n = 15),
  ``numerical_error`` if the normal matrix loses definiteness or the steps stall.

tol = ``ACCURACY[accuracy]`` (default high, 1e-9). Warm start: an optimal answer's ``warm_state`` is
its dual z (D-scaled, in force units); given as ``warm_start`` (``ipm_solve_warm``), the Newton stage
starts from it instead of 0 (whatever the ``newton`` option), so along a trajectory a solve is a
step or two; the interior point itself starts cold (it gains little from a point on the cones'
boundary) and only runs if the Newton stage gives up. Anything but a float vector of length 3n is
ignored (a cold solve).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from graspbench.problems import Formulation

from ..base import ACCURACY, Cone, Method, MethodResult, Option, Status, accuracy_option, unbalanceable
from ..compiled.codes import IPM_CAPPED, IPM_INFEASIBLE, IPM_OPTIMAL
from .backend import backend_option, canonical, cone_kernel
from .reduced_dual import CERTIFICATE_RADIUS

# f = f_p with no null space: accepted when it leaves the cones by at most this times tol.
TRIVIAL_SLACK = 1.0
NEWTON_CHOICES = ("auto", "on", "off")
CONVERGED_MESSAGE = "converged: cone slack and duality gap (relative to the force scale) within tol"


@dataclass(frozen=True, slots=True)
class IpmKernels:
    """The kernels of one backend and the buffer's layout (``methods.compiled.cone_kernels``), looked up once."""

    setup: Callable[..., None]
    solve: Callable[[np.ndarray], int]
    solve_warm: Callable[[np.ndarray, np.ndarray], int]
    work_size: Callable[[int, int], int]  # plain Python, cached (a compiled call costs more than the arithmetic)
    header: int  # forces at [header, header + rows), the dual z after them
    iterations_at: int
    gap_at: int
    newton_at: int  # the Newton stage's steps
    newton_from: int  # contacts from which newton=auto tries the Newton stage first


@functools.cache
def ipm_kernels(backend: str) -> IpmKernels:
    """The compiled kernels, or (numpy backend, or no numba) the same code interpreted."""
    from ..compiled import cone_kernels as ck

    setup, solve, warm = (cone_kernel(name, backend) for name in ("ipm_setup", "ipm_solve", "ipm_solve_warm"))
    size = functools.cache(getattr(ck.ipm_work_size, "py_func", ck.ipm_work_size))
    return IpmKernels(
        setup,
        solve,
        warm,
        size,
        ck.HEADER,
        ck.H_ITERATIONS,
        ck.H_GAP,
        ck.H_NEWTON_ITERATIONS,
        ck.NEWTON_FROM_CONTACTS,
    )


def ipm_buffer(
    kernels: IpmKernels, formulation: Formulation, tol: float, max_iter: int, newton: str = "auto"
) -> np.ndarray:
    """The build phase: a buffer with the formulation's data in the kernel's form (``ipm_setup``).
    The formulation's own arrays go in as they are (read-only C-contiguous, the types compiled in
    ``prepare``; compiling is then disabled); other array types as canonical copies."""
    basis = formulation.null_space.basis
    work = np.empty(kernels.work_size(*basis.shape))
    first = int(newton == "on" or (newton == "auto" and formulation.n_contacts >= kernels.newton_from))
    try:
        kernels.setup(basis, formulation.particular, formulation.mu, tol, max_iter, CERTIFICATE_RADIUS, first, work)
    except TypeError:
        kernels.setup(*cone_arrays(formulation), tol, max_iter, CERTIFICATE_RADIUS, first, work)
    return work


def cone_arrays(formulation: Formulation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """N, f_p and mu as the kernel is compiled for them (``backend.canonical``)."""
    return canonical(formulation.null_space.basis), canonical(formulation.particular), canonical(formulation.mu)


def cone_slack(formulation: Formulation, forces: np.ndarray) -> float:
    """Largest ||ft_i|| - mu_i fn_i (<= 0 inside every cone)."""
    f = np.asarray(forces).reshape(-1, 3)
    return float(np.max(np.hypot(f[:, 1], f[:, 2]) - formulation.mu * f[:, 0], initial=-np.inf))


def ray_result(radius: float, iterations: int) -> MethodResult:
    """What a dual ray v of the exact cones proves. Every balancing f inside the cones has
    ``||f|| >= radius = -v.w / ||P_K(G^T v)||``: infeasible only where the radius is infinite (G^T v
    lies in the cones' polar exactly: a Farkas certificate); otherwise ``forces_unbounded``, with the
    radius (a feasible pinch at mu = 1e-6 needs forces 7e5 times its load: a finite radius is no proof)."""
    if math.isinf(radius):
        return MethodResult.failure(
            Status.INFEASIBLE,
            "Farkas certificate: a dual ray in the cones' polar exactly: no forces balance",
            iterations,
        )
    return MethodResult.failure(
        Status.FORCES_UNBOUNDED,
        f"a dual ray: any balancing forces inside the cones need ||f|| >= {radius:.3g}",
        iterations,
        radius=radius,
    )


def certificate_radius(formulation: Formulation, z: np.ndarray) -> float:
    """For z in K (the D-scaled dual): no feasible h has ||h|| below -c.z / ||A^T z||; 0 if z is
    not in K or c.z >= 0. The same radius as ``reduced_dual.farkas_radius`` for the pyramid."""
    zz = np.asarray(z).reshape(-1, 3)
    if np.any(zz[:, 0] < np.hypot(zz[:, 1], zz[:, 2])):
        return 0.0
    scale = np.ones(3 * formulation.n_contacts)
    scale[0::3] = formulation.mu
    lam = scale * np.asarray(z)  # the multiplier of f: lam.f = z.(D f)
    cz = float(lam @ formulation.particular)
    if cz >= 0.0:
        return 0.0
    atz = float(np.linalg.norm(formulation.null_space.basis.T @ lam))
    return np.inf if atz == 0.0 else -cz / atz


def force_scale_exact(formulation: Formulation) -> float:
    """sigma = max |D f_p|, the scale the kernel solves at (its tolerances are relative to it)."""
    f = np.asarray(formulation.particular).reshape(-1, 3)
    return float(max(np.max(np.abs(f[:, 0]) * formulation.mu, initial=0.0), np.max(np.abs(f[:, 1:]), initial=0.0)))


def trivial_exact(formulation: Formulation, tol: float) -> MethodResult:
    """G has no null space: f = f_p is the only balancing force; inside the cones or not."""
    slack = cone_slack(formulation, formulation.particular)
    if slack <= TRIVIAL_SLACK * tol * max(1.0, float(np.linalg.norm(formulation.particular))):
        return MethodResult(Status.OPTIMAL, np.array(formulation.particular), 0, "G has no null space: f = f_p")
    return MethodResult.failure(Status.INFEASIBLE, f"G has no null space and f_p leaves the cones by {slack:.3g}")


def prepare_ipm(backend: str) -> None:
    """Compile (or load from numba's cache) the kernels for a built formulation's arrays and for
    canonical copies, then forbid compiling: no timed solve ever compiles."""
    from graspbench.problems import build_formulation
    from graspbench.problems.paper import paper_example

    kernels = ipm_kernels(backend)
    built = build_formulation(paper_example(1), 4)
    kernels.solve(ipm_buffer(kernels, built, 1e-9, 5, "on"))
    dual = np.zeros(3 * built.n_contacts)
    kernels.solve_warm(ipm_buffer(kernels, built, 1e-9, 5), dual)
    work = np.empty_like(ipm_buffer(kernels, built, 1e-9, 5))
    kernels.setup(*cone_arrays(built), 1e-9, 5, CERTIFICATE_RADIUS, 0, work)
    kernels.setup(*[np.array(a) for a in cone_arrays(built)], 1e-9, 5, CERTIFICATE_RADIUS, 0, work)
    for kernel in (kernels.setup, kernels.solve, kernels.solve_warm):
        if hasattr(kernel, "disable_compile"):
            kernel.disable_compile()


@dataclass(eq=False, slots=True)
class BuiltIpm:
    """A problem made ready for the kernel (``ipm_setup``'s buffer), so that the solve phase is one
    call of ``ipm_solve`` on it; the buffer also receives the outputs (read by ``to_result``)."""

    formulation: Formulation
    work: np.ndarray
    solve: Callable[[np.ndarray], int]
    kernels: IpmKernels
    max_iter: int


class SocpIpm(Method):
    name = "socp-ipm"
    description = (
        "Primal-dual interior point on the exact cones (NT scaling, Mehrotra), compiled, dense Cholesky; "
        "a semismooth Newton stage first"
    )
    family = "interior-point"
    cone = Cone.EXACT
    supports_warm_start = True
    # newton: the semismooth Newton stage before the interior point: auto (from NEWTON_FROM_CONTACTS
    # contacts on, where it measured faster), on, off.
    options = {
        "accuracy": accuracy_option("high"),
        "max_iter": Option(100, above=0),
        "backend": backend_option(),
        "newton": Option("auto", choices=NEWTON_CHOICES),
    }

    def prepare(self, options: Mapping[str, Any]) -> None:
        prepare_ipm(options["backend"])

    def build(self, formulation: Formulation, options: Mapping[str, Any]) -> Any:
        early = unbalanceable(formulation)
        if early is not None:
            return early
        tol = ACCURACY[options["accuracy"]]
        if formulation.null_dim == 0:
            return trivial_exact(formulation, tol)
        max_iter = int(options["max_iter"])
        kernels = ipm_kernels(options["backend"])
        work = ipm_buffer(kernels, formulation, tol, max_iter, options["newton"])
        return BuiltIpm(formulation, work, kernels.solve, kernels, max_iter)

    def solve_built(self, built: BuiltIpm, options: Mapping[str, Any], warm_start: Any = None) -> int:
        if warm_start is None:
            return built.solve(built.work)
        rows = built.formulation.null_space.basis.shape[0]
        if type(warm_start) is not np.ndarray or warm_start.shape != (rows,) or warm_start.dtype != np.float64:
            warm_start = np.asarray(warm_start, dtype=np.float64) if np.ndim(warm_start) == 1 else None
            if warm_start is None or warm_start.shape != (rows,) or not np.all(np.isfinite(warm_start)):
                return built.solve(built.work)  # not a dual of this grasp: a cold solve
        return built.kernels.solve_warm(built.work, warm_start)

    def to_result(self, built: BuiltIpm, raw: int, options: Mapping[str, Any]) -> MethodResult:
        work, formulation, layout = built.work, built.formulation, built.kernels
        start, rows = layout.header, formulation.null_space.basis.shape[0]
        iterations = int(work[layout.iterations_at])
        if raw == IPM_OPTIMAL:
            # the forces and (the warm state) the dual in force units, in one copy: the buffer is reused
            answer = work[start : start + 2 * rows].copy()
            info = {"gap": float(work[layout.gap_at]), "newton_steps": int(work[layout.newton_at])}
            return MethodResult(Status.OPTIMAL, answer[:rows], iterations, CONVERGED_MESSAGE, answer[rows:], info)
        if raw == IPM_INFEASIBLE:
            radius = certificate_radius(formulation, work[start + rows : start + 2 * rows])
            if radius > CERTIFICATE_RADIUS * max(force_scale_exact(formulation), 1e-300):
                return ray_result(radius, iterations)
            return MethodResult.failure(
                Status.NUMERICAL_ERROR,
                f"a dual ray that did not survive the exact check (radius {radius:.3g})",
                iterations,
            )
        if raw == IPM_CAPPED:
            return MethodResult.failure(Status.ITERATION_LIMIT, f"stopped at max_iter={built.max_iter}", iterations)
        return MethodResult.failure(
            Status.NUMERICAL_ERROR, "the interior-point steps stalled before the stopping test held", iterations
        )
