"""Writers replace only what they wrote: report, report --keep-run, export, export-problems,
run --overwrite and make-set refuse (one line, exit 2) to replace or delete a file that is not
their own output, and a failed write leaves no half-written file."""

from __future__ import annotations

import errno
import hashlib
import json
from pathlib import Path

import pytest
from graspbench.methods.registry import reload_plugins
from graspbench.problems import owned
from graspbench.runners import worker
from graspbench.runners.cli import main
from graspbench.runners.commands import export_problems as export_problems_mod

SMALL = ["--methods", "qp-clarabel", "--families", "paper", "--faces", "4", "--pyramids", "outer"]
SMALL += ["--repeats", "1", "--quiet"]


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


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert err.startswith("graspbench: error:"), err
    assert len(err.splitlines()) == 1, err
    return err


def _digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}  # fmt: skip


def _paper_folder(folder: Path) -> Path:
    """A user's paper folder: figures and tables of its own, and a report.html of its own."""
    (folder / "figures").mkdir(parents=True)
    (folder / "tables").mkdir()
    (folder / "figures" / "my-plot.png").write_bytes(b"not graspbench's")
    (folder / "tables" / "my-table.csv").write_text("a,b\n1,2\n")
    return folder


def test_report_keeps_a_folders_other_files_and_replaces_its_own(finished_run, tmp_path, capsys) -> None:
    out = _paper_folder(tmp_path / "paper")
    mine = _digest(out)
    assert main(["report", str(finished_run), "--out", str(out)]) == 0
    assert main(["report", str(finished_run), "--out", str(out)]) == 0  # its own files: replaced
    after = _digest(out)
    assert {name: after[name] for name in mine} == mine
    assert "report.html" in after


def test_report_refuses_to_replace_a_file_it_did_not_write(finished_run, tmp_path, capsys) -> None:
    out = _paper_folder(tmp_path / "paper")
    (out / "report.html").write_text("<p>my own report</p>")
    before = _digest(out)
    capsys.readouterr()
    assert main(["report", str(finished_run), "--out", str(out)]) == 2
    assert "not written by graspbench report" in _one_line_error(capsys)
    assert _digest(out) == before


def test_keep_run_refuses_another_runs_manifest(finished_run, tmp_path, capsys) -> None:
    out = tmp_path / "report"
    (out / "run").mkdir(parents=True)
    (out / "run" / "manifest.json").write_text(json.dumps({"config": {}, "note": "another run's"}))
    before = _digest(out)
    capsys.readouterr()
    assert main(["report", str(finished_run), "--out", str(out), "--keep-run"]) == 2
    assert "manifest.json" in _one_line_error(capsys)
    assert _digest(out) == before


def test_a_markers_stale_files_are_removed_and_no_others(tmp_path) -> None:
    (tmp_path / "old.csv").write_text("mine\n")
    (tmp_path / "user.csv").write_text("yours\n")
    owned.record(tmp_path, "report", ["old.csv"])
    before = owned.claim(tmp_path, "report", ["new.csv"])
    (tmp_path / "new.csv").write_text("new\n")
    owned.record(tmp_path, "report", ["new.csv"], before)
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != owned.MARKER) == ["new.csv", "user.csv"]
    with pytest.raises(owned.OwnershipError):
        owned.claim(tmp_path, "report", ["user.csv"])
    with pytest.raises(owned.OwnershipError):
        owned.claim(tmp_path, "make-set", [])  # another writer's folder


def test_export_refuses_to_replace_a_file_it_did_not_write(finished_run, tmp_path, capsys) -> None:
    problem = tmp_path / "problem.json"
    problem.write_text('{"name": "mine"}\n')
    assert main(["export", str(finished_run), "--out", str(problem)]) == 2
    assert "not a table graspbench exported" in _one_line_error(capsys)
    assert problem.read_text() == '{"name": "mine"}\n'
    table = tmp_path / "t.csv"
    assert main(["export", str(finished_run), "--out", str(table)]) == 0
    assert main(["export", str(finished_run), "--out", str(table)]) == 0  # its own: replaced


def test_export_problems_refuses_a_runs_store_and_replaces_its_own(finished_run, tmp_path, capsys) -> None:
    before = _digest(finished_run)
    argv = ["export-problems", "--format", "qpbenchmark", "--families", "paper", "--faces", "4"]
    assert main([*argv, "--out", str(finished_run / "results.sqlite")]) == 2
    assert "not written by graspbench export-problems" in _one_line_error(capsys)
    assert _digest(finished_run) == before
    target = tmp_path / "qps.parquet"
    assert main([*argv, "--out", str(target)]) == 0
    assert main([*argv, "--out", str(target)]) == 0
    cbf = tmp_path / "cbf"
    cbf.mkdir()
    (cbf / "index.json").write_text('{"mine": true}')
    assert main(["export-problems", "--format", "cbf", "--families", "paper", "--out", str(cbf)]) == 2
    _one_line_error(capsys)
    assert (cbf / "index.json").read_text() == '{"mine": true}'


def test_export_problems_on_a_bad_or_full_path_is_one_line(tmp_path, capsys, monkeypatch) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    argv = ["export-problems", "--format", "qpbenchmark", "--families", "paper", "--faces", "4"]
    assert main([*argv, "--out", str(blocker / "qps.parquet")]) == 2
    assert "cannot write" in _one_line_error(capsys)

    def full_disk(problems, path):
        Path(path).write_bytes(b"PAR1 half")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(export_problems_mod, "write_qp_parquet", full_disk)
    out = tmp_path / "out"
    out.mkdir()
    assert main([*argv, "--out", str(out / "qps.parquet")]) == 2
    assert "No space left" in _one_line_error(capsys)
    assert list(out.iterdir()) == []


def test_report_of_a_run_in_a_folder_it_cannot_write_is_one_line(finished_run, tmp_path, capsys, monkeypatch):
    real_mkdir = Path.mkdir

    def read_only(self, *args, **kwargs):
        if tmp_path in self.parents or self == tmp_path:
            raise PermissionError(errno.EACCES, "Permission denied", str(self))
        return real_mkdir(self, *args, **kwargs)

    monkeypatch.setattr(Path, "mkdir", read_only)
    assert main(["report", str(finished_run), "--out", str(tmp_path / "r"), "--keep-run"]) == 2
    assert "Permission denied" in _one_line_error(capsys)
    assert not (tmp_path / "r").exists()


def test_overwrite_refuses_a_problem_sets_folder(tmp_path, capsys) -> None:
    folder = tmp_path / "my-set"
    folder.mkdir()
    (folder / "manifest.json").write_text(json.dumps({"format": "graspbench-problem-set/1", "name": "my-set"}))
    before = _digest(folder)
    assert main(["run", *SMALL, "--out", str(folder), "--overwrite"]) == 2
    assert "not a graspbench run's manifest" in _one_line_error(capsys)
    assert _digest(folder) == before


def test_overwrite_still_replaces_a_run(finished_run, tmp_path) -> None:
    import shutil

    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    assert main(["run", *SMALL, "--out", str(run), "--overwrite"]) == 0


def test_make_set_keeps_files_it_did_not_write(tmp_path, capsys) -> None:
    target = tmp_path / "sets" / "paper-published"
    target.mkdir(parents=True)
    (target / "notes.json").write_text('{"mine": true}')
    assert main(["make-set", "paper-published", "--out", str(tmp_path / "sets")]) == 0
    assert main(["make-set", "paper-published", "--out", str(tmp_path / "sets")]) == 0  # its own: replaced
    assert (target / "notes.json").read_text() == '{"mine": true}'
    other = tmp_path / "other" / "paper-published"
    other.mkdir(parents=True)
    (other / "paper-example-1.json").write_text('{"mine": true}')
    capsys.readouterr()
    assert main(["make-set", "paper-published", "--out", str(tmp_path / "other")]) == 2
    assert "not a file of the set make-set wrote" in _one_line_error(capsys)
    assert (other / "paper-example-1.json").read_text() == '{"mine": true}'


def test_a_report_folder_of_before_the_marker_is_reported_into_again(finished_run, tmp_path) -> None:
    out = tmp_path / "report"
    assert main(["report", str(finished_run), "--out", str(out)]) == 0
    (out / owned.MARKER).unlink()  # as an older graspbench left it
    (out / "figures" / "my-plot.png").write_bytes(b"not graspbench's")
    assert main(["report", str(finished_run), "--out", str(out)]) == 0
    assert (out / "figures" / "my-plot.png").read_bytes() == b"not graspbench's"
    assert "figures/my-plot.png" not in owned.owned(out, "report")


def test_a_kept_run_of_before_the_marker_is_kept_into_again(finished_run, tmp_path) -> None:
    out = tmp_path / "report"
    assert main(["report", str(finished_run), "--out", str(out), "--keep-run"]) == 0
    (out / "run" / owned.MARKER).unlink()  # as an older graspbench left it
    (out / owned.MARKER).unlink()
    assert main(["report", str(finished_run), "--out", str(out), "--keep-run"]) == 0
