"""The benchmark runner: a sweep end to end, resumable after SIGINT and SIGKILL, fault isolation,
determinism across --jobs and Dask, the store lock, and the export contract.

Sweeps that use the test plugins (tests/plugins/faulty.py) run in subprocesses, or in-process with
the registry reset afterwards, so no test method leaks into other tests.
"""

from __future__ import annotations

import gc
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import ClassVar

import pandas as pd
import pytest
from graspbench.methods import Cone, Method, MethodResult, Status, register
from graspbench.methods.registry import reload_plugins
from graspbench.problems import build_formulation
from graspbench.problems.paper import paper_example
from graspbench.runners import worker
from graspbench.runners.cli import main
from graspbench.runners.store import CONTRACT, RunLock, load_results
from graspbench.runners.sweep import cell_tasks, expand_cases, load_config, validate_config
from graspbench.runners.timing import timed_solves

from tests.plugins.faulty import GATE_ENV

pytestmark = pytest.mark.slow  # sweeps end to end

ROOT = Path(__file__).resolve().parent.parent
NON_TIMING = [
    "problem_id",
    "method",
    "options",
    "faces",
    "pyramid",
    "trajectory_step",
    "status",
    "claimed_status",
    "expected_status",
    "objective",
    "iterations",
    "pyramid_gap",
    "cone_gap",
    "message",
]
KEY = ["problem_id", "method", "options", "faces", "pyramid", "trajectory_step"]

SWEEP = """
methods = ["paper-dual", "qp-clarabel", "socp-clarabel", "null", "test-slow"]
families = ["paper", "pinch", "infeasible", "sphere", "trajectory"]
faces = [4, 8]
pyramids = ["outer"]
n = [3]
mu = [0.6]
problems_per_cell = 1
seed = 3
accuracy = "mid"
repeats = 2
time_limit = 5.0
jobs = 1
plugins = ["tests.plugins.faulty"]
[family_params.trajectory]
steps = 3
"""


@pytest.fixture(autouse=True)
def _clean_registry():
    yield
    reload_plugins()  # forget the null method and test plugins registered by in-process runs
    worker._state.update(initialized=False, prepared={})


@pytest.fixture(scope="module")
def config_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cfg") / "sweep.toml"
    path.write_text(SWEEP)
    return path


@pytest.fixture(scope="module")
def baseline(config_file: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[pd.DataFrame, dict]:
    """An uninterrupted run, --jobs 1, in-process."""
    out = tmp_path_factory.mktemp("runs") / "baseline"
    try:
        assert main(["run", "--config", str(config_file), "--out", str(out), "--quiet"]) == 0
    finally:
        reload_plugins()
        worker._state.update(initialized=False, prepared={})
    return load_results(out)


def _non_timing(frame: pd.DataFrame) -> pd.DataFrame:
    return frame[NON_TIMING].sort_values(KEY).reset_index(drop=True)


def _subprocess(args: list[str], gate: Path | None = None) -> subprocess.Popen:
    """``graspbench run`` in a child; ``gate``: the file that holds test-slow there (faulty.GATE_ENV)."""
    env = None if gate is None else {**os.environ, GATE_ENV: str(gate)}
    return subprocess.Popen(
        [sys.executable, "-m", "graspbench.runners.cli", "run", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _done(out: Path) -> int:
    try:
        with sqlite3.connect(f"file:{out / 'results.sqlite'}?mode=ro", uri=True, timeout=5) as db:
            return int(db.execute("SELECT COUNT(*) FROM tasks_done").fetchone()[0])
    except sqlite3.Error:
        return 0


def _wait_for_cells(proc: subprocess.Popen, out: Path, at_least: int, timeout: float = 600.0) -> int:
    end = time.monotonic() + timeout
    while time.monotonic() < end and proc.poll() is None:
        done = _done(out)
        if done >= at_least:
            return done
        time.sleep(0.02)
    raise AssertionError(f"the run did not reach {at_least} cells (exit {proc.poll()})")


def test_sweep_end_to_end(baseline: tuple[pd.DataFrame, dict]) -> None:
    frame, manifest = baseline
    assert list(frame.columns[: len(CONTRACT)]) == CONTRACT
    assert not frame.duplicated(KEY).any()
    # 2 paper + 1 pinch + 1 infeasible + 1 sphere problems, 3 trajectory steps; 4 pyramid methods at 2
    # face counts, and the exact cone's socp-clarabel once (m does not apply to it)
    assert len(frame) == (5 + 3) * (4 * 2 + 1)
    infeasible = frame[frame.family == "infeasible"]
    assert (infeasible.expected_status == "infeasible").all()
    assert set(infeasible[infeasible.method.isin(["qp-clarabel", "socp-clarabel"])].status) == {"infeasible"}
    assert infeasible[infeasible.method == "qp-clarabel"].status_correct.all()
    # the reference methods agree with the references (gap ~0) and pass the independent check
    qp = frame[(frame.method == "qp-clarabel") & (frame.status == "optimal")]
    assert len(qp) > 0 and qp.pyramid_gap.abs().max() < 1e-5
    socp = frame[(frame.method == "socp-clarabel") & (frame.status == "optimal")]
    assert socp.cone_gap.abs().max() < 1e-5 and (socp.objective >= socp.reference_exact_objective * (1 - 1e-5)).all()
    # the null method never claims optimal; its forces are still scored
    null = frame[frame.method == "null"]
    assert set(null.status) <= {"iteration_limit", "infeasible"} and null.objective.notna().any()
    # trajectories: one row per step, warm starts where the method supports them
    traj = frame[frame.family == "trajectory"]
    assert sorted(traj.trajectory_step.dropna().unique()) == [0.0, 1.0, 2.0]
    assert traj[traj.method == "paper-dual"].warm.all() and not traj[traj.method == "qp-clarabel"].warm.any()
    assert frame[frame.family != "trajectory"].trajectory_step.isna().all()
    timed = frame[frame.status == "optimal"]
    assert (timed.solve_time_min_s <= timed.solve_time_median_s).all()
    assert (timed.solve_time_median_s <= timed.solve_time_p90_s).all() and (timed.repeats >= 1).all()
    for key in (
        "config",
        "versions",
        "cpu",
        "cores",
        "blas",
        "os",
        "python",
        "git_commit",
        "started",
        "finished",
        "jobs",
        "harness_overhead_s",
        "paper",
    ):
        assert key in manifest
    assert manifest["harness_overhead_s"] > 0 and manifest["finished"]
    assert manifest["paper"]["examples"][0]["status"] == "optimal"
    assert "clarabel" in manifest["versions"]


def test_independent_check_demotes_false_optimal(tmp_path: Path) -> None:
    out = tmp_path / "liar"
    args = [
        "run",
        "--methods",
        "test-liar,qp-clarabel",
        "--families",
        "paper",
        "--faces",
        "4",
        "--repeats",
        "1",
        "--jobs",
        "1",
        "--out",
        str(out),
        "--quiet",
    ]
    config = tmp_path / "liar.toml"
    config.write_text('plugins = ["tests.plugins.faulty"]\nfamilies = ["paper"]\n')
    assert main([*args, "--config", str(config)]) == 0
    frame, _ = load_results(out)
    liar = frame[frame.method == "test-liar"]
    assert set(liar.claimed_status) == {"optimal"} and set(liar.status) == {"inaccurate"}
    assert liar.message.str.contains("independent check").all()
    assert set(frame[frame.method == "qp-clarabel"].status) == {"optimal"}


def test_interrupt_then_kill_then_resume_equals_uninterrupted(
    config_file: Path, baseline: tuple[pd.DataFrame, dict], tmp_path: Path
) -> None:
    out = tmp_path / "killed"
    common = ["--config", str(config_file), "--out", str(out), "--quiet"]
    # Ctrl-C mid-sweep: a clean stop, a consistent store, a hint to resume. test-slow is held on the
    # second case's problem (an event, not a sleep: under load a run once finished between the poll
    # that saw 5 cells and the signal), so the signal lands mid-sweep: 14 cells come before it
    gate = tmp_path / "gate"
    gate.write_text("paper-example-2\n")
    first = _subprocess(common, gate=gate)
    _wait_for_cells(first, out, 5)
    first.send_signal(signal.SIGINT)
    _, err = first.communicate(timeout=600)
    assert first.returncode == 130, err
    assert "--resume" in err
    after_interrupt = _done(out)
    # SIGKILL mid-sweep of the resumed run, held on the third case (10 cells after the first hold)
    gate.write_text("pinch-\n")
    second = _subprocess([*common, "--resume"], gate=gate)
    _wait_for_cells(second, out, after_interrupt + 5)
    os.kill(second.pid, signal.SIGKILL)
    second.wait(timeout=600)
    gate.unlink()  # releases the killed run's orphaned worker too
    killed_at = _done(out)
    assert after_interrupt < killed_at < len(baseline[0].task_key.unique()), "the kill must land mid-sweep"
    # finish
    third = _subprocess([*common, "--resume"])
    _, err = third.communicate(timeout=600)
    assert third.returncode == 0, err
    frame, manifest = load_results(out)
    assert not frame.duplicated(KEY).any()
    pd.testing.assert_frame_equal(_non_timing(frame), _non_timing(baseline[0]))
    assert len(manifest["resumed"]) == 2
    with sqlite3.connect(out / "results.sqlite") as db:
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def test_a_finished_run_is_not_overwritten_without_asking(
    config_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "small"
    args = [
        "run",
        "--methods",
        "qp-clarabel",
        "--families",
        "pinch",
        "--faces",
        "4",
        "--pyramids",
        "outer",
        "--repeats",
        "1",
        "--problems-per-cell",
        "1",
        "--out",
        str(out),
        "--quiet",
    ]
    assert main(args) == 0
    assert main(args) == 2
    assert "--resume" in capsys.readouterr().err
    assert main([*args, "--resume"]) == 0  # nothing left to do
    frame, _ = load_results(out)
    assert len(frame) == 1


def test_second_run_on_the_same_store_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "locked"
    lock = RunLock(out).acquire()  # as a running sweep holds it
    try:
        code = main(["run", "--methods", "qp-clarabel", "--families", "pinch", "--faces", "4", "--out", str(out)])
    finally:
        lock.release()
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and "another graspbench run" in err


def test_faulty_methods_are_recorded_and_the_sweep_completes(tmp_path: Path) -> None:
    config = tmp_path / "faulty.toml"
    # qp-clarabel's limit must not depend on the machine's load (its solve takes milliseconds, a
    # first call in a loaded worker many times that); the hanging methods take any limit
    config.write_text(
        'methods = ["test-raise", "test-segfault", "test-hang", "test-hang-c", "test-hog", "qp-clarabel"]\n'
        'families = ["pinch"]\nfaces = [4]\nproblems_per_cell = 1\nrepeats = 1\ntime_limit = 3.0\n'
        'kill_grace_s = 2.0\nmemory_limit_mb = 3072\njobs = 2\nplugins = ["tests.plugins.faulty"]\n'
    )
    out = tmp_path / "faulty"
    proc = _subprocess(["--config", str(config), "--out", str(out), "--quiet"])
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    frame, _ = load_results(out)
    by_method = frame.set_index("method")
    assert by_method.loc["test-raise", "status"] == "error"
    assert "deliberate failure" in by_method.loc["test-raise", "message"]
    assert by_method.loc["test-segfault", "status"] == "crashed"
    assert "SIGSEGV" in by_method.loc["test-segfault", "message"]
    assert by_method.loc["test-hang", "status"] == "time_limit"
    assert by_method.loc["test-hang-c", "status"] == "time_limit"
    assert "killed" in by_method.loc["test-hang-c", "message"]
    assert by_method.loc["test-hog", "status"] in ("error", "crashed")
    assert "MemoryError" in by_method.loc["test-hog", "message"]
    assert by_method.loc["qp-clarabel", "status"] == "optimal"


def test_jobs_and_dask_give_the_same_rows(
    config_file: Path, baseline: tuple[pd.DataFrame, dict], tmp_path: Path
) -> None:
    from distributed import LocalCluster

    parallel = tmp_path / "jobs2"
    assert main(["run", "--config", str(config_file), "--jobs", "2", "--out", str(parallel), "--quiet"]) == 0
    frame, manifest = load_results(parallel)
    pd.testing.assert_frame_equal(_non_timing(frame), _non_timing(baseline[0]))
    assert manifest["parallel_timing"] is True and set(frame.worker_jobs) == {2}
    reload_plugins()
    worker._state.update(initialized=False, prepared={})
    with LocalCluster(n_workers=1, processes=False, threads_per_worker=1, dashboard_address=None) as cluster:
        on_dask = tmp_path / "dask"
        code = main(
            ["run", "--config", str(config_file), "--dask", cluster.scheduler_address, "--out", str(on_dask), "--quiet"]
        )
    assert code == 0
    frame, manifest = load_results(on_dask)
    pd.testing.assert_frame_equal(_non_timing(frame), _non_timing(baseline[0]))
    assert manifest["dask"]


def test_export_has_the_contract_columns(baseline: tuple[pd.DataFrame, dict], tmp_path: Path) -> None:
    run_dir = tmp_path / "export"
    assert (
        main(
            [
                "run",
                "--methods",
                "qp-clarabel,socp-clarabel",
                "--families",
                "paper,trajectory",
                "--n",
                "3",
                "--faces",
                "4",
                "--pyramids",
                "outer",
                "--problems-per-cell",
                "1",
                "--repeats",
                "1",
                "--out",
                str(run_dir),
                "--quiet",
            ]
        )
        == 0
    )
    csv = tmp_path / "cells.csv"
    assert main(["export", str(run_dir), "--format", "csv", "--out", str(csv)]) == 0
    table = pd.read_csv(csv)
    assert list(table.columns[: len(CONTRACT)]) == CONTRACT
    assert main(["export", str(run_dir), "--format", "parquet"]) == 0
    parquet = pd.read_parquet(run_dir / "results.parquet")
    assert list(parquet.columns[: len(CONTRACT)]) == CONTRACT
    steps = load_config()["family_params"].get("trajectory", {}).get("steps", 20)  # the default config's
    assert len(parquet) == len(table) == 2 * (2 + steps)
    assert parquet.trajectory_step.isna().sum() == 4 and parquet.warm.dtype == bool
    assert main(["export", str(tmp_path / "missing"), "--format", "csv"]) == 2


def test_bad_sweep_input_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for args in (["--families", "nope"], ["--faces", "4,x"], ["--methods", "no-such-*"], ["--config", "missing.toml"]):
        assert main(["run", *args, "--out", str(tmp_path / "bad"), "--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("graspbench: error:") and len(err.splitlines()) == 1


class _Counting(Method):
    """Counts solves and prepares; records whether the garbage collector was on while solving."""

    name = "test-counting"
    description = "counts its calls"
    family = "test"
    cone = Cone.PYRAMID
    solves = 0
    prepares = 0
    gc_seen: ClassVar[list[bool]] = []

    def prepare(self, options):
        type(self).prepares += 1

    def solve(self, formulation, options, warm_start=None):
        type(self).solves += 1
        type(self).gc_seen.append(gc.isenabled())
        return MethodResult(Status.ITERATION_LIMIT, formulation.particular, 0, "")


def test_timing_protocol_warm_up_repeats_and_gc() -> None:
    formulation = build_formulation(paper_example(1), 4, "outer")
    _Counting.solves, _Counting.gc_seen = 0, []
    timed = timed_solves(_Counting(), formulation, {}, repeats=4, time_limit=5.0)
    assert _Counting.solves == 1 + 4 and len(timed.times_ns) == 4  # the warm-up is not counted
    assert not any(_Counting.gc_seen) and gc.isenabled()  # off while solving, restored after
    summary = timed.summary()
    assert summary["solve_time_min_s"] <= summary["solve_time_median_s"] <= summary["solve_time_p90_s"]


def test_prepare_runs_once_per_worker_and_options() -> None:
    register(_Counting)
    config = validate_config(
        {
            "methods": ["test-counting"],
            "families": ["pinch", "paper"],
            "faces": [4, 8],
            "problems_per_cell": 1,
            "repeats": 1,
        }
    )
    cases = expand_cases(config)
    tasks = cell_tasks(config, cases, ["test-counting"])
    _Counting.prepares = 0
    worker._state.update(initialized=True, prepared={})
    for task in tasks:
        worker.execute_task(task.with_refs({}))
    assert len(tasks) == 3 * 2 and _Counting.prepares == 1


def test_independent_check_tolerance() -> None:
    """The check's tolerance is relative to the forces in play (the wrench, the answer, the reference);
    an infeasibility claim is refuted by a certified optimum."""
    from graspbench.methods import get_method
    from graspbench.runners.checking import ProblemCopy, Reference, tolerance, verify

    problem = paper_example(1)
    formulation = build_formulation(problem, 8, "outer")
    copy = ProblemCopy.of(problem, 8, "outer")
    qp = get_method("qp-clarabel")
    best = qp().solve(formulation, qp.resolve_options({"accuracy": "high"})).forces
    ref = Reference("optimal", float(__import__("numpy").linalg.norm(best)))
    tol = tolerance("mid")
    assert verify(copy, "optimal", best, "pyramid", "l2", tol, ref).status == "optimal"
    assert verify(copy, "infeasible", best, "pyramid", "l2", tol, ref).status == "refuted"
    assert verify(copy, "infeasible", None, "pyramid", "l2", tol, None).status == "infeasible"
    assert verify(copy, "optimal", None, "pyramid", "l2", tol, ref).status == "inaccurate"
    assert verify(copy, "optimal", best * 1.001, "pyramid", "l2", tol, ref).status == "inaccurate"  # off balance
    verdict = verify(copy, "optimal", formulation.particular, "pyramid", "l2", tol, ref)
    assert verdict.status == "inaccurate" and "pyramid violation" in verdict.note
    # large internal forces do not widen the tolerance: a squeeze with the same violation is refused
    squeeze = best + 1e4 * formulation.null_space.basis[:, 0]
    assert verify(copy, "optimal", squeeze, "pyramid", "sum_normal", tol, ref).status == "inaccurate"
    # no trustworthy reference: only an answer the runner's own dual bound certifies is optimal
    inner = qp().solve(build_formulation(problem, 8, "inner"), qp.resolve_options({"accuracy": "high"})).forces
    for untrusted in (None, Reference("error", None), Reference("optimal", float("nan"))):
        assert verify(copy, "optimal", best, "pyramid", "l2", tol, untrusted).status == "optimal"
        assert verify(copy, "optimal", inner, "pyramid", "l2", tol, untrusted).status == "unverified"


def test_option_lists_are_grids_of_settings() -> None:
    """benchopt style: a list of option values gives one setting per value (their product)."""
    config = validate_config(
        {
            "methods": ["paper-dual"],
            "families": ["paper"],
            "faces": [4],
            "pyramids": ["outer"],
            "options": {"paper-dual": {"eps": [1e-4, 1e-8], "alpha": [0.5, 0.7], "backend": "numpy"}},
        }
    )
    tasks = cell_tasks(config, expand_cases(config), ["paper-dual"])
    settings = {(json.loads(t.options)["eps"], json.loads(t.options)["alpha"]) for t in tasks}
    assert settings == {(1e-4, 0.5), (1e-4, 0.7), (1e-8, 0.5), (1e-8, 0.7)}
    assert len({t.key for t in tasks}) == len(tasks)  # each setting is its own cell


def test_bad_run_input_leaves_no_run_folder(tmp_path, capsys) -> None:
    from graspbench.runners.cli import main

    for flags in (["--faces", "2"], ["--methods", "nope"], ["--methods", "paper-dual", "--n", "0"]):
        out = tmp_path / "run"
        assert main(["run", "--out", str(out), "--quiet", *flags]) == 2
        assert not out.exists()
        assert len(capsys.readouterr().err.strip().splitlines()) == 1
