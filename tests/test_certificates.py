"""Duality gaps computed by the runner from a method's face multipliers: they certify optimal
answers without a reference solver, and no set of multipliers can certify a wrong answer."""

from __future__ import annotations

import numpy as np
import pytest
from graspbench.methods import get_method
from graspbench.problems import build_formulation
from graspbench.problems.paper import paper_example
from graspbench.runners import checking
from graspbench.runners.commands.bench import random_grasps

MULTIPLIER_METHODS = ["dual-active-set", "qp-daqp", "qp-osqp", "qp-clarabel", "qp-quadprog", "dual-fista"]


def _solve(name: str, problem, faces: int = 8):
    cls = get_method(name)
    return cls().solve(build_formulation(problem, faces), cls.resolve_options())


CASES = [
    (name, form)
    for name in MULTIPLIER_METHODS
    if get_method(name).available()
    for form in (("reduced", "full") if "form" in get_method(name).options else ("reduced",))
]


@pytest.mark.parametrize(("name", "form"), CASES)
def test_every_method_s_multipliers_certify_its_optimum(name: str, form: str) -> None:
    cls = get_method(name)
    options = cls.resolve_options({"form": form} if "form" in cls.options else {})
    for problem in [paper_example(2), *random_grasps(3, 5, seed=9)]:
        result = cls().solve(build_formulation(problem, 8), options)
        if str(result.status) != "optimal":
            continue
        copy = checking.ProblemCopy.of(problem, 8, "outer")
        certificate = checking.dual_certificate(copy, result.forces, result.multipliers)
        assert certificate is not None, name
        assert abs(certificate.duality_gap) <= 1e-5 and certificate.kkt_residual <= 1e-4, (name, certificate)


def test_any_nonnegative_multipliers_bound_the_optimum_from_below() -> None:
    """Weak duality: whatever lam a method returns, a feasible answer's gap is >= 0, so a liar's
    multipliers can never certify forces above the optimum."""
    rng = np.random.default_rng(4)
    problem = paper_example(2)
    exact = _solve("qp-clarabel", problem, 12)
    copy = checking.ProblemCopy.of(problem, 12, "outer")
    rows = copy.face_matrix.shape[0]
    for _ in range(50):
        lam = rng.exponential(rng.uniform(0.01, 10.0), rows) * (rng.random(rows) < 0.4)
        certificate = checking.dual_certificate(copy, exact.forces, lam)
        assert certificate.duality_gap >= -1e-8
    # the optimum's own multipliers close the gap; scaled forces (feasible, not optimal) do not
    tight = checking.dual_certificate(copy, exact.forces, exact.multipliers)
    assert abs(tight.duality_gap) <= 1e-7
    loose = checking.dual_certificate(copy, exact.forces * 1.01 + 0.0, exact.multipliers)
    assert loose.duality_gap > 1e-3 or loose.kkt_residual > 1e-3


def test_bad_multipliers_give_no_certificate() -> None:
    problem = paper_example(1)
    result = _solve("dual-active-set", problem)
    copy = checking.ProblemCopy.of(problem, 8, "outer")
    rows = copy.face_matrix.shape[0]
    for bad in (None, np.zeros(rows - 1), np.full(rows, np.nan), np.zeros(rows, dtype=complex), "lam", [[1.0]]):
        assert checking.dual_certificate(copy, result.forces, bad) is None


def test_the_check_certifies_without_a_reference_and_only_within_tolerance() -> None:
    problem = paper_example(2)
    result = _solve("dual-active-set", problem, 12)
    copy = checking.ProblemCopy.of(problem, 12, "outer")
    tol = checking.tolerance("mid")
    good = checking.dual_certificate(copy, result.forces, result.multipliers)
    no_reference = checking.Reference(None, None)
    verdict = checking.verify(copy, "optimal", result.forces, "pyramid", "l2", tol, no_reference, good)
    assert verdict.status == "optimal" and "certified by its multipliers" in verdict.note
    weak = checking.dual_certificate(copy, result.forces, np.zeros(copy.face_matrix.shape[0]))
    assert weak.duality_gap > tol
    verdict = checking.verify(copy, "optimal", result.forces, "pyramid", "l2", tol, no_reference, weak)
    # the weak multipliers certify nothing; the runner's own dual bound, found from the forces, does
    assert verdict.status == "optimal" and "certified by its multipliers" not in verdict.note, verdict
    assert "runner's dual bound" in verdict.note


def test_no_friction_needed_reads_as_stationary() -> None:
    """f = f_p with lam = 0 (a grasp whose least-norm forces need no friction): h is rounding noise,
    and the residual must not read as 1 relative to that noise."""
    problem = paper_example(1)
    copy = checking.ProblemCopy.of(problem, 8, "outer")
    g = np.asarray(copy.grasp_matrix)
    particular = -np.linalg.pinv(g) @ np.asarray(copy.wrench)
    certificate = checking.dual_certificate(copy, particular + 1e-17, np.zeros(copy.face_matrix.shape[0]))
    assert certificate.kkt_residual <= 1e-12
