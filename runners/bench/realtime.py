"""The real-time solver's targets (issue 25): its whole call from (G, w, mu) against its method's
solve phase, against DAQP's fastest whole call from the same numpy arrays and against Clarabel's
whole call in its natural form; its trajectory step against the cold solve phase and against
DAQP's own warm step (its update included).

Every ratio is the median over grasps of per-grasp medians over alternating rounds (each round a
block of one side right after a block of the other, so that a slow spell of the machine falls on
both). A real-time solve recomputes everything from (G, w, mu) (nothing is reused between solves),
so repeating one grasp's call costs what a new grasp does.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from functools import partial
from typing import Any

import numpy as np
from graspbench.methods.realtime import RealtimeSolver
from graspbench.problems import GraspProblem, build_formulation

from ..timing import timed_solves
from .measure import Target, exact_feasible, feasible, random_grasps, solver

CELLS = [(n, m) for n in (3, 4, 5, 8) for m in (8, 16)]
CELLS_QUICK = [(4, 8), (8, 16)]
EXACT_SIZES = (3, 4, 5, 8)
EXACT_SIZES_QUICK = (4,)


def arrays(problem: GraspProblem) -> tuple[np.ndarray, np.ndarray, Any]:
    """(G, w, mu) as a controller has them: plain writable numpy arrays, mu one number where every
    contact has the same (the sphere grasps: each side then skips rewriting its faces)."""
    mu = np.array(problem.grasp.mu)
    return np.array(problem.grasp.grasp_matrix), np.array(problem.wrench), float(mu[0]) if np.all(mu == mu[0]) else mu


def block_ns(call: Callable[[], Any], block: int) -> float:
    """Mean nanoseconds of ``call()`` over a block of calls."""
    start = time.perf_counter_ns()
    for _ in range(block):
        call()
    return (time.perf_counter_ns() - start) / block


def phase_ns(method: Any, options: dict[str, Any], formulation: Any, repeats: int) -> float:
    """The method's median solve phase as the runner times it (a fresh build per repeat: cold)."""
    return float(np.median(timed_solves(method, formulation, options, repeats, time_limit=0.0).times_ns))


def alternating(first: Callable[[], float], second: Callable[[], float], rounds: int) -> tuple[float, float, float]:
    """(median of first / second over rounds, median first, median second): each a time in ns."""
    first(), second()
    a, b = np.empty(rounds), np.empty(rounds)
    ratios = np.empty(rounds)
    for i in range(rounds):
        a[i] = first()
        b[i] = second()
        ratios[i] = a[i] / b[i]
    return float(np.median(ratios)), float(np.median(a)), float(np.median(b))


def clarabel_natural(n: int) -> Callable[[np.ndarray, np.ndarray, np.ndarray], Any]:
    """Clarabel's whole call in its natural form, from (G, w, mu): :func:`clarabel_natural_solver`
    and its ``solve()``."""
    build = clarabel_natural_solver(n)
    return lambda g, w, mu: build(g, w, mu).solve()


def clarabel_natural_solver(n: int) -> Callable[[np.ndarray, np.ndarray, np.ndarray], Any]:
    """Clarabel set up in its natural form from (G, w, mu): f itself the variable, the six
    equalities as a zero cone and each contact's (mu fn, ft) in a second-order cone, A in CSC built
    from its fixed pattern (scipy's vstack and block_diag cost more than the solve), at the settings
    of ``socp-clarabel`` (high accuracy); the solver object, not yet solved."""
    import clarabel
    import scipy.sparse as sp
    from graspbench.methods.adapters.clarabel_solver import clarabel_settings

    k = 3 * n
    per = 7  # each column: G's six rows and its contact's cone row
    indices = np.concatenate([np.broadcast_to(np.arange(6), (k, 6)), 6 + np.arange(k)[:, None]], axis=1).ravel()
    indptr = np.arange(0, k * per + 1, per)
    hessian = sp.identity(k, format="csc") * 2.0
    cones = [clarabel.ZeroConeT(6)] + [clarabel.SecondOrderConeT(3) for _ in range(n)]
    settings = clarabel_settings("high", 200)
    q = np.zeros(k)

    def build(g: np.ndarray, w: np.ndarray, mu: Any) -> Any:
        cone = np.full((k, 1), -1.0)
        cone[0::3, 0] = -np.asarray(mu)
        data = np.concatenate([g.T, cone], axis=1).ravel()
        a = sp.csc_matrix((data, indices, indptr), shape=(6 + k, k))
        rhs = np.concatenate([-w, np.zeros(k)])
        return clarabel.DefaultSolver(hessian, q, a, rhs, cones, settings)

    return build


def target_whole_over_phase(
    cells: list[tuple[int, int]], sizes: tuple[int, ...], grasps: int, rounds: int
) -> Iterator[Target]:
    """The real-time whole call over the same method's solve phase (the pyramid per (n, m), the
    exact cone per n), new G and w each call."""
    worst, details, wrong = 0.0, [], 0
    settings = [("dual-active-set", n, m) for n, m in cells] + [("dual-exact-newton", n, None) for n in sizes]
    for name, n, m in settings:
        method, options = solver(name)
        s = RealtimeSolver(name, n, faces=m)
        per, ours_t, phase_t = [], [], []
        problems = feasible(random_grasps(3 * grasps, n, seed=2500 + n), m or 16)[:grasps]
        for problem in problems:
            g, w, mu = arrays(problem)
            f = build_formulation(problem, m or 16)
            expected = method.solve(f, options)
            status, forces = s.solve(g, w, mu)
            wrong += status != expected.status or not np.allclose(forces.ravel(), expected.forces, atol=1e-7)
            whole = partial(block_ns, partial(s.solve, g, w, mu), 50)
            ratio, a, b = alternating(whole, partial(phase_ns, method, options, f, 50), rounds)
            per.append(ratio)
            ours_t.append(a)
            phase_t.append(b)
        cell = float(np.median(per))
        worst = max(worst, cell)
        where = f"n={n} m={m}" if m else f"n={n} exact"
        details.append(
            f"{name} {where}: whole call {np.median(ours_t) / 1e3:.2f} us, "
            f"solve phase {np.median(phase_t) / 1e3:.2f} us, {cell:.2f}x"
        )
    yield Target(
        "real-time whole call (new G, w each call) / the same method's solve phase (worst cell)",
        worst,
        2.0,
        worst <= 2.0 and wrong == 0,
        "x",
        "; ".join(details) + f"; answers that differ from the method's own: {wrong}",
    )


def daqp_reduced(problem: GraspProblem, m: int) -> Callable[[], Any]:
    """DAQP's other form, for the 'measure both forms' rule: graspbench's setup from the problem
    (the reduced QP in h, the null space of G) and qp-daqp's one-call API."""
    method, options = solver("qp-daqp", {"api": "call"})
    return lambda: method.solve(build_formulation(problem, m), options)


def target_over_daqp(cells: list[tuple[int, int]], grasps: int, rounds: int) -> Iterator[Target]:
    """The real-time whole call of dual-active-set over DAQP's fastest whole call for the same
    pyramid QP from the same numpy G, w and mu (its arrays written each call, as a DAQP user must:
    ``RealtimeSolver("qp-daqp")``), and over DAQP's reduced form through graspbench's setup; DAQP's
    own C solve time beside its Python call."""
    worst, details, wrong = 0.0, [], 0
    for n, m in cells:
        ours_s, daqp_s = RealtimeSolver("dual-active-set", n, faces=m), RealtimeSolver("qp-daqp", n, faces=m)
        per, ours_t, daqp_t, c_time, reduced_ratio = [], [], [], [], []
        for problem in feasible(random_grasps(3 * grasps, n, seed=2600 + n * m), m)[:grasps]:
            g, w, mu = arrays(problem)
            a_status, a_forces = ours_s.solve(g, w, mu)
            a_forces = a_forces.copy()
            b_status, b_forces = daqp_s.solve(g, w, mu)
            wrong += a_status != b_status or not np.allclose(a_forces, b_forces, atol=1e-6)
            ours = partial(block_ns, partial(ours_s.solve, g, w, mu), 50)
            ratio, a, b = alternating(ours, partial(block_ns, partial(daqp_s.solve, g, w, mu), 50), rounds)
            c_time.append(daqp_s.solve_time_s)
            reduced = partial(block_ns, daqp_reduced(problem, m), 10)
            reduced_ratio.append(alternating(ours, reduced, max(3, rounds // 3))[0])
            per.append(ratio)
            ours_t.append(a)
            daqp_t.append(b)
        cell = float(np.median(per))
        worst = max(worst, cell)
        details.append(
            f"n={n} m={m}: ours {np.median(ours_t) / 1e3:.2f} us, DAQP's whole call {np.median(daqp_t) / 1e3:.2f} us "
            f"(its own C solve {np.median(c_time) * 1e6:.2f} us), {cell:.2f}x; over DAQP's reduced form through "
            f"graspbench's setup {np.median(reduced_ratio):.2f}x"
        )
    yield Target(
        "real-time dual-active-set whole call / DAQP's fastest whole call from the same G, w (worst cell)",
        worst,
        0.5,
        worst <= 0.5 and wrong == 0,
        "x",
        "; ".join(details)
        + "; DAQP: daqp.solve on the full QP (equalities beside the faces), arrays written from G, w, mu each call"
        f"; answers that differ: {wrong}",
    )


def trajectory(w0: np.ndarray, steps: int) -> list[np.ndarray]:
    """A smooth wrench path from w0: a slow swing of its size and a turning lateral push."""
    t = np.arange(steps) * 0.02
    scale = max(1e-3, float(np.linalg.norm(w0)))
    return [
        w0 * (1.0 + 0.05 * np.sin(ti)) + 0.02 * scale * np.array([np.cos(ti), np.sin(ti), 0.0, 0.0, 0.0, 0.0])
        for ti in t
    ]


def path_ns(s: Any, path: list[np.ndarray]) -> float:
    """Mean ns of ``s.step`` along the path (each step warm from the last)."""
    start = time.perf_counter_ns()
    for w in path:
        s.step(w)
    return (time.perf_counter_ns() - start) / len(path)


def target_trajectory(
    cells: list[tuple[int, int]], sizes: tuple[int, ...], grasps: int, rounds: int
) -> Iterator[Target]:
    """A trajectory step (``step``: the new wrench's update and a warm solve) along a smooth path on
    one grasp, over the cold solve phase of the same method, for both methods; and over DAQP's own
    warm step (a set-up daqp.Model: its ``update`` of the bounds and its solve from its kept
    working set) along the same path."""
    cold_worst, daqp_worst, details = 0.0, 0.0, []
    settings = [("dual-active-set", n, m) for n, m in cells] + [("dual-exact-newton", n, None) for n in sizes]
    for name, n, m in settings:
        method, options = solver(name)
        s = RealtimeSolver(name, n, faces=m)
        d = RealtimeSolver("qp-daqp", n, faces=m) if m else None
        cold, over_daqp = [], []
        for problem in feasible(random_grasps(3 * grasps, n, seed=2700 + n), m or 16)[:grasps]:
            g, w, mu = arrays(problem)
            path = trajectory(w, 40)
            f = build_formulation(problem, m or 16)
            s.solve(g, w, mu)
            steps = partial(path_ns, s, path)
            cold.append(alternating(steps, partial(phase_ns, method, options, f, 40), rounds)[0])
            if d is not None:
                d.solve(g, w, mu)
                over_daqp.append(alternating(steps, partial(path_ns, d, path), rounds)[0])
        cold_worst = max(cold_worst, float(np.median(cold)))
        text = f"{name} n={n} {f'm={m}' if m else 'exact'}: step / cold solve phase {np.median(cold):.2f}x"
        if over_daqp:
            daqp_worst = max(daqp_worst, float(np.median(over_daqp)))
            text += f", / DAQP's warm step {np.median(over_daqp):.2f}x"
        details.append(text)
    worst = max(cold_worst, daqp_worst)
    yield Target(
        "real-time trajectory step / cold solve phase and / DAQP's own warm step, update included (worst)",
        worst,
        1.0,
        worst <= 1.0,
        "x",
        f"worst over the cold solve phase {cold_worst:.2f}x, over DAQP's warm step {daqp_worst:.2f}x; "
        + "; ".join(details)
        + "; a smooth path of 40 wrenches (a 5% swing and a turning lateral push), each step warm from the last",
    )


def reduced_whole(method: Any, options: dict[str, Any], problem: GraspProblem, faces: int) -> Any:
    """socp-clarabel's whole call in graspbench's reduced form, its setup included."""
    return method.solve(build_formulation(problem, faces), options)


def target_exact_over_clarabel(
    sizes: tuple[int, ...], grasps: int, rounds: int, faces: int = 16
) -> Iterator[Target]:
    """dual-exact-newton's real-time whole call from (G, w, mu) against Clarabel's whole call in its
    faster form: its natural one (:func:`clarabel_natural`) or graspbench's reduced one (the setup
    and socp-clarabel); both are printed."""
    worst, details, wrong = float("inf"), [], 0
    for n in sizes:
        s = RealtimeSolver("dual-exact-newton", n)
        natural = clarabel_natural(n)
        reduced_method, reduced_options = solver("socp-clarabel")
        per, natural_t, reduced_t, ours_t = [], [], [], []
        for problem in exact_feasible(random_grasps(3 * grasps, n, seed=2800 + n), faces)[:grasps]:
            g, w, mu = arrays(problem)
            status, forces = s.solve(g, w, mu)
            solution = natural(g, w, mu)
            # the bench's accuracy bar for the exact cone: ||f|| within 1e-8 of Clarabel's (whose forces
            # at its high accuracy agree to about 1e-6)
            a_norm, b_norm = np.linalg.norm(forces), np.linalg.norm(solution.x)
            wrong += status != "optimal" or str(solution.status) != "Solved" or abs(a_norm - b_norm) > 1e-8 * b_norm
            ours = partial(block_ns, partial(s.solve, g, w, mu), 50)
            a = alternating(partial(block_ns, partial(natural, g, w, mu), 3), ours, rounds)
            reduced = partial(reduced_whole, reduced_method, reduced_options, problem, faces)
            b = alternating(partial(block_ns, reduced, 3), ours, rounds)
            per.append(min(a[0], b[0]))
            natural_t.append(a[1])
            reduced_t.append(b[1])
            ours_t.append(a[2])
        cell = float(np.median(per))
        worst = min(worst, cell)
        details.append(
            f"n={n}: ours {np.median(ours_t) / 1e3:.2f} us, Clarabel natural {np.median(natural_t) / 1e3:.0f} us, "
            f"reduced (graspbench's setup + socp-clarabel) {np.median(reduced_t) / 1e3:.0f} us, {cell:.1f}x"
        )
    yield Target(
        "real-time dual-exact-newton whole call speed-up over Clarabel's whole call, its faster form (worst n)",
        worst,
        10.0,
        worst >= 10.0 and wrong == 0,
        "x",
        "; ".join(details) + f"; answers off the accuracy bar (||f|| within 1e-8 of Clarabel's): {wrong}",
    )


def realtime_targets(quick: bool) -> Iterator[Target]:
    cells, sizes = (CELLS_QUICK, EXACT_SIZES_QUICK) if quick else (CELLS, EXACT_SIZES)
    grasps, rounds = (1, 5) if quick else (3, 15)
    yield from target_whole_over_phase(cells, sizes, grasps, rounds)
    yield from target_over_daqp(cells, grasps, rounds)
    yield from target_trajectory(cells, sizes, grasps, rounds)
    yield from target_exact_over_clarabel(sizes, grasps, rounds)
