"""Nothing lost, nothing mixed: no command writes onto a run's store or manifest, a resume
continues exactly the recorded sweep (the store holds its configuration) or is refused, and a
damaged store or odd manifest gives one line, never a traceback."""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import sqlite3
from pathlib import Path

import pandas as pd
import pytest
from graspbench.methods.registry import reload_plugins
from graspbench.runners import worker
from graspbench.runners.cli import main
from graspbench.runners.commands.run import _resolve_config
from graspbench.runners.store import DB_NAME, MANIFEST_NAME, Store, load_results
from graspbench.runners.sweep import ConfigError, row_keys, validate_config
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pytestmark = pytest.mark.slow  # sweeps, resumed and exported

SMALL = ["--methods", "qp-clarabel,socp-clarabel", "--families", "pinch,paper", "--faces", "4,8", "--repeats", "1"]
SMALL += ["--problems-per-cell", "1", "--time-limit", "5", "--quiet"]
NON_TIMING = ["problem_id", "method", "options", "faces", "pyramid", "status", "objective", "iterations", "message"]


@pytest.fixture(autouse=True)
def _clean_registry():
    yield
    reload_plugins()
    worker._state.update(initialized=False, prepared={})


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "done"
    assert main(["run", *SMALL, "--out", str(out)]) == 0
    return out


def _copy(run: Path, tmp_path: Path, name: str = "copy") -> Path:
    target = tmp_path / name
    shutil.copytree(run, target)
    return target


def _digest(run: Path) -> dict[str, str]:
    """What a run holds: the manifest's bytes and the store's content (its bytes where SQLite cannot
    read it; SQLite's own -shm index may change on any open)."""
    out = {}
    for path in sorted(run.iterdir()):
        if path.is_file() and not path.name.endswith(("-shm", "-wal")):
            out[path.name] = hashlib.sha256(path.read_bytes()).hexdigest()
    try:
        with sqlite3.connect(f"{(run / DB_NAME).resolve().as_uri()}?mode=ro", uri=True) as db:
            out[DB_NAME] = hashlib.sha256("\n".join(db.iterdump()).encode()).hexdigest()
    except sqlite3.Error:
        pass
    return out


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert err.startswith("graspbench: error:"), err
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in captured.err
    return err


def _rows(run: Path) -> pd.DataFrame:
    frame, _ = load_results(run)
    return frame[NON_TIMING].sort_values(NON_TIMING[:5]).reset_index(drop=True)


# --- no command writes onto a run's own files -------------------------------------------------------


@pytest.mark.parametrize("name", [DB_NAME, MANIFEST_NAME, ".lock", f"{DB_NAME}-wal", f"{DB_NAME}-shm"])
@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_export_never_overwrites_a_runs_own_files(finished_run, tmp_path, capsys, name, fmt) -> None:
    run = _copy(finished_run, tmp_path)
    before = _digest(run)
    assert main(["export", str(run), "--format", fmt, "--out", str(run / name)]) == 2
    assert "run's own file" in _one_line_error(capsys)
    assert _digest(run) == before


def test_export_refuses_another_runs_store_a_sqlite_file_and_a_folder(finished_run, tmp_path, capsys) -> None:
    other = _copy(finished_run, tmp_path, "other")
    before = _digest(other)
    renamed = tmp_path / "renamed.db"
    shutil.copy(other / DB_NAME, renamed)
    for target in (other / DB_NAME, renamed, tmp_path, tmp_path / "no" / "such" / "folder.csv"):
        assert main(["export", str(finished_run), "--out", str(target)]) == 2
        _one_line_error(capsys)
    assert _digest(other) == before
    assert hashlib.sha256(renamed.read_bytes()).digest() == hashlib.sha256((other / DB_NAME).read_bytes()).digest()


def test_export_through_a_symlink_onto_the_store_is_refused(finished_run, tmp_path, capsys) -> None:
    run = _copy(finished_run, tmp_path)
    link = tmp_path / "innocent.csv"
    link.symlink_to(run / DB_NAME)
    before = _digest(run)
    assert main(["export", str(run), "--out", str(link)]) == 2
    _one_line_error(capsys)
    assert _digest(run) == before


def test_export_replaces_its_own_file_whole(finished_run, tmp_path, capsys) -> None:
    target = tmp_path / "table.csv"
    assert main(["export", str(finished_run), "--out", str(target)]) == 0  # an earlier export's file
    assert main(["export", str(finished_run), "--out", str(target)]) == 0
    assert len(pd.read_csv(target)) == len(load_results(finished_run)[0])
    assert len(pd.read_csv(target)) == len(load_results(finished_run)[0])
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


# --- a resume continues exactly the recorded sweep --------------------------------------------------


def _forget_half(run: Path) -> int:
    """Remove half of the finished cells, as an interrupted run would have left them."""
    with sqlite3.connect(run / DB_NAME) as db:
        keys = [k for (k,) in db.execute("SELECT task_key FROM tasks_done ORDER BY task_key")]
        gone = keys[: len(keys) // 2]
        db.executemany("DELETE FROM tasks_done WHERE task_key = ?", [(k,) for k in gone])
        db.executemany("DELETE FROM results WHERE task_key = ?", [(k,) for k in gone])
    return len(gone)


def test_the_store_records_its_configuration(finished_run) -> None:
    store = Store(finished_run)
    try:
        recorded = store.recorded_config()
    finally:
        store.close()
    assert recorded is not None
    assert recorded["methods"] == ["qp-clarabel", "socp-clarabel"] and recorded["time_limit"] == 5.0
    assert validate_config(recorded) == recorded


def test_resume_without_the_manifest_continues_the_recorded_sweep(finished_run, tmp_path) -> None:
    run = _copy(finished_run, tmp_path)
    assert _forget_half(run) > 0
    (run / MANIFEST_NAME).unlink()
    assert main(["run", "--out", str(run), "--resume", "--quiet"]) == 0  # no flags: the store says what
    pd.testing.assert_frame_equal(_rows(run), _rows(finished_run))
    manifest = json.loads((run / MANIFEST_NAME).read_text())
    assert manifest["config"]["methods"] == ["qp-clarabel", "socp-clarabel"]
    assert manifest["cells_done"] == manifest["cells_total"]


@pytest.mark.parametrize("manifest", ["[1, 2]", '{"config": 5}'])
def test_resume_with_an_odd_manifest_continues_from_the_store(finished_run, tmp_path, manifest) -> None:
    run = _copy(finished_run, tmp_path)
    _forget_half(run)
    (run / MANIFEST_NAME).write_text(manifest)
    assert main(["run", "--out", str(run), "--resume", "--quiet"]) == 0
    pd.testing.assert_frame_equal(_rows(run), _rows(finished_run))


@pytest.mark.parametrize(
    "flags",
    [
        ["--time-limit", "1e-6"],
        ["--accuracy", "high"],
        ["--repeats", "3"],
        ["--faces", "4"],
        ["--methods", "qp-clarabel"],
        ["--seed", "7"],
        ["--mu", "0.3"],
        ["--config", "quick"],
    ],
)
def test_resume_with_settings_that_change_rows_is_refused(finished_run, tmp_path, capsys, flags) -> None:
    run = _copy(finished_run, tmp_path)
    _forget_half(run)
    before = _digest(run)
    assert main(["run", "--out", str(run), "--resume", "--quiet", *flags]) == 2
    assert "differs from the recorded" in _one_line_error(capsys)
    assert _digest(run) == before


def test_resume_repeating_the_recorded_settings_is_accepted(finished_run, tmp_path) -> None:
    run = _copy(finished_run, tmp_path)
    _forget_half(run)
    assert main(["run", "--out", str(run), "--resume", *SMALL, "--jobs", "1"]) == 0
    pd.testing.assert_frame_equal(_rows(run), _rows(finished_run))


def test_resume_without_a_recorded_configuration_is_refused(finished_run, tmp_path, capsys) -> None:
    run = _copy(finished_run, tmp_path)
    _forget_half(run)
    with sqlite3.connect(run / DB_NAME) as db:
        db.execute("DELETE FROM meta")
    (run / MANIFEST_NAME).unlink()
    before = _digest(run)
    assert main(["run", "--out", str(run), "--resume", "--quiet"]) == 2
    assert "records no sweep configuration" in _one_line_error(capsys)
    assert _digest(run) == before
    assert main(["run", "--out", str(tmp_path / "never-ran"), "--resume", "--quiet"]) == 2
    assert "no run to resume" in _one_line_error(capsys)
    assert not (tmp_path / "never-ran").exists()


def _namespace(**given) -> argparse.Namespace:
    fields = dict.fromkeys(
        ["config", "methods", "families", "faces", "pyramids", "n", "mu", "problems_per_cell", "seed",
         "accuracy", "repeats", "time_limit", "jobs"]
    )  # fmt: skip
    fields.update(given, resume=True)
    return argparse.Namespace(**fields)


CHANGES = {
    "time_limit": st.floats(1e-6, 1e4).filter(lambda v: v != 5.0).map(lambda v: {"time_limit": v}),
    "repeats": st.integers(1, 50).filter(lambda v: v != 1).map(lambda v: {"repeats": v}),
    "seed": st.integers(1, 2**31).map(lambda v: {"seed": v}),
    "problems_per_cell": st.integers(3, 5).map(lambda v: {"problems_per_cell": v}),
    "accuracy": st.sampled_from(["low", "high"]).map(lambda v: {"accuracy": v}),
    "faces": st.lists(st.integers(3, 64), min_size=1, max_size=3).filter(lambda v: sorted(set(v)) != [4, 8]).map(
        lambda v: {"faces": ",".join(map(str, v))}
    ),
    "mu": st.floats(0.05, 2.0).filter(lambda v: v != 0.5).map(lambda v: {"mu": repr(v)}),
}


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(change=st.sampled_from(sorted(CHANGES)).flatmap(lambda key: CHANGES[key]))
def test_property_any_row_changing_flag_on_resume_is_refused(change) -> None:
    recorded = validate_config(
        {"methods": ["qp-clarabel"], "families": ["pinch"], "faces": [4, 8], "repeats": 1, "time_limit": 5.0}
    )
    assert _resolve_config(_namespace(), recorded) == recorded  # no flags: exactly the recorded sweep
    with pytest.raises(ConfigError, match="differs from the recorded"):
        _resolve_config(_namespace(**change), recorded)


@settings(max_examples=30, deadline=None)
@given(jobs=st.integers(1, 2), name=st.text(max_size=5))
def test_property_what_may_differ_on_resume_changes_no_row(jobs, name) -> None:
    recorded = validate_config({"methods": ["qp-clarabel"], "families": ["pinch"], "name": name})
    assert "jobs" not in row_keys(recorded) and "name" not in row_keys(recorded)
    config = _resolve_config(_namespace(jobs=jobs), recorded)
    assert config["jobs"] == jobs
    assert {k: config[k] for k in row_keys(config)} == {k: recorded[k] for k in row_keys(recorded)}


# --- damaged stores and odd manifests: one line -------------------------------------------------------


def _damage(run: Path, how: str) -> None:
    db = run / DB_NAME
    data = db.read_bytes()
    if how == "truncated":
        db.write_bytes(data[: len(data) // 3])
    elif how == "garbage":
        db.write_bytes(b"\x00\x01not a database at all" * 100)
    elif how == "header-only":
        db.write_bytes(data[:100])
    elif how == "scribbled":
        db.write_bytes(data[:2048] + bytes(range(256)) * 8 + data[2048 + 2048 :])
    elif how == "foreign":
        db.unlink()
        with sqlite3.connect(db) as conn:
            conn.execute("CREATE TABLE something (x)")
    elif how == "folder":
        db.unlink()
        db.mkdir()


@pytest.mark.parametrize("how", ["truncated", "garbage", "header-only", "scribbled", "foreign", "folder"])
def test_a_damaged_store_is_one_line_for_every_command(finished_run, tmp_path, capsys, how) -> None:
    run = _copy(finished_run, tmp_path)
    _damage(run, how)
    before = _digest(run)
    assert main(["run", "--out", str(run), "--resume", "--quiet"]) == 2
    _one_line_error(capsys)
    assert main(["export", str(run), "--out", str(tmp_path / "t.csv")]) == 2
    _one_line_error(capsys)
    assert main(["report", str(run), "--out", str(tmp_path / "report")]) == 2
    _one_line_error(capsys)
    assert _digest(run) == before


@pytest.mark.parametrize("manifest", ["[1, 2]", '{"config": 5}', "{not json", "\udcff", '"text"'])
def test_an_odd_manifest_is_one_line_for_report_and_export(finished_run, tmp_path, capsys, manifest) -> None:
    run = _copy(finished_run, tmp_path)
    (run / MANIFEST_NAME).write_text(manifest, errors="surrogateescape")
    assert main(["export", str(run), "--out", str(tmp_path / "t.csv")]) == 2
    _one_line_error(capsys)
    assert main(["report", str(run), "--out", str(tmp_path / "report")]) == 2
    _one_line_error(capsys)
    assert main(["run", "--out", str(run), "--quiet", *SMALL]) == 2  # a new run: the folder holds one
    _one_line_error(capsys)


def test_a_store_on_read_only_media_is_read_as_immutable(finished_run, tmp_path, monkeypatch, capsys) -> None:
    """SQLite cannot create a WAL store's index on read-only media; the read falls back to an
    immutable open (a real read-only mount was checked by hand: see the README)."""
    run = _copy(finished_run, tmp_path)
    real_connect = sqlite3.connect
    opened = []

    def read_only_media(target, *args, **kwargs):
        opened.append(str(target))
        if "immutable=1" not in str(target):
            raise sqlite3.OperationalError("unable to open database file")
        return real_connect(target, *args, **kwargs)

    monkeypatch.setattr(sqlite3, "connect", read_only_media)
    frame, _ = load_results(run)
    assert len(frame) > 0
    assert any("immutable=1" in target for target in opened)
    assert main(["export", str(run), "--out", str(tmp_path / "t.csv")]) == 0
    monkeypatch.setattr(sqlite3, "connect", real_connect)
    assert len(pd.read_csv(tmp_path / "t.csv")) == len(frame)


@pytest.mark.parametrize("name", [DB_NAME, MANIFEST_NAME, f"{MANIFEST_NAME}/report"])
def test_report_never_writes_onto_a_runs_files(finished_run, tmp_path, capsys, name) -> None:
    run = _copy(finished_run, tmp_path)
    before = _digest(run)
    assert main(["report", str(run), "--out", str(run / name)]) == 2
    assert "not a folder" in _one_line_error(capsys)
    assert _digest(run) == before
