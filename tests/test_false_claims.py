"""Nothing false: the runner's check (runners/checking.py) on the examples the audit found."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from graspbench.methods import Cone, Method, MethodResult, Status, get_method, register
from graspbench.methods.registry import reload_plugins
from graspbench.problems import GraspProblem, build_formulation, save_problem
from graspbench.problems.paper import paper_example
from graspbench.runners.checking import ProblemCopy, Reference, tolerance, verify
from graspbench.runners.cli import main

TOL = tolerance("mid")
ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(autouse=True)
def _clean_registry():
    yield
    reload_plugins()


def _optimum(problem: GraspProblem, faces: int = 8) -> tuple[np.ndarray, Reference]:
    cls = get_method("qp-clarabel")
    forces = cls().solve(build_formulation(problem, faces, "outer"), cls.resolve_options({"accuracy": "high"})).forces
    return forces, Reference("optimal", float(np.linalg.norm(forces)))


@pytest.mark.parametrize("scale", [1e-8, 1.0, 1e8])
def test_tiny_and_huge_wrenches_are_judged_relatively(scale) -> None:
    problem = paper_example(1).with_wrench(paper_example(1).wrench * scale)
    copy = ProblemCopy.of(problem, 8, "outer")
    best, ref = _optimum(problem)
    assert verify(copy, "optimal", best, "pyramid", "l2", TOL, ref).status == "optimal"
    # a 50% relative pyramid violation on the first contact (tangential push), at any scale
    bad = best.copy()
    bad[1] += 0.5 * np.linalg.norm(best[:3])
    verdict = verify(copy, "optimal", bad, "pyramid", "sum_normal", TOL, None)
    assert verdict.status == "inaccurate", verdict


def test_absurd_forces_stay_absurd_for_every_objective_kind() -> None:
    problem = paper_example(1)
    copy = ProblemCopy.of(problem, 8, "outer")
    best, ref = _optimum(problem)
    for kind in ("l2", "sum_normal", "max_normal"):
        assert verify(copy, "optimal", best * 1e200, "pyramid", kind, TOL, ref).status == "inaccurate"
        assert verify(copy, "optimal", best + 1.0, "pyramid", kind, TOL, ref).status == "inaccurate"


def test_without_a_trustworthy_reference_only_a_certified_answer_is_optimal() -> None:
    """No trusted reference: the optimum is certified by the runner's own dual bound; a feasible
    answer above it (the inner pyramid's optimum, inside the outer pyramid) is unverified."""
    problem = paper_example(1)
    copy = ProblemCopy.of(problem, 8, "outer")
    best, _ = _optimum(problem)
    cls = get_method("qp-clarabel")
    inner = cls().solve(build_formulation(problem, 8, "inner"), cls.resolve_options({"accuracy": "high"})).forces
    assert np.linalg.norm(inner) > np.linalg.norm(best) * (1 + 1e-3)
    for ref in (None, Reference("numerical_error", None), Reference("inaccurate", None), Reference("optimal", 0.0)):
        verdict = verify(copy, "optimal", best, "pyramid", "l2", TOL, ref)
        assert verdict.status == "optimal" and "runner's dual bound" in verdict.note, verdict
        assert verify(copy, "optimal", inner, "pyramid", "l2", TOL, ref).status == "unverified"
        assert verify(copy, "optimal", best * 1.1, "pyramid", "l2", TOL, ref).status == "inaccurate"  # off balance


def test_at_a_zero_wrench_the_exact_answer_is_recognized() -> None:
    problem = paper_example(1).with_wrench(np.zeros(6))
    copy = ProblemCopy.of(problem, 8, "outer")
    zero = np.zeros(copy.n_vars)
    poor_reference = Reference("optimal", 1.75e-5)  # what the audit saw the reference return
    for kind in ("l2", "sum_normal", "max_normal"):
        assert verify(copy, "optimal", zero, "pyramid", kind, TOL, poor_reference).status == "optimal"
        assert verify(copy, "optimal", zero, "pyramid", kind, TOL, None).status == "optimal"
    squeeze = build_formulation(problem, 8, "outer")
    internal = squeeze.null_space.basis @ np.ones(squeeze.null_dim)  # balances itself, not zero
    assert verify(copy, "optimal", internal, "pyramid", "l2", TOL, poor_reference).status == "inaccurate"


@pytest.fixture
def frictionless_limit(tmp_path) -> str:
    """Example 1 with mu = 1e12: the references (Clarabel at high accuracy) give up on it."""
    path = tmp_path / "p.json"
    save_problem(paper_example(1), path)
    doc = json.loads(path.read_text())
    doc["mu"] = 1e12
    for contact in doc["contacts"]:
        contact.pop("mu", None)
    path.write_text(json.dumps(doc))
    return str(path)


def test_solve_reports_unverified_where_the_references_fail(frictionless_limit, capsys) -> None:
    """No trusted reference: a method without multipliers is certified by the runner's own dual
    bound (or unverified); one whose own face multipliers close the duality gap is certified by them."""
    capsys.readouterr()
    assert main(["solve", frictionless_limit, "--method", "qp-piqp", "--json", "--faces", "4"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["claimed_status"] == "optimal" and record["status"] in ("optimal", "unverified"), record
    assert "runner's dual bound" in record["message"], record
    assert main(["solve", frictionless_limit, "--method", "dual-active-set", "--json", "--faces", "4"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["status"] == "optimal" and "certified by its multipliers" in record["message"], record


def test_osqp_chatter_never_reaches_solve_json_stdout(frictionless_limit) -> None:
    """OSQP prints "Polishing not needed" from C on this problem: it must land on stderr."""
    proc = subprocess.run(
        [sys.executable, "-m", "graspbench.runners.cli", "solve", frictionless_limit, "--method", "qp-osqp", "--json",
         "--faces", "4"],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    (line,) = proc.stdout.splitlines()
    assert json.loads(line)["method"] == "qp-osqp"
    assert "Polishing not needed" in proc.stderr


class _ZeroForces(Method):
    name = "test-zero-forces"
    description = "returns f = 0, exact at a zero wrench"
    family = "test"
    cone = Cone.PYRAMID

    def solve(self, formulation, options, warm_start=None):
        return MethodResult(Status.OPTIMAL, np.zeros(formulation.n_vars), 0, "exact")


def test_solve_accepts_the_exact_zero_answer(tmp_path, capsys) -> None:
    register(_ZeroForces)
    path = tmp_path / "zero.json"
    save_problem(paper_example(1).with_wrench(np.zeros(6)), path)
    capsys.readouterr()
    assert main(["solve", str(path), "--method", "test-zero-forces", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["status"] == "optimal", record
