"""The fair timing protocol, and the null method that measures the harness's own overhead.

Per cell (see the README's "Fair timing"):
1. the formulation is built once; its build time is the cell's ``setup_time_s``, reported apart;
2. ``method.prepare(options)`` ran once per worker before (a JIT compile is never timed);
3. one warm-up repeat, not counted;
4. repeats, each timing the method's three phases apart with ``time.perf_counter_ns`` and the
   garbage collector off: ``build`` (or, along a trajectory of one grasp, ``update`` of the previous
   step's build in place), ``solve_built`` (the solver's own call) and ``to_result`` (its output
   mapped to forces): ``repeats`` of them, fewer only once ``max_timing_s`` of timed work has
   accumulated (the row says so in ``repeats_limited_by``);
5. min, median and p90 of each phase; the last repeat's result is the one scored.
BLAS/OpenMP pools are pinned by the worker (threadpoolctl), not here.

A repeat that runs past ``time_limit`` is interrupted where Python can be (SIGALRM in a worker's
main thread); a hang inside C code is left to the parent, which kills the worker.
"""

from __future__ import annotations

import gc
import signal
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from graspbench.methods import Cone, Method, MethodResult, Status
from graspbench.problems import Formulation

NULL_METHOD = "null"
# Each worker times this fixed solve at its start and after its cells: a drift between the two
# beyond the limit means the machine's speed changed during the run.
CALIBRATION_SOLVE = "qp-clarabel on the paper's Example 1, m = 8 outer, median of 31 timed repeats"
CALIBRATION_DRIFT_LIMIT = 0.2
# How a timed solve started (the row's ``solve_mode``).
COLD, WARM, UPDATE, UPDATE_WARM = "cold", "warm", "update", "update+warm"
BUDGET = "timing_budget"  # ``repeats_limited_by``: max_timing_s was reached before ``repeats``


class SolveTimeout(Exception):
    """Raised inside a solve by the per-solve alarm."""


# The keys of ``TimedSolves.summary()``: the row's timing columns a worker fills.
SUMMARY_KEYS = (
    *(f"{phase}_{stat}_s" for phase in ("solve_time", "build_time") for stat in ("min", "median", "p90")),
    "output_time_median_s", "solver_time_s", "solve_mode", "repeats_limited_by",
)


def time_summary(prefix: str, times_ns: list[int]) -> dict[str, float]:
    """``{prefix}_min_s``, ``_median_s`` and ``_p90_s`` of the times (NaN when there are none)."""
    if not times_ns:
        nan = float("nan")
        return {f"{prefix}_min_s": nan, f"{prefix}_median_s": nan, f"{prefix}_p90_s": nan}
    arr = np.asarray(times_ns, dtype=float) * 1e-9
    return {
        f"{prefix}_min_s": float(arr.min()),
        f"{prefix}_median_s": float(np.median(arr)),
        f"{prefix}_p90_s": float(np.percentile(arr, 90)),
    }


@dataclass
class Timed:
    result: MethodResult
    times_ns: list[int]  # the timed solve phases (the warm-up excluded)
    build_ns: list[int] = field(default_factory=list)  # build (or update) phases
    output_ns: list[int] = field(default_factory=list)  # to_result phases
    solver_s: list[float] = field(default_factory=list)  # the solver's own reported times
    mode: str = COLD
    built: Any = None  # the last build, for an update at the next trajectory step
    limited_by: str | None = None
    timed_out: bool = False
    raised: BaseException | None = None

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {**time_summary("solve_time", self.times_ns), **time_summary("build_time", self.build_ns)}
        # The repeats in two halves, in the order timed (a drift of the machine lands in one): the
        # report's label agreement between the verdicts of the two halves.
        half = len(self.times_ns) // 2
        first, second = self.times_ns[:half], self.times_ns[half:2 * half]
        out["solve_time_half_a_s"] = float(np.median(first)) * 1e-9 if half else float("nan")
        out["solve_time_half_b_s"] = float(np.median(second)) * 1e-9 if half else float("nan")
        out["output_time_median_s"] = float(np.median(self.output_ns)) * 1e-9 if self.output_ns else float("nan")
        out["solver_time_s"] = float(np.median(self.solver_s)) if self.solver_s else None
        out["solve_mode"] = self.mode
        out["repeats_limited_by"] = self.limited_by
        return out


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
    previous_build: Any = None,
) -> Timed:
    """One warm-up repeat, then up to ``repeats`` timed repeats of the method's phases (all from
    the same ``warm_start``). With ``previous_build`` (the build of the previous step of a
    trajectory of the same grasp) the build phase is ``method.update`` of it in place, where the
    method supports that; otherwise a fresh ``method.build``."""
    limit_ns = int(time_limit * 1e9) if time_limit > 0 else None
    timed = Timed(MethodResult.failure(Status.ERROR, "not solved"), [])
    use_update = previous_build is not None and type(previous_build) is not MethodResult
    built = previous_build
    solve_built, to_result, clock = method.solve_built, method.to_result, time.perf_counter_ns
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        budget_ns = max_timing_s * 1e9
        total_ns = 0
        for count in range(max(1, repeats) + 1):  # the first is the warm-up
            with _Alarm(time_limit):
                t0 = clock()
                if use_update:
                    use_update = method.update(built, formulation, options)
                if not use_update:
                    built = method.build(formulation, options)
                t1 = clock()
                if type(built) is MethodResult:  # the build answered: nothing to solve
                    t2 = t3 = clock()
                    result = built
                else:
                    raw = solve_built(built, options, warm_start)
                    t2 = clock()
                    result = to_result(built, raw, options)
                    t3 = clock()
            if count == 0:
                timed.mode = (
                    (UPDATE if use_update else COLD) if warm_start is None else (UPDATE_WARM if use_update else WARM)
                )
            if limit_ns is not None and t3 - t0 > limit_ns:
                timed.result, timed.timed_out = _limit_result(time_limit), True
                return timed
            timed.result, timed.built = result, built
            if count == 0:
                continue
            timed.build_ns.append(t1 - t0)
            timed.times_ns.append(t2 - t1)
            timed.output_ns.append(t3 - t2)
            info = getattr(result, "info", None)  # a plugin may return anything: checked later
            solver_time = info.get("solver_time_s") if isinstance(info, dict) else None
            if isinstance(solver_time, float):
                timed.solver_s.append(solver_time)
            total_ns += t3 - t0
            if total_ns >= budget_ns:
                if count < repeats:
                    timed.limited_by = BUDGET
                break
    except SolveTimeout:
        timed.result, timed.timed_out = _limit_result(time_limit), True
    except Exception as err:  # a method bug is a recorded error, never a dead sweep
        if _alarm_in_compiled_code(err):
            timed.result, timed.timed_out = _limit_result(time_limit), True
            return timed
        timed.result, timed.raised = MethodResult.failure(Status.ERROR, f"{type(err).__name__}: {err}"), err
    finally:
        if was_enabled:
            gc.enable()
    return timed


def _alarm_in_compiled_code(err: BaseException) -> bool:
    """The alarm fired inside compiled code (a numba kernel, a C extension): its handler's
    SolveTimeout surfaces as the SystemError CPython raises for a call that returned a result with
    an exception set, the SolveTimeout as its cause. That is the time limit, not a method bug."""
    return isinstance(err, SystemError) and isinstance(err.__cause__, SolveTimeout)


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

    def solve_built(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        # The answer is precomputed once per formulation, so a timed solve costs only the harness.
        if self._last is None or self._last[0] is not formulation:
            result = MethodResult(Status.ITERATION_LIMIT, formulation.particular, 0, "null method: no solve")
            self._last = (formulation, result)
        return self._last[1]


def register_null_method() -> None:
    """Make ``null`` known to the registry (in the parent and in every worker)."""
    from graspbench.methods import all_methods, register

    if all_methods().get(NULL_METHOD) is not NullMethod:
        register(NullMethod)


def harness_overhead(formulation: Formulation, repeats: int = 200) -> float:
    """The median time the timing loop records for the null method, in seconds."""
    timed = timed_solves(NullMethod(), formulation, {}, repeats, time_limit=0.0)
    return float(np.median(np.asarray(timed.times_ns, float))) * 1e-9


def calibration_time() -> float:
    """Seconds of the fixed calibration solve (``CALIBRATION_SOLVE``) through the timing loop."""
    from graspbench.methods import get_method
    from graspbench.problems import build_formulation
    from graspbench.problems.paper import paper_example

    cls = get_method("qp-clarabel")
    options = cls.resolve_options()
    method = cls()
    method.prepare(options)
    timed = timed_solves(method, build_formulation(paper_example(1), 8), options, 31, time_limit=0.0)
    return float(np.median(np.asarray(timed.times_ns, float))) * 1e-9
