"""The plugin contract: registration checks it and fills defaults, options are declared, one way to
load a plugin (``--plugin``) everywhere, "not installed" is not "unknown", and installed entry-point
plugins are probed in a child process before a command imports them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from graspbench.methods import (
    ACCURACY,
    Cone,
    ExternalQpMethod,
    Method,
    MethodContractError,
    Option,
    OptionError,
    accuracy_option,
    accuracy_tolerance,
    all_methods,
    get_method,
    register,
)
from graspbench.methods.registry import builtin_methods, reload_plugins
from graspbench.problems import save_problem
from graspbench.problems.paper import paper_example
from graspbench.runners.cli import main

ROOT = Path(__file__).resolve().parent.parent
NO_FAMILY = '''
from graspbench.methods import Cone, Method, get_method


class NoFamily(Method):
    """The pyramid reference's answer, from a plugin that declares no family."""

    name = "test-no-family"
    cone = Cone.PYRAMID

    def solve(self, formulation, options, warm_start=None):
        cls = get_method("qp-clarabel")
        return cls().solve(formulation, cls.resolve_options())
'''


@pytest.fixture(autouse=True)
def _clean_registry():
    reload_plugins()
    yield
    reload_plugins()


@pytest.fixture
def example(tmp_path: Path) -> str:
    path = tmp_path / "example.json"
    save_problem(paper_example(1), path)
    return str(path)


@pytest.fixture
def no_family(tmp_path: Path) -> str:
    path = tmp_path / "no_family.py"
    path.write_text(NO_FAMILY)
    return str(path)


# --- registration --------------------------------------------------------------------------------


def test_a_plugin_without_family_gets_the_default_and_list_methods_works(no_family, capsys) -> None:
    from graspbench.runners.sweep import load_plugins

    load_plugins([no_family])
    cls = get_method("test-no-family")
    assert cls.family == "other" and cls.description.startswith("The pyramid reference's answer")
    capsys.readouterr()
    assert main(["list", "methods"]) == 0
    (row,) = [line for line in capsys.readouterr().out.splitlines() if line.startswith("test-no-family")]
    assert " other " in row


@pytest.mark.parametrize(
    ("attributes", "needle"),
    [
        ({"cone": "pyramidal"}, "cone must be one of pyramid, exact"),
        ({"cone": Cone.PYRAMID, "objective": "l2-ish"}, "objective must be one of"),
        ({"cone": Cone.PYRAMID, "requires": "numpy"}, "requires must be a tuple"),
        ({"cone": Cone.PYRAMID, "family": 3}, "family must be"),
        ({}, "cone must be one of"),
    ],
)
def test_registration_checks_the_contract(attributes, needle) -> None:
    def solve(self, formulation, options, warm_start=None):
        raise AssertionError("never called")

    cls = type("Broken", (Method,), {"name": "test-broken", "description": "x", "solve": solve, **attributes})
    with pytest.raises(MethodContractError, match=needle):
        register(cls)
    assert "test-broken" not in all_methods()


def test_a_method_that_solves_nothing_is_refused() -> None:
    cls = type("Idle", (Method,), {"name": "test-idle", "description": "x", "cone": Cone.PYRAMID})
    with pytest.raises(MethodContractError, match="neither solve nor solve_built"):
        register(cls)


def test_a_string_cone_is_the_enum_after_registration() -> None:
    cls = type("Str", (Method,), {"name": "test-str-cone", "cone": "exact", "solve": lambda *a: None})
    register(cls)
    assert get_method("test-str-cone").cone is Cone.EXACT


def test_a_sweep_plugin_that_breaks_the_contract_is_one_line(tmp_path: Path, capsys) -> None:
    plugin = tmp_path / "badcone.py"
    plugin.write_text(
        "from graspbench.methods import Method\nclass Bad(Method):\n    name = 'test-bad-cone'\n"
        "    cone = 'round'\n    def solve(self, f, o, w=None):\n        return None\n"
    )
    config = tmp_path / "bad.toml"
    config.write_text(f'plugins = ["{plugin}"]\nfamilies = ["pinch"]\nmethods = ["qp-clarabel"]\n')
    assert main(["run", "--config", str(config), "--out", str(tmp_path / "run"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "cone must be one of" in err


# --- declared options ----------------------------------------------------------------------------


def test_built_in_methods_declare_their_options_instead_of_checking_them() -> None:
    for cls in builtin_methods():
        assert cls.check_options.__func__ is Method.check_options.__func__, cls.name
        assert set(cls.option_specs) == set(cls.options), cls.name
        if "accuracy" in cls.options:
            assert cls.option_specs["accuracy"].choices == tuple(ACCURACY), cls.name
            with pytest.raises(OptionError, match="must be one of low, mid, high"):
                cls.resolve_options({"accuracy": "extreme"})


def test_declared_options_are_checked_and_inherited() -> None:
    class Declared(Method):
        name = "test-declared"
        cone = Cone.PYRAMID
        options = {"accuracy": accuracy_option("mid"), "steps": Option(10, above=0, maximum=100), "plain": 0.5}

        def solve(self, formulation, options, warm_start=None):
            raise AssertionError("never called")

    assert Declared.options == {"accuracy": "mid", "steps": 10, "plain": 0.5}  # the defaults, as before
    assert Declared.resolve_options({"steps": "7", "plain": "2"}) == {"accuracy": "mid", "steps": 7, "plain": 2.0}
    bad = [({"steps": 0}, "must be > 0"), ({"steps": 101}, "at most 100"), ({"accuracy": "x"}, "one of")]
    for given, needle in bad:
        with pytest.raises(OptionError, match=needle):
            Declared.resolve_options(given)

    class Wrapped(ExternalQpMethod):  # a plain dict of new defaults keeps the base's declarations
        name = "test-wrapped"
        options = {"accuracy": "low", "form": "full", "max_iter": 5}

    assert Wrapped.resolve_options() == {"accuracy": "low", "form": "full", "max_iter": 5}
    with pytest.raises(OptionError, match="'form' must be one of reduced, full"):
        Wrapped.resolve_options({"form": "sparse"})


def test_accuracy_tolerance_maps_the_preset_unless_tol_is_set() -> None:
    assert accuracy_tolerance({"accuracy": "high"}) == ACCURACY["high"]
    assert accuracy_tolerance({"accuracy": "low", "tol": 0.0}) == ACCURACY["low"]
    assert accuracy_tolerance({"accuracy": "low", "tol": 1e-3}) == 1e-3
    assert accuracy_tolerance({}) == ACCURACY["mid"]


# --- one way to load a plugin; "not installed" ------------------------------------------------------


def test_solve_and_check_method_take_plugin(example: str, no_family: str, capsys) -> None:
    assert main(["solve", example, "--plugin", no_family, "--method", "test-no-family", "--json"]) == 0
    (line,) = capsys.readouterr().out.splitlines()
    assert json.loads(line)["status"] == "optimal"
    assert main(["check-method", "test-no-family", "--plugin", no_family, "--time-limit", "60"]) == 0
    assert "7 passed, 0 failed" in capsys.readouterr().out


def test_a_plugin_flag_whose_import_prints_leaves_json_clean(example: str, tmp_path: Path) -> None:
    plugin = tmp_path / "chatty.py"
    plugin.write_text("import os\nprint('hello from import')\nos.write(1, b'raw\\n')\n" + NO_FAMILY)
    code = "import sys; from graspbench.runners.cli import main; sys.exit(main(sys.argv[1:]))"
    args = ["solve", example, "--plugin", str(plugin), "--method", "test-no-family", "--json"]
    proc = subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    (line,) = proc.stdout.splitlines()
    assert json.loads(line)["status"] == "optimal" and "hello from import" in proc.stderr


def test_a_plugin_flag_that_cannot_be_imported_is_one_line(example: str, tmp_path: Path, capsys) -> None:
    missing = str(tmp_path / "missing.py")
    assert main(["solve", example, "--plugin", missing, "--method", "qp-clarabel"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "missing.py" in err


def test_a_known_method_without_its_solver_is_not_installed_not_unknown(example: str, capsys) -> None:
    class NeedsMissing(Method):
        name = "test-needs-missing"
        cone = Cone.PYRAMID
        requires = ("graspbench_no_such_solver",)

        def solve(self, formulation, options, warm_start=None):
            raise AssertionError("never called")

    register(NeedsMissing)
    for argv in (["solve", example, "--method", "test-needs-missing"], ["check-method", "test-needs-missing"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "not installed" in err and "unknown method" not in err


# --- installed entry points: probed, and silent on stdout ------------------------------------------


def _install(root: Path, module: str, body: str) -> None:
    (root / f"{module}.py").write_text(body)
    dist = root / f"{module}-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {module}\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[graspbench.methods]\n{module} = {module}:Thing\n")


def _cli(root: Path, *args: str, probe_s: float | None = None) -> subprocess.CompletedProcess:
    """The CLI in a fresh process that sees the distributions installed under ``root``."""
    patch = f"registry.ENTRY_POINT_PROBE_TIMEOUT_S = {probe_s}; " if probe_s is not None else ""
    code = (
        f"import sys; from graspbench.methods import registry; {patch}"
        "from graspbench.runners.cli import main; sys.exit(main(sys.argv[1:]))"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), str(ROOT)])}
    return subprocess.run(
        [sys.executable, "-c", code, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600
    )


@pytest.mark.parametrize(
    ("body", "needle", "probe_s"),
    [
        ("import os\nos._exit(3)\n", "ended the process (exit status 3)", None),
        ("import os, signal\nos.kill(os.getpid(), signal.SIGKILL)\n", "ended the process", None),
        # never finishes: any deadline gives the same answer, so a short one keeps the test short
        ("import time\ntime.sleep(3600)\n", "did not finish within 0.5 s", 0.5),
    ],
    ids=["os-exit", "killed", "hangs"],
)
def test_an_entry_point_whose_import_ends_or_hangs_is_skipped(tmp_path, example, body, needle, probe_s) -> None:
    _install(tmp_path, "gb_deadly", body)
    proc = _cli(tmp_path, "solve", example, "--method", "socp-clarabel", "--json", probe_s=probe_s)
    assert proc.returncode == 0, proc.stderr
    (line,) = proc.stdout.splitlines()
    assert json.loads(line)["status"] == "optimal"
    proc = _cli(tmp_path, "solve", example, "--method", "gb_deadly", probe_s=probe_s)
    assert proc.returncode == 2 and "not installed" in proc.stderr and needle in proc.stderr


def test_an_entry_point_that_prints_at_import_leaves_json_clean(tmp_path: Path, example: str) -> None:
    chatter = (
        "import os, sys\nfor i in range(157):\n    print('chatter', i)\n"
        "os.write(1, b'raw chatter on fd 1\\n')\nsys.stdout.flush()\n"
        + NO_FAMILY.replace("class NoFamily", "class Thing").replace("test-no-family", "gb_chatty")
    )
    _install(tmp_path, "gb_chatty", chatter)
    proc = _cli(tmp_path, "solve", example, "--method", "gb_chatty", "--json")
    assert proc.returncode == 0, proc.stderr
    (line,) = proc.stdout.splitlines()  # nothing but the record on fd 1
    assert json.loads(line)["method"] == "gb_chatty"
    assert "raw chatter on fd 1" in proc.stderr and "chatter 156" in proc.stderr


def test_an_entry_point_is_probed_once_per_process_tree(tmp_path: Path, monkeypatch) -> None:
    from importlib.metadata import EntryPoint

    from graspbench.methods import registry

    monkeypatch.setattr(sys, "path", [str(tmp_path), *sys.path])
    monkeypatch.delenv(registry._PROBED_ENV, raising=False)
    log = tmp_path / "imports.log"
    (tmp_path / "gb_counted.py").write_text(f"with open({str(log)!r}, 'a') as f:\n    f.write('import\\n')\n")
    ep = EntryPoint("gb_counted", "gb_counted:Thing", "graspbench.methods")
    assert registry.probe_entry_point(ep) is None
    assert registry.probe_entry_point(ep) is None  # a worker of this process: the recorded answer
    assert log.read_text().splitlines() == ["import"]
    reload_plugins()  # forgets the answers with the registry
    assert registry.probe_entry_point(ep) is None
    assert log.read_text().splitlines() == ["import", "import"]
