"""The fair timing protocol, and the null method that measures the harness's own overhead.

Per cell (see the README's "Fair timing"):
1. the formulation is built once; its build time is the cell's ``setup_time_s``, reported apart;
2. ``method.prepare(options)`` ran once per worker before (a JIT compile is never timed);
3. one warm-up solve, not counted;
4. ``repeats`` timed solves with ``time.perf_counter_ns`` and the garbage collector off, stopped
   early once ``max_timing_s`` of timed solving has accumulated (at least one timed solve);
5. min, median and p90 of the timed solves; the last solve's result is the one scored.
BLAS/OpenMP pools are pinned by the worker (threadpoolctl), not here.

A solve that runs past ``time_limit`` is interrupted where Python can be (SIGALRM in a worker's main
thread); a hang inside C code is left to the parent, which kills the worker.
"""

from __future__ import annotations

import gc
import signal
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from methods import Cone, Method, MethodResult, Status
from problems import Formulation

NULL_METHOD = "null"


class SolveTimeout(Exception):
    """Raised inside a solve by the per-solve alarm."""


@dataclass
class Timed:
    result: MethodResult
    times_ns: list[int]  # the timed repeats (the warm-up excluded)
    timed_out: bool = False
    raised: BaseException | None = None

    def summary(self) -> dict[str, float]:
        if not self.times_ns:
            nan = float("nan")
            return {"solve_time_min_s": nan, "solve_time_median_s": nan, "solve_time_p90_s": nan}
        arr = np.asarray(self.times_ns, dtype=float) * 1e-9
        return {
            "solve_time_min_s": float(arr.min()),
            "solve_time_median_s": float(np.median(arr)),
            "solve_time_p90_s": float(np.percentile(arr, 90)),
        }


def _alarm_handler(signum: int, frame: Any) -> None:
    raise SolveTimeout


class _Alarm:
    """A per-solve wall-clock alarm; active only in a main thread (signals need one)."""

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds
        self.active = seconds > 0 and threading.current_thread() is threading.main_thread()

    def __enter__(self) -> _Alarm:
        if self.active:
            self.previous = signal.signal(signal.SIGALRM, _alarm_handler)
            signal.setitimer(signal.ITIMER_REAL, self.seconds)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.active:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            signal.signal(signal.SIGALRM, self.previous)


def timed_solves(
    method: Method,
    formulation: Formulation,
    options: Mapping[str, Any],
    repeats: int,
    time_limit: float,
    warm_start: Any = None,
    max_timing_s: float = float("inf"),
) -> Timed:
    """One warm-up solve, then up to ``repeats`` timed solves (all from the same ``warm_start``)."""
    limit_ns = int(time_limit * 1e9) if time_limit > 0 else None
    times: list[int] = []
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        with _Alarm(time_limit):
            start = time.perf_counter_ns()
            result = method.solve(formulation, options, warm_start)
            warmup_ns = time.perf_counter_ns() - start
        if limit_ns is not None and warmup_ns > limit_ns:
            return Timed(_limit_result(time_limit), [], timed_out=True)
        budget_ns = max_timing_s * 1e9
        for _ in range(max(1, repeats)):
            with _Alarm(time_limit):
                start = time.perf_counter_ns()
                result = method.solve(formulation, options, warm_start)
                elapsed = time.perf_counter_ns() - start
            if limit_ns is not None and elapsed > limit_ns:
                return Timed(_limit_result(time_limit), times, timed_out=True)
            times.append(elapsed)
            if sum(times) >= budget_ns:
                break
    except SolveTimeout:
        return Timed(_limit_result(time_limit), times, timed_out=True)
    except Exception as err:  # a method bug is a recorded error, never a dead sweep
        return Timed(MethodResult.failure(Status.ERROR, f"{type(err).__name__}: {err}"), times, raised=err)
    finally:
        if was_enabled:
            gc.enable()
    return Timed(result, times)


def _limit_result(time_limit: float) -> MethodResult:
    return MethodResult.failure(Status.TIME_LIMIT, f"a solve ran past the time limit of {time_limit:g} s")


class NullMethod(Method):
    """Returns precomputed forces (the formulation's particular solution f_p) without solving: what
    the harness costs around a solve. Its status is ``iteration_limit`` since it never optimizes."""

    name = NULL_METHOD
    description = "Harness overhead: returns precomputed forces (f_p) without solving"
    family = "harness"
    cone = Cone.PYRAMID
    options: Mapping[str, Any] = {}

    def __init__(self) -> None:
        self._last: tuple[Formulation, MethodResult] | None = None

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        # The answer is precomputed once per formulation, so a timed call costs only the harness.
        if self._last is None or self._last[0] is not formulation:
            result = MethodResult(Status.ITERATION_LIMIT, formulation.particular, 0, "null method: no solve")
            self._last = (formulation, result)
        return self._last[1]


def register_null_method() -> None:
    """Make ``null`` known to the registry (in the parent and in every worker)."""
    from methods import all_methods, register

    if all_methods().get(NULL_METHOD) is not NullMethod:
        register(NullMethod)


def harness_overhead(formulation: Formulation, repeats: int = 200) -> float:
    """The median time the timing loop records for the null method, in seconds."""
    timed = timed_solves(NullMethod(), formulation, {}, repeats, time_limit=0.0)
    return float(np.median(np.asarray(timed.times_ns, float))) * 1e-9
