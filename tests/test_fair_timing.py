"""The fair-timing protocol: methods in phases (build, solve, result) timed apart, adapters whose
in-place trajectory updates give the same answers as fresh builds, cold repeats that stay cold,
one-phase plugins that keep working, and the rows and manifest that record it all."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from graspbench.methods import Cone, Method, MethodResult, Status, get_method
from graspbench.methods.registry import reload_plugins
from graspbench.problems import build_formulation
from graspbench.problems.paper import paper_example
from graspbench.runners import worker
from graspbench.runners.bench.measure import random_grasps
from graspbench.runners.cli import main
from graspbench.runners.store import load_results
from graspbench.runners.timing import BUDGET, COLD, UPDATE, UPDATE_WARM, WARM, timed_solves

# Every adapter that sets its solver up in the build phase and can update it in place.
UPDATING = ["qp-daqp", "qp-quadprog", "qp-piqp", "qp-proxqp", "qp-osqp", "qp-clarabel", "qp-highs", "socp-clarabel",
            "socp-scs"]  # fmt: skip
PHASED = [*UPDATING, "qp-cvxpy", "socp-cvxpy", "lp-sum-normal", "lp-max-normal", "socp-sum-normal",
          "socp-max-normal", "dual-active-set"]  # fmt: skip


def _available(names: list[str]) -> list[str]:
    return [name for name in names if get_method(name).available()]


def _grasp(n: int = 4, seed: int = 11):
    return random_grasps(1, n, seed=seed)[0]


def _objective(result: MethodResult) -> float:
    assert result.status is Status.OPTIMAL, result.message
    return float(np.linalg.norm(result.forces))


@pytest.mark.parametrize("name", [*_available(UPDATING), "qp-daqp api=call"])
@pytest.mark.parametrize("form", ["reduced", "full"])
def test_update_in_place_matches_a_fresh_build(name: str, form: str) -> None:
    name, _, setting = name.partition(" ")
    cls = get_method(name)
    options = cls.resolve_options({"form": form, **dict([setting.split("=")] if setting else [])})
    problem = _grasp()
    first = build_formulation(problem, 8)
    step = first.with_wrench(problem.with_wrench(problem.wrench * 1.3 + np.array([0.05, 0, 0, 0, 0.01, 0])))
    method = cls()
    method.prepare(options)
    built = method.build(first, options)
    method.to_result(built, method.solve_built(built, options), options)  # the solver has solved once
    assert method.update(built, step, options) is True
    updated = method.to_result(built, method.solve_built(built, options), options)
    fresh = method.solve(step, options)
    assert _objective(updated) == pytest.approx(_objective(fresh), rel=1e-6)
    assert np.allclose(updated.forces, fresh.forces, atol=1e-5 * max(1.0, np.abs(fresh.forces).max()))


@pytest.mark.parametrize("name", _available(PHASED))
def test_repeats_on_fresh_builds_are_cold(name: str) -> None:
    """Every timed repeat starts from a fresh build: the same iterations as a one-call solve, so no
    solver object carries a solution from one repeat into the next."""
    cls = get_method(name)
    options = cls.resolve_options()
    method = cls()
    method.prepare(options)
    formulation = build_formulation(_grasp(5, seed=3), 16)
    timed = timed_solves(method, formulation, options, repeats=4, time_limit=10.0)
    once = cls().solve(formulation, options)
    assert timed.mode == COLD and len(timed.times_ns) == len(timed.build_ns) == len(timed.output_ns) == 4
    assert (timed.result.status, timed.result.iterations) == (once.status, once.iterations)
    summary = timed.summary()
    assert summary["build_time_min_s"] <= summary["build_time_median_s"] <= summary["build_time_p90_s"]


def test_solver_reported_time_is_kept_beside_the_wall_time() -> None:
    for name in _available(["qp-daqp", "qp-osqp", "qp-clarabel", "qp-piqp", "qp-proxqp", "socp-scs", "qp-highs"]):
        cls = get_method(name)
        options = cls.resolve_options()
        timed = timed_solves(cls(), build_formulation(paper_example(2), 12), options, repeats=3, time_limit=10.0)
        solver_time = timed.summary()["solver_time_s"]
        assert solver_time is not None and 0.0 < solver_time < 1.0, name


def test_update_and_warm_modes_along_a_trajectory() -> None:
    cls = get_method("qp-osqp") if get_method("qp-osqp").available() else get_method("qp-clarabel")
    options = cls.resolve_options()
    method = cls()
    problem = _grasp()
    first = build_formulation(problem, 8)
    step = first.with_wrench(problem.with_wrench(problem.wrench * 1.1))
    cold = timed_solves(method, first, options, repeats=2, time_limit=10.0)
    warm_state = cold.result.warm_state
    along = timed_solves(method, step, options, 2, 10.0, warm_state, previous_build=cold.built)
    assert along.mode == (UPDATE_WARM if warm_state is not None else UPDATE)
    rebuilt = timed_solves(method, step, options, 2, 10.0, warm_state)
    assert rebuilt.mode == (WARM if warm_state is not None else COLD)
    assert _objective(along.result) == pytest.approx(_objective(rebuilt.result), rel=1e-6)


class _OnePhase(Method):
    """A plugin written for the one-phase interface: ``solve`` only."""

    name = "test-one-phase"
    description = "returns f_p when it is inside the pyramid"
    family = "test"
    cone = Cone.PYRAMID

    def solve(self, formulation, options, warm_start=None):
        return MethodResult(Status.ITERATION_LIMIT, formulation.particular, 3, "one phase")


class _NoPhase(Method):
    name = "test-no-phase"
    description = "implements nothing"
    family = "test"
    cone = Cone.PYRAMID


def test_one_phase_plugins_still_run_and_an_empty_method_is_an_error() -> None:
    formulation = build_formulation(paper_example(1), 4)
    timed = timed_solves(_OnePhase(), formulation, {}, repeats=3, time_limit=5.0)
    assert timed.result.message == "one phase" and timed.result.iterations == 3 and len(timed.times_ns) == 3
    assert _OnePhase().solve(formulation, {}).message == "one phase"
    broken = timed_solves(_NoPhase(), formulation, {}, repeats=1, time_limit=5.0)
    assert broken.result.status is Status.ERROR and "neither solve nor solve_built" in broken.result.message


class _Slow(Method):
    name = "test-slow-phases"
    description = "sleeps in its solve"
    family = "test"
    cone = Cone.PYRAMID

    def solve(self, formulation, options, warm_start=None):
        import time

        time.sleep(0.01)
        return MethodResult(Status.ITERATION_LIMIT, formulation.particular, 0, "")


def test_a_cell_stopped_by_its_timing_budget_says_so() -> None:
    formulation = build_formulation(paper_example(1), 4)
    timed = timed_solves(_Slow(), formulation, {}, repeats=20, time_limit=5.0, max_timing_s=0.03)
    assert len(timed.times_ns) < 20 and timed.summary()["repeats_limited_by"] == BUDGET
    full = timed_solves(_Slow(), formulation, {}, repeats=2, time_limit=5.0)
    assert full.summary()["repeats_limited_by"] is None


class _AlarmInCompiledCode(Method):
    """Stands in for a numba kernel the alarm interrupted: CPython then reports the handler's
    exception as the cause of a SystemError ("returned a result with an exception set")."""

    name = "test-alarm-in-compiled-code"
    description = "a SystemError caused by the alarm, or (timeout_cause=False) by nothing"
    family = "test"
    cone = Cone.PYRAMID
    timeout_cause = True

    def solve(self, formulation, options, warm_start=None):
        import time

        try:
            if self.timeout_cause:
                time.sleep(5.0)
        except BaseException as alarm:
            raise SystemError("<CPUDispatcher(kernel)> returned a result with an exception set") from alarm
        raise SystemError("a C extension's own bug")


def test_an_alarm_inside_compiled_code_is_the_time_limit_not_an_error() -> None:
    formulation = build_formulation(paper_example(1), 4)
    timed = timed_solves(_AlarmInCompiledCode(), formulation, {}, repeats=1, time_limit=0.05)
    assert timed.result.status is Status.TIME_LIMIT and timed.timed_out
    buggy = _AlarmInCompiledCode()
    buggy.timeout_cause = False
    timed = timed_solves(buggy, formulation, {}, repeats=1, time_limit=5.0)
    assert timed.result.status is Status.ERROR and "SystemError" in timed.result.message


SWEEP = """
methods = ["qp-clarabel", "socp-clarabel", "dual-active-set"]
families = ["sphere", "trajectory"]
faces = [8]
pyramids = ["outer"]
n = [3]
mu = [0.6]
problems_per_cell = 1
seed = 5
accuracy = "mid"
repeats = 3
time_limit = 5.0
jobs = 1
[family_params.trajectory]
steps = 3
"""


@pytest.mark.slow  # a sweep
def test_sweep_rows_and_manifest_carry_the_phases_and_the_calibration(tmp_path: Path) -> None:
    config = tmp_path / "sweep.toml"
    config.write_text(SWEEP)
    out = tmp_path / "run"
    try:
        assert main(["run", "--config", str(config), "--out", str(out), "--quiet"]) == 0
    finally:
        reload_plugins()
        worker._state.update(initialized=False, prepared={})
    frame, manifest = load_results(out)
    solved = frame[frame["status"] == "optimal"]
    assert not solved.empty
    for column in ("build_time_median_s", "solve_time_median_s", "output_time_median_s"):
        assert (solved[column] > 0).all(), column
    clarabel = solved[solved["method"] == "qp-clarabel"]
    assert (clarabel["solver_time_s"] > 0).all()
    # the runner's duality gap from the face multipliers: tight for the pyramid QPs, absent for the cone
    pyramid = solved[solved["method"].isin(["qp-clarabel", "dual-active-set"])]
    assert pyramid["duality_gap"].notna().all() and (pyramid["duality_gap"].abs() <= 1e-6).all()
    assert solved[solved["method"] == "socp-clarabel"]["duality_gap"].isna().all()
    steps = frame[(frame["family"] == "trajectory") & (frame["method"] == "qp-clarabel")]
    modes = steps.sort_values("trajectory_step")["solve_mode"].tolist()
    assert modes[0] == COLD and set(modes[1:]) == {UPDATE}  # Clarabel has no warm start: updated cold
    static = frame[frame["family"] == "sphere"]
    assert set(static["solve_mode"]) == {COLD}
    calibration = manifest["calibration"]
    assert calibration["workers"] and calibration["workers"][0]["first_s"] > 0
    assert isinstance(calibration["flagged"], bool)
    assert set(manifest["cpu_state_start"]) == {"governor", "frequency_mhz", "throttle_count"}


def test_the_report_states_the_calibration_drift() -> None:
    from graspbench.report.build import calibration_text

    held = {"solve": "s", "workers": [{}, {}], "max_abs_drift": 0.05, "limit": 0.2, "flagged": False}
    assert "5%" in calibration_text(held) and not calibration_text(held).startswith("Warning")
    moved = {**held, "max_abs_drift": 0.35, "flagged": True}
    assert calibration_text(moved).startswith("Warning") and "35%" in calibration_text(moved)
    assert "not recorded" in calibration_text(None)


@pytest.mark.parametrize("name", _available(UPDATING))
def test_solver_time_is_per_solve_after_updates(name: str) -> None:
    """A solver's own clock read per solve, not added up over an updated object's life (HiGHS's is)."""
    cls = get_method(name)
    options = cls.resolve_options()
    method = cls()
    method.prepare(options)
    problem = _grasp()
    first = build_formulation(problem, 8)
    step = first.with_wrench(problem.with_wrench(problem.wrench * 1.1))
    cold = timed_solves(method, first, options, repeats=3, time_limit=10.0)
    along = timed_solves(method, step, options, 10, 10.0, previous_build=cold.built)
    summary = along.summary()
    if summary["solver_time_s"] is not None:
        assert summary["solver_time_s"] <= 3.0 * summary["solve_time_median_s"], summary


def test_the_report_marks_solves_with_fewer_repeats() -> None:
    import pandas as pd
    from graspbench.report.build import repeats_text

    frame = pd.DataFrame({"method": ["a", "b", "b"], "repeats": [20, 3, 4],
                          "repeats_limited_by": [None, "timing_budget", "timing_budget"]})  # fmt: skip
    text = repeats_text(frame, {"config": {"repeats": 20}})
    assert "2 of 3 solves stopped early" in text and "b (2)" in text and "20 configured" in text
    full = repeats_text(frame.iloc[:1], {"config": {"repeats": 20}})
    assert "Every solve got its configured repeats" in full


@pytest.mark.slow  # a sweep
def test_a_sweep_prints_no_solver_chatter_on_stdout(tmp_path: Path) -> None:
    """OSQP's C code prints "Polishing not needed" on fd 1; a sweep worker's fd 1 goes nowhere."""
    import subprocess
    import sys

    if not get_method("qp-osqp").available():
        pytest.skip("osqp not installed")
    proc = subprocess.run(
        [sys.executable, "-m", "graspbench.runners.cli", "run", "--methods", "qp-osqp",
         "--families", "sphere,trajectory",
         "--faces", "4", "--n", "3", "--problems-per-cell", "1", "--repeats", "2", "--jobs", "1",
         "--out", str(tmp_path / "run"), "--quiet"],
        capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "" and "Polishing" not in proc.stderr
