"""The one declaration of the result row, the statuses and the tolerances (problems.contract), which
every package may read (the layering is checked in test_layout): the store's schema, the report's defaults, the
worker's rows, the test fixture and the README's column table all agree with it. And the sweep's
tasks, typed records."""

from __future__ import annotations

import importlib.util
import re
import sqlite3
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from graspbench.methods import Cone, Method, MethodResult, register
from graspbench.methods.registry import reload_plugins
from graspbench.problems import contract
from graspbench.problems.contract import (
    CONTRACT_NAMES,
    METHOD_STATUSES,
    RESULT_ROW,
    ROW_NAMES,
    RUNNER_STATUSES,
    Status,
)
from graspbench.report import tables
from graspbench.runners import cells, checking, store, worker
from graspbench.runners.cli import main
from graspbench.runners.sweep import cell_tasks, expand_cases, validate_config

from tests.grasps import cell_rows_of

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location(
    "report_synthetic", Path(__file__).parent / "fixtures" / "report" / "synthetic.py")
synthetic = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(synthetic)


@pytest.fixture(autouse=True)
def _clean_registry():
    yield
    reload_plugins()
    worker._state.update(initialized=False, prepared={})


# --- statuses and tolerances -----------------------------------------------------------------------


def test_one_status_enum_holds_the_methods_and_the_runners_statuses() -> None:
    from graspbench.methods.base import ACCURACY as base_accuracy
    from graspbench.methods.base import Status as base_status

    assert base_status is Status and base_accuracy is contract.ACCURACY  # plugins import them from base
    assert {str(s) for s in METHOD_STATUSES} == {
        "optimal", "infeasible", "iteration_limit", "time_limit", "budget_exhausted", "numerical_error",
        "forces_unbounded", "error"}
    assert {str(s) for s in RUNNER_STATUSES} == {"inaccurate", "unverified", "refuted", "crashed", "unavailable",
                                                 "unsupported"}
    assert set(Status) == METHOD_STATUSES | RUNNER_STATUSES
    assert all(s.runner_only for s in RUNNER_STATUSES) and not any(s.runner_only for s in METHOD_STATUSES)
    assert checking.INACCURATE == "inaccurate" and checking.UNVERIFIED == "unverified"
    assert worker.CRASHED == "crashed"


STATUS_LITERAL = re.compile(
    r'(?:(?<!expected_)status\w*(?:"\])?\s*(?:==|!=|=)\s*|(?<!expected_)status\w*"\]\.eq\(|"status":\s*'
    r'|fault_rows\(task,\s*|"fault":\s*\()"(\w+)"'
)


def test_every_status_the_runner_and_report_write_is_declared() -> None:
    """No status string outside the enum: every quoted literal compared with or stored as a status
    in runners/ and report/ is one of Status's values."""
    for sample in ('df["status"] == "x"', 'g["claimed_status"].eq("x")', '"status": "x"', 'status != "x"',
                   'fault_rows(task, "x", m)', '{"fault": ("x", m)}'):
        assert STATUS_LITERAL.findall(sample) == ["x"], sample
    assert STATUS_LITERAL.findall('df["expected_status"] == "feasible"') == []  # a label, not a status
    for package in ("runners", "report"):
        for path in sorted((ROOT / package).glob("*.py")):
            for literal in STATUS_LITERAL.findall(path.read_text(encoding="utf-8")):
                assert literal in Status._value2member_map_, f"{path.name}: status {literal!r} is not a Status"


def test_the_report_and_the_runner_read_the_one_set_of_tolerances() -> None:
    assert tables.BRACKET_TOLERANCE is contract.BRACKET_TOLERANCE
    assert checking.GAP_FLOOR == contract.REFERENCE_GAP_FLOOR
    for accuracy, tol in contract.ACCURACY.items():
        assert checking.tolerance(accuracy) == contract.CHECK_FACTOR * tol
    # the report's Pareto front takes the run's preset from the same table
    df = tables.prepare(pd.DataFrame([{"accuracy": "low", "method": "m", "status": "optimal"}]))
    assert len(tables.pareto_points(df)) == 0  # nothing timed; the preset lookup itself must not fail
    for path in sorted((ROOT / "report").glob("*.py")):
        text = path.read_text(encoding="utf-8")
        assert "1e-3, \"mid\": 1e-6" not in text and "ACCURACY_TOLERANCE" not in text, path.name


@pytest.mark.parametrize("status", sorted(RUNNER_STATUSES))
def test_the_check_refuses_a_method_that_returns_a_runner_status(status: Status) -> None:
    forces = np.zeros(9)
    for given in (status, str(status)):
        checked = checking.validate_result(MethodResult(given, forces), 9)
        assert checked.status == Status.ERROR
        assert "runner's own" in checked.broken, checked
    honest = checking.validate_result(MethodResult(Status.ITERATION_LIMIT, None), 9)
    assert honest.status == "iteration_limit" and not honest.broken


def test_a_method_claiming_crashed_is_an_error_in_its_row() -> None:
    class ClaimsCrashed(Method):
        name = "test-claims-crashed"
        description = "says the runner's own status"
        family = "test"
        cone = Cone.PYRAMID

        def solve(self, formulation, options, warm_start=None):
            return MethodResult(Status.CRASHED, formulation.particular, 1, "pretending")

    register(ClaimsCrashed)
    config = validate_config({"methods": [ClaimsCrashed.name], "families": ["pinch"], "faces": [4],
                              "problems_per_cell": 1, "repeats": 1})
    (task,) = cell_tasks(config, expand_cases(config), [ClaimsCrashed.name])
    worker._state.update(initialized=True, prepared={})
    (row,) = cell_rows_of(task.with_refs({}))
    assert row["status"] == "error" and "runner's own" in row["message"], row


# --- the row ---------------------------------------------------------------------------------------


def test_the_row_is_declared_once_and_well_formed() -> None:
    assert len(ROW_NAMES) == len(set(ROW_NAMES)) == len(RESULT_ROW)
    assert ROW_NAMES[: len(CONTRACT_NAMES)] == CONTRACT_NAMES
    for column in RESULT_ROW:
        assert column.kind in ("text", "integer", "real", "bool") and column.meaning, column
        assert column.source in ("cell", "outcome", "sweep"), column
        if column.default is not None:
            expected = {"text": str, "integer": int, "real": float, "bool": bool}[column.kind]
            assert type(column.default) is expected, column


def test_the_store_schema_and_the_report_defaults_derive_from_the_row(tmp_path: Path) -> None:
    assert [name for name, _ in store.RESULT_COLUMNS] == list(CONTRACT_NAMES)
    assert list(ROW_NAMES) == store.ALL_COLUMNS
    db = store.Store(tmp_path / "run")
    try:
        info = db.db.execute("PRAGMA table_info(results)").fetchall()
    finally:
        db.close()
    kinds = {"text": "TEXT", "integer": "INTEGER", "real": "REAL", "bool": "INTEGER"}
    # the declared row, then the store's own checksum of each row's values
    declared = [(c.name, kinds[c.kind]) for c in RESULT_ROW] + [(store.CHECKSUM, "TEXT")]
    assert [(name, kind) for _, name, kind, *_ in info] == declared
    assert list(tables.CONTRACT_COLUMNS) == list(CONTRACT_NAMES)
    for column in RESULT_ROW:
        if not column.contract:
            continue
        value = tables.CONTRACT_COLUMNS[column.name]
        if column.default is not None:
            assert value == column.default, column
        elif column.kind == "text":
            assert value == "", column
        else:
            assert np.isnan(value), column
    # a table with no columns at all reads as the declared defaults
    empty = tables.prepare(pd.DataFrame([{}]))
    assert empty.loc[0, "status"] == "error" and empty.loc[0, "cone"] == "pyramid" and empty.loc[0, "repeats"] == 0


def test_the_worker_rows_have_exactly_the_declared_columns() -> None:
    """A cell's rows and a fault's rows hold every column the worker fills, and nothing else (the
    store would drop an undeclared one silently); the sweep's parent adds only ``worker_jobs``."""
    config = validate_config({"methods": ["qp-clarabel", "socp-clarabel"], "families": ["pinch", "trajectory"],
                              "faces": [4], "n": [3], "problems_per_cell": 1, "repeats": 1,
                              "family_params": {"trajectory": {"steps": 2}}})
    tasks = cell_tasks(config, expand_cases(config), ["qp-clarabel", "socp-clarabel"])
    worker._state.update(initialized=True, prepared={})
    expected = set(ROW_NAMES) - set(contract.columns_from("sweep"))
    rows = [row for task in tasks for row in cell_rows_of(task.with_refs({}))]
    assert len(rows) == 2 * (1 + 2)
    for row in rows:
        assert set(row) == expected, (set(row) ^ expected)
    assert {row["status"] for row in rows} <= {"optimal", "unverified"}  # no references given
    for task in tasks:
        for row in cells.fault_rows(task, Status.CRASHED, "the worker died"):
            assert set(row) == expected and row["status"] == "crashed" and type(row["status"]) is str
    assert set(cells.base_row(tasks[0], 0, None)) == set(contract.columns_from("cell"))


@pytest.mark.slow  # a sweep
def test_a_real_sweep_stores_exactly_the_declared_row(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert main(["run", "--methods", "qp-clarabel", "--families", "pinch", "--faces", "4", "--pyramids", "outer",
                 "--problems-per-cell", "1", "--repeats", "4", "--jobs", "1", "--out", str(out), "--quiet"]) == 0
    with sqlite3.connect(out / store.DB_NAME) as db:
        cursor = db.execute("SELECT * FROM results")
        names = [d[0] for d in cursor.description]
        (stored,) = cursor.fetchall()
    assert names == [*ROW_NAMES, store.CHECKSUM]  # the store's own checksum of the row's values last
    row = dict(zip(names, stored, strict=True))
    row.pop(store.CHECKSUM)
    assert row["status"] == "optimal" and row["worker_jobs"] == 1
    for column in RESULT_ROW:
        if column.required:
            assert row[column.name] is not None, column.name
    # An optimal qp-clarabel cell fills every column (its multipliers give the duality gap, it reports
    # its own time) but the one that only a cut-short timing sets: a declared column no code fills fails.
    # (and a soft family's point-contact twin, which a point-contact pinch has not)
    assert [name for name, value in row.items() if value is None] == ["point_optimum", "point_feasible",
                                                                       "repeats_limited_by"]
    frame, _ = store.load_results(out)
    assert list(frame.columns) == list(ROW_NAMES)


def test_the_report_fixture_is_the_declared_row_of_an_older_store() -> None:
    frame = synthetic.make_results(problems_per_size=1, trajectory=False)
    assert list(frame.columns) == [n for n in CONTRACT_NAMES if n not in synthetic.OLDER_STORE_LACKS]
    assert set(synthetic.OLDER_STORE_LACKS) <= set(CONTRACT_NAMES)


def test_the_readme_column_table_is_the_declared_row() -> None:
    readme = (ROOT / "docs" / "sweeps.md").read_text(encoding="utf-8")
    found = re.search(r"<!-- result-row:start -->\n(.*?)\n<!-- result-row:end -->", readme, flags=re.S)
    assert found, "docs/sweeps.md has no <!-- result-row:start --> ... <!-- result-row:end --> table"
    expected = contract.columns_markdown()
    assert found.group(1) == expected, (
        "README's column table differs from problems.contract.RESULT_ROW; paste the output of\n"
        "  python -c 'from graspbench.problems.contract import columns_markdown; print(columns_markdown())'\n"
        f"between the markers:\n{expected}"
    )


# --- the sweep's tasks -----------------------------------------------------------------------------


def test_tasks_are_typed_immutable_records() -> None:
    import dataclasses
    import pickle

    from graspbench.runners import sweep
    from graspbench.runners.tasks import CellTask, RefsTask

    config = validate_config({"methods": ["qp-clarabel"], "families": ["pinch"], "faces": [4, 8],
                              "problems_per_cell": 1, "repeats": 3})
    cases = expand_cases(config)
    cells = cell_tasks(config, cases, ["qp-clarabel"])
    refs = sweep.reference_tasks(config, cases, set())
    assert len(cells) == 2 and all(type(t) is CellTask and t.kind == "cell" for t in cells)
    assert len(refs) == 1 and type(refs[0]) is RefsTask and refs[0].grid == ((4, "outer"), (8, "outer"))
    cell = cells[0]
    assert (cell.repeats, cell.faces, cell.kill_grace_s, cell.steps) == (3, 4, config["kill_grace_s"], 1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cell.faces = 8  # type: ignore[misc]
    pid = cell.ids[0]
    stored = {f"{pid}|4|outer": {"status": "optimal", "objective": 1.0}, f"{pid}|0|exact": {"status": "optimal"},
              f"{pid}|8|outer": {"status": "optimal"}, "other|4|outer": {"status": "optimal"}}
    judged = cell.with_refs(stored)
    assert set(judged.refs) == {f"{pid}|4|outer", f"{pid}|0|exact"} and cell.refs == {}
    copy = pickle.loads(pickle.dumps(judged))  # what a local worker or Dask receives
    assert type(copy) is CellTask and copy.key == judged.key and copy.refs == judged.refs
    with pytest.raises(TypeError, match="not a task"):
        worker.execute_task({"kind": "cell"})  # type: ignore[arg-type]
