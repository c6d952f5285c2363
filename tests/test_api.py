"""The library entry point (runners.api): docs/library.md's example runs as shown, answers are judged by
the runner's check, and bad input raises one-line errors."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from graspbench.methods import OptionError, UnknownMethodError
from graspbench.methods.registry import reload_plugins
from graspbench.problems import ProblemError, problem_to_dict
from graspbench.problems.paper import paper_example
from graspbench.runners import api, worker

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow  # the docs/library.md example runs sweeps
def test_the_readme_example_runs_as_shown(monkeypatch, capsys) -> None:
    text = (ROOT / "docs" / "library.md").read_text()
    match = re.search(r"<!-- library-example -->\s*```python\n(.*?)```", text, re.S)
    assert match, "docs/library.md has no library example block"
    monkeypatch.chdir(ROOT)
    try:
        exec(compile(match.group(1), "docs/library.md", "exec"), {"__name__": "__main__"})
    finally:
        reload_plugins()
        worker._state.update(initialized=False, prepared={})
    out = capsys.readouterr().out
    assert "qp-daqp: ||f|| = 12.5732" in out
    assert "real-time: optimal, ||f|| = 12.5732" in out  # the controller's solver, the same optimum
    assert "certified by the runner's dual bound" in out  # no reference solved: the verdict is a proof
    assert "\noptimal (duality gap " in out  # ... unless the method's multipliers certify it
    times = re.findall(r'^(dual-active-set|qp-daqp|\s+)\s+\{.*"(?:backend|api)":"(\w+)".*\}\s+([\d.]+|nan)$', out, re.M)
    assert len(times) == 3 and all(t[2] != "nan" and float(t[2]) > 0 for t in times), out  # three settings, timed


@pytest.mark.slow  # the docs/library.md example runs sweeps
def test_the_readme_example_runs_as_a_script(tmp_path: Path) -> None:
    """As a user runs it: a script whose sweep spawns workers (they import the script again)."""
    text = (ROOT / "docs" / "library.md").read_text()
    block = re.search(r"<!-- library-example -->\s*```python\n(.*?)```", text, re.S).group(1)
    script = tmp_path / "example.py"
    script.write_text(block)
    proc = subprocess.run([sys.executable, str(script)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and "Error" not in proc.stderr, proc.stderr[-2000:]
    assert proc.stdout.count("qp-daqp: ||f|| = 12.5732") == 1  # printed once: the workers did not rerun it
    assert "NaN" not in proc.stdout and "nan" not in proc.stdout


def test_solve_takes_a_problem_a_document_or_a_path() -> None:
    problem = paper_example(1)
    by_object = api.solve(problem, "qp-clarabel", faces=8)
    by_document = api.solve(problem_to_dict(problem), "qp-clarabel", faces=8)
    by_path = api.solve(ROOT / "problems/examples/paper-example-1.json", "qp-clarabel", faces=8)
    assert by_object.success and by_object.objective == pytest.approx(by_document.objective, rel=1e-12)
    assert by_path.objective == pytest.approx(by_object.objective, rel=1e-6)
    assert by_object.forces.shape == (3, 3) and np.isfinite(by_object.metrics["equilibrium_residual"])


def test_without_verification_an_l2_optimum_is_certified_by_the_runners_own_bound() -> None:
    result = api.solve(paper_example(2), "socp-clarabel", verify=False)
    assert result.claimed_status == "optimal" and result.status == "optimal", result
    assert "runner's dual bound" in result.message
    assert result.metrics["cone_gap"] is None


def test_bad_input_raises_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(UnknownMethodError, match="unknown method"):
        api.solve(paper_example(1), "qp-nonesuch")
    with pytest.raises(OptionError, match="no option"):
        api.solve(paper_example(1), "qp-daqp", tolerance=3)
    with pytest.raises(ProblemError):
        api.solve(paper_example(1), "qp-daqp", faces=2)
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(ProblemError):
        api.load_problem(bad)
    with pytest.raises(TypeError):
        api.solve(42)  # type: ignore[arg-type]
