"""The contact-model families (problems/contact_families.py): feasible by construction on every cone,
linearization and limit; the soft pinch infeasible without torsion; caps that bind; stances."""

from __future__ import annotations

import json

import graspbench
import numpy as np
import pytest
from graspbench.problems import dumps_problem, problem_to_dict
from graspbench.problems.families import generate_cases, problem_id
from graspbench.problems.feasibility import SOFT_SHARE
from graspbench.problems.soft_cone import sphere_directions

CASES = [("soft-sphere", 4), ("soft-fingertips", 3), ("soft-pinch", 2), ("bounded-fingertips", 4),
         ("stance", 3), ("stance", 4), ("stance-patch", 8), ("stance-patch", 16)]  # fmt: skip


def test_the_robust_soft_share_is_inside_every_inner_soft_linearization() -> None:
    assert all(1.0 / sphere_directions(2 * m)[1] > SOFT_SHARE for m in range(3, 65))


@pytest.mark.parametrize("family, n", CASES)
def test_contact_families_are_feasible_on_every_formulation_and_deterministic(family, n) -> None:
    cases = generate_cases(family, n, 0.5, 2, seed=3)
    again = generate_cases(family, n, 0.5, 2, seed=3)
    assert [problem_id(c[0]) for c in cases] == [problem_id(c[0]) for c in again]
    for (problem,) in cases:
        assert problem.metadata["expected"] == "feasible" and problem.n_contacts == n
        assert problem.features
        for method, pyramid, faces in (("socp-clarabel", "outer", 8), ("qp-clarabel", "inner", 3),
                                       ("qp-clarabel", "outer", 4), ("qp-daqp", "inner", 8)):  # fmt: skip
            assert graspbench.solve(problem, method, faces=faces, pyramid=pyramid).status == "optimal"


def test_the_soft_pinch_needs_its_torsion() -> None:
    for (problem,) in generate_cases("soft-pinch", 2, 0.5, 4, seed=1):
        point = problem_to_dict(problem)
        for c in point["contacts"]:
            del c["torsion"]
        assert graspbench.solve(point, "socp-clarabel").status == "infeasible"
        assert problem.metadata["params"]["point_feasible"] is False


def test_the_caps_bind_on_most_bounded_grasps() -> None:
    bound = 0
    cases = generate_cases("bounded-fingertips", 4, 0.5, 6, seed=2)
    for (problem,) in cases:
        f = np.asarray(graspbench.solve(problem, "socp-clarabel", faces=8).forces).reshape(-1)
        fn = f[problem.grasp.normal_indices()]
        cap = problem.grasp.max_normal
        assert np.all(fn <= cap * (1 + 1e-6)) and np.all(fn >= problem.grasp.min_normal * (1 - 1e-6))
        free = json.loads(dumps_problem(problem))
        for c in free["contacts"]:
            del c["max_normal"], c["min_normal"]
        g = np.asarray(graspbench.solve(free, "socp-clarabel", faces=8).forces).reshape(-1)
        gn = g[problem.grasp.normal_indices()]
        bound += bool(np.max(gn) > cap[0] * (1 + 1e-6) or np.min(gn) < problem.grasp.min_normal[0] * (1 - 1e-6))
        assert abs(np.linalg.norm(f) - np.linalg.norm(g)) > 1e-6 * np.linalg.norm(g)  # the bounds change it
    assert bound == len(cases)  # the free answer leaves the bounds on every draw


def test_a_patch_foot_bounds_its_corners_total_normal_force() -> None:
    (problem,) = generate_cases("stance-patch", 12, 0.6, 1, seed=5)[0]
    t = problem.torque_rows
    assert t.shape == (3, 36) and np.all(t.sum(axis=1) == 4)
    assert set(np.flatnonzero(t.sum(axis=0))) == set(problem.grasp.normal_indices())
    weight = problem.metadata["params"]["mass"] * 9.81
    assert np.allclose(problem.max_torque, 0.8 * weight)
    assert problem.wrench[2] < 0 and np.allclose(problem.wrench[3:], 0)  # about the centre of mass
