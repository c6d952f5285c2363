"""Nothing lost: a row's key holds its case, so one problem in two cases is two cells and two rows;
a store of the older layout is refused for --resume in one line and still read by report/export."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest
from graspbench.methods.registry import reload_plugins
from graspbench.problems import problem_to_dict
from graspbench.problems.paper import paper_example, paper_rotation
from graspbench.runners import worker
from graspbench.runners.cli import main
from graspbench.runners.store import DB_NAME, Store, load_results
from graspbench.runners.sweep import cell_tasks, expand_cases, load_plugins, validate_config

pytestmark = pytest.mark.slow  # sweeps

FAST = ["--methods", "qp-clarabel", "--faces", "4", "--pyramids", "outer", "--repeats", "1", "--quiet"]


@pytest.fixture(autouse=True)
def _clean_registry():
    yield
    reload_plugins()
    worker._state.update(initialized=False, prepared={})


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert err.startswith("graspbench: error:"), err
    assert len(err.splitlines()) == 1, err
    return err


def test_a_sets_copy_of_a_familys_problem_is_its_own_cell() -> None:
    # paper-published holds the paper family's two grasps: the same problem ids.
    config = validate_config({"families": ["paper"], "sets": ["paper-published"], "methods": ["qp-clarabel"],
                              "faces": [4], "pyramids": ["outer"]})
    load_plugins([])
    tasks = cell_tasks(config, expand_cases(config), ["qp-clarabel"])
    assert sorted(t.family for t in tasks) == ["paper", "paper", "paper-published", "paper-published"]
    assert len({t.key for t in tasks}) == 4


def _two_trajectories(folder: Path) -> Path:
    """Two trajectories that start from one state (the same step-0 problem) and then part."""
    folder.mkdir()
    start = paper_example(1)
    steps = {"left": [start, paper_example(2)], "right": [start, paper_rotation(3)[1]]}
    files = []
    for case, problems in steps.items():
        for k, problem in enumerate(problems):
            doc = problem_to_dict(problem)
            doc["metadata"] = {"case": case, "step": k}
            files.append(f"{case}-{k}.json")
            (folder / files[-1]).write_text(json.dumps(doc))
    manifest = {"format": "graspbench-problem-set/1", "name": "forks", "description": "two trajectories, one start",
                "source": "tests", "citation": "none", "licence": "MIT", "command": "tests", "problems": files,
                "references": []}  # fmt: skip
    (folder / "manifest.json").write_text(json.dumps(manifest))
    return folder


def test_two_trajectories_from_one_state_keep_both_step_zero_rows(tmp_path: Path) -> None:
    forks = _two_trajectories(tmp_path / "forks")
    out = tmp_path / "run"
    assert main(["run", *FAST, "--set", str(forks), "--out", str(out)]) == 0
    frame, _ = load_results(out)
    assert len(frame) == 4
    first = frame[frame["trajectory_step"] == 0]
    assert sorted(first["case"]) == ["forks/left", "forks/right"]
    assert first["problem_id"].nunique() == 1


def test_a_family_and_a_set_of_its_problems_both_reach_the_store(tmp_path: Path) -> None:
    out = tmp_path / "run"
    argv = ["run", *FAST, "--families", "paper", "--set", "paper-published", "--out", str(out)]
    assert main(argv) == 0
    frame, _ = load_results(out)
    assert sorted(frame["family"]) == ["paper", "paper", "paper-published", "paper-published"]


def test_the_store_keys_rows_by_their_case(tmp_path: Path) -> None:
    store = Store(tmp_path)
    row = {"problem_id": "p", "method": "m", "options": "{}", "faces": 4, "pyramid": "outer", "n": 3,
           "task_key": "t", "status": "optimal"}  # fmt: skip
    store.commit_task("a", [{**row, "family": "f", "case": "one", "objective": 1.0}])
    store.commit_task("b", [{**row, "family": "f", "case": "two", "objective": 2.0}])
    assert store.count_results() == 2
    store.close()


def _old_layout(run: Path) -> None:
    """Rewrite a store in the layout of before the case was part of a row's key (no schema mark)."""
    with sqlite3.connect(run / DB_NAME) as db:
        columns = [row[1] for row in db.execute("PRAGMA table_info(results)")]
        quoted = ", ".join(f'"{c}"' for c in columns)
        db.execute("ALTER TABLE results RENAME TO new_results")
        db.execute(f"CREATE TABLE results ({quoted}, PRIMARY KEY "
                   "(problem_id, method, options, faces, pyramid, trajectory_step))")
        db.execute(f"INSERT INTO results SELECT {quoted} FROM new_results")
        db.execute("DROP TABLE new_results")


def test_a_store_of_the_older_layout_is_refused_for_resume_and_still_read(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    assert main(["run", *FAST, "--families", "paper", "--out", str(out)]) == 0
    _old_layout(out)
    capsys.readouterr()
    assert main(["run", "--out", str(out), "--resume", "--quiet"]) == 2
    assert "older layout" in _one_line_error(capsys)
    frame, _ = load_results(out)
    assert len(frame) == 2
