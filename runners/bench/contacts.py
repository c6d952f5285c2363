"""Targets on the contact models (issue 22): dual-exact-newton on soft-finger contacts against
Clarabel's bare solve, and dual-active-set with normal bounds against DAQP's fastest call.

Each side at its best call and its best natural formulation, solve phase against solve (the build
or the solver's setup done untimed, as ``exact.target_exact_speed`` and
``pyramid.target_kernel_vs_daqp`` do for point contacts):
- Clarabel, in the faster of its two forms on the scaled variables x = W f (where the soft cone is
  the Lorentz cone and the objective ||x||^2): natural (x the variable, G x = -w a zero cone, a
  3- or 4-dimensional SOC per contact) and reduced (h the variable, x = x_p + N h, the SOCs of
  ``cone_data``'s reduced form);
- DAQP, the faster of ``daqp.solve`` and ``Model.solve`` on the reduced QP in h, its rows the
  pyramid's faces and one two-sided row per bounded contact (lo - fn_p <= n_i.N h <= hi - fn_p:
  DAQP takes two-sided rows natively, where our active set has one row per side).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
from graspbench.methods import Status
from graspbench.problems import Formulation, GraspProblem, build_formulation
from graspbench.problems.model import Contact, Grasp

from .measure import Target, interleaved_ratio, random_grasps, solver
from .pyramid import pooled_ratio

SOFT_SIZES = (3, 5, 8)
TORSION_RANGE = (0.005, 0.03)  # m: MuJoCo's dexterous-hand scenes use 0.005 (and up)


def soft_variant(
    problem: GraspProblem, rng: np.random.Generator, bounds: tuple[Any, Any] = (None, None)
) -> GraspProblem:
    """The same contacts (positions, normals, tangents, mu) as soft fingers, mu_t drawn in
    ``TORSION_RANGE``; optional normal bounds (one (lo, hi) for every contact)."""
    contacts = [
        Contact.create(
            c.position, c.normal, c.mu, (c.t1, c.t2), f"contacts[{i}]", float(rng.uniform(*TORSION_RANGE)), *bounds
        )
        for i, c in enumerate(problem.grasp.contacts)
    ]
    return GraspProblem.create(Grasp.from_contacts(contacts), problem.wrench, problem.name + "-soft")


def bounded_variant(problem: GraspProblem, lo: float | None, hi: float | None) -> GraspProblem:
    contacts = [
        Contact.create(c.position, c.normal, c.mu, (c.t1, c.t2), f"contacts[{i}]", None, lo, hi)
        for i, c in enumerate(problem.grasp.contacts)
    ]
    return GraspProblem.create(Grasp.from_contacts(contacts), problem.wrench, problem.name + "-bounded")


def clarabel_soft_natural(f: Formulation) -> Any:
    """Clarabel's solver object in the natural form on x (not yet solved)."""
    import clarabel
    import scipy.sparse as sp
    from graspbench.methods.adapters.clarabel_solver import clarabel_settings

    g = np.asarray(f.grasp_matrix)
    k = g.shape[1]
    offsets = f.problem.grasp.offsets
    cone_rows = -np.eye(k)
    for i, o in enumerate(offsets[:-1]):
        cone_rows[o, o] = -float(f.mu[i])
    a = sp.csc_matrix(np.vstack([g, cone_rows]))
    rhs = np.concatenate([-np.asarray(f.wrench), np.zeros(k)])
    cones = [clarabel.ZeroConeT(6)] + [clarabel.SecondOrderConeT(int(d)) for d in f.problem.grasp.dims]
    return clarabel.DefaultSolver(
        sp.identity(k, format="csc") * 2.0, np.zeros(k), a, rhs, cones, clarabel_settings("high", 200)
    )


def clarabel_soft_reduced(f: Formulation) -> Any:
    """Clarabel's solver object in the reduced form (h; x = x_p + N h in the SOCs)."""
    import clarabel
    import scipy.sparse as sp
    from graspbench.methods.adapters.clarabel_solver import clarabel_settings

    basis, particular = np.asarray(f.null_space.basis), np.asarray(f.particular)
    scale = np.ones(basis.shape[0])
    scale[f.problem.grasp.offsets[:-1]] = f.mu
    a = -(scale[:, None] * basis)
    rhs = scale * particular
    cones = [clarabel.SecondOrderConeT(int(d)) for d in f.problem.grasp.dims]
    dim = basis.shape[1]
    return clarabel.DefaultSolver(
        sp.identity(dim, format="csc") * 2.0,
        np.zeros(dim),
        sp.csc_matrix(a),
        rhs,
        cones,
        clarabel_settings("high", 200),
    )


def natural_objective(solution: Any) -> float | None:
    x = np.asarray(solution.x)
    return float(x @ x) if str(solution.status) in ("Solved", "SolverStatus.Solved") else None


def target_soft_newton(sizes: tuple[int, ...], rounds: int, problems_per_n: int) -> Iterator[Target]:
    """dual-exact-newton's solve phase on soft-finger grasps (the sphere family's contacts, mu_t in
    ``TORSION_RANGE``) against Clarabel's bare solve in its faster form; medians per n, the worst
    n the measure. Off the accuracy bar: ||x||^2 differing from Clarabel's by more than 1e-7."""
    newton, options = solver("dual-exact-newton")
    rng = np.random.default_rng(2200)
    medians, details, off_bar, checked = [], [], 0, 0
    for n in sizes:
        per, per_natural, per_reduced, ours_t = [], [], [], []
        for problem in random_grasps(4 * problems_per_n, n, seed=2200 + n):
            if len(per) == problems_per_n:
                break
            f = build_formulation(soft_variant(problem, rng), 4)
            natural, reduced = clarabel_soft_natural(f), clarabel_soft_reduced(f)
            want = natural_objective(natural.solve())
            result = newton.solve(f, options)
            if want is None or result.status is not Status.OPTIMAL:
                continue
            checked += 1
            x = np.asarray(result.forces) * np.asarray(f.weights)
            off_bar += abs(float(x @ x) - want) > 1e-7 * max(want, 1e-300)
            built = newton.build(f, options)
            ours = functools.partial(newton.solve_built, built, options)
            natural_ratio, _, t = interleaved_ratio(natural.solve, ours, rounds)
            reduced_ratio = interleaved_ratio(reduced.solve, ours, rounds)[0]
            per.append(min(natural_ratio, reduced_ratio))
            per_natural.append(natural_ratio)
            per_reduced.append(reduced_ratio)
            ours_t.append(t)
        medians.append(float(np.median(per)) if per else float("nan"))
        details.append(
            f"n={n}: {medians[-1]:.1f}x (natural form {np.median(per_natural):.1f}x, "
            f"reduced {np.median(per_reduced):.1f}x; "
            f"solve phase {np.median(ours_t) * 1e6:.1f} us; {len(per)} grasps)"
        )
    worst = min(medians)
    yield Target(
        "dual-exact-newton speed-up over Clarabel's bare solve on soft-finger contacts, solve phase, cold (worst n)",
        worst,
        10.0,
        worst >= 10.0 and off_bar == 0,
        "x",
        "; ".join(details)
        + f"; answers off the accuracy bar (||x||^2 within 1e-7 of Clarabel's): {off_bar} of {checked}",
    )


def daqp_bounded(f: Formulation) -> tuple[Callable[[], Any], Callable[[], Any]]:
    """DAQP on the reduced QP with the faces and one two-sided row per bounded contact: its
    ``daqp.solve`` call and a factory of set-up ``Model`` objects."""
    from ctypes import c_int

    import daqp

    grasp = f.problem.grasp
    basis, particular = np.asarray(f.null_space.basis), np.asarray(f.particular)
    idx = grasp.offsets[:-1]
    bounded = np.flatnonzero((grasp.min_normal > 0.0) | np.isfinite(grasp.max_normal))
    rows = np.vstack([np.asarray(f.reduced_matrix), basis[idx[bounded]]])
    dim = rows.shape[1]
    upper = np.concatenate(
        [-np.asarray(f.reduced_offset), np.minimum(grasp.max_normal[bounded], 1e30) - particular[idx[bounded]]]
    )
    lower = np.concatenate(
        [np.full(f.reduced_matrix.shape[0], -1e30), grasp.min_normal[bounded] - particular[idx[bounded]]]
    )
    sense = np.zeros(upper.size, dtype=c_int)
    h, q = 2.0 * np.eye(dim), np.zeros(dim)

    def call() -> Any:
        return daqp.solve(h, q, rows, upper, lower, sense, primal_tol=1e-9)

    def make() -> Any:
        model = daqp.Model()
        model.settings = {"primal_tol": 1e-9}
        model.setup(h, q, rows, upper, lower, np.zeros(upper.size, dtype=c_int))
        return model

    return call, make


def bounded_grasps(n: int, faces: int, count: int) -> list[Formulation]:
    """Sphere grasps with a max_normal on every contact that binds (0.8 of the largest normal force
    of the unbounded optimum) and a min_normal (a fifth of the smallest nonzero one), kept where
    the bounded problem still has an optimum (dual-active-set's answer, checked by DAQP's)."""
    das, options = solver("dual-active-set")
    out = []
    for problem in random_grasps(6 * count, n, seed=2300 + n):
        if len(out) == count:
            break
        free = das.solve(build_formulation(problem, faces), options)
        if free.status is not Status.OPTIMAL:
            continue
        fn = np.asarray(free.forces)[0::3]
        low = 0.2 * float(np.min(fn[fn > 1e-9])) if np.any(fn > 1e-9) else None
        f = build_formulation(bounded_variant(problem, low, 0.8 * float(np.max(fn))), faces)
        if das.solve(f, options).status is Status.OPTIMAL:
            out.append(f)
    return out


def target_bounded_active_set(cells: list[tuple[int, int]], rounds: int, grasps: int) -> Iterator[Target]:
    """dual-active-set's solve phase (its kernel call) on grasps with binding normal bounds against
    DAQP's fastest call (the faster of daqp.solve and Model.solve) on the same reduced QP; medians
    per cell, the worst cell the measure. Off the bar: ||f||^2 differing from DAQP's by > 1e-7."""
    das, options = solver("dual-active-set")
    worst, details, off_bar, checked = 0.0, [], 0, 0
    for n, m in cells:
        per, ours_t, c_time = [], [], []
        for f in bounded_grasps(n, m, grasps):
            call, make = daqp_bounded(f)
            x, _, exitflag, _ = call()
            result = das.solve(f, options)
            checked += 1
            h = np.asarray(x)
            theirs = float(np.sum((np.asarray(f.particular) + np.asarray(f.null_space.basis) @ h) ** 2))
            mine = float(np.sum(np.asarray(result.forces) ** 2))
            off_bar += exitflag < 1 or abs(mine - theirs) > 1e-7 * max(theirs, 1e-300)
            built = das.build(f, options)
            ours = functools.partial(das.solve_built, built, options)
            call_ratio, t, _ = interleaved_ratio(ours, call, rounds)
            model_ratio = pooled_ratio(ours, make, rounds, 20)
            per.append(max(call_ratio, model_ratio))
            ours_t.append(t)
            c_time.append(float(np.median([call()[3]["solve_time"] for _ in range(9)])))
        cell = float(np.median(per)) if per else float("nan")
        worst = max(worst, cell)
        # the win over DAQP's fastest call is its binding's overhead where its C solve is faster: said here
        details.append(
            f"n={n} m={m}: {cell:.2f}x (kernel call {np.median(ours_t) * 1e6:.2f} us, DAQP's own C solve inside "
            f"its call {np.median(c_time) * 1e6:.2f} us: kernel / C solve {np.median(ours_t) / np.median(c_time):.2f}; "
            f"{len(per)} grasps)"
        )
    yield Target(
        "dual-active-set / DAQP's fastest call with binding normal bounds, solve phase, cold (worst cell)",
        worst,
        1.0,
        worst <= 1.0 and off_bar == 0,
        "x",
        "; ".join(details)
        + f"; answers off the bar (||f||^2 within 1e-7 of DAQP's): {off_bar} of {checked}; against DAQP's C solve "
        "alone (its info solve_time) the kernel is slower where the ratio above exceeds 1: the win over its "
        "fastest call is then the binding's overhead",
    )


def contact_targets(quick: bool) -> Iterator[Target]:
    rounds = 10 if quick else 40
    yield from target_soft_newton(SOFT_SIZES, rounds, 2 if quick else 6)
    cells = [(3, 4), (4, 4)] if quick else [(3, 4), (4, 4), (4, 8), (5, 8)]
    yield from target_bounded_active_set(cells, rounds, 2 if quick else 6)
