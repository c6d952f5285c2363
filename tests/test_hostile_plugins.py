"""A plugin never stops a sweep and never makes a false claim: every promise a return value can
break (tests/plugins/hostile.py) is recorded as not optimal, honest cells are exactly what they are
without the hostile ones, and ``solve`` / ``check-method`` judge, isolate and time-limit the same way."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from graspbench.methods.registry import reload_plugins
from graspbench.problems import save_problem
from graspbench.problems.paper import paper_example
from graspbench.runners import worker
from graspbench.runners.cli import main
from graspbench.runners.store import load_results

from tests.grasps import cell_rows_of
from tests.plugins.hostile import RETURN_VALUE_BREAKERS

pytestmark = pytest.mark.slow  # sweeps of hostile plugins

ROOT = Path(__file__).resolve().parent.parent
HONEST = ["test-liar", "qp-clarabel", "socp-clarabel"]
POISONERS = ["test-prepare-poisoner", "test-poisoner", "test-wrench-shrinker"]
# Dying processes cost a worker start each; they are covered by check-method below and by
# tests/test_runner.py's faulty sweep.
IN_SWEEP = [name for name in RETURN_VALUE_BREAKERS if name not in ("test-os-exit",)]
NON_TIMING = ["problem_id", "method", "options", "faces", "pyramid", "status", "claimed_status", "objective",
              "iterations", "pyramid_gap", "cone_gap", "message", "expected_status", "status_correct"]  # fmt: skip
SWEEP = """
families = ["paper", "pinch"]
faces = [4, 8]
pyramids = ["outer", "inner"]
problems_per_cell = 1
repeats = 1
time_limit = 5.0
jobs = 1
plugins = ["tests.plugins.faulty", "tests.plugins.hostile"]
"""


@pytest.fixture(autouse=True)
def _clean_registry():
    yield
    reload_plugins()
    worker._state.update(initialized=False, prepared={})


def _sweep(tmp_path: Path, name: str, methods: list[str]) -> pd.DataFrame:
    config = tmp_path / f"{name}.toml"
    config.write_text(SWEEP + f"methods = {json.dumps(methods)}\n")
    proc = subprocess.run(
        [sys.executable, "-m", "graspbench.runners.cli", "run", "--config", str(config),
         "--out", str(tmp_path / name), "--quiet"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    frame, _ = load_results(tmp_path / name)
    return frame


def test_a_sweep_with_hostile_plugins_completes_and_honest_cells_are_intact(tmp_path: Path) -> None:
    # Poisoners first: the liar and the honest methods run after them in the same worker.
    hostile = _sweep(tmp_path, "hostile", [*POISONERS, *IN_SWEEP, *HONEST])
    clean = _sweep(tmp_path, "clean", HONEST)
    per_method = hostile.groupby("method").size()
    assert set(per_method.index) == set(IN_SWEEP) | set(POISONERS) | set(HONEST)
    # every method has every cell: each pyramid method one per (problem, m, pyramid), the exact cone
    # one per problem (m does not apply to it)
    pyramid_cells = hostile[hostile.cone != "exact"].groupby("method").size()
    assert pyramid_cells.nunique() == 1
    exact_cells = hostile[hostile.cone == "exact"].groupby("method").size()
    assert (exact_cells * 4 == pyramid_cells.iloc[0]).all()  # faces [4, 8] x pyramids [outer, inner]
    bad = hostile[hostile.method.isin(IN_SWEEP)]
    assert not (bad.status == "optimal").any(), bad[bad.status == "optimal"][["method", "message"]]
    assert set(bad.status) <= {"error", "inaccurate", "iteration_limit"}, set(bad.status)
    honest_but_wrong = {"test-control-text", "test-huge-forces", "test-prepare-poisoner", "test-huge-message"}
    broken = bad[bad.method.isin(set(IN_SWEEP) - honest_but_wrong)]
    assert (broken.status == "error").all(), broken[broken.status != "error"][["method", "status", "message"]]
    assert broken.message.str.contains("broken result|changed its inputs|SystemExit").all()
    assert hostile.message.dropna().map(str.isprintable).all()  # control characters escaped
    assert hostile.message.dropna().str.len().max() < 30_000  # a 5 MB message is cut
    assert hostile.iterations.dropna().between(0, 2**63 - 1).all()
    mutated = hostile[hostile.method.isin(["test-poisoner", "test-wrench-shrinker", "test-options-mutator"])]
    assert (mutated.status == "error").all() and mutated.message.str.contains("changed its inputs").all()
    # the liar stays caught after the poisoning, and every honest cell is what it is without hostiles
    honest = hostile[hostile.method.isin(HONEST)][NON_TIMING].sort_values(NON_TIMING[:5]).reset_index(drop=True)
    expected = clean[NON_TIMING].sort_values(NON_TIMING[:5]).reset_index(drop=True)
    pd.testing.assert_frame_equal(honest, expected)
    assert set(honest[honest.method == "test-liar"].status) == {"inaccurate"}
    assert set(honest[honest.method == "qp-clarabel"].status) == {"optimal"}
    # plugin text reaches the report escaped: no control character in any file it writes
    report = tmp_path / "report"
    assert main(["report", str(tmp_path / "hostile"), "--out", str(report)]) == 0
    written = [p for p in report.rglob("*") if p.suffix in (".md", ".html", ".csv")]
    assert written
    for path in written:
        text = path.read_text(encoding="utf-8")
        raw = {ch for ch in text if (ord(ch) < 32 and ch not in "\n\t") or ord(ch) == 127}
        assert not raw, (path.name, raw)
    # a resume over the finished hostile store reads every row back without a crash
    again = subprocess.run(
        [sys.executable, "-m", "graspbench.runners.cli", "run", "--out", str(tmp_path / "hostile"), "--resume",
         "--quiet"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert again.returncode == 0, again.stderr


def test_unstorable_rows_become_errors_in_the_parent() -> None:
    from graspbench.runners.checking import storable_rows
    from graspbench.runners.store import RESULT_COLUMNS

    rows = [{"status": "optimal", "message": b"bytes", "iterations": 2**70, "objective": "1.0", "n": 3}]
    (row,) = storable_rows(rows, RESULT_COLUMNS)
    assert row["status"] == "error" or row["message"].startswith("unstorable")
    assert row["iterations"] is None and row["objective"] is None and row["n"] == 3
    assert "iterations" in row["message"] and "objective" in row["message"]
    with pytest.raises(TypeError):
        storable_rows("not rows", RESULT_COLUMNS)


def test_a_plugin_that_exits_at_import_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plugin = tmp_path / "exits.py"
    plugin.write_text("raise SystemExit(0)\n")
    config = tmp_path / "exits.toml"
    config.write_text(f'plugins = ["{plugin}"]\nmethods = ["qp-clarabel"]\nfamilies = ["pinch"]\n')
    out = tmp_path / "run"
    assert main(["run", "--config", str(config), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "SystemExit" in err
    assert not out.exists()


@pytest.mark.parametrize(
    ("body", "needle", "probe_s"),
    [
        # the probe's own deadline (60 s): a child that imports graspbench on a loaded machine
        # must not be mistaken for a hang (a 0.5 s one failed these two under load)
        ("import os\nos._exit(3)\n", "ended the process (exit status 3)", None),
        ("import os, signal\nos.kill(os.getpid(), signal.SIGKILL)\n", "ended the process", None),
        # never finishes: any deadline gives the same answer, so a short one keeps the test short
        ("import time\ntime.sleep(3600)\n", "did not finish within 0.5 s", 0.5),
    ],
    ids=["os-exit", "killed", "hangs"],
)
def test_a_plugin_whose_import_ends_the_process_or_hangs_is_one_line(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    body: str,
    needle: str,
    probe_s: float | None,
) -> None:
    from graspbench.runners import sweep

    if probe_s is not None:
        monkeypatch.setattr(sweep, "PLUGIN_PROBE_TIMEOUT_S", probe_s)
    plugin = tmp_path / "dies.py"
    plugin.write_text(body)
    config = tmp_path / "dies.toml"
    config.write_text(f'plugins = ["{plugin}"]\nmethods = ["qp-clarabel"]\nfamilies = ["pinch"]\n')
    out = tmp_path / "run"
    assert main(["run", "--config", str(config), "--out", str(out), "--quiet"]) == 2  # this process lives on
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err and "dies.py" in err
    assert not out.exists()


def test_a_method_name_with_control_characters_is_refused(tmp_path: Path, capsys) -> None:
    plugin = tmp_path / "badname.py"
    plugin.write_text(
        "from graspbench.methods import Cone, Method\n"
        "class Bad(Method):\n    name = 'bad\\x1b[31m'\n    description = 'x'\n    family = 'x'\n"
        "    cone = Cone.PYRAMID\n"
    )
    config = tmp_path / "badname.toml"
    config.write_text(f'plugins = ["{plugin}"]\nfamilies = ["pinch"]\n')
    assert main(["run", "--config", str(config), "--out", str(tmp_path / "run"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "printable" in err and "\x1b" not in err


# --- solve and check-method: the same check, in a worker, under a time limit -------------------------


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """The CLI in a fresh process that knows the test plugins (as an installed plugin would be)."""
    code = (
        "import sys; from graspbench.runners.sweep import load_plugins; "
        "load_plugins(['tests.plugins.faulty', 'tests.plugins.hostile']); "
        "from graspbench.runners.cli import main; sys.exit(main(sys.argv[1:]))"
    )
    return subprocess.run(
        [sys.executable, "-c", code, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


def _in_process(capsys: pytest.CaptureFixture[str], *args: str) -> subprocess.CompletedProcess:
    """The CLI in this process with the test plugins registered (its workers are forked from it)."""
    from graspbench.runners.sweep import load_plugins

    load_plugins(["tests.plugins.faulty", "tests.plugins.hostile"])
    capsys.readouterr()
    code = main(list(args))
    captured = capsys.readouterr()
    return subprocess.CompletedProcess(args, code, captured.out, captured.err)


@pytest.fixture(scope="module")
def example(tmp_path_factory: pytest.TempPathFactory) -> str:
    path = tmp_path_factory.mktemp("ex") / "example.json"
    save_problem(paper_example(1), path)
    return str(path)


def test_solve_json_is_json_only_at_the_file_descriptor_level(example: str) -> None:
    proc = _cli("solve", example, example, "--method", "test-chatter", "--json")
    assert proc.returncode == 0, proc.stderr
    records = [json.loads(line) for line in proc.stdout.splitlines()]  # nothing else on fd 1
    assert len(records) == 2 and all(r["status"] == "optimal" for r in records)
    assert "Polishing not needed" in proc.stderr and "chatter on fd 1" in proc.stderr


@pytest.mark.parametrize(
    ("method", "status"),
    [
        ("test-nan-forces", "error"),
        ("test-complex-forces", "error"),
        ("test-matrix-forces", "error"),
        ("test-object-forces", "error"),
        ("test-huge-iterations", "error"),
        ("test-bytes-message", "error"),
        ("test-returns-dict", "error"),
        ("test-poisoner", "error"),
        ("test-wrench-shrinker", "error"),
        ("test-huge-forces", "inaccurate"),
        ("test-liar", "inaccurate"),
        ("test-segfault", "crashed"),
        ("test-exit", "error"),
        ("test-os-exit", "crashed"),
    ],
)
def test_solve_prints_the_checked_status(capsys, example: str, method: str, status: str) -> None:
    proc = _in_process(capsys, "solve", example, "--method", method, "--json", "--time-limit", "5")
    assert "Traceback" not in proc.stderr
    (line,) = proc.stdout.splitlines()
    record = json.loads(line)
    assert record["status"] == status, record
    assert proc.returncode == (1 if status in ("error", "crashed") else 0)


@pytest.mark.parametrize("method", ["test-hang", "test-hang-c"])
def test_solve_stops_a_hanging_method_at_its_time_limit(capsys, example: str, method: str) -> None:
    proc = _in_process(capsys, "solve", example, "--method", method, "--json", "--time-limit", "0.5")
    (line,) = proc.stdout.splitlines()
    assert json.loads(line)["status"] == "time_limit"


@pytest.mark.parametrize(
    ("method", "failing"),
    [
        ("test-os-exit", "the method's process died"),
        ("test-segfault", "SIGSEGV"),
        ("test-nan-forces", "not finite"),
        ("test-poisoner", "changed"),
        ("test-wrench-shrinker", "changed"),
        ("test-liar", "independent check"),
    ],
)
def test_check_method_fails_what_the_runner_would_not_accept(capsys, method: str, failing: str) -> None:
    proc = _in_process(capsys, "check-method", method, "--time-limit", "5")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    assert failing in proc.stdout
    assert "0 passed" in proc.stdout or "FAIL" in proc.stdout


def test_check_method_survives_a_hang(capsys) -> None:
    proc = _in_process(capsys, "check-method", "test-hang-c", "--time-limit", "0.3")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "time_limit" in proc.stdout


def test_under_dask_a_hanging_method_costs_only_its_own_cells(tmp_path: Path) -> None:
    """Each cell's deadline is kept where the cell runs: honest cells on the same Dask worker as a
    method hung in C code keep their results."""
    from distributed import LocalCluster

    config = tmp_path / "dask.toml"
    # a limit qp-clarabel meets on a loaded machine too; the hanging method takes any limit
    config.write_text(
        'methods = ["test-hang-c", "qp-clarabel"]\nfamilies = ["paper"]\nfaces = [4]\nproblems_per_cell = 1\n'
        'repeats = 1\ntime_limit = 3.0\nkill_grace_s = 2.0\nplugins = ["tests.plugins.faulty"]\n'
    )
    with LocalCluster(n_workers=1, processes=False, threads_per_worker=1, dashboard_address=None) as cluster:
        out = tmp_path / "dask"
        code = main(["run", "--config", str(config), "--dask", cluster.scheduler_address, "--out", str(out), "--quiet"])
    assert code == 0
    frame, _ = load_results(out)
    assert set(frame[frame.method == "test-hang-c"].status) == {"time_limit"}
    assert set(frame[frame.method == "qp-clarabel"].status) == {"optimal"}
    assert len(frame) == 2 * 2


def test_a_demoted_claim_still_warm_starts_the_next_step_a_broken_one_does_not() -> None:
    """Along a trajectory the method gets back what it claimed optimal (as a controller would),
    whatever the check made of it; never the state of a result that broke its contract."""
    from graspbench.methods import Cone, Method, MethodResult, Status, register
    from graspbench.runners.sweep import cell_tasks, expand_cases, validate_config

    class WarmLiar(Method):
        name = "test-warm-liar"
        description = "claims f_p optimal and says whether it was warm-started"
        family = "test"
        cone = Cone.PYRAMID
        supports_warm_start = True
        broken = False

        def solve(self, formulation, options, warm_start=None):
            message = f"warm={warm_start is not None}"
            return MethodResult(Status.OPTIMAL, formulation.particular, 2**70 if self.broken else 1, message, "state")

    register(WarmLiar)
    config = validate_config(
        {"methods": ["test-warm-liar"], "families": ["trajectory"], "faces": [4], "n": [3], "problems_per_cell": 1,
         "repeats": 1, "family_params": {"trajectory": {"steps": 3}}}
    )  # fmt: skip
    (task,) = cell_tasks(config, expand_cases(config), ["test-warm-liar"])
    worker._state.update(initialized=True, prepared={})
    rows = cell_rows_of(task.with_refs({}))
    assert [row["status"] for row in rows] == ["inaccurate"] * 3
    assert [row["message"].split(";")[0] for row in rows] == ["warm=False", "warm=True", "warm=True"]
    WarmLiar.broken = True
    worker._state.update(prepared={})
    rows = cell_rows_of(task.with_refs({}))
    assert [row["status"] for row in rows] == ["error"] * 3


def test_check_method_command_passes_an_honest_method_in_its_worker(capsys) -> None:
    proc = _in_process(capsys, "check-method", "qp-clarabel", "--time-limit", "30")
    assert proc.returncode == 0, proc.stdout
    assert "7 passed, 0 failed" in proc.stdout
