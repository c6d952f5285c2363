"""Faults that heal: a cell lost to the machinery (its worker killed from outside) is run again by
--resume and its row replaced; a store changed in place, an older store schema and a method whose
code changed since the run started are each caught; a sweep the harness failed entirely exits
non-zero; what a method forks dies with its worker; solve's workers have a memory limit."""

from __future__ import annotations

import os
import signal
import sqlite3
import struct
import subprocess
import time
from pathlib import Path

import pytest
from graspbench.methods import Cone, Method, MethodResult, Status, register
from graspbench.methods.registry import reload_plugins
from graspbench.runners import engine as run_mod  # the sweep's orchestration
from graspbench.runners import worker
from graspbench.runners.cli import main
from graspbench.runners.store import DB_NAME, Store, load_results

pytestmark = pytest.mark.slow  # sweeps killed and resumed

PLUGIN = '''
import os, signal
from pathlib import Path
from graspbench.methods.adapters.clarabel_solver import QpClarabel

MARK = Path(__file__).with_suffix(".kill")


class KilledOnce(QpClarabel):
    name = "test-killed-once"
    description = "its worker is killed (SIGKILL, as by the OOM killer) while the mark file exists"

    def build_qp(self, data, options):
        if MARK.exists():
            MARK.unlink()
            os.kill(os.getpid(), signal.SIGKILL)
        return super().build_qp(data, options)
'''


@pytest.fixture(autouse=True)
def _clean_registry():
    yield
    reload_plugins()
    worker._state.update(initialized=False, prepared={})


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("graspbench: error:") and len(err.splitlines()) == 1, err
    return err


def _sweep(tmp_path: Path, method: str = "test-killed-once") -> tuple[Path, Path]:
    plugin = tmp_path / "killed_plugin.py"
    plugin.write_text(PLUGIN)
    config = tmp_path / "sweep.toml"
    config.write_text(
        f'methods = ["{method}"]\nfamilies = ["paper"]\nfaces = [4]\npyramids = ["outer"]\nrepeats = 1\n'
        f'time_limit = 5.0\njobs = 1\nplugins = ["{plugin}"]\n'
    )
    return plugin, config


def test_a_cell_whose_worker_was_killed_is_run_again_on_resume(tmp_path) -> None:
    plugin, config = _sweep(tmp_path)
    plugin.with_suffix(".kill").touch()
    out = tmp_path / "run"
    assert main(["run", "--config", str(config), "--out", str(out), "--quiet"]) == 0
    first, _ = load_results(out)
    assert sorted(first["status"]) == ["crashed", "optimal"]
    assert "--resume runs the cell again" in first.loc[first["status"] == "crashed", "message"].iloc[0]
    assert main(["run", "--out", str(out), "--resume", "--quiet"]) == 0
    healed, _ = load_results(out)
    assert len(healed) == 2 and set(healed["status"]) == {"optimal"}


def test_a_method_whose_code_changed_is_not_resumed(tmp_path, capsys) -> None:
    plugin, config = _sweep(tmp_path)
    out = tmp_path / "run"
    assert main(["run", "--config", str(config), "--out", str(out), "--quiet"]) == 0
    with sqlite3.connect(out / DB_NAME) as db:
        db.execute("DELETE FROM tasks_done")  # as if interrupted before its cells
    plugin.write_text(PLUGIN + "\n# a new version\n")
    reload_plugins()
    capsys.readouterr()
    assert main(["run", "--out", str(out), "--resume", "--quiet"]) == 2
    assert "code of method 'test-killed-once' changed" in _one_line_error(capsys)


def test_a_sweep_the_harness_failed_entirely_exits_non_zero(tmp_path, monkeypatch, capsys) -> None:
    class LostPool:
        def __init__(self, jobs, config):
            pass

        def run(self, tasks, on_result):
            for task in tasks:
                on_result(task, {"fault": (Status.CRASHED, "the worker was killed (SIGKILL)"), "retry": True})

        def close(self):
            pass

        def terminate(self):
            pass

    monkeypatch.setattr(run_mod, "LocalPool", LostPool)
    out = tmp_path / "run"
    argv = ["run", "--methods", "qp-clarabel", "--families", "paper", "--faces", "4", "--pyramids", "outer"]
    assert main([*argv, "--out", str(out), "--quiet"]) not in (0, 2)
    assert "every cell failed for the harness's own reason" in capsys.readouterr().err


def _damaged_value(run: Path) -> None:
    """Change one stored objective in place in the file (as a bad disk page would): SQLite's own
    check sees a well-formed page."""
    frame, _ = load_results(run)
    value = float(frame["objective"].dropna().iloc[0])
    data = (run / DB_NAME).read_bytes()
    packed = struct.pack(">d", value)
    assert packed in data
    (run / DB_NAME).write_bytes(data.replace(packed, struct.pack(">d", value * 1.25), 1))


def test_a_store_changed_in_place_is_refused_by_export_report_and_resume(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    argv = ["run", "--methods", "qp-clarabel", "--families", "paper", "--faces", "4", "--pyramids", "outer"]
    assert main([*argv, "--repeats", "1", "--out", str(out), "--quiet"]) == 0
    _damaged_value(out)
    capsys.readouterr()
    assert main(["export", str(out), "--out", str(tmp_path / "t.csv")]) == 2
    assert "checksum" in _one_line_error(capsys)
    assert not (tmp_path / "t.csv").exists()
    assert main(["report", str(out), "--out", str(tmp_path / "r")]) == 2
    assert "checksum" in _one_line_error(capsys)
    assert main(["run", "--out", str(out), "--resume", "--quiet"]) == 2
    assert "checksum" in _one_line_error(capsys)


def test_an_older_schema_is_read_with_the_declared_defaults(tmp_path) -> None:
    out = tmp_path / "run"
    argv = ["run", "--methods", "qp-clarabel", "--families", "paper", "--faces", "4", "--pyramids", "outer"]
    assert main([*argv, "--repeats", "1", "--out", str(out), "--quiet"]) == 0
    dropped = ("kkt_residual", "solve_mode", "cone", "duality_gap", "row_checksum")
    with sqlite3.connect(out / DB_NAME) as db:
        for column in dropped:
            db.execute(f'ALTER TABLE results DROP COLUMN "{column}"')
    frame, _ = load_results(out)
    assert len(frame) == 2
    assert frame["kkt_residual"].isna().all() and (frame["cone"] == "pyramid").all()


def test_rows_of_a_cell_lost_to_the_machinery_are_stored_unmarked(tmp_path) -> None:
    store = Store(tmp_path)
    row = {"problem_id": "p", "method": "m", "options": "{}", "faces": 4, "pyramid": "outer", "n": 3,
           "task_key": "t", "family": "f", "case": "c", "status": "crashed"}  # fmt: skip
    store.commit_task("t", [row], done=False)
    assert store.done_tasks() == set() and store.count_results() == 1
    store.commit_task("t", [{**row, "status": "optimal"}])
    assert store.done_tasks() == {"t"} and store.count_results() == 1
    store.close()


def test_a_stopped_worker_is_told_from_a_running_one() -> None:
    from graspbench.runners import processes

    child = subprocess.Popen(["sleep", "600"])
    try:
        assert not processes.is_stopped(child.pid)
        os.kill(child.pid, signal.SIGSTOP)
        deadline = time.monotonic() + 60
        while not processes.is_stopped(child.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert processes.is_stopped(child.pid)
    finally:
        child.kill()
        child.wait()


# --- what a method forks, and memory, in solve's worker ------------------------------------------


class _Probe(Method):
    family = "test-probe"
    cone = Cone.PYRAMID
    options: dict = {}
    pid_file: Path | None = None


class Forks(_Probe):
    name = "test-forks"
    description = "leaves a child process behind"

    def solve(self, formulation, options, warm_start=None):
        child = subprocess.Popen(["sleep", "600"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        Path(os.environ["GRASPBENCH_TEST_PID_FILE"]).write_text(str(child.pid))
        return MethodResult.failure(Status.ERROR, "left a child")


class Limits(_Probe):
    name = "test-limits"
    description = "reports its address-space limit"

    def solve(self, formulation, options, warm_start=None):
        import resource

        return MethodResult.failure(Status.ERROR, f"rlimit-as {resource.getrlimit(resource.RLIMIT_AS)[0]}")


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as handle:
            return handle.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def test_a_child_a_method_forks_dies_with_its_worker(tmp_path, monkeypatch, capsys) -> None:
    from graspbench.problems import save_problem
    from graspbench.problems.paper import paper_example

    register(Forks)
    pid_file = tmp_path / "child.pid"
    monkeypatch.setenv("GRASPBENCH_TEST_PID_FILE", str(pid_file))
    problem = tmp_path / "p.json"
    save_problem(paper_example(1), problem)
    main(["solve", str(problem), "--method", "test-forks"])
    pid = int(pid_file.read_text())
    try:
        deadline = time.monotonic() + 60
        while _alive(pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(pid)
    finally:
        if _alive(pid):
            os.kill(pid, signal.SIGKILL)


def test_solves_worker_has_a_memory_limit(tmp_path, capsys) -> None:
    from graspbench.problems import save_problem
    from graspbench.problems.paper import paper_example

    register(Limits)
    problem = tmp_path / "p.json"
    save_problem(paper_example(1), problem)
    capsys.readouterr()
    main(["solve", str(problem), "--method", "test-limits"])
    assert f"rlimit-as {4096 * 2**20}" in capsys.readouterr().out  # a sweep's default memory_limit_mb


def test_a_resume_keeps_the_environment_the_run_started_in(tmp_path) -> None:
    import json

    out = tmp_path / "run"
    argv = ["run", "--methods", "qp-clarabel", "--families", "paper", "--faces", "4", "--pyramids", "outer"]
    assert main([*argv, "--repeats", "1", "--out", str(out), "--quiet"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["versions"] = {**manifest["versions"], "numpy": "0.0-where-it-started"}
    (out / "manifest.json").write_text(json.dumps(manifest))
    with sqlite3.connect(out / DB_NAME) as db:
        db.execute("DELETE FROM tasks_done")
    assert main(["run", "--out", str(out), "--resume", "--quiet"]) == 0
    resumed = json.loads((out / "manifest.json").read_text())
    assert resumed["versions"]["numpy"] == "0.0-where-it-started"
    assert resumed["resumed_environments"][-1]["versions"]["numpy"] != "0.0-where-it-started"


def test_cells_judged_without_lost_references_are_run_again_on_resume(tmp_path, monkeypatch) -> None:
    from graspbench.runners.tasks import RefsTask

    class RefsLost(worker.LocalPool):
        def run(self, tasks, on_result):
            tasks = list(tasks)
            if tasks and isinstance(tasks[0], RefsTask):  # the references' worker is lost
                for task in tasks:
                    on_result(task, {"fault": (Status.CRASHED, "the worker was killed (SIGKILL)"), "retry": True})
                return
            super().run(tasks, on_result)

    monkeypatch.setattr(run_mod, "LocalPool", RefsLost)
    out = tmp_path / "run"
    argv = ["run", "--methods", "qp-clarabel", "--families", "paper", "--faces", "4", "--pyramids", "outer"]
    assert main([*argv, "--repeats", "1", "--out", str(out), "--quiet"]) == 0
    first, _ = load_results(out)
    assert first["reference_pyramid_objective"].isna().all()
    monkeypatch.undo()
    assert main(["run", "--out", str(out), "--resume", "--quiet"]) == 0
    healed, _ = load_results(out)
    assert len(healed) == 2 and set(healed["status"]) == {"optimal"}
    assert healed["reference_pyramid_objective"].notna().all()


def test_a_reference_changed_in_place_is_refused_by_report_and_resume(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    argv = ["run", "--methods", "qp-clarabel", "--families", "paper", "--faces", "4", "--pyramids", "outer"]
    assert main([*argv, "--repeats", "1", "--out", str(out), "--quiet"]) == 0
    with sqlite3.connect(out / DB_NAME) as db:  # as a damaged page would leave it: well-formed, other value
        db.execute("UPDATE refs SET objective = objective * 1.25 WHERE rowid = 1")
    capsys.readouterr()
    assert main(["report", str(out), "--out", str(tmp_path / "r")]) == 2
    assert "does not match its checksum" in _one_line_error(capsys)
    with sqlite3.connect(out / DB_NAME) as db:
        db.execute("DELETE FROM tasks_done")
    assert main(["run", "--out", str(out), "--resume", "--quiet"]) == 2
    assert "does not match its checksum" in _one_line_error(capsys)
