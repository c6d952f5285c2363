"""The compiled exact-cone methods (issue 13) against the exact-cone reference ``socp-clarabel``."""

from __future__ import annotations

import numpy as np
import pytest
from graspbench.methods import ACCURACY, Status, get_method
from graspbench.problems import Grasp, GraspProblem, build_formulation
from graspbench.problems.contract import NO_FORCES
from graspbench.problems.paper import paper_example
from graspbench.runners.scoring import score

from tests.grasps import cannot_hold_problem, pinch_problem, sphere_problem

EXACT_METHODS = ["socp-ipm", "dual-exact-newton", "paper-dual-exact", "dual-exact-fista"]
# The compiled second-order methods, held to the bench's accuracy bar; the equilibrium residual each
# leaves (socp-ipm balances by construction, the Newton method drives G f + w to tol / 10).
SECOND_ORDER = {"socp-ipm": 1e-12, "dual-exact-newton": 1e-10}


def agrees(status: Status, expected: Status) -> bool:
    """The same status as the reference; a reference's infeasible is matched by either no-forces claim."""
    return status in NO_FORCES if expected is Status.INFEASIBLE else status is expected


def solve(name: str, formulation, warm=None, **given):
    cls = get_method(name)
    options = cls.resolve_options(given)
    method = cls()
    method.prepare(options)
    return method.solve(formulation, options, warm)


def reference(formulation):
    return solve("socp-clarabel", formulation)


def relative_gap(result, expected) -> float:
    a, b = np.linalg.norm(result.forces), np.linalg.norm(expected.forces)
    return abs(a - b) / b


def sample_problems() -> list[GraspProblem]:
    problems = [paper_example(1), paper_example(2), pinch_problem()]
    problems += [sphere_problem(seed, n) for n in (3, 4, 5, 8) for seed in range(4)]
    return problems


@pytest.mark.parametrize("name", sorted(SECOND_ORDER))
def test_agrees_with_the_reference_at_high_accuracy(name):
    """The bench's accuracy target: objective within 1e-8 and cone violation <= 1e-9 (relative)."""
    compared = 0
    for problem in sample_problems():
        f = build_formulation(problem, 4)
        expected, result = reference(f), solve(name, f)
        if expected.status is not Status.OPTIMAL:
            assert result.status is not Status.OPTIMAL or score(f, result.forces).cone_violation <= 1e-9
            continue
        assert result.status is Status.OPTIMAL, (problem.name, result.message)
        metrics = score(f, result.forces)
        assert relative_gap(result, expected) <= 1e-8, problem.name
        assert metrics.cone_violation <= 1e-9 and metrics.equilibrium_residual <= SECOND_ORDER[name], problem.name
        compared += 1
    assert compared >= 12


@pytest.mark.parametrize("name", sorted(SECOND_ORDER))
@pytest.mark.parametrize("accuracy", ["low", "mid", "high"])
def test_the_accuracy_knob_bounds_the_error(name, accuracy):
    tol = ACCURACY[accuracy]
    for problem in sample_problems()[:10]:
        f = build_formulation(problem, 4)
        expected, result = reference(f), solve(name, f, accuracy=accuracy)
        if expected.status is Status.OPTIMAL:
            assert result.status is Status.OPTIMAL
            assert relative_gap(result, expected) <= 10 * tol
            assert score(f, result.forces).cone_violation <= 10 * tol


@pytest.mark.parametrize("name", EXACT_METHODS)
def test_a_grasp_that_cannot_hold_is_infeasible_by_certificate(name):
    """A dual ray: infeasible where it lies in the cones' polar exactly (an infinite radius), else
    forces_unbounded with its radius (no proof of infeasibility, but a bound on the forces)."""
    result = solve(name, build_formulation(cannot_hold_problem(), 4))
    assert result.status in NO_FORCES and result.forces is None
    assert "certificate" in result.message if result.status is Status.INFEASIBLE else ">=" in result.message
    if result.status is Status.FORCES_UNBOUNDED:
        assert result.info["radius"] > 1e6


@pytest.mark.parametrize("name", sorted(SECOND_ORDER))
def test_a_wrench_outside_the_range_of_g_is_infeasible(name):
    pinch = pinch_problem()
    twisted = pinch.with_wrench([0.0, 0.0, -0.2, 0.3, 0.0, 0.0])  # a torque about the finger axis
    f = build_formulation(twisted, 4)
    assert f.rank == 5 and not f.equilibrium_feasible
    assert solve(name, f).status is Status.INFEASIBLE


@pytest.mark.parametrize("name", sorted(SECOND_ORDER))
def test_no_null_space_gives_f_p_or_infeasible(name):
    """A 6 x 6 grasp matrix of full rank: f = f_p is the only balancing force."""
    rng = np.random.default_rng(3)
    g = rng.normal(size=(6, 6))
    inside = np.array([1.0, 0.1, -0.2, 2.0, 0.3, 0.3])  # both contacts inside the cones of mu 0.5
    outside = np.array([1.0, 0.9, 0.0, 2.0, 0.3, 0.3])
    for forces, status in ((inside, Status.OPTIMAL), (outside, Status.INFEASIBLE)):
        problem = GraspProblem.create(Grasp.from_matrix(g, 0.5), -g @ forces, "square")
        f = build_formulation(problem, 4)
        assert f.null_dim == 0
        result = solve(name, f)
        assert result.status is status
        if status is Status.OPTIMAL:
            np.testing.assert_allclose(result.forces, forces, atol=1e-9)


@pytest.mark.parametrize("name", sorted(SECOND_ORDER))
def test_zero_wrench_gives_zero_forces(name):
    problem = sphere_problem(0, 4).with_wrench(np.zeros(6))
    result = solve(name, build_formulation(problem, 4))
    assert result.status is Status.OPTIMAL and np.allclose(result.forces, 0.0)


@pytest.mark.parametrize("name", sorted(SECOND_ORDER))
def test_left_handed_frames_change_nothing(name):
    """Flipping t2 of every contact mirrors the tangential forces; the optimum stays."""
    problem = sphere_problem(5, 4)
    flipped = Grasp.from_matrix(problem.grasp.grasp_matrix * np.tile([1.0, 1.0, -1.0], 4), problem.grasp.mu)
    mirrored = GraspProblem.create(flipped, problem.wrench, "mirrored")
    a = solve(name, build_formulation(problem, 4))
    b = solve(name, build_formulation(mirrored, 4))
    assert a.status is b.status is Status.OPTIMAL
    np.testing.assert_allclose(b.forces.reshape(-1, 3) * [1, 1, -1], a.forces.reshape(-1, 3), atol=1e-7)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_socp_ipm_phases_solve_a_build_again_and_again(backend):
    """build once, solve_built twice: the same answer, the first result not overwritten by the
    second solve (the buffer is reused), and the whole call gives the same."""
    cls = get_method("socp-ipm")
    options = cls.resolve_options({"backend": backend})
    method = cls()
    method.prepare(options)
    f = build_formulation(sphere_problem(2, 5), 4)
    built = method.build(f, options)
    first = method.to_result(built, method.solve_built(built, options), options)
    kept = first.forces.copy()
    second = method.to_result(built, method.solve_built(built, options), options)
    assert first.status is second.status is Status.OPTIMAL
    assert first.iterations == second.iterations
    np.testing.assert_array_equal(first.forces, kept)
    np.testing.assert_array_equal(second.forces, kept)
    np.testing.assert_array_equal(method.solve(f, options).forces, kept)
    infeasible = method.build(build_formulation(cannot_hold_problem(), 4), options)
    for _ in range(2):
        result = method.to_result(infeasible, method.solve_built(infeasible, options), options)
        assert result.status in NO_FORCES and "a dual ray" in result.message


def test_socp_ipm_newton_stage_agrees_with_the_interior_point():
    """The semismooth Newton stage (default from n = 3) answers only through the interior point's
    stopping test: on and off agree with the reference; an infeasible grasp falls back to the
    interior point and its certificate."""
    used = 0
    for problem in sample_problems():
        f = build_formulation(problem, 4)
        expected = reference(f)
        for newton in ("on", "off", "auto"):
            result = solve("socp-ipm", f, newton=newton)
            assert agrees(result.status, expected.status), (problem.name, newton)
            if expected.status is Status.OPTIMAL:
                assert relative_gap(result, expected) <= 1e-8, (problem.name, newton)
                assert score(f, result.forces).cone_violation <= 1e-9
                steps = result.info["newton_steps"]
                if newton == "off" or (newton == "auto" and f.n_contacts < 3):
                    assert steps == 0
                elif steps == result.iterations:  # answered by the Newton stage alone
                    used += 1
    assert used >= 8
    result = solve("socp-ipm", build_formulation(cannot_hold_problem(), 4), newton="on")
    assert result.status in NO_FORCES and "a dual ray" in result.message


@pytest.mark.parametrize("n", [3, 5])
def test_socp_ipm_warm_start_is_the_newton_stage_from_the_previous_dual(n):
    """The warm state is the dual in force units: the same problem again needs a step at most, a nearby
    one a few, with the cold answer's objective; a warm start of the wrong shape is a cold solve."""
    problem = sphere_problem(2, n)
    first = build_formulation(problem, 4)
    previous = solve("socp-ipm", first, newton="off")  # an interior-point answer's dual works too
    assert previous.warm_state.shape == (3 * n,)
    assert solve("socp-ipm", first, previous.warm_state).iterations <= 1  # the IPM stops near, not at, the optimum
    nearby = first.with_wrench(problem.with_wrench(problem.wrench * 1.1))
    cold, warm = solve("socp-ipm", nearby), solve("socp-ipm", nearby, previous.warm_state)
    assert warm.status is Status.OPTIMAL and 0 < warm.iterations <= 4
    assert relative_gap(warm, cold) <= 1e-8 and score(nearby, warm.forces).cone_violation <= 1e-9
    ignored = solve("socp-ipm", nearby, np.zeros(5))
    assert ignored.iterations == cold.iterations
    np.testing.assert_array_equal(ignored.forces, cold.forces)


def test_the_numpy_fallback_runs_the_same_method():
    for problem, newton in ((paper_example(1), "auto"), (sphere_problem(1, 5), "on")):
        f = build_formulation(problem, 4)
        compiled = solve("socp-ipm", f, newton=newton)
        interpreted = solve("socp-ipm", f, backend="numpy", newton=newton)
        assert compiled.status is interpreted.status is Status.OPTIMAL
        assert abs(compiled.iterations - interpreted.iterations) <= 1
        np.testing.assert_allclose(compiled.forces, interpreted.forces, atol=1e-7)


def test_fista_meets_its_stopping_rule_against_the_reference():
    for problem in sample_problems():
        f = build_formulation(problem, 4)
        expected, result = reference(f), solve("dual-exact-fista", f)
        if expected.status is Status.OPTIMAL:
            assert result.status is Status.OPTIMAL, (problem.name, result.message)
            assert relative_gap(result, expected) <= 10 * ACCURACY["mid"], problem.name
            assert score(f, result.forces).cone_violation <= ACCURACY["mid"]


def test_the_paper_step_on_the_exact_cone_numpy_and_numba_run_the_same_iterates():
    for example, steps in ((1, 732), (2, 1775)):  # recorded on the paper's examples (m plays no part)
        f = build_formulation(paper_example(example), 12)
        numpy_result = solve("paper-dual-exact", f)
        numba_result = solve("paper-dual-exact", f, backend="numba")
        assert numpy_result.iterations == numba_result.iterations == steps
        np.testing.assert_allclose(numpy_result.forces, numba_result.forces, rtol=0, atol=1e-12)
        # its stop ||dlam|| < 1e-4 leaves an objective error of the paper-dual's order, not more
        assert relative_gap(numpy_result, reference(f)) < 1e-3


def test_the_dual_cone_projection_is_the_moreau_projection():
    """P(x) lies in C^* (friction 1/mu), x - P(x) in its polar cone -C, and the two are orthogonal;
    the numpy and compiled projections agree."""
    from graspbench.methods.compiled.cone_kernels import project_dual_cone as compiled_projection
    from graspbench.methods.native.paper_dual_exact import project_dual_cone

    rng = np.random.default_rng(0)
    mu = rng.uniform(0.2, 1.5, size=50)
    x = rng.normal(size=150) * 3.0
    p = project_dual_cone(x, mu)
    q = x.copy()
    compiled_projection(q, mu)
    np.testing.assert_allclose(p, q, atol=1e-14)
    pp, rest = p.reshape(-1, 3), (x - p).reshape(-1, 3)
    assert np.all(np.hypot(pp[:, 1], pp[:, 2]) <= pp[:, 0] / mu + 1e-12)  # in C^*
    assert np.all(np.hypot(rest[:, 1], rest[:, 2]) <= -mu * rest[:, 0] + 1e-12)  # in -C
    np.testing.assert_allclose(np.sum(pp * rest, axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(project_dual_cone(p, mu), p, atol=1e-14)


@pytest.mark.parametrize("name", ["paper-dual-exact", "dual-exact-fista", "socp-ipm", "dual-exact-newton"])
def test_warm_start_along_a_trajectory_saves_iterations(name):
    problem = sphere_problem(2, 4)
    first = build_formulation(problem, 4)
    second = first.with_wrench(problem.with_wrench(problem.wrench * 1.02))
    previous = solve(name, first)
    cold, warm = solve(name, second), solve(name, second, previous.warm_state)
    assert cold.status is warm.status is Status.OPTIMAL
    assert warm.iterations < cold.iterations
    assert abs(np.linalg.norm(warm.forces) - np.linalg.norm(cold.forces)) <= 1e-3 * np.linalg.norm(cold.forces)


@pytest.mark.parametrize("name", sorted(SECOND_ORDER))
@pytest.mark.parametrize("scale", [1e-6, 1e6])
def test_second_order_methods_scale_with_the_wrench(name, scale):
    """The cones are homogeneous: scaling w scales the optimal forces (the kernels solve at the
    force scale, so their tolerances are relative)."""
    problem = sphere_problem(1, 5)
    base = solve(name, build_formulation(problem, 4))
    scaled = solve(name, build_formulation(problem.with_wrench(problem.wrench * scale), 4))
    assert base.status is scaled.status is Status.OPTIMAL
    np.testing.assert_allclose(scaled.forces / scale, base.forces, rtol=0, atol=1e-7 * np.abs(base.forces).max())


def test_list_methods_states_warm_start(capsys):
    from graspbench.runners.cli import main

    assert main(["list", "methods"]) == 0
    lines = {line.split()[0]: line.split() for line in capsys.readouterr().out.splitlines()[1:]}
    assert all(lines[name][5] == "yes" for name in EXACT_METHODS)


# --- dual-exact-newton ---------------------------------------------------------------------------


def test_newton_answers_most_grasps_alone_in_few_steps():
    """The six-multiplier Newton method answers without its fallback on most sample grasps, in a
    handful of steps, and its forces lie on or inside the cones by construction."""
    alone, steps = 0, []
    for problem in sample_problems():
        f = build_formulation(problem, 4)
        result = solve("dual-exact-newton", f)
        if result.status is Status.OPTIMAL and "fallback" not in result.info:
            alone += 1
            steps.append(result.iterations)
            assert score(f, result.forces).cone_violation <= 1e-12
    assert alone >= 12 and np.median(steps) <= 10


@pytest.mark.parametrize("seed", [18, 48])
def test_newton_gives_up_to_the_interior_point_not_to_a_wrong_answer(seed):
    """A grasp close to infeasibility (the dual far out): after max_iter steps the interior point
    answers in the same call, and agrees with the reference; with fallback=off the status is
    iteration_limit, never a guess."""
    f = build_formulation(sphere_problem(seed, 3), 4)
    expected, result = reference(f), solve("dual-exact-newton", f)
    assert result.info["fallback"] == "ipm" and result.info["newton_steps"] == 20
    assert expected.status is result.status is Status.OPTIMAL
    assert relative_gap(result, expected) <= 1e-8 and score(f, result.forces).cone_violation <= 1e-9
    alone = solve("dual-exact-newton", f, fallback="off")
    assert alone.status is Status.ITERATION_LIMIT and alone.forces is None


def test_newton_numpy_and_numba_take_the_same_steps():
    for problem in (paper_example(1), sphere_problem(1, 5), pinch_problem()):
        f = build_formulation(problem, 4)
        compiled = solve("dual-exact-newton", f)
        interpreted = solve("dual-exact-newton", f, backend="numpy")
        assert compiled.status is interpreted.status is Status.OPTIMAL
        assert abs(compiled.iterations - interpreted.iterations) <= 1
        np.testing.assert_allclose(compiled.forces, interpreted.forces, atol=1e-8)


def test_newton_build_solves_again_and_update_moves_it_to_a_new_wrench():
    """solve_built twice on one build gives the same answer, the first not overwritten; update()
    of a build to a trajectory step answers as a fresh build of that step."""
    cls = get_method("dual-exact-newton")
    options = cls.resolve_options()
    method = cls()
    method.prepare(options)
    problem = sphere_problem(2, 5)
    f = build_formulation(problem, 4)
    built = method.build(f, options)
    first = method.to_result(built, method.solve_built(built, options), options)
    kept = first.forces.copy()
    second = method.to_result(built, method.solve_built(built, options), options)
    assert first.status is second.status is Status.OPTIMAL and first.iterations == second.iterations
    np.testing.assert_array_equal(first.forces, kept)
    np.testing.assert_array_equal(second.forces, kept)
    step = f.with_wrench(problem.with_wrench(problem.wrench * 1.05))
    assert method.update(built, step, options)
    moved = method.to_result(built, method.solve_built(built, options), options)
    fresh = method.solve(step, options)
    assert moved.status is Status.OPTIMAL and moved.iterations == fresh.iterations
    np.testing.assert_allclose(moved.forces, fresh.forces, atol=1e-12)
    warm = method.to_result(built, method.solve_built(built, options, first.warm_state), options)
    assert warm.status is Status.OPTIMAL and warm.iterations < fresh.iterations
    assert relative_gap(warm, fresh) <= 1e-8


def test_newton_certificate_is_checked_again_in_numpy():
    """An infeasible grasp's certificate holds in numpy: every balancing force inside the cones
    would be larger than the radius the message states; a wrong ray is not reported infeasible."""
    from graspbench.methods.native.dual_exact_newton import newton_certificate_radius

    f = build_formulation(cannot_hold_problem(), 4)
    result = solve("dual-exact-newton", f)
    assert result.status in NO_FORCES and ("certificate" in result.message or "dual ray" in result.message)
    assert newton_certificate_radius(f, np.zeros(6)) == 0.0
    assert newton_certificate_radius(f, f.wrench) == 0.0  # v.w > 0: no bound
    assert newton_certificate_radius(f, -f.wrench) > 0.0


def test_newton_agrees_with_the_reference_on_160_sphere_grasps():
    """The README's accuracy row: on 40 sphere grasps per n = 3, 4, 5, 8 the same status as
    socp-clarabel at high accuracy, and every optimal answer within the bench's bar (gap <= 1e-8,
    cone violation <= 1e-9) with a residual <= 1e-10; where Clarabel fails, an optimal answer of
    ours must still balance the wrench inside the cones."""
    counts = {"optimal": 0, "infeasible": 0, "fallback": 0}
    for n in (3, 4, 5, 8):
        for seed in range(40):
            f = build_formulation(sphere_problem(seed, n), 4)
            expected, result = reference(f), solve("dual-exact-newton", f)
            counts["fallback"] += "fallback" in result.info
            if expected.status in (Status.OPTIMAL, Status.INFEASIBLE):
                assert agrees(result.status, expected.status), (n, seed, result.message)
                counts[str(expected.status)] += 1
            if result.status is Status.OPTIMAL:
                metrics = score(f, result.forces)
                assert metrics.cone_violation <= 1e-9 and metrics.equilibrium_residual <= 1e-10, (n, seed)
                if expected.status is Status.OPTIMAL:
                    assert relative_gap(result, expected) <= 1e-8, (n, seed)
    assert counts["optimal"] >= 135 and counts["infeasible"] >= 15 and counts["fallback"] <= 4  # 142, 18, 1


def test_newton_at_a_tiny_friction_coefficient_keeps_the_boundary_contacts():
    """mu = 1e-17: the cones are nearly rays, and a contact on a cone's boundary must still count in
    the Newton matrix (its curvature c is about mu, far below 1 + c's rounding). A push through the
    centre of a sphere is held by normal forces alone: optimal without the fallback, no pulling
    normal force, no tangential force, and the objective of mu = 1e-12 (continuity)."""
    base = sphere_problem(3, 8, mu=1e-17)
    push = base.with_wrench([0.2, -0.1, 0.3, 0.0, 0.0, 0.0])
    result = solve("dual-exact-newton", build_formulation(push, 4), fallback="off")
    assert result.status is Status.OPTIMAL, result.message
    forces = result.forces.reshape(-1, 3)
    scale = np.linalg.norm(result.forces)
    assert forces[:, 0].min() >= -1e-12 * scale and np.abs(forces[:, 1:]).max() <= 1e-9 * scale
    nearby = sphere_problem(3, 8, mu=1e-12).with_wrench(push.wrench)
    other = solve("dual-exact-newton", build_formulation(nearby, 4), fallback="off")
    assert other.status is Status.OPTIMAL and relative_gap(result, other) <= 1e-6


def test_newton_warm_starts_that_lead_nowhere_are_retried_cold():
    """A tiny multiple of the optimal dual (its certificate test uses the driver's force scale, so
    it cannot claim a ray the driver rejects) and an absurd one (phi overflows) both end optimal,
    without the fallback."""
    f = build_formulation(sphere_problem(2, 5), 4)
    cold = solve("dual-exact-newton", f)
    for factor in (1e-13, 1e200):
        warm = solve("dual-exact-newton", f, cold.warm_state * factor, fallback="off")
        assert warm.status is Status.OPTIMAL, (factor, warm.message)
        assert relative_gap(warm, cold) <= 1e-8


def test_newton_says_which_way_it_failed_without_the_fallback():
    f = build_formulation(sphere_problem(18, 3), 4)  # near infeasibility: the dual lies far out
    capped = solve("dual-exact-newton", f, fallback="off", max_iter=3)
    assert capped.status is Status.ITERATION_LIMIT and "max_iter=3" in capped.message


def test_newton_max_iter_has_a_ceiling():
    from graspbench.methods import OptionError

    cls = get_method("dual-exact-newton")
    with pytest.raises(OptionError, match="at most 10000"):
        cls.check_options(cls.resolve_options({"max_iter": 2**63 - 1}))
