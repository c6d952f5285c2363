"""The bench's measuring tools: a target row, medians, interleaved and alternating rounds, a quiet
machine, the grasps every target draws (the sweeps' ``sphere`` family) and the reference checks.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
from graspbench.methods import Status, get_method
from graspbench.problems import Formulation, GraspProblem, build_formulation
from graspbench.problems.families import generate_cases

from ..timing import timed_solves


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


def alternating_rounds(calls: list[Callable[[], Any]], rounds: int) -> list[np.ndarray]:
    """Each call's wall time once per round, the calls one after the other within a round (so that
    a slow spell of the machine touches all of them): a row of times per call."""
    times = np.empty((len(calls), rounds))
    for i in range(rounds):
        for j, call in enumerate(calls):
            times[j, i] = median_time(call, 1)
    return list(times)


def exact_feasible(problems: list[GraspProblem], faces: int) -> list[GraspProblem]:
    """The grasps that hold their wrench inside the true cones (socp-clarabel at high accuracy)."""
    ref = get_method("socp-clarabel")
    return [p for p in problems if ref().solve(build_formulation(p, faces), ref.resolve_options()).status == "optimal"]
