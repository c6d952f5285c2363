"""The judge at the edges (issue "The judge cannot be fooled"): tiny and huge mu, loose method options,
zero wrenches, false infeasibility claims, wrong references. Each case failed before the one judge
(``runners.judge``) and its certified references (``runners.certify``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from graspbench import solve
from graspbench.methods import Cone, Method, MethodResult, Objective, Status, register
from graspbench.methods.registry import reload_plugins
from graspbench.problems import Contact, Grasp, GraspProblem, build_formulation
from graspbench.runners import certify, checking, worker
from graspbench.runners.judge import judge, solve_reference, status_correct

from tests.grasps import cell_rows_of


@pytest.fixture(autouse=True)
def _clean_registry():
    yield
    reload_plugins()
    worker._state.update(initialized=False, prepared={})


def pinch(mu: float, wrench=(0.0, 0.0, 1.0, 0.0, 0.0, 0.0), name: str = "pinch") -> GraspProblem:
    """Two fingers on +-x, squeezing; a 1 N load along z is held by friction alone (optimum
    ||f|| = sqrt(2) 0.5 / mu: each finger carries 0.5 N tangentially)."""
    contacts = [
        Contact.create([1, 0, 0], [-1, 0, 0], mu, None, "a"),
        Contact.create([-1, 0, 0], [1, 0, 0], mu, None, "b"),
    ]
    return GraspProblem.create(Grasp.from_contacts(contacts), list(wrench), f"{name}-{mu:g}")


def tripod(mu: float) -> GraspProblem:
    """Three fingers under a plate, pushing up, holding a unit weight."""
    contacts = [
        Contact.create([np.cos(a), np.sin(a), 0.0], [0.0, 0.0, 1.0], mu, None, f"c{i}")
        for i, a in enumerate((0.0, 2 * np.pi / 3, 4 * np.pi / 3))
    ]
    return GraspProblem.create(Grasp.from_contacts(contacts), [0.0, 0.0, -1.0, 0.0, 0.0, 0.0], "tripod")


def _register(name: str, answer, cone: Cone = Cone.PYRAMID, objective: Objective = Objective.L2) -> None:
    class Plugin(Method):
        description = "a test method with a fixed answer"
        family = "test"

        def solve(self, formulation, options, warm_start=None):
            return answer(formulation)

    Plugin.name, Plugin.cone, Plugin.objective = name, cone, objective
    register(Plugin)


def _least_squares_with_zero_multipliers(formulation):
    rows = formulation.face_matrix.shape[0]
    return MethodResult(Status.OPTIMAL, np.array(formulation.particular), 1, "f_p", None, {}, np.zeros(rows))


@pytest.mark.parametrize("mu", [1e-5, 1e-6])
def test_zero_multipliers_certify_nothing_where_the_forces_leave_the_cone(mu: float) -> None:
    _register("test-fp-zero-multipliers", _least_squares_with_zero_multipliers)
    result = solve(pinch(mu), method="test-fp-zero-multipliers", faces=8, verify=False)
    assert result.status == Status.INACCURATE, result
    assert "pyramid violation" in result.message
    assert result.metrics["pyramid_violation"] > 0.1  # 0.5 N on a 1 N load, whatever mu


@pytest.mark.parametrize("mu", [1e-7, 1e-8])
def test_a_reference_that_wrongly_says_infeasible_does_not_make_a_pass(mu: float) -> None:
    _register("test-fp-zero-multipliers", _least_squares_with_zero_multipliers)
    result = solve(pinch(mu), method="test-fp-zero-multipliers", faces=8)
    assert result.status != Status.OPTIMAL, result


@pytest.mark.parametrize("eps", [0.5, 2.0])
def test_a_methods_own_loose_option_does_not_loosen_the_judge(eps: float) -> None:
    from graspbench.problems.paper import paper_example

    result = solve(paper_example(2), method="paper-dual", faces=12, eps=eps)
    assert result.status == Status.INACCURATE, result


def test_the_default_paper_dual_stop_is_judged_at_mid_like_the_sweep() -> None:
    from graspbench.problems.paper import paper_example

    result = solve(paper_example(2), method="paper-dual", faces=12)
    assert result.status == Status.INACCURATE, result  # ||dlam|| < 1e-4 leaves an error of ~1e-4
    assert solve(paper_example(2), method="paper-dual", faces=12, accuracy="low").status == Status.OPTIMAL


def test_at_a_zero_wrench_the_answer_must_be_zero_within_the_tolerance_not_its_square() -> None:
    problem = pinch(0.5, wrench=(0.0,) * 6, name="zero")
    squeeze = np.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.0]) * 2e-5 / np.sqrt(2)  # balanced, in the cones, ||f|| 2e-5
    _register("test-small-forces", lambda f: MethodResult(Status.OPTIMAL, squeeze, 1))
    assert solve(problem, method="test-small-forces", accuracy="high").status == Status.INACCURATE
    assert solve(problem, method="test-small-forces", accuracy="low").status == Status.OPTIMAL


def _turned(formulation, angle: float = 9e-3):
    """The exact optimum with one contact's force turned by ``angle`` about the contact's t1 axis."""
    exact = solve(formulation.problem, method="socp-clarabel", accuracy="high").forces.copy()
    fn, t2 = exact[0, 0], exact[0, 2]
    exact[0, 0], exact[0, 2] = fn * np.cos(angle) - t2 * np.sin(angle), fn * np.sin(angle) + t2 * np.cos(angle)
    return MethodResult(Status.OPTIMAL, exact.reshape(-1), 1)


def test_small_mu_does_not_inflate_the_tolerance_of_a_tripod() -> None:
    _register("test-turned", _turned, cone=Cone.EXACT)
    result = solve(tripod(1e-3), method="test-turned")
    assert result.status == Status.INACCURATE, result


def test_a_pulling_contact_is_as_far_from_its_cone_as_its_force_is_long() -> None:
    problem = tripod(1e-3)
    copy = checking.ProblemCopy.of(problem, 8, "outer")
    forces = np.zeros(9)
    forces[0] = -1.0  # pulls
    distances = certify.distances(forces, copy.mu, None)
    assert distances[0] == pytest.approx(1.0, rel=1e-6)
    blocks = certify.face_blocks(copy.face_matrix, 3)
    assert certify.distances(forces, copy.mu, blocks)[0] == pytest.approx(1.0, rel=1e-6)


def test_a_dual_ray_at_tiny_mu_is_forces_unbounded_not_infeasible() -> None:
    for method in ("dual-exact-newton", "socp-ipm"):
        result = solve(pinch(1e-6), method=method)
        assert result.claimed_status in (Status.OPTIMAL, Status.FORCES_UNBOUNDED), (method, result)
        assert result.status != Status.INFEASIBLE
        if result.claimed_status == Status.FORCES_UNBOUNDED:
            assert ">=" in result.message  # the radius, stated


def test_a_false_infeasible_claim_is_refuted_by_a_certified_reference() -> None:
    _register("test-says-infeasible", lambda f: MethodResult.failure(Status.INFEASIBLE, "no"))
    result = solve(tripod(0.5), method="test-says-infeasible")
    assert result.status == Status.REFUTED, result
    assert status_correct(result.status, "feasible") is False


def test_a_radius_claim_below_the_certified_optimum_stands_and_above_it_is_refuted() -> None:
    problem = tripod(0.5)
    optimum = solve(problem, method="socp-clarabel", accuracy="high").objective
    for radius, expected in ((0.5 * optimum, Status.FORCES_UNBOUNDED), (2.0 * optimum, Status.REFUTED)):
        name = f"test-radius-{expected}"
        _register(name, lambda f, r=radius: MethodResult.failure(Status.FORCES_UNBOUNDED, "ray", radius=r),
                  cone=Cone.EXACT)  # fmt: skip
        assert solve(problem, method=name).status == expected, radius


def _with_mu(problem: GraspProblem, mu: float) -> GraspProblem:
    contacts = [Contact.create(c.position, c.normal, mu, None, c.name) for c in problem.grasp.contacts]
    return GraspProblem.create(Grasp.from_contacts(contacts), problem.wrench, problem.name)


def test_an_uncertified_reference_is_not_trusted_and_does_not_demote_a_right_answer() -> None:
    problem = pinch(0.5)
    copy = checking.ProblemCopy.of(problem, 8, "outer")
    exact = solve(problem, method="socp-clarabel", accuracy="high").forces.reshape(-1)
    # A reference 1e-4 above the optimum (feasible: the right answer with both fingers squeezing harder).
    squeeze = exact.copy()
    squeeze[0::3] *= 1.0 + 1e-4
    off = checking.reference_answer(MethodResult(Status.OPTIMAL, squeeze, 1), copy, "exact")
    assert off.status == Status.UNVERIFIED and not off.trusted, off
    good = checking.reference_answer(MethodResult(Status.OPTIMAL, exact, 1), copy, "exact")
    assert good.trusted, good
    # With the untrusted reference the right answer certifies itself (the runner's own dual bound).
    verdict = judge(copy, MethodResult(Status.OPTIMAL, exact, 1), "exact", "l2", checking.tolerance("high"),
                    {"exact": off, "pyramid": None})  # fmt: skip
    assert verdict.status == Status.OPTIMAL and "runner's dual bound" in verdict.message, verdict


@pytest.mark.parametrize("seed", [0, 1])
def test_at_a_huge_mu_clarabels_drifting_reference_no_longer_demotes_a_right_answer(seed: int) -> None:
    """At mu 30..1e3 Clarabel's optimum drifts above the true one (3e-6 here): it is not certified,
    and dual-exact-newton's right answer at the high preset stands, certified by the runner's bound."""
    from graspbench.problems.families import generate_cases

    ((problem,),) = generate_cases("stress", 4, 0.5, 1, seed, {"kind": "huge-mu"})
    assert solve_reference(problem, 8, "outer", "exact").status == Status.UNVERIFIED
    result = solve(problem, method="dual-exact-newton", accuracy="high")
    assert result.status == Status.OPTIMAL and "runner's dual bound" in result.message, result


def test_a_pinch_held_by_its_normal_forces_at_a_tiny_mu_is_certified_whatever_the_reference_says() -> None:
    problem = pinch(1e-9, wrench=(1.0, 0.0, 0.0, 0.0, 0.0, 0.0), name="squeeze")
    result = solve(problem, method="dual-exact-newton")
    assert result.claimed_status == Status.OPTIMAL
    assert result.status == Status.OPTIMAL, result


def test_lp_objectives_are_judged_against_an_lp_reference_of_their_own() -> None:
    problem = pinch(0.5)
    best = solve(problem, method="lp-sum-normal", faces=8)
    assert best.status == Status.OPTIMAL, best
    # The same answer with both fingers squeezing 140 times harder: balanced, feasible, not minimal.
    forces = best.forces.reshape(-1).copy()
    forces[0::3] *= 140.0
    _register("test-lp-squeeze", lambda f: MethodResult(Status.OPTIMAL, forces, 1), objective=Objective.SUM_NORMAL)
    squeezed = solve(problem, method="test-lp-squeeze", faces=8)
    assert squeezed.status == Status.INACCURATE and "LP optimum" in squeezed.message, squeezed
    exact = solve(problem, method="socp-sum-normal")
    assert exact.status == Status.OPTIMAL, exact


def test_the_library_judges_on_private_copies_and_a_method_exit_is_an_error() -> None:
    def leaves(formulation):
        raise SystemExit(3)

    _register("test-exits", leaves)
    assert solve(tripod(0.5), method="test-exits").status == Status.ERROR


def test_a_poisoned_face_block_cache_never_reaches_the_next_method() -> None:
    problem = tripod(0.5)

    def poisons(formulation):
        from graspbench.problems import formulation as module

        _, blocks = module._cached_faces(formulation.faces, tuple(formulation.mu.tolist()), formulation.pyramid)
        blocks.setflags(write=True)
        blocks *= 0.5
        return MethodResult.failure(Status.NUMERICAL_ERROR, "poisoned")

    _register("test-poisons-blocks", poisons)
    assert solve(problem, method="test-poisons-blocks", faces=8).status == Status.ERROR
    honest = solve(problem, method="dual-active-set", faces=8)
    assert honest.status == Status.OPTIMAL and abs(honest.metrics["pyramid_gap"]) < 1e-6, honest


def test_the_runners_dual_bound_certifies_a_reference_on_both_cones() -> None:
    from graspbench.problems.paper import paper_example

    problem = paper_example(2)
    for cone, method in (("exact", "socp-clarabel"), ("pyramid", "qp-clarabel")):
        formulation = build_formulation(problem, 12, "outer")
        copy = checking.ProblemCopy.of(problem, 12, "outer")
        cls = __import__("graspbench.methods", fromlist=["get_method"]).get_method(method)
        answer = cls().solve(formulation, cls.resolve_options({"accuracy": "high"}))
        face_matrix = None if cone == "exact" else copy.face_matrix
        bound = certify.lower_bound(answer.forces, copy.grasp_matrix, copy.wrench, copy.mu, face_matrix, 1e-9)
        upper = float(np.linalg.norm(answer.forces))
        assert bound.lower <= upper * (1 + 1e-12)
        assert (upper - bound.lower) / upper < 1e-8, (cone, upper, bound.lower)


def test_the_stress_family_labels_agree_with_certified_references_and_the_judge() -> None:
    from graspbench.problems.families import generate_cases
    from graspbench.problems.stress import VARIANTS

    cases = generate_cases("stress", 4, 0.5, 1)
    assert len(cases) == len(VARIANTS)
    kinds = set()
    for (problem,) in cases:
        params = problem.metadata["params"]
        kinds.add(params["kind"])
        label = params.get("expected_exact", problem.metadata["expected"])
        ref = solve_reference(problem, 8, "outer", "exact")
        answer = solve(problem, method="dual-exact-newton")
        if label == "feasible":
            assert ref.status in (Status.OPTIMAL, Status.UNVERIFIED), (params, ref)
            assert answer.status == Status.OPTIMAL, (params, answer)
        else:
            assert ref.status != Status.OPTIMAL and answer.status in (Status.INFEASIBLE, Status.FORCES_UNBOUNDED)
    assert kinds == {"boundary", "tiny-mu", "huge-mu", "rank-deficient"}


def test_a_certified_optimum_overrides_a_sets_infeasible_label() -> None:
    from graspbench.runners.judge import expected_label

    assert expected_label("infeasible", Status.OPTIMAL) == "feasible"
    assert expected_label("infeasible", Status.UNVERIFIED) == "infeasible"
    assert expected_label("unknown", Status.UNVERIFIED) == "unknown"  # an uncertified reference proves nothing
    assert expected_label("unknown", Status.INFEASIBLE) == "infeasible"
    # a label proven by construction (a push 1e-6 beyond the largest feasible one) is the truth, even
    # where an answer within the check's tolerance exists
    assert expected_label("infeasible", Status.OPTIMAL, proven=True) == "infeasible"


def test_a_sweep_row_of_a_mislabelled_set_grasp_is_judged_feasible() -> None:
    from graspbench.runners.sweep import cell_tasks, expand_cases, validate_config

    config = validate_config({"methods": ["dual-active-set"], "families": ["pinch"], "faces": [4], "n": [2],
                              "problems_per_cell": 1, "repeats": 1})  # fmt: skip
    (task,) = cell_tasks(config, expand_cases(config), ["dual-active-set"])
    document = dict(task.problems[0])
    document["metadata"] = {**document.get("metadata", {}), "expected": "infeasible"}
    problem = __import__("graspbench.problems", fromlist=["problem_from_dict"]).problem_from_dict(document)
    ref = solve_reference(problem, 4, "outer", "pyramid")
    assert ref.status == Status.OPTIMAL
    key = f"{task.ids[0]}|4|outer"
    task = dataclasses.replace(task, problems=(document,)).with_refs(
        {key: {"status": ref.status, "objective": ref.objective}})
    worker._state.update(initialized=True, prepared={})
    (row,) = cell_rows_of(task)
    assert row["expected_status"] == "feasible" and row["status_correct"] is True, row
