"""``graspbench bench``: the performance targets, each measured side by side in one run.

Ratios, not absolute times, are the targets (these machines are noisy): every target compares
two things measured in the same process, interleaved, with one BLAS thread and the garbage
collector off. Nothing here is a test; the tests check correctness.
"""

from __future__ import annotations

import argparse
import functools
import gc
import json
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from graspbench.methods import Status, get_method
from graspbench.methods.compiled.codes import AS_OPTIMAL
from graspbench.problems import Formulation, GraspProblem, build_formulation, warm_up
from graspbench.problems.families import generate_cases
from graspbench.problems.paper import paper_example

from ..errors import UsageError
from ..timing import harness_overhead, timed_solves


@dataclass(frozen=True)
class Target:
    target: str
    measured: float
    goal: float
    met: bool
    unit: str
    detail: str


def median_time(fn: Callable[[], Any], repeats: int) -> float:
    """Median seconds of ``fn()`` over ``repeats`` calls (after one warm-up call)."""
    fn()
    times = np.empty(repeats)
    for i in range(repeats):
        start = time.perf_counter_ns()
        fn()
        times[i] = time.perf_counter_ns() - start
    return float(np.median(times)) * 1e-9


@contextmanager
def quiet_machine() -> Iterator[None]:
    from threadpoolctl import threadpool_limits

    was = gc.isenabled()
    gc.disable()
    with threadpool_limits(limits=1):
        try:
            yield
        finally:
            if was:
                gc.enable()


def random_grasps(count: int, n: int, seed: int = 0, mu: float = 0.7) -> list[GraspProblem]:
    """Grasps of the ``sphere`` family (n contacts on a sphere, a weight at an offset centre of
    mass), the same generator as the sweeps'."""
    return [case[0] for case in generate_cases("sphere", n, mu, count, seed)]


def feasible(problems: list[GraspProblem], faces: int) -> list[GraspProblem]:
    ref = get_method("qp-clarabel")
    return [p for p in problems if ref().solve(build_formulation(p, faces), ref.resolve_options()).status == "optimal"]


def solver(name: str, given: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
    """A prepared method (JIT compiles done) and its resolved options."""
    cls = get_method(name)
    options = cls.resolve_options(given)
    method = cls()
    method.prepare(options)
    return method, options


def solve_median(
    name: str, formulation: Formulation, repeats: int, warm: Any = None, options: dict[str, Any] | None = None
) -> tuple[float, Any]:
    """Median seconds of a solve through the runner's timing loop, and the last result."""
    method, options = solver(name, options)
    timed = timed_solves(method, formulation, options, repeats, time_limit=0.0, warm_start=warm)
    return float(np.median(timed.times_ns)) * 1e-9, timed.result


def solve_phase_ratio(first: str, second: str, formulation: Formulation, rounds: int) -> float:
    """The ratio of two methods' solve phases as the runner times them (its timing loop: a fresh
    build per repeat, so every solve is cold), the medians of alternating rounds of 20 repeats."""
    times: dict[str, list[float]] = {first: [], second: []}
    for _ in range(rounds):
        for name in (first, second):
            times[name].append(solve_median(name, formulation, 20)[0])
    return float(np.median(times[first]) / np.median(times[second]))


def verified(result: Any, formulation: Formulation) -> bool:
    ref = get_method("qp-clarabel")
    expected = ref().solve(formulation, ref.resolve_options())
    if result.status is not Status.OPTIMAL or expected.status is not Status.OPTIMAL:
        return result.status == expected.status
    a, b = np.linalg.norm(result.forces), np.linalg.norm(expected.forces)
    return abs(a - b) <= 1e-6 * b


def target_harness(repeats: int) -> Target:
    overhead = harness_overhead(build_formulation(paper_example(1), 12), repeats=max(200, repeats))
    return Target(
        "harness overhead (null method through the timing loop)",
        overhead * 1e6,
        1.0,
        overhead <= 1e-6,
        "us",
        "median of the runner's timed repeats of a method that returns f_p",
    )


def interleaved_ratio(first: Callable[[], Any], second: Callable[[], Any], rounds: int, block: int = 20) -> tuple:
    """Median over rounds of (time of ``first`` / time of ``second``), each round timing a block of
    calls of one right after a block of the other, so that drifts of the machine cancel."""
    first(), second()
    ratios, a_times, b_times = [], [], []
    for _ in range(rounds):
        start = time.perf_counter_ns()
        for _ in range(block):
            first()
        a = (time.perf_counter_ns() - start) / block
        start = time.perf_counter_ns()
        for _ in range(block):
            second()
        b = (time.perf_counter_ns() - start) / block
        ratios.append(a / b)
        a_times.append(a)
        b_times.append(b)
    return float(np.median(ratios)), float(np.median(a_times)) * 1e-9, float(np.median(b_times)) * 1e-9


# The external QP solvers whose adapters are held to their solver's own call.
ADAPTED_SOLVERS = ("qp-daqp", "qp-quadprog", "qp-piqp", "qp-proxqp", "qp-osqp", "qp-clarabel", "qp-highs")
ADAPTER_GOAL = 1.15


def bare_call(name: str, built: Any) -> Callable[[], Any]:
    """The solver's own call on an adapter's prebuilt data, as a user of that solver alone would make
    it in a loop: DAQP's and quadprog's one-call APIs on the prebuilt arrays, the other solvers'
    ``solve``/``run`` on the object set up in the build."""
    if name == "qp-quadprog":
        import quadprog

        return lambda: quadprog.solve_qp(*built.solver)
    if name == "qp-osqp":
        return lambda: built.solver.solve(raise_error=False)
    if name == "qp-highs":
        return built.highs.run
    return built.solver.solve  # DAQP's Model, PIQP, ProxQP, Clarabel


def adapter_ratio(name: str, f: Formulation, rounds: int, block: int) -> tuple[float, float, float, float, int]:
    """Median solve phase through the runner's timing loop over the median bare call on the same
    prebuilt data, in alternating blocks: each call on a fresh build (made untimed), since a
    reused solver object may keep state from its last solve. Returns (ratio, through, bare, build,
    iterations equal in both)."""
    method, options = solver(name)
    through, bare, builds = [], [], []
    same = True
    for _ in range(rounds):
        timed = timed_solves(method, f, options, block, time_limit=0.0)
        through += timed.times_ns
        builds += timed.build_ns
        for _ in range(block):
            built = method.build(f, options)
            call = bare_call(name, built)
            start = time.perf_counter_ns()
            call()
            bare.append(time.perf_counter_ns() - start)
        check = method.build(f, options)
        expected = method.to_result(check, method.solve_built(check, options), options)
        same = same and expected.iterations == timed.result.iterations and expected.status == timed.result.status
    t, b = float(np.median(through)) * 1e-9, float(np.median(bare)) * 1e-9
    return t / b, t, b, float(np.median(builds)) * 1e-9, same


def target_adapters(cells: list[tuple[int, int]], rounds: int) -> Iterator[Target]:
    """Each external QP solver timed through graspbench against its own bare call (issue: fair timing)."""
    problems = {(n, m): feasible(random_grasps(20, n, seed=n * 100 + m), m)[0] for n, m in cells}
    for name in ADAPTED_SOLVERS:
        if not get_method(name).available():
            yield Target(f"{name} solve through graspbench / its bare call", float("nan"), ADAPTER_GOAL, False,
                         "x", "solver not installed")  # fmt: skip
            continue
        worst, details, same = 0.0, [], True
        for n, m in cells:
            f = build_formulation(problems[n, m], m)
            # Slow solvers get fewer calls per block; every block still alternates the two.
            block = 20 if name in ("qp-daqp", "qp-quadprog", "qp-piqp") else 5
            ratio, through, bare, build, equal = adapter_ratio(name, f, rounds, block)
            worst, same = max(worst, ratio), same and equal
            details.append(
                f"n={n} m={m}: through graspbench {through * 1e6:.1f} us, bare {bare * 1e6:.1f} us, "
                f"ratio {ratio:.2f}; build {build * 1e6:.1f} us"
            )
        yield Target(
            f"{name} solve through graspbench / its bare call (worst cell)",
            worst,
            ADAPTER_GOAL,
            worst <= ADAPTER_GOAL and same,
            "x",
            "; ".join(details) + ("" if same else "; ITERATIONS DIFFER between the two calls"),
        )


def target_dual_class_overhead(rounds: int) -> Iterator[Target]:
    """What ``dual-active-set``'s class adds over its compiled kernel: the median solve phase through
    the runner's timing loop minus the median bare kernel call on the same prepared arguments, each
    on a fresh build (made untimed: a reused workspace keeps the last solve's factorizations)."""
    from graspbench.methods.native.dual_active_set import NO_ACTIVE_SET

    method, options = solver("dual-active-set")
    f = build_formulation(feasible(random_grasps(20, 3, seed=304), 4)[0], 4)
    through, bare = [], []
    for _ in range(rounds):
        through += timed_solves(method, f, options, 50, time_limit=0.0).times_ns
        for _ in range(50):
            built = method.build(f, options)
            call, arguments = built.kernel, (*built.prepared, NO_ACTIVE_SET)  # solve_prepared's entry point
            start = time.perf_counter_ns()
            call(*arguments)
            bare.append(time.perf_counter_ns() - start)
    t, b = float(np.median(through)) * 1e-9, float(np.median(bare)) * 1e-9
    yield Target(
        "dual-active-set solve phase over its bare kernel call (n=3, m=4)",
        (t - b) * 1e6,
        1.0,
        t - b <= 1e-6,
        "us",
        f"through the timing loop {t * 1e6:.2f} us, kernel {b * 1e6:.2f} us (medians of {rounds} x 50, interleaved)",
    )


def target_setup(cells: list[tuple[int, int]], repeats: int, fast: tuple[str, ...]) -> Iterator[Target]:
    """graspbench's setup of a grasp (the formulation every method shares) against the fastest
    method's solve phase on it (the runner's timing loop, fresh builds), in alternating rounds."""
    worst, details = 0.0, []
    for n, m in cells:
        problem = feasible(random_grasps(20, n, seed=n * 100 + m), m)[0]
        f = build_formulation(problem, m)
        name = min(fast, key=lambda name: solve_median(name, f, repeats)[0])  # the fastest solver here
        setups, solves = [], []
        for _ in range(max(5, repeats // 30)):
            setups.append(median_time(lambda p=problem, m=m: build_formulation(p, m), 20))
            solves.append(solve_median(name, f, 20)[0])
        setup, solve = float(np.median(setups)), float(np.median(solves))
        ratio = setup / solve
        step = problem.with_wrench(problem.wrench * 0.9)
        along = median_time(lambda f=f, q=step: f.with_wrench(q), repeats)
        worst = max(worst, ratio)
        details.append(
            f"n={n} m={m}: setup {setup * 1e6:.1f} us, {name} solve phase {solve * 1e6:.1f} us, ratio {ratio:.2f}, "
            f"trajectory step {along * 1e6:.1f} us"
        )
    yield Target(
        "setup / fastest solver's solve (n <= 5, worst cell)",
        worst,
        2.0,
        worst <= 2.0,
        "x",
        "; ".join(details) + f" (fastest of {', '.join(fast)}, medians of alternating rounds)",
    )


def target_paper_numba(repeats: int) -> Iterator[Target]:
    f = build_formulation(paper_example(1), 12)
    numpy_times, numba_times = [], []
    for _ in range(5):  # alternating rounds: a slow spell of the machine falls on both sides
        numpy_time, numpy_result = solve_median("paper-dual", f, max(3, repeats // 100), options={"backend": "numpy"})
        numba_time, numba_result = solve_median("paper-dual", f, max(3, repeats // 5), options={"backend": "numba"})
        numpy_times.append(numpy_time)
        numba_times.append(numba_time)
    numpy_time, numba_time = float(np.median(numpy_times)), float(np.median(numba_times))
    same = numpy_result.iterations == numba_result.iterations
    speedup = numpy_time / numba_time
    yield Target(
        "paper-dual numba speed-up over numpy, Example 1",
        speedup,
        30.0,
        speedup >= 30.0 and same,
        "x",
        f"numpy {numpy_time * 1e6:.0f} us, numba {numba_time * 1e6:.1f} us (medians of 5 alternating rounds), "
        f"steps {numpy_result.iterations} / {numba_result.iterations}",
    )
    yield Target(
        "paper-dual numba time, Example 1 (paper: ~20 ms in Matlab)",
        numba_time * 1e6,
        20_000.0,
        numba_time < 0.02,
        "us",
        f"{numba_result.iterations} steps",
    )


def raw_daqp_median(f: Formulation, repeats: int) -> float:
    """DAQP's own solve on prebuilt arrays of the reduced QP: no adapter, the strictest baseline."""
    from ctypes import c_int

    import daqp

    dim = f.null_dim
    h, q = 2.0 * np.eye(dim), np.zeros(dim)
    a = np.array(f.reduced_matrix)
    upper = -np.array(f.reduced_offset)
    lower = np.full_like(upper, -1e30)
    sense = np.zeros(upper.size, dtype=c_int)
    return median_time(lambda: daqp.solve(h, q, a, upper, lower, sense), repeats)


def target_dual_vs_daqp(cells: list[tuple[int, int]], repeats: int, problems_per_cell: int) -> Iterator[Target]:
    for mode in ("cold", "warm"):
        ratios, raw_ratios, unverified, details = [], [], 0, []
        for n, m in cells:
            cell_ratios, cell_raw = [], []
            for problem in feasible(random_grasps(3 * problems_per_cell, n, seed=7 * n + m), m)[:problems_per_cell]:
                f = build_formulation(problem, m)
                times = {}
                for name in ("dual-active-set", "qp-daqp"):
                    warm = None
                    if mode == "warm":  # warm from the answer at a 5% smaller wrench (a trajectory step)
                        previous = build_formulation(problem.with_wrench(problem.wrench * 0.95), m)
                        warm = solve_median(name, previous, 1)[1].warm_state
                    seconds, result = solve_median(name, f, repeats, warm)
                    unverified += not verified(result, f)
                    times[name] = seconds
                cell_ratios.append(times["dual-active-set"] / times["qp-daqp"])
                if mode == "cold":
                    cell_raw.append(times["dual-active-set"] / raw_daqp_median(f, repeats))
            ratios.append(float(np.median(cell_ratios)))
            text = f"n={n} m={m}: {ratios[-1]:.2f}"
            if cell_raw:
                raw_ratios.append(float(np.median(cell_raw)))
                text += f" (vs DAQP's bare solve {raw_ratios[-1]:.2f})"
            details.append(text)
        worst = max(ratios + raw_ratios)
        yield Target(
            f"dual-active-set / DAQP median solve time, {mode} (n <= 5, m <= 16, worst cell)",
            worst,
            2.0,
            worst <= 2.0 and unverified == 0,
            "x",
            "; ".join(details)
            + f"; against qp-daqp (DAQP through graspbench's adapter){' and its bare solve' if raw_ratios else ''}; "
            f"answers not verified against qp-clarabel: {unverified}",
        )


KERNEL_CELLS = [(n, m) for n in (3, 5, 8, 16, 32) for m in (4, 16, 32)]
KERNEL_CELLS_QUICK = [(3, 4), (8, 16), (16, 16), (32, 16)]
GROWTH_SIZES = (8, 16, 32)  # n for the fitted exponent, at m = 16


def _daqp_call(f: Formulation) -> tuple[Callable[..., Any], tuple]:
    """DAQP's fastest Python call (explicit lower bounds and senses, primal_tol 1e-9) on arrays of
    the reduced QP built once, as ``call(dual_start)``; and (N, f_p) to map its h to forces."""
    from ctypes import c_int

    import daqp

    r = np.array(f.reduced_matrix)
    dim = r.shape[1]
    h, q = 2.0 * np.eye(dim), np.zeros(dim)
    upper = -np.array(f.reduced_offset)
    lower = np.full_like(upper, -1e30)
    sense = np.zeros(upper.size, dtype=c_int)

    def call(dual_start: np.ndarray | None = None) -> tuple:
        return daqp.solve(h, q, r, upper, lower, sense, primal_tol=1e-9, dual_start=dual_start)

    return call, (np.array(f.null_space.basis), np.array(f.particular))


def _daqp_model(f: Formulation) -> Callable[[], Any]:
    """A factory of DAQP ``Model`` objects set up on the reduced QP of ``f`` (DAQP's interface for
    repeated solves: its setup factors the Hessian once, its solve allocates nothing)."""
    from ctypes import c_int

    import daqp

    r = np.array(f.reduced_matrix)
    dim = r.shape[1]
    h, q = 2.0 * np.eye(dim), np.zeros(dim)
    upper = -np.array(f.reduced_offset)
    lower = np.full_like(upper, -1e30)

    def make() -> Any:
        model = daqp.Model()
        model.settings = {"primal_tol": 1e-9}
        model.setup(h, q, r, upper, lower, np.zeros(upper.size, dtype=c_int))
        return model

    return make


def pooled_ratio(ours: Callable[[], Any], make: Callable[[], Any], rounds: int, block: int) -> float:
    """Median over rounds of (a block of ``ours()``) / (a block of ``solve()`` on fresh objects from
    ``make``, made untimed before the block): a DAQP model solves cold only once."""
    ratios = []
    for _ in range(rounds):
        pool = [make() for _ in range(block)]
        start = time.perf_counter_ns()
        for _ in range(block):
            ours()
        a = time.perf_counter_ns() - start
        start = time.perf_counter_ns()
        for model in pool:
            model.solve()
        ratios.append(a / (time.perf_counter_ns() - start))
    return float(np.median(ratios))


def _agree(forces: np.ndarray, code: int, theirs: tuple, basis_fp: tuple) -> bool:
    """Both optimal with the same forces (DAQP's h mapped to f = f_p + N h) to 1e-6 relative."""
    basis, f_p = basis_fp
    if code != AS_OPTIMAL or theirs[2] != 1:  # DAQP's exit flag 1: optimal
        return False
    expected = f_p + basis @ np.asarray(theirs[0])
    return bool(np.linalg.norm(forces - expected) <= 1e-6 * max(1.0, np.linalg.norm(expected)))


def _block(seconds: float, budget: float = 2e-4) -> int:
    """Calls per timed block: about ``budget`` seconds of them, at least 1."""
    return max(1, min(200, int(budget / max(seconds, 1e-7))))


def kernel_cell(n: int, m: int, grasps: int, rounds: int) -> dict[str, Any]:
    """Cold and warm ratios of the ``dual-active-set`` kernel over DAQP's fastest call on
    ``grasps`` feasible sphere grasps of one cell, each the median over ``rounds`` interleaved
    blocks (:func:`interleaved_ratio`); both bare, on arrays built once.

    Cold: ``solve_prepared`` (through its compiled entry point, as the method class calls it) in a
    workspace with reuse off (E's basis and every factorization made again, as for a new grasp);
    also ``dual_active_set_grasp``, which allocates and returns its arrays. Warm: a
    trajectory back and forth between the wrench and 95% of it, each solve starting from the
    other's answer: the kernel from its active set (in the workspace the trajectory shares, which
    keeps that set's factorization), DAQP from its multipliers (``dual_start``); also the kernel
    with nothing kept (its warm set factorized again, as DAQP does)."""
    from graspbench.methods.compiled import kernels
    from graspbench.methods.native.dual_active_set import DEPENDENCE_TOLERANCE, NO_ACTIVE_SET

    out: dict[str, Any] = {"cold": [], "allocating": [], "warm": [], "refactoring": [], "ours_s": [], "daqp_s": []}
    out.update(cold_call=[], cold_model=[], warm_call=[], warm_model=[])
    out["disagree"] = 0
    solve = kernels.prepared_entry()
    for problem in feasible(random_grasps(3 * grasps, n, seed=7 * n + m), m)[:grasps]:
        f = build_formulation(problem, m)
        theirs, basis_fp = _daqp_call(f)
        grasp, wrench, cold_work, cold_iwork = kernels.prepare_grasp(f, 1e-9, 10_000, DEPENDENCE_TOLERANCE, reuse=False)
        forces, _, _ = kernels.prepared_results(cold_work, cold_iwork)

        def ours(g=grasp, b=wrench, wk=cold_work, iw=cold_iwork, call=solve, cold=NO_ACTIVE_SET) -> int:
            return call(g, b, wk, iw, cold)

        arrays = kernels.grasp_arrays(f)

        def allocating(a=arrays, call=kernels.dual_active_set_grasp) -> tuple:
            return call(*a[:5], NO_ACTIVE_SET, 1e-9, 10_000, DEPENDENCE_TOLERANCE, *a[5:])

        out["disagree"] += not _agree(forces, ours(), theirs(), basis_fp)
        out["disagree"] += not _agree(allocating()[0], allocating()[4], theirs(), basis_fp)
        block = _block(median_time(theirs, 3))
        ratio, ours_s, daqp_s = interleaved_ratio(ours, theirs, rounds, block)
        model_ratio = pooled_ratio(ours, _daqp_model(f), rounds, block)
        # DAQP's fastest call is whichever of daqp.solve and Model.solve is faster here.
        out["cold"].append(max(ratio, model_ratio))
        out["cold_call"].append(ratio)
        out["cold_model"].append(model_ratio)
        out["ours_s"].append(ours_s)
        out["daqp_s"].append(daqp_s)
        out["allocating"].append(interleaved_ratio(allocating, theirs, max(5, rounds // 3), block)[0])

        before = build_formulation(problem.with_wrench(problem.wrench * 0.95), m)
        wrench_before = kernels.prepared_wrench(before)
        theirs_before, basis_fp_before = _daqp_call(before)
        lam_before, lam = (np.array(call()[3]["lam"], dtype=float) for call in (theirs_before, theirs))
        _, _, work, iwork = kernels.prepare_grasp(f, 1e-9, 10_000, DEPENDENCE_TOLERANCE, reuse=True)
        forces, _, active = kernels.prepared_results(work, iwork)
        sets = {}
        for side in ("before", "after", "before", "after"):  # settle both ends' active sets
            other = sets.get("after" if side == "before" else "before", NO_ACTIVE_SET)
            solve(grasp, wrench_before if side == "before" else wrench, work, iwork, other)
            sets[side] = active[: iwork[kernels.HEADER_K]].copy()
        k_before, k_after = sets["before"], sets["after"]

        def ours_steps(
            g=grasp, b0=wrench_before, b1=wrench, wk=work, iw=iwork, a0=k_before, a1=k_after, call=solve
        ) -> None:
            call(g, b1, wk, iw, a0)  # to the wrench from 95% of it
            call(g, b0, wk, iw, a1)  # and back

        def theirs_steps(t0=theirs_before, t1=theirs, l0=lam_before, l1=lam) -> None:
            t1(l0)
            t0(l1)

        code = solve(grasp, wrench, work, iwork, k_before)
        out["disagree"] += not _agree(forces, code, theirs(lam_before), basis_fp)
        code = solve(grasp, wrench_before, work, iwork, k_after)
        out["disagree"] += not _agree(forces, code, theirs_before(lam), basis_fp_before)
        warm_call = interleaved_ratio(ours_steps, theirs_steps, rounds, max(1, block // 2))[0]
        model = _daqp_model(f)()
        upper_before, upper_after = -np.array(before.reduced_offset), -np.array(f.reduced_offset)
        model.solve()

        def model_steps(d=model, u0=upper_before, u1=upper_after) -> None:  # a model kept along the trajectory
            d.update(bupper=u1)  # its working set stays: DAQP's own warm start
            d.solve()
            d.update(bupper=u0)
            d.solve()

        warm_model = interleaved_ratio(ours_steps, model_steps, rounds, max(1, block // 2))[0]
        out["warm"].append(max(warm_call, warm_model))
        out["warm_call"].append(warm_call)
        out["warm_model"].append(warm_model)

        def refactoring_steps(
            g=grasp, b0=wrench_before, b1=wrench, wk=cold_work, iw=cold_iwork, a0=k_before, a1=k_after, call=solve
        ) -> None:  # the same steps with nothing kept: the warm set factorized again, as DAQP does
            call(g, b1, wk, iw, a0)
            call(g, b0, wk, iw, a1)

        out["refactoring"].append(
            interleaved_ratio(refactoring_steps, theirs_steps, max(5, rounds // 3), max(1, block // 2))[0]
        )
    return out


def _spread(values: list[float]) -> str:
    return f"{np.median(values):.2f} [{min(values):.2f}-{max(values):.2f}]"


def target_kernel_vs_daqp(cells: list[tuple[int, int]], grasps: int, rounds: int) -> Iterator[Target]:
    """The ``dual-active-set`` kernel against DAQP's fastest call, both bare on prebuilt arrays,
    interleaved in this process: cold and warm ratios per cell (median over the grasps of each
    grasp's median over rounds; the range over the grasps in brackets), and the growth of both
    solve times with n at m = 16."""
    results = {cell: kernel_cell(*cell, grasps, rounds) for cell in cells}
    disagree = sum(r["disagree"] for r in results.values())
    for mode, goal in (("cold", 1.0), ("warm", 0.5)):
        worst = max(float(np.median(r[mode])) for r in results.values())
        details = "; ".join(
            f"n={n} m={m}: {_spread(r[mode])}"
            + f" (vs daqp.solve {np.median(r[mode + '_call']):.2f}, vs daqp.Model {np.median(r[mode + '_model']):.2f}"
            + (f"; allocating call {np.median(r['allocating']):.2f})" if mode == "cold" else "")
            + (f"; nothing kept {np.median(r['refactoring']):.2f})" if mode == "warm" else "")
            for (n, m), r in results.items()
        )
        yield Target(
            f"dual-active-set kernel / DAQP's fastest call, {mode}{' (a trajectory step)' if mode == 'warm' else ''}"
            " (median over sphere grasps, worst cell)",
            worst,
            goal,
            worst <= goal and disagree == 0,
            "x",
            details
            + "; both bare on arrays built once, the kernel (solve_prepared's entry point) in a reused workspace"
            + (" with nothing kept between solves" if mode == "cold" else ", kept along the trajectory")
            + "; DAQP's fastest call per grasp: daqp.solve with explicit lower bounds and senses or a set-up"
            " daqp.Model (a fresh one per cold solve), primal_tol 1e-9"
            + (
                ", warm from its previous multipliers (daqp.solve) or its kept working set (Model)"
                if mode == "warm"
                else ""
            )
            + f"; {len(next(iter(results.values()))[mode])} grasps a cell; answers that differ: {disagree}",
        )
    sizes = [n for n in GROWTH_SIZES if (n, 16) in results]
    if len(sizes) >= 2:
        x = np.log(sizes)
        ours_p = float(np.polyfit(x, np.log([np.median(results[(n, 16)]["ours_s"]) for n in sizes]), 1)[0])
        daqp_p = float(np.polyfit(x, np.log([np.median(results[(n, 16)]["daqp_s"]) for n in sizes]), 1)[0])
        medians = {n: [np.median(results[(n, 16)][key]) * 1e6 for key in ("ours_s", "daqp_s")] for n in sizes}
        times = ", ".join(f"n={n}: {a:.1f} / {b:.1f} us" for n, (a, b) in medians.items())
        yield Target(
            f"growth exponent in n of the dual-active-set kernel's cold solve (m=16, n={sizes[0]}..{sizes[-1]}; "
            "goal: DAQP's)",
            ours_p,
            daqp_p,
            ours_p <= daqp_p,
            "",
            f"fitted time ~ n^p: kernel p = {ours_p:.2f}, DAQP p = {daqp_p:.2f}; median times kernel / DAQP {times}",
        )


def setup_and_solve_loop(name: str, given: dict[str, Any] | None, problems: list[GraspProblem]) -> Callable[[], None]:
    """A Python loop of setup (the formulation at m = 8) and one method's whole call over
    ``problems``: the baseline the batch targets compare against."""
    method, options = solver(name, given)

    def loop() -> None:
        for p in problems:
            method.solve(build_formulation(p, 8), options)

    return loop


def alternating_rounds(calls: list[Callable[[], Any]], rounds: int) -> list[np.ndarray]:
    """Each call's wall time once per round, the calls one after the other within a round (so that
    a slow spell of the machine touches all of them): a row of times per call."""
    times = np.empty((len(calls), rounds))
    for i in range(rounds):
        for j, call in enumerate(calls):
            times[j, i] = median_time(call, 1)
    return list(times)


def target_batch(count: int, repeats: int) -> Iterator[Target]:
    """Throughput of the batch (every core, and one thread) against a Python loop of setup plus
    qp-daqp over a sample of the same grasps, timed round by round. The measure is the ratio of
    the fastest rounds (timeit's rule: the minimum is what the code costs, slower rounds are other
    work on the machine); the median of the per-round ratios is printed beside it."""
    from graspbench.methods.native.batched import max_threads, prepare_batch, solve_stacked, stack_problems

    prepare_batch()
    problems = random_grasps(count, 4, seed=42)
    data = stack_problems(problems, 8, "outer")
    threads = max_threads()
    loop_sample = problems[: max(200, count // 10)]
    # a new grasp each time: DAQP's one-call API is faster
    loop = setup_and_solve_loop("qp-daqp", {"api": "call"}, loop_sample)
    rounds = max(3, repeats // 30)
    batch, one_thread, looped = alternating_rounds(
        [lambda: solve_stacked(*data), lambda: solve_stacked(*data, threads=1), loop], rounds
    )
    looped *= count / len(loop_sample)
    ratio = float(looped.min() / batch.min())
    yield Target(
        f"batched throughput / Python loop over qp-daqp (K={count}, n=4, m=8)",
        ratio,
        10.0,
        ratio >= 10.0,
        "x",
        f"batch on {threads} thread{'s' if threads > 1 else ''} {count / batch.min():,.0f} grasps/s; "
        f"on 1 thread {count / one_thread.min():,.0f} grasps/s ({looped.min() / one_thread.min():.1f}x); "
        f"loop (setup + qp-daqp with api=call, one Python thread) {count / looped.min():,.0f} grasps/s; "
        f"fastest of {rounds} rounds each; the median of the rounds' ratios is {np.median(looped / batch):.1f}x",
    )


def target_growth(repeats: int) -> Iterator[Target]:
    """Fitted exponents of median solve time against m (n = 4) for the compiled dual methods."""
    faces = (4, 8, 16, 32, 64)
    problem = feasible(random_grasps(20, 4, seed=5), 64)[0]
    for name in ("dual-active-set", "qp-daqp"):
        times = [solve_median(name, build_formulation(problem, m), repeats)[0] for m in faces]
        slope = float(np.polyfit(np.log(faces), np.log(times), 1)[0])
        yield Target(
            f"growth of {name} solve time with m (fitted exponent, n=4, m=4..64)",
            slope,
            float("nan"),
            True,
            "",
            "reported; the report fits it for every method over the sweep",
        )


def exact_feasible(problems: list[GraspProblem], faces: int) -> list[GraspProblem]:
    """The grasps that hold their wrench inside the true cones (socp-clarabel at high accuracy)."""
    ref = get_method("socp-clarabel")
    return [p for p in problems if ref().solve(build_formulation(p, faces), ref.resolve_options()).status == "optimal"]


def clarabel_bare_solve(f: Formulation) -> Callable[[], Any]:
    """Clarabel's best call on the reduced exact-cone problem (the data socp-clarabel builds, the
    solver object set up once): what is left is ``solver.solve()``, a cold solve every call."""
    import clarabel
    import scipy.sparse as sp
    from graspbench.methods.adapters.clarabel_solver import clarabel_settings
    from graspbench.methods.adapters.qp_data import cone_data

    cd = cone_data(f, "reduced")
    a = np.vstack([cd.eq_matrix, -(cd.scale[:, None] * cd.basis)])
    rhs = np.concatenate([cd.eq_rhs, cd.scale * cd.offset])
    rhs = rhs / max(float(np.max(np.abs(rhs))), 1e-300)
    cones = [clarabel.SecondOrderConeT(3) for _ in range(f.n_contacts)]
    p = sp.identity(cd.dim, format="csc") * 2.0
    solver = clarabel.DefaultSolver(p, np.zeros(cd.dim), sp.csc_matrix(a), rhs, cones, clarabel_settings("high", 200))
    return solver.solve


def exact_verified(result: Any, expected: Any, f: Formulation) -> bool:
    """The bench's accuracy bar: relative objective gap <= 1e-8 to socp-clarabel at high accuracy
    and cone violation <= 1e-9 (relative to max(1, ||w||), as the runner scores it)."""
    from ..scoring import score

    if result.status is not Status.OPTIMAL or expected.status is not Status.OPTIMAL:
        return False
    a, b = np.linalg.norm(result.forces), np.linalg.norm(expected.forces)
    return abs(a - b) <= 1e-8 * b and score(f, result.forces).cone_violation <= 1e-9


# The fastest single-grasp exact-cone method, by the solve phases this bench prints beside its
# targets (dual-exact-newton against socp-ipm, per n).
FASTEST_EXACT = "dual-exact-newton"


def target_exact_speed(sizes: tuple[int, ...], repeats: int, problems_per_n: int, faces: int = 16) -> Iterator[Target]:
    """The fastest exact-cone method (``FASTEST_EXACT``; its solve phase against socp-ipm's is printed
    per n) against Clarabel (through socp-clarabel, and its bare solve on a prebuilt solver
    object, the stricter baseline) and against dual-active-set at m = 16, each pair timed in
    alternating blocks on the same grasp; medians over the grasps per n.

    Against the bare solve, each side is timed at its solve phase (the fair-timing issue's "its best
    call"): Clarabel's ``solver.solve()`` with its constructor done untimed (its copy, equilibration,
    KKT assembly and its symbolic factorization, and our ``cone_data`` conversion for it), against
    dual-exact-newton's ``solve_built`` with its ``build`` done untimed (the buffer: G, w and mu copied,
    G_i G_i^T per contact and the least-squares multipliers of f_p, the start: data of the shared
    setup, no iteration). Both solve phases do all the iterative work (every factorization and
    step, and the interior point where the Newton method gives up); the whole-call ratio (its build,
    solve and result against the same bare solve) is printed beside it."""
    fast, fast_options = solver(FASTEST_EXACT)
    clarabel_method, clarabel_options = solver("socp-clarabel")
    das, das_options = solver("dual-active-set")
    rounds = max(10, repeats // 10)
    adapter, bare, bare_whole, pyramid, pyramid_whole, details, unverified, checked = [], [], [], [], [], [], 0, 0
    for n in sizes:
        problems = exact_feasible(random_grasps(3 * problems_per_n, n, seed=900 + n), faces)[:problems_per_n]
        per_adapter, per_bare, per_pyramid, per_time, per_solve_time, per_bare_whole = [], [], [], [], [], []
        per_pyramid_whole, per_ipm = [], []
        for problem in problems:
            f = build_formulation(problem, faces)
            result, expected = fast.solve(f, fast_options), clarabel_method.solve(f, clarabel_options)
            checked += 1
            unverified += not exact_verified(result, expected, f)
            ours = functools.partial(fast.solve, f, fast_options)
            theirs = functools.partial(clarabel_method.solve, f, clarabel_options)
            ratio, _, fast_time = interleaved_ratio(theirs, ours, rounds)
            per_adapter.append(ratio)
            per_time.append(fast_time)
            built = fast.build(f, fast_options)
            ours_solve = functools.partial(fast.solve_built, built, fast_options)
            bare_solve = clarabel_bare_solve(f)
            ratio, _, solve_time = interleaved_ratio(bare_solve, ours_solve, rounds)
            per_bare.append(ratio)
            per_solve_time.append(solve_time)
            per_bare_whole.append(interleaved_ratio(bare_solve, ours, rounds)[0])
            per_pyramid.append(solve_phase_ratio(FASTEST_EXACT, "dual-active-set", f, max(5, rounds // 3)))
            per_ipm.append(solve_phase_ratio(FASTEST_EXACT, "socp-ipm", f, max(5, rounds // 3)))
            per_pyramid_whole.append(interleaved_ratio(ours, functools.partial(das.solve, f, das_options), rounds)[0])
        adapter.append(float(np.median(per_adapter)))
        bare.append(float(np.median(per_bare)))
        bare_whole.append(float(np.median(per_bare_whole)))
        pyramid.append(float(np.median(per_pyramid)))
        pyramid_whole.append(float(np.median(per_pyramid_whole)))
        details.append(
            f"n={n}: {FASTEST_EXACT} {np.median(per_time) * 1e6:.1f} us "
            f"(its solve phase {np.median(per_solve_time) * 1e6:.1f} us), "
            f"{adapter[-1]:.1f}x socp-clarabel (spread {min(per_adapter):.1f}-{max(per_adapter):.1f}), solve phase "
            f"{bare[-1]:.1f}x Clarabel's bare solve ({min(per_bare):.1f}-{max(per_bare):.1f}; whole call "
            f"{bare_whole[-1]:.1f}x), solve phase {pyramid[-1]:.2f}x dual-active-set's m={faces} "
            f"({min(per_pyramid):.2f}-{max(per_pyramid):.2f}; whole call {pyramid_whole[-1]:.2f}x), solve phase "
            f"{np.median(per_ipm):.2f}x socp-ipm's; {len(problems)} grasps"
        )
    tail = f"; answers off the accuracy bar (gap <= 1e-8, cone violation <= 1e-9): {unverified} of {checked}"
    worst_adapter, worst_bare = min(adapter), min(bare)
    yield Target(
        f"{FASTEST_EXACT} speed-up over socp-clarabel, cold (n = 3, 5, 8, worst n of the per-n medians)",
        worst_adapter,
        10.0,
        worst_adapter >= 10.0 and unverified == 0,
        "x",
        "; ".join(details) + tail,
    )
    yield Target(
        f"{FASTEST_EXACT} speed-up over Clarabel's bare solve (prebuilt solver object), solve phase against solve, "
        "cold (worst n)",
        worst_bare,
        10.0,
        worst_bare >= 10.0 and unverified == 0,
        "x",
        "the stricter baseline of the fair-timing issue: Clarabel's own solve() with its setup (constructor: "
        f"copy, equilibration, KKT assembly and symbolic factorization) done untimed, against {FASTEST_EXACT}'s "
        "solve_built with its build (data conversion: the buffer, G_i G_i^T, the least-squares dual of f_p) "
        "done untimed; both do every "
        "iteration and the starting point in the timed call; "
        + ", ".join(f"n={n}: {b:.1f}x (whole call {w:.1f}x)" for n, b, w in zip(sizes, bare, bare_whole, strict=True)),
    )
    worst_pyramid = max(pyramid)
    yield Target(
        f"{FASTEST_EXACT} / dual-active-set at m={faces} median solve time, cold (worst n)",
        worst_pyramid,
        2.0,
        worst_pyramid <= 2.0 and unverified == 0,
        "x",
        ", ".join(
            f"n={n}: {r:.2f}x (whole call {w:.2f}x)" for n, r, w in zip(sizes, pyramid, pyramid_whole, strict=True)
        )
        + " (the exact cone against the pyramid: each method's solve phase in the runner's timing loop, fresh"
        " builds, alternating rounds; the whole call, build included, beside it)",
    )


def target_exact_iterations() -> Iterator[Target]:
    """The paper's fixed step on the pyramid (m = 12) and on the exact cone, beside the accelerated
    and interior-point exact methods, on the paper's Examples 1 and 2 (reported, no goal)."""
    names = (
        ("paper-dual", {"backend": "numba"}),
        ("paper-dual-exact", {"backend": "numba"}),
        ("dual-exact-fista", {}),
        ("socp-ipm", {}),
        ("dual-exact-newton", {}),
    )
    parts, exact_steps = [], 0
    for example in (1, 2):
        f = build_formulation(paper_example(example), 12)
        counts = []
        for name, given in names:
            method, options = solver(name, given)
            result = method.solve(f, options)
            if name == "paper-dual-exact" and example == 1:
                exact_steps = result.iterations
            note = "" if result.status is Status.OPTIMAL else f" ({result.status})"
            counts.append(f"{name} {result.iterations}{note}")
        parts.append(f"Example {example}: " + ", ".join(counts))
    yield Target(
        "paper-dual-exact steps on Example 1 (paper-dual at m=12 outer beside it; the rest on the exact cone)",
        float(exact_steps),
        float("nan"),
        True,
        " steps",
        "; ".join(parts),
    )


def target_exact_batch(count: int, repeats: int) -> Iterator[Target]:
    """Throughput of the batched exact cone (``solve --batch --cone exact``) on one thread against a
    Python loop of setup plus ``FASTEST_EXACT`` (the fastest single-grasp exact method) over a sample of the
    same grasps, round by round; the ratio of the fastest rounds, the median of the rounds' ratios
    beside it (as ``target_batch``)."""
    from graspbench.methods.native.batched_exact import prepare_exact_batch, solve_exact_stacked, stack_exact

    prepare_exact_batch()
    problems = random_grasps(count, 4, seed=42)
    data = stack_exact(problems)
    loop_sample = problems[: max(200, count // 10)]
    loop = setup_and_solve_loop(FASTEST_EXACT, None, loop_sample)
    rounds = max(3, repeats // 30)
    one_thread, looped = alternating_rounds([lambda: solve_exact_stacked(*data, threads=1), loop], rounds)
    looped *= count / len(loop_sample)
    ratio = float(looped.min() / one_thread.min())
    yield Target(
        f"batched exact-cone throughput / Python loop over {FASTEST_EXACT} (K={count}, n=4, one thread)",
        ratio,
        10.0,
        ratio >= 10.0,
        "x",
        f"batch on 1 thread {count / one_thread.min():,.0f} grasps/s; loop (setup + {FASTEST_EXACT}) "
        f"{count / looped.min():,.0f} grasps/s; fastest of {rounds} rounds each; the median of the rounds' "
        f"ratios is {np.median(looped / one_thread):.2f}x",
    )


def target_exact_crossover(
    sizes: tuple[int, ...], faces: tuple[int, ...], repeats: int, problems_per_n: int
) -> Iterator[Target]:
    """Per n: the smallest m at which dual-active-set on the outer m-pyramid is as slow as
    ``FASTEST_EXACT`` on the exact cones, by their solve phases as the runner times them (the report's ranking; the
    median over the grasps of their ratio) and, beside it, by their whole calls (build included),
    and the pyramid's error there: its optimum's relative gap to the exact one (a relaxation, so
    below it) and its forces' cone violation (reported, no goal)."""
    from ..scoring import score

    fast, fast_options = solver(FASTEST_EXACT)
    das, das_options = solver("dual-active-set")
    rounds = max(10, repeats // 10)
    parts, crossings = [], []
    for n in sizes:
        problems = exact_feasible(random_grasps(10 * problems_per_n, n, seed=700 + n), faces[0])[:problems_per_n]
        found: dict[str, tuple | None] = {"solve": None, "whole": None}
        curves: dict[str, list[str]] = {"solve": [], "whole": []}
        for m in faces:
            ratios: dict[str, list[float]] = {"solve": [], "whole": []}
            gaps, violations = [], []
            for problem in problems:
                f = build_formulation(problem, m)
                exact, pyramid = fast.solve(f, fast_options), das.solve(f, das_options)
                if exact.status is not Status.OPTIMAL or pyramid.status is not Status.OPTIMAL:
                    continue
                ratios["solve"].append(solve_phase_ratio("dual-active-set", FASTEST_EXACT, f, max(3, rounds // 5)))
                pyramid_call = functools.partial(das.solve, f, das_options)
                exact_call = functools.partial(fast.solve, f, fast_options)
                ratios["whole"].append(interleaved_ratio(pyramid_call, exact_call, rounds)[0])
                exact_norm = float(np.linalg.norm(exact.forces))
                gaps.append((float(np.linalg.norm(pyramid.forces)) - exact_norm) / exact_norm)
                violations.append(score(f, pyramid.forces).cone_violation)
            if not gaps:
                continue
            for kind, values in ratios.items():
                ratio = float(np.median(values))
                curves[kind].append(f"m={m} {ratio:.2f}")
                if found[kind] is None and ratio >= 1.0:
                    found[kind] = (m, ratio, min(gaps), max(violations))
        if not curves["solve"]:
            parts.append(f"n={n}: no grasp of the sample holds its wrench in the exact cones")
            continue
        words = []
        for kind, label in (("solve", "solve phases"), ("whole", "whole calls")):
            hit = found[kind]
            if hit is None:
                words.append(f"by {label} dual-active-set stays faster up to m={faces[-1]} ({', '.join(curves[kind])})")
            else:
                m, ratio, gap, violation = hit
                words.append(
                    f"by {label} m={m} (ratio pyramid/exact {ratio:.2f}; the outer pyramid's gap to the exact "
                    f"optimum down to {gap:.2e}, its forces leave the cone by up to {violation:.2e}; "
                    f"ratios {', '.join(curves[kind])})"
                )
        hit = found["solve"]
        crossings.append(float(faces[-1] if hit is None else hit[0]))  # at least the largest m tried
        parts.append(f"n={n}: " + "; ".join(words))
    yield Target(
        f"smallest m where dual-active-set (outer pyramid) is as slow as {FASTEST_EXACT} (exact), solve phases, "
        "worst n (the largest m tried where it never is)",
        max(crossings) if crossings else float("nan"),
        float("nan"),
        True,
        "",
        " | ".join(parts) + f"; {problems_per_n} grasps per n, medians over the grasps",
    )


def run_targets(quick: bool) -> list[Target]:
    repeats = 30 if quick else 300
    cells = [(3, 4), (5, 16)] if quick else [(3, 4), (3, 8), (4, 8), (4, 16), (5, 8), (5, 16)]
    with quiet_machine():
        warm_up()
        targets = [target_harness(repeats)]
        targets += target_adapters([(3, 4), (5, 16)], 5 if quick else 20)
        targets += target_dual_class_overhead(5 if quick else 20)
        targets += target_setup(cells, repeats, ("dual-active-set", "qp-daqp", "qp-quadprog"))
        targets += target_paper_numba(repeats)
        targets += target_dual_vs_daqp(cells, repeats, 2 if quick else 5)
        targets += target_kernel_vs_daqp(
            KERNEL_CELLS_QUICK if quick else KERNEL_CELLS, 1 if quick else 5, 15 if quick else 41
        )
        targets += target_batch(1000 if quick else 10_000, repeats)
        targets += target_growth(repeats)
        targets += target_exact_speed((3, 5, 8), repeats, 2 if quick else 6)
        targets += target_exact_iterations()
        targets += target_exact_batch(1000 if quick else 10_000, repeats)
        crossover_faces = (8, 32) if quick else (4, 8, 16, 24, 32, 48, 64, 96, 128)
        targets += target_exact_crossover((3, 5, 8), crossover_faces, repeats, 2 if quick else 5)
    return targets


def format_targets(targets: list[Target]) -> str:
    lines = []
    for t in targets:
        goal = (
            "reported"
            if np.isnan(t.goal)
            else (
                f">= {t.goal:g}{t.unit}"
                if "speed-up" in t.target or "throughput" in t.target
                else f"<= {t.goal:g}{t.unit}"
            )
        )
        lines.append(f"{'MET  ' if t.met else 'UNMET'}  {t.target}: {t.measured:.3g}{t.unit} (goal {goal})")
        lines.append(f"       {t.detail}")
    return "\n".join(lines)


README_BEGIN = "<!-- bench:begin (generated by `make readme-bench`; do not edit by hand) -->"
README_END = "<!-- bench:end -->"


def targets_json(targets: list[Target]) -> list[dict[str, Any]]:
    return [{**asdict(t), "goal": None if np.isnan(t.goal) else t.goal} for t in targets]


def targets_markdown(rows: list[dict[str, Any]], machine: str) -> str:
    """The README's table of targets, from ``bench --json`` rows."""
    lines = [
        f"Measured by `graspbench bench` on {machine}.",
        "",
        "| target | measured | goal | met |",
        "|---|---|---|---|",
    ]
    details = []
    for i, row in enumerate(rows, 1):
        goal = row.get("goal")
        unit = row.get("unit", "")
        word = ">=" if "speed-up" in row["target"] or "throughput" in row["target"] else "<="
        goal_text = "reported" if goal is None else f"{word} {goal:g}{unit}"
        measured = row["measured"]
        measured_text = "n/a" if measured is None or measured != measured else f"{measured:.3g}{unit}"
        met = "-" if goal is None else "yes" if row["met"] else "**no**"  # a reported figure meets nothing
        lines.append(f"| {row['target']} [{i}] | {measured_text} | {goal_text} | {met} |")
        details.append(f"{i}. {row.get('detail', '')}")
    return "\n".join([*lines, "", *details])


def replace_generated(text: str, block: str) -> str:
    """``text`` with the part between the bench markers replaced by ``block``."""
    start, end = text.find(README_BEGIN), text.find(README_END)
    if start < 0 or end < start:
        raise ValueError("the file has no bench markers (README_BEGIN ... README_END)")
    return text[: start + len(README_BEGIN)] + "\n" + block + "\n" + text[end:]


def machine_line() -> str:
    import os
    import platform

    from .run import cpu_model, git_commit

    git = git_commit()
    commit = (git.get("commit") or "unknown")[:10] + (" (dirty)" if git.get("dirty") else "")
    return f"{cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, commit {commit}"


def add_parser(sub: Any) -> None:
    p = sub.add_parser("bench", help="measure the performance targets side by side")
    p.add_argument("--json", action="store_true", help="a JSON list of {target, measured, goal, met}")
    p.add_argument("--quick", action="store_true", help="fewer repeats and cells (a smoke run, not the figures)")
    p.add_argument("--readme", metavar="FILE", help="write the targets as a table between FILE's bench markers")
    p.add_argument("--from-json", metavar="FILE", help="with --readme: take the targets from a saved --json output")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:

    if args.from_json:
        if not args.readme:
            raise UsageError("--from-json needs --readme FILE")
        try:
            rows, machine = json.loads(Path(args.from_json).read_text()), "the machine of the saved run"
        except (OSError, ValueError) as err:
            raise UsageError(f"{args.from_json}: cannot read bench targets ({err})") from None
    else:
        rows, machine = targets_json(run_targets(args.quick)), machine_line()
    if args.readme:
        path = Path(args.readme)
        try:
            path.write_text(replace_generated(path.read_text(), targets_markdown(rows, machine)))
        except (OSError, ValueError) as err:
            raise UsageError(f"{path}: {err}") from None
        print(f"wrote the bench table into {path}")
    elif args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(format_targets([Target(**{**r, "goal": float("nan") if r["goal"] is None else r["goal"]}) for r in rows]))
    return 0
