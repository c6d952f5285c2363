"""Plugins: docs/methods.md's example runs as shown, and entry points are discovered (issue 3, section 7)."""

import re
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from graspbench.methods import Status, all_methods, get_method, plugin_errors, register
from graspbench.methods.registry import reload_plugins
from graspbench.problems import build_formulation
from graspbench.problems.paper import paper_example
from graspbench.runners.battery import run_battery
from graspbench.runners.cli import main

README = Path(__file__).resolve().parents[1] / "docs" / "methods.md"
METHODS_README = Path(__file__).resolve().parents[1] / "methods" / "README.md"


def example_source(path: Path, marker: str) -> str:
    text = path.read_text(encoding="utf-8")
    match = re.search(rf"<!-- {marker} -->\s*```python\n(.*?)```", text, re.S)
    assert match, f"{path.name} has no {marker} block"
    return match.group(1)


def readme_plugin_source() -> str:
    return example_source(README, "plugin-example")


@pytest.fixture
def clean_registry():
    reload_plugins()
    yield
    reload_plugins()


def install_plugin(tmp_path: Path, module: str, source: str, entry_points: str) -> None:
    """A real installed distribution: a module plus a *.dist-info with entry_points.txt on sys.path."""
    (tmp_path / f"{module}.py").write_text(source, encoding="utf-8")
    dist = tmp_path / f"{module}-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {module}\nVersion: 0.1\n", encoding="utf-8")
    (dist / "entry_points.txt").write_text(entry_points, encoding="utf-8")
    sys.path.insert(0, str(tmp_path))


def test_readme_plugin_runs_as_shown(tmp_path, clean_registry, monkeypatch):
    namespace: dict = {}
    exec(compile(readme_plugin_source(), "docs/methods.md", "exec"), namespace)
    plugin = namespace["LeastDistanceNNLS"]
    register(plugin)
    f = build_formulation(paper_example(1), 12)
    result = plugin().solve(f, plugin.resolve_options())
    assert result.status is Status.OPTIMAL
    ref = get_method("qp-clarabel")
    expected = np.linalg.norm(ref().solve(f, ref.resolve_options()).forces)
    assert np.linalg.norm(result.forces) == pytest.approx(expected, rel=1e-7)
    assert all(r.passed for r in run_battery(plugin, {})), run_battery(plugin, {})


def test_external_qp_example_runs_as_shown(clean_registry, capsys):
    """methods/README.md's ExternalQpMethod example: it solves, agrees with qp-clarabel, and passes
    the conformance battery through ``graspbench check-method``."""
    pytest.importorskip("quadprog")
    namespace: dict = {}
    exec(compile(example_source(METHODS_README, "external-qp-example"), "methods/README.md", "exec"), namespace)
    plugin = namespace["QuadprogPlugin"]
    register(plugin)
    assert get_method("my-quadprog") is plugin
    f = build_formulation(paper_example(1), 12)
    result = plugin().solve(f, plugin.resolve_options())
    assert result.status is Status.OPTIMAL
    ref = get_method("qp-clarabel")
    expected = np.linalg.norm(ref().solve(f, ref.resolve_options()).forces)
    assert np.linalg.norm(result.forces) == pytest.approx(expected, rel=1e-7)
    assert main(["check-method", "my-quadprog"]) == 0, capsys.readouterr()


def test_entry_point_discovery(tmp_path, clean_registry, capsys, monkeypatch):
    monkeypatch.setattr(sys, "path", list(sys.path))
    install_plugin(
        tmp_path,
        "gb_demo_plugin",
        readme_plugin_source(),
        "[graspbench.methods]\nldp-nnls = gb_demo_plugin:LeastDistanceNNLS\n",
    )
    assert "ldp-nnls" in all_methods()
    assert main(["check-method", "ldp-nnls"]) == 0
    assert "7 passed, 0 failed" in capsys.readouterr().out


def test_a_broken_plugin_is_reported_not_fatal(tmp_path, clean_registry, monkeypatch):
    monkeypatch.setattr(sys, "path", list(sys.path))
    install_plugin(
        tmp_path,
        "gb_broken_plugin",
        "raise RuntimeError('boom')\n",
        "[graspbench.methods]\nbroken = gb_broken_plugin:Nothing\n",
    )
    assert "paper-dual" in all_methods()
    assert any("broken" in line and "boom" in line for line in plugin_errors)


def test_a_wrong_method_fails_the_battery(clean_registry):
    """The battery can fail: a method that returns the particular solution as 'optimal'."""
    from graspbench.methods import Cone, Method, MethodResult

    class ParticularOnly(Method):
        name = "particular-only"
        description = "returns f_p"
        family = "test"
        cone = Cone.PYRAMID

        def solve(self, formulation, options, warm_start=None):
            return MethodResult(Status.OPTIMAL, formulation.particular.copy(), 0, "")

    results = {r.check: r for r in run_battery(ParticularOnly, {})}
    failed = [name for name, r in results.items() if not r.passed]
    assert any(name.startswith("optimal answers match the references") for name in failed)
    assert any(name.startswith("no optimal claim where no force holds") for name in failed)
    assert textwrap.shorten(results[failed[0]].detail, 200)
