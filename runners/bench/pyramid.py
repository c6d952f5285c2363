"""Targets on the pyramid: setup against the fastest solve, the paper's numba speed-up, dual-active-set
against DAQP (through graspbench, and both kernels bare), the batch's throughput, growth with m.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
from graspbench.methods.compiled.codes import AS_OPTIMAL
from graspbench.problems import Formulation, GraspProblem, build_formulation
from graspbench.problems.paper import paper_example

from .measure import (
    Target,
    alternating_rounds,
    feasible,
    interleaved_ratio,
    median_time,
    random_grasps,
    solve_median,
    solver,
    verified,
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
    out["daqp_c_s"] = []  # DAQP's own C solve time (its info["solve_time"]) of its Python call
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
        out["daqp_c_s"].append(float(np.median([theirs()[3]["solve_time"] for _ in range(5)])))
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
            + (
                f" [kernel {np.median(r['ours_s']) * 1e6:.2f} us, daqp.solve {np.median(r['daqp_s']) * 1e6:.2f} us,"
                f" DAQP's own C solve in it {np.median(r['daqp_c_s']) * 1e6:.2f} us: kernel / C solve "
                f"{np.median(r['ours_s']) / np.median(r['daqp_c_s']):.2f}x]"
                if mode == "cold"
                else ""
            )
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
            + (
                "; where kernel / C solve is above 1, the win over daqp.solve is DAQP's Python binding, not its"
                " algorithm"
                if mode == "cold"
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
