"""Generated grasp families: determinism, stable ids, labels and the properties each family promises."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from graspbench.methods import Status, get_method
from graspbench.problems import build_formulation
from graspbench.problems.families import (
    FAMILIES,
    FEASIBLE,
    INFEASIBLE,
    UNKNOWN,
    FamilyError,
    describe_families,
    generate_cases,
    problem_id,
)
from graspbench.runners.cli import main


def _ids(family: str, n: int = 3, mu: float = 0.5, count: int = 3, seed: int = 0) -> list[str]:
    return [problem_id(p) for case in generate_cases(family, n, mu, count, seed) for p in case]


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_same_seed_same_ids_and_metadata(family: str) -> None:
    n = 2 if family in ("pinch",) else max(3, FAMILIES[family].n_range[0])
    first, second = generate_cases(family, n, 0.5, 2, seed=7), generate_cases(family, n, 0.5, 2, seed=7)
    assert [[problem_id(p) for p in c] for c in first] == [[problem_id(p) for p in c] for c in second]
    for case in first:
        for problem in case:
            meta = problem.metadata
            assert meta["family"] == family
            assert meta["expected"] in (FEASIBLE, INFEASIBLE, UNKNOWN)
            assert isinstance(meta["params"], dict)
            if FAMILIES[family].trajectory:
                assert "step" in meta


@pytest.mark.parametrize("family", ["sphere", "cylinder", "box", "ellipsoid", "infeasible", "ill-conditioned"])
def test_seed_and_index_change_the_problems(family: str) -> None:
    ids = _ids(family, seed=0)
    assert len(set(ids)) == len(ids)  # cases differ from each other
    assert set(ids).isdisjoint(_ids(family, seed=1))  # and from another seed's
    # case i depends only on its index: a longer list starts with the shorter one
    assert _ids(family, count=5)[:3] == ids


def test_problem_id_is_a_hash_of_the_data_only() -> None:
    problem = generate_cases("sphere", 3, 0.5, 1)[0][0]
    renamed = type(problem).create(problem.grasp, problem.wrench, "another-name", {"other": 1})
    assert problem_id(renamed) == problem_id(problem)
    assert problem_id(problem.with_wrench(problem.wrench * 2.0)) != problem_id(problem)
    assert len(problem_id(problem)) == 16 and int(problem_id(problem), 16) >= 0


def test_contact_frames_are_orthonormal_and_normals_inward() -> None:
    for family in ("sphere", "cylinder", "box", "ellipsoid", "fingertips"):
        for case in generate_cases(family, 4, 0.5, 3):
            for c in case[0].grasp.contacts:
                frame = c.frame
                assert np.allclose(frame.T @ frame, np.eye(3), atol=1e-9)
                # on these convex objects centred at 0, the inward normal points back towards the centre
                assert float(c.normal @ c.position) < 0.0


def _solve(name: str, problem, faces: int = 8, pyramid: str = "outer"):
    cls = get_method(name)
    return cls().solve(build_formulation(problem, faces, pyramid), cls.resolve_options())


def test_infeasible_family_is_infeasible_for_every_cone() -> None:
    cases = generate_cases("infeasible", 4, 0.6, 4) + generate_cases("infeasible", 3, 1.5, 2)
    kinds = {case[0].metadata["params"]["kind"] for case in cases}
    assert kinds == {"one-sided", "out-of-range"}
    for case in cases:
        problem = case[0]
        assert problem.metadata["expected"] == INFEASIBLE
        assert _solve("socp-clarabel", problem).status is Status.INFEASIBLE
        for faces in (3, 8):
            for pyramid in ("outer", "inner"):
                assert _solve("qp-clarabel", problem, faces, pyramid).status is Status.INFEASIBLE


def test_pinch_is_rank_deficient_yet_holds_a_weight_through_its_centre() -> None:
    for case in generate_cases("pinch", 2, 0.5, 3):
        problem = case[0]
        assert problem.n_contacts == 2
        assert np.linalg.matrix_rank(problem.grasp.grasp_matrix) == 5
        assert _solve("socp-clarabel", problem).status is Status.OPTIMAL


def test_ill_conditioned_grasps_are_near_degenerate() -> None:
    sphere = generate_cases("sphere", 4, 0.5, 1)[0][0]
    ill = generate_cases("ill-conditioned", 4, 0.5, 1)[0][0]
    assert np.linalg.cond(ill.grasp.grasp_matrix) > 10 * np.linalg.cond(sphere.grasp.grasp_matrix)
    assert float(ill.grasp.mu.max()) == pytest.approx(0.5 * 0.25)
    normals = np.array([c.normal for c in ill.grasp.contacts])
    assert np.max(np.abs(normals[:, 2])) < 1e-2  # nearly coplanar


def test_trajectory_turns_slowly_on_a_fixed_grasp() -> None:
    (case,) = generate_cases("trajectory", 3, 0.5, 1, params={"steps": 6, "turn_deg": 30.0})
    assert len(case) == 6
    assert all(np.array_equal(p.grasp.grasp_matrix, case[0].grasp.grasp_matrix) for p in case)
    forces = np.array([p.wrench[:3] for p in case])
    angles = [
        np.degrees(np.arccos(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)), -1, 1)))
        for a, b in itertools.pairwise(forces)
    ]
    # equal turns, each at most 30/5 degrees (less when the random axis is not normal to the force)
    assert np.allclose(angles, angles[0], atol=1e-9) and 0.0 < angles[0] <= 6.0 + 1e-9
    assert [p.metadata["step"] for p in case] == list(range(6))


def test_paper_families_reuse_the_paper() -> None:
    examples = generate_cases("paper", 3, 0.3, 1)
    assert [c[0].name for c in examples] == ["paper-example-1", "paper-example-2"]
    assert all(c[0].metadata["expected"] == FEASIBLE for c in examples)
    (rotation,) = generate_cases("paper-rotation", 3, 0.3, 1)
    assert len(rotation) == 100


def test_bad_family_input_is_a_clear_error() -> None:
    with pytest.raises(FamilyError, match="unknown family"):
        generate_cases("nope", 3, 0.5, 1)
    with pytest.raises(FamilyError, match="takes n in"):
        generate_cases("fingertips", 33, 0.5, 1)
    with pytest.raises(FamilyError, match="no parameter"):
        generate_cases("sphere", 3, 0.5, 1, params={"radiuss": 2.0})


def test_list_families(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["list", "families"]) == 0
    out = capsys.readouterr().out
    for row in describe_families():
        assert row["name"] in out
    assert "turn_deg" in out


@pytest.mark.parametrize("family", ["sphere", "cylinder", "box", "ellipsoid", "fingertips", "pinch"])
def test_generated_grasps_hold_their_wrench_on_every_cone(family: str) -> None:
    """Drawn until feasible (problems.feasibility): labelled feasible, and the references agree on the
    exact cone and on the smallest inner pyramid (m = 3, the tightest a sweep can ask for)."""
    from graspbench.problems import build_formulation
    from graspbench.runners.judge import solve_reference

    n = 2 if family == "pinch" else 3
    for (problem,) in generate_cases(family, n, 0.5, 4, seed=11):
        assert problem.metadata["expected"] == FEASIBLE and problem.metadata["params"]["draws"] >= 1
        assert solve_reference(problem, 3, "inner", "pyramid").status == "optimal", problem.name
        assert solve_reference(problem, 3, "outer", "exact").status == "optimal", problem.name
        assert build_formulation(problem, 3, "inner").n_contacts == n


def test_fingertips_pinch_at_two_contacts_holds_its_wrench() -> None:
    """At n = 2 (a thumb and one finger, not antipodal) the wrench has no moment about the contact
    line, so the grasp holds it: the references find an optimum on the exact cone and the pyramid."""
    from graspbench.runners.judge import solve_reference

    for (problem,) in generate_cases("fingertips", 2, 0.5, 4, seed=3):
        assert problem.metadata["expected"] == FEASIBLE
        a, b = (c.position for c in problem.grasp.contacts)
        axis = (b - a) / np.linalg.norm(b - a)
        force, torque = problem.wrench[:3], problem.wrench[3:]
        assert abs(axis @ (torque - np.cross(a, force))) < 1e-12
        assert solve_reference(problem, 4, "inner", "pyramid").status == "optimal", problem.name
        assert solve_reference(problem, 3, "outer", "exact").status == "optimal", problem.name


def test_mu_range_draws_each_case_its_own_mu() -> None:
    first = generate_cases("sphere", 4, 0.5, 6, seed=2, mu_range=(0.2, 1.0))
    again = generate_cases("sphere", 4, 0.5, 6, seed=2, mu_range=(0.2, 1.0))
    assert [problem_id(c[0]) for c in first] == [problem_id(c[0]) for c in again]
    mus = [c[0].metadata["params"]["mu"] for c in first]
    assert all(0.2 <= mu <= 1.0 for mu in mus) and len(set(mus)) == len(mus)
    assert all(float(min(c[0].grasp.mu)) == mu for c, mu in zip(first, mus, strict=True))
    # the paper's examples keep their own mu
    assert generate_cases("paper", 3, 0.5, 1, mu_range=(0.2, 1.0))[0][0].metadata["expected"] == FEASIBLE


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6, 8, 12, 16, 32])
def test_every_size_has_feasible_generated_families(n: int) -> None:
    """Each n from 2 to 32 has generated families whose every case is feasible by construction."""
    families = [name for name, spec in FAMILIES.items() if spec.generator is not None and not spec.trajectory
                and n in spec.contact_counts([n]) and name not in ("infeasible", "ill-conditioned", "stress")]
    assert len(families) >= 2, families
    for family in families:
        cases = generate_cases(family, n, 0.5, 2, seed=5, mu_range=(0.2, 1.0))
        assert all(c[0].metadata["expected"] == FEASIBLE and c[0].n_contacts == n for c in cases), family
