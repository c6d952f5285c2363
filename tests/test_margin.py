"""The robust objective (issue 26): least norm with a friction margin (``socp-margin``, ``qp-margin``),
judged by the runner's own check of the shifted least-norm problem (``runners.judge``)."""

from __future__ import annotations

import numpy as np
import pytest
from graspbench.methods import MethodResult, Status
from graspbench.problems import Contact, Grasp, GraspProblem, build_formulation
from graspbench.problems.margin import margin_preload
from graspbench.runners import checking
from graspbench.runners.api import solve
from graspbench.runners.judge import judge

pytest.importorskip("clarabel")


def _grasp() -> GraspProblem:
    contacts = [
        Contact.create([np.cos(a), np.sin(a), 0.0], [-np.cos(a), -np.sin(a), 0.0], 0.6, None, f"c{i}")
        for i, a in enumerate((0.0, 2.1, 4.2))
    ]
    return GraspProblem.create(Grasp.from_contacts(contacts), [0.3, -0.2, -1.0, 0.05, 0.02, -0.03], "three")


@pytest.mark.parametrize(("method", "faces", "pyramid"), [("socp-margin", 12, "outer"), ("qp-margin", 8, "inner")])
def test_every_contact_keeps_the_margin(method: str, faces: int, pyramid: str) -> None:
    problem = _grasp()
    result = solve(problem, method, faces=faces, pyramid=pyramid)
    assert result.status == "optimal", result.message
    preload = margin_preload(problem.grasp.grasp_matrix, problem.wrench)[0]
    mu = np.asarray(problem.grasp.mu)
    f = result.forces
    # Distance of each force to its exact cone's boundary, at least the preload's (inner pyramid: inside it).
    distance = (mu * f[:, 0] - np.linalg.norm(f[:, 1:], axis=1)) / np.sqrt(1 + mu**2)
    assert np.all(distance >= preload * mu / np.sqrt(1 + mu**2) * (1 - 1e-6))
    grasp = problem.grasp.grasp_matrix
    assert np.allclose(grasp @ f.ravel(), -problem.wrench, atol=1e-7)
    plain = solve(problem, "socp-clarabel")
    assert result.objective > plain.objective  # the margin costs force: the plain optimum sits on a boundary


def test_the_plain_least_norm_answer_is_not_a_margin_answer() -> None:
    problem = _grasp()
    plain = solve(problem, "socp-clarabel")
    copy = checking.ProblemCopy.of(problem, 12, "outer")
    claimed = MethodResult(Status.OPTIMAL, plain.forces.ravel().copy(), 10, "")
    verdict = judge(copy, claimed, "exact", "margin_l2", checking.tolerance(), {})
    assert verdict.status != "optimal"  # f - c leaves the cone where f sat on its boundary
    margin = solve(problem, "socp-margin")
    honest = MethodResult(Status.OPTIMAL, margin.forces.ravel().copy(), 10, "")
    assert judge(copy, honest, "exact", "margin_l2", checking.tolerance(), {}).status == "optimal"
    # Its formulation is the original problem's: the method shifts the wrench itself.
    assert build_formulation(problem, 12, "outer").wrench.tolist() == problem.wrench.tolist()
