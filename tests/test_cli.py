"""The command line: solve, list methods, reproduce-paper, and one-line errors (issue 2, sections 5-6)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from graspbench.problems import save_problem
from graspbench.problems.paper import paper_example
from graspbench.runners.cli import main

from . import paper_facts as facts

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def example_files(tmp_path):
    paths = []
    for number in (1, 2):
        path = tmp_path / f"example{number}.json"
        save_problem(paper_example(number), path)
        paths.append(str(path))
    return paths


def test_solve_json_lines(example_files, capsys):
    assert main(["solve", *example_files, "--method", "paper-dual", "--faces", "12", "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2
    records = [json.loads(line) for line in lines]
    for record in records:
        for key in ("problem", "method", "faces", "pyramid", "status", "objective", "forces", "iterations",
                    "solve_time_s", "metrics"):
            assert key in record
        for key in ("equilibrium_residual", "cone_violation", "pyramid_violation"):
            assert key in record["metrics"]
        assert len(record["forces"]) == 3 and all(len(f) == 3 for f in record["forces"])
    assert records[0]["problem"] == "paper-example-1"
    assert records[0]["iterations"] == facts.STEPS_1
    assert round(records[0]["objective"], 4) == facts.OBJECTIVE_1
    assert records[1]["iterations"] == facts.STEPS_2
    # the runner scored it against the references
    assert 0 < records[0]["metrics"]["pyramid_gap"] + 1 < 1.001


def test_solve_table_and_options(example_files, capsys):
    code = main(["solve", example_files[0], "--method", "socp-clarabel", "--option", "form=full"])
    out = capsys.readouterr().out
    assert code == 0
    assert "optimal" in out and "2.53817" in out and "fn" in out


def test_list_methods_json(capsys):
    assert main(["list", "methods", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert {"paper-dual", "qp-clarabel", "socp-clarabel"} <= set(rows)
    assert rows["socp-clarabel"]["cone"] == "exact"
    assert rows["paper-dual"]["objective"] == "l2"
    for row in rows.values():
        assert {"cone", "objective", "family", "available", "description"} <= set(row)


def test_reproduce_paper_json(capsys):
    assert main(["reproduce-paper", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    ex = {e["example"]: e for e in data["examples"]}
    assert abs(ex[1]["steps"] - facts.STEPS_1) <= 2
    assert round(ex[1]["objective"], 4) == facts.OBJECTIVE_1
    assert round(ex[2]["objective"], 3) == round(facts.OBJECTIVE_2, 3)
    assert ex[1]["paper"]["steps"] == facts.PAPER_STEPS_1
    assert ex[2]["paper"]["objective"] == facts.PAPER_OBJECTIVE_2
    assert ex[1]["exact_optimum"] == pytest.approx(facts.EXACT_OPTIMUM_1, abs=1e-5)
    assert ex[3]["max_steps"] >= ex[3]["steps"] > 0
    assert len(ex[3]["step_counts"]) == 100


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--method", "nope"], "unknown method"),
        (["--method", "paper-dual", "--faces", "2"], "faces"),
        (["--method", "paper-dual", "--pyramid", "round"], "pyramid"),
        (["--method", "paper-dual", "--option", "alpha=-1"], "alpha"),
        (["--method", "paper-dual", "--option", "colour=red"], "no option"),
        (["--method", "paper-dual", "--option", "eps"], "KEY=VALUE"),
        (["--method", "paper-dual", "--faces", "abc"], "faces"),
    ],
)
def test_bad_arguments_give_one_line_and_exit_2(example_files, capsys, args, needle):
    assert main(["solve", example_files[0], *args]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in captured.err


def test_bad_file_names_the_file_and_field(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"mu": 0.3, "contacts": [{"position": [0,0,1], "normal": [0,0,-1]}], "wrench": [0,0]}')
    good = tmp_path / "good.json"
    save_problem(paper_example(1), good)
    assert main(["solve", str(good), str(bad), "--method", "paper-dual"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""  # nothing solved or printed when any file is bad
    assert str(bad) in captured.err and "wrench" in captured.err


def test_console_script_entry_point_runs(example_files):
    proc = subprocess.run(
        [sys.executable, "-m", "graspbench.runners.cli", "solve", example_files[0], "--method", "qp-clarabel",
         "--json"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["status"] == "optimal"


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.startswith("graspbench ")


@pytest.mark.parametrize(("args", "needle"), [
    (["solve", "FILE", "--methods", "qp-daqp"], "did you mean --method?"),
    (["solve", "FILE", "--method", "qp-daqp", "--pyramids", "inner"], "did you mean --pyramid?"),
    (["solve", "FILE", "--method", "qp-daq"], "did you mean 'qp-daqp'?"),
    (["run", "--methods", "dual-fist", "--out", "OUT"], "did you mean 'dual-fista'?"),
])
def test_near_misses_get_a_suggestion(example_files, tmp_path, capsys, args, needle):
    args = [example_files[0] if a == "FILE" else str(tmp_path / "run") if a == "OUT" else a for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1
    assert "null" not in err.replace("null method", "")  # the harness's own method is never offered


@pytest.mark.slow  # a sweep
def test_run_says_cells_and_method_settings(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--methods", "paper-dual", "--families", "pinch", "--faces", "4", "--pyramids", "outer",
                 "--n", "2", "--problems-per-cell", "1", "--repeats", "1", "--jobs", "1", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    # quick.toml gives paper-dual two eps settings: one method, two settings
    assert "cells" in err and "2 method settings of 1 method," in err


def _runner_imports(source: str, path: Path) -> list[str]:
    """The modules of ``graspbench.runners`` that ``source``, a file at ``path`` in runners/,
    imports (relative or absolute, at the top or inside a function)."""
    import ast

    package = ["graspbench", "runners", *path.relative_to(ROOT / "runners").parent.parts]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            names = [target] + [f"{target}.{alias.name}" for alias in node.names]  # a name may be a module
        elif isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        else:
            continue
        found += [name for name in names if name.startswith("graspbench.runners")]
    return found


def _import_faults(source: str, path: Path) -> list[str]:
    imports = _runner_imports(source, path)
    faults = [name for name in imports if name == "graspbench.runners.cli"]
    if path.parent == ROOT / "runners":  # the engine
        faults += [name for name in imports if name.startswith("graspbench.runners.commands")]
    return faults


def test_no_command_module_imports_the_cli_and_the_engine_imports_no_command() -> None:
    """The CLI imports the command modules and none imports it back; the engine they share
    (runners/*.py) never imports a command module (no import cycle hidden in a function)."""
    front_ends = {ROOT / "runners" / "cli.py"}  # the library's api calls the engine, as the commands do
    for path in sorted((ROOT / "runners").rglob("*.py")):
        if path not in front_ends:
            faults = _import_faults(path.read_text(), path)
            assert not faults, f"{path.relative_to(ROOT)} imports {faults}"


def test_the_runner_import_scan_sees_what_it_must_refuse() -> None:
    source = "def f():\n    from ..cli import main\n    from . import solve\n"
    assert set(_import_faults(source, ROOT / "runners" / "commands" / "x.py")) == {"graspbench.runners.cli"}
    engine = "def f():\n    from .commands.run import run\n    from graspbench.runners import cli\n"
    faults = set(_import_faults(engine, ROOT / "runners" / "x.py"))
    assert {"graspbench.runners.cli", "graspbench.runners.commands.run"} <= faults
    assert not _import_faults("from .solving import run_method\n", ROOT / "runners" / "x.py")


