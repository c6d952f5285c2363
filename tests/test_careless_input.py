"""Careless input: every mistake on the command line or in a sweep file is one line, exit status 2,
and leaves no half-made run folder; harmless repetition (a grid value given twice) is one cell."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from graspbench.methods.registry import reload_plugins
from graspbench.problems import save_problem
from graspbench.problems.paper import paper_example
from graspbench.runners import worker
from graspbench.runners.cli import main
from graspbench.runners.engine import available_cores
from graspbench.runners.store import load_results, read_manifest
from graspbench.runners.sweep import INTEGER_BOUNDS, MAX_CONTACTS, ConfigError, apply_overrides, load_config
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parent.parent
ONE_CELL = ["--methods", "qp-clarabel", "--families", "pinch", "--faces", "4", "--repeats", "1", "--quiet"]


@pytest.fixture(autouse=True)
def _clean_registry():
    yield
    reload_plugins()
    worker._state.update(initialized=False, prepared={})


def _one_line(capsys: pytest.CaptureFixture[str]) -> str:
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert err.startswith("graspbench: error:") and len(err.splitlines()) == 1, captured.err
    assert captured.out == ""
    return err


def _refused(capsys, tmp_path: Path, *args: str, needle: str = "") -> None:
    out = tmp_path / "run"
    assert main(["run", *args, "--out", str(out)]) == 2
    err = _one_line(capsys)
    assert needle in err, err
    assert not out.exists()


@pytest.fixture(scope="module")
def example(tmp_path_factory: pytest.TempPathFactory) -> str:
    path = tmp_path_factory.mktemp("ex") / "example.json"
    save_problem(paper_example(1), path)
    return str(path)


# --- run settings ------------------------------------------------------------------------------------


def test_more_jobs_than_cores_is_refused(tmp_path, capsys) -> None:
    _refused(capsys, tmp_path, *ONE_CELL, "--jobs", str(available_cores() + 1), needle="cores")
    _refused(capsys, tmp_path, *ONE_CELL, "--jobs", "1000", needle="cores")


@pytest.mark.parametrize("value", ["inf", "-inf", "nan", "0", "-1", "1e400", "1e7"])
def test_time_limits_that_are_no_limit_are_refused(tmp_path, capsys, value) -> None:
    _refused(capsys, tmp_path, *ONE_CELL, f"--time-limit={value}", needle="time_limit")


@pytest.mark.parametrize(
    ("flag", "value"),
    [("--seed", "99999999999999999999"), ("--repeats", "10" * 10), ("--problems-per-cell", "10" * 10),
     ("--n", "100000"), ("--mu", "inf"), ("--mu", "nan"), ("--faces", "4," + "9" * 20)],
)  # fmt: skip
def test_absurd_integers_and_numbers_are_refused(tmp_path, capsys, flag, value) -> None:
    _refused(capsys, tmp_path, *ONE_CELL, flag, value)


@pytest.mark.parametrize(
    "table",
    [
        "[family_params.trajectory]\nsteps = 0\n",
        "[family_params.trajectory]\nsteps = 2.5\n",
        "[family_params.trajectory]\nsteps = 10000000\n",
        "[family_params.sphere]\nscale = inf\n",
        "[family_params.sphere]\nscale = nan\n",
        "[family_params.sphere]\nradius = -1\n",
        "[family_params.sphere]\nradius = 0\n",
        "[family_params.cylinder]\nheight = 1e300\n",
        "[options.qp-clarabel]\nmax_iter = 99999999999999999999\n",
        "[options.qp-clarabel]\nmax_iter = [1, 99999999999999999999]\n",
    ],
)
def test_absurd_family_parameters_and_options_are_refused(tmp_path, capsys, table) -> None:
    config = tmp_path / "sweep.toml"
    config.write_text('methods = ["qp-clarabel"]\nfamilies = ["pinch"]\n' + table)
    _refused(capsys, tmp_path, "--config", str(config), "--quiet")


def test_a_20_digit_option_is_refused_by_solve(example, capsys) -> None:
    assert main(["solve", example, "--method", "qp-clarabel", "--option", "max_iter=99999999999999999999"]) == 2
    assert "64 bits" in _one_line(capsys)


@pytest.mark.parametrize("value", ["inf", "nan", "0", "-3", "soon"])
def test_solve_and_check_method_refuse_a_time_limit_that_is_none(example, capsys, value) -> None:
    assert main(["solve", example, "--method", "qp-clarabel", "--time-limit", value]) == 2
    _one_line(capsys)
    assert main(["check-method", "qp-clarabel", "--time-limit", value]) == 2
    _one_line(capsys)


def test_duplicated_grid_values_are_one_cell(tmp_path) -> None:
    out = tmp_path / "dup"
    args = ["run", "--methods", "qp-clarabel,qp-clarabel", "--families", "pinch,pinch", "--faces", "4,4,04",
            "--pyramids", "outer,outer", "--n", "3,3", "--mu", "0.5,0.50", "--repeats", "1", "--problems-per-cell", "1",
            "--quiet"]  # fmt: skip
    assert main([*args, "--out", str(out)]) == 0
    frame, manifest = load_results(out)
    assert len(frame) == 1
    assert manifest["cells_total"] == manifest["cells_done"] == 1
    config = manifest["config"]
    assert config["faces"] == [4] and config["mu"] == [0.5] and config["families"] == ["pinch"]


def test_an_option_grid_with_a_repeated_value_is_one_setting(tmp_path) -> None:
    from graspbench.runners.sweep import cell_tasks, expand_cases, validate_config

    options = {"qp-clarabel": {"max_iter": [50, 50]}}
    config = validate_config(
        {"methods": ["qp-clarabel"], "families": ["pinch"], "faces": [4], "problems_per_cell": 1, "options": options}
    )
    tasks = cell_tasks(config, expand_cases(config), ["qp-clarabel"])
    assert len(tasks) == len({t.key for t in tasks}) == 1


# --- where a run or an export goes ---------------------------------------------------------------------


def test_run_out_onto_a_file_under_a_file_and_a_device_is_refused(tmp_path, capsys) -> None:
    target = tmp_path / "file.txt"
    target.write_text("keep me\n")
    for out in (target, target / "run", Path("/dev/null"), Path("/dev/null/run")):
        assert main(["run", *ONE_CELL, "--out", str(out)]) == 2
        _one_line(capsys)
    assert target.read_text() == "keep me\n"
    assert Path("/dev/null").is_char_device()


def test_run_out_in_a_folder_that_cannot_be_written_is_refused(tmp_path, capsys, monkeypatch) -> None:
    """As on a read-only mount (checked by hand with a read-only bind mount: the same one line)."""
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode: False if Path(path) == tmp_path else real_access(path, mode))
    assert main(["run", *ONE_CELL, "--out", str(tmp_path / "run")]) == 2
    assert "not writable" in _one_line(capsys)
    assert not (tmp_path / "run").exists()


def test_a_bad_dask_address_is_one_line_and_leaves_no_folder(tmp_path, capsys) -> None:
    _refused(capsys, tmp_path, *ONE_CELL, "--dask", "notanaddress", needle="Dask scheduler")


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "small"
    assert main(["run", *ONE_CELL, "--out", str(out)]) == 0
    return out


def test_export_onto_a_folder_is_refused(small_run, tmp_path, capsys) -> None:
    assert main(["export", str(small_run), "--out", str(tmp_path)]) == 2
    assert "folder" in _one_line(capsys)


def test_export_onto_a_full_disk_leaves_the_old_file_and_no_part(small_run, tmp_path, capsys, monkeypatch) -> None:
    from graspbench.runners import store

    target = tmp_path / "table.csv"
    assert main(["export", str(small_run), "--out", str(target)]) == 0  # an earlier export: its own to replace
    old = target.read_text()
    capsys.readouterr()

    def full_disk(frame, fmt, path):
        Path(path).write_text("half a tab")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(store, "_write_table", full_disk)
    assert main(["export", str(small_run), "--out", str(target)]) == 2
    assert "No space left" in _one_line(capsys)
    assert target.read_text() == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table.csv"]


# --- problem files -------------------------------------------------------------------------------------


def test_a_fifo_as_a_problem_file_is_refused_not_waited_on(tmp_path) -> None:
    fifo = tmp_path / "problem.json"
    os.mkfifo(fifo)
    proc = subprocess.run(
        [sys.executable, "-m", "graspbench.runners.cli", "solve", str(fifo), "--method", "qp-clarabel"],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 2 and proc.stdout == ""
    assert "not a regular file" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


# --- property tests over the command line and sweep settings --------------------------------------------

hostile_text = st.one_of(
    st.sampled_from(["inf", "-inf", "nan", "0", "-1", "1e400", "1e-400", "", ",", "4,,4", " ", "0x10", "1_000",
                     "99999999999999999999", "-99999999999999999999", "3.5", "1e3", "\x00", "\u00e9", "4,4,4"]),
    st.integers(-(10**25), 10**25).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(max_size=8),
)  # fmt: skip
RUN_FLAGS = ["--faces", "--n", "--mu", "--pyramids", "--families", "--seed", "--repeats", "--time-limit",
             "--problems-per-cell", "--jobs", "--accuracy"]  # fmt: skip


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(flags=st.lists(st.tuples(st.sampled_from(RUN_FLAGS), hostile_text), min_size=1, max_size=3))
def test_property_any_run_flags_are_one_line_and_no_folder(tmp_path, capsys, flags) -> None:
    """Whatever the flags (with a method that does not exist, so nothing runs): exit 2, one line,
    no traceback, no folder."""
    out = tmp_path / "never"
    args = [item for pair in flags for item in pair]
    if any(value.startswith("-") and value[1:2].isalpha() for value in args[1::2]):
        return  # a value argparse takes for a flag: not this property's subject
    capsys.readouterr()
    assert main(["run", *args, "--methods", "no-such-method", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("graspbench: error:") and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


OVERRIDES = st.fixed_dictionaries(
    {},
    optional={
        "faces": hostile_text,
        "n": hostile_text,
        "mu": hostile_text,
        "seed": st.integers(-(10**25), 10**25),
        "repeats": st.integers(-(10**25), 10**25),
        "problems_per_cell": st.integers(-(10**25), 10**25),
        "jobs": st.integers(-(10**25), 10**25),
        "time_limit": st.floats(allow_nan=True, allow_infinity=True),
    },
)


@settings(max_examples=150, deadline=None)
@given(overrides=OVERRIDES)
def test_property_sweep_settings_are_refused_or_sound(overrides) -> None:
    """Each setting is refused with a ConfigError or gives a sound sweep: finite numbers in range,
    grids without repeats."""
    try:
        config = apply_overrides(load_config("quick"), overrides)
    except ConfigError as err:
        assert "\n" not in str(err)
        return
    for key in ("faces", "n", "mu", "pyramids", "families", "methods"):
        assert len(config[key]) == len(set(config[key])) > 0
    assert all(3 <= m <= 4096 for m in config["faces"]) and all(1 <= n <= MAX_CONTACTS for n in config["n"])
    assert all(0 < v <= 1e12 for v in config["mu"])
    for key, (low, high) in INTEGER_BOUNDS.items():
        assert low <= config[key] <= high
    assert 0 < config["time_limit"] < float("inf")
    json.dumps(config, allow_nan=False)  # a manifest can hold it


def test_the_manifest_of_a_careless_run_is_never_written(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    out.mkdir()
    assert main(["run", *ONE_CELL, "--time-limit", "inf", "--out", str(out)]) == 2
    _one_line(capsys)
    assert list(out.iterdir()) == [] and read_manifest(out) == {}


@pytest.mark.slow  # a sweep
def test_a_config_files_jobs_beyond_the_cores_are_capped_with_a_note(tmp_path, capsys) -> None:
    config = tmp_path / "many.toml"
    config.write_text('methods = ["qp-clarabel"]\nfamilies = ["pinch"]\nfaces = [4]\nproblems_per_cell = 1\n'
                      "repeats = 1\njobs = 4096\n")  # fmt: skip
    out = tmp_path / "run"
    assert main(["run", "--config", str(config), "--out", str(out), "--quiet"]) == 0
    assert "capped at the" in capsys.readouterr().err
    _, manifest = load_results(out)
    assert manifest["jobs"] == available_cores()
