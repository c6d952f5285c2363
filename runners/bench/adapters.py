"""Targets of the timing harness and the adapters: the runner's overhead, each external QP solver
through graspbench against its own bare call, dual-active-set's class over its kernel.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
from graspbench.methods import get_method
from graspbench.problems import Formulation, build_formulation
from graspbench.problems.paper import paper_example

from ..timing import harness_overhead, timed_solves
from .measure import Target, feasible, random_grasps, solver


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
