"""dual-active-set with normal bounds and torque rows as faces and on soft-finger pyramids
(methods.native.limit_rows) against an independent cvxpy/Clarabel model of the same linearized QP
(tests/contact_cases.py: the faces are the formulation's, P = F W in the contacts' own forces, the
linearization being tested with the model; the bounds, torque limits, objective and equilibrium are
written from the problem's raw data): optima, infeasible grasps, warm starts and trajectory updates."""

from __future__ import annotations

import numpy as np
import pytest
from graspbench.methods import Status, get_method
from graspbench.problems import build_formulation

from .contact_cases import objective, random_problem, reference

FACES = 4


def pyramid_in_forces(formulation) -> np.ndarray:
    return np.asarray(formulation.face_matrix) * np.asarray(formulation.weights)[None, :]


def check(problem, result, formulation) -> str:
    status, _, value = reference(problem, pyramid_in_forces(formulation))
    if status == "optimal":
        assert result.status is Status.OPTIMAL, (result.status, result.message)
        f = np.asarray(result.forces)
        g = problem.grasp
        scale = max(1.0, float(np.linalg.norm(problem.wrench)))
        assert np.linalg.norm(g.grasp_matrix @ f + problem.wrench) <= 1e-8 * scale
        assert np.all(pyramid_in_forces(formulation) @ f <= 1e-8 * scale)
        lim, upper = g.limit_rows()
        assert np.all(lim @ f <= upper + 1e-8 * scale)
        assert objective(problem, f) == pytest.approx(value, rel=1e-6, abs=1e-9)
    elif status == "infeasible":
        assert result.status is Status.INFEASIBLE, (result.status, result.message)
    return status


@pytest.mark.parametrize(
    ("soft", "bounds", "torque"),
    [(0.0, True, False), (0.7, True, False), (0.7, False, False), (0.0, False, True), (0.7, True, True)],
)
def test_agrees_with_an_independent_model(soft: float, bounds: bool, torque: bool) -> None:
    rng = np.random.default_rng(int(10 * soft) + 2 * bounds + torque)
    method = get_method("dual-active-set")()
    options = method.resolve_options({})
    seen: dict[str, int] = {}
    for _ in range(40):
        problem = random_problem(rng, int(rng.integers(2, 6)), soft, bounds, torque, float(rng.choice([0.3, 1.0])))
        f = build_formulation(problem, FACES)
        status = check(problem, method.solve(f, options), f)
        seen[status] = seen.get(status, 0) + 1
    assert seen.get("optimal", 0) >= 8, seen
    if bounds or torque:
        assert seen.get("infeasible", 0) >= 2, seen


def test_the_numpy_backend_takes_the_same_path() -> None:
    rng = np.random.default_rng(4)
    method = get_method("dual-active-set")()
    compiled, plain = method.resolve_options({}), method.resolve_options({"backend": "numpy"})
    for _ in range(10):
        problem = random_problem(rng, 3, 0.5, True, True, 0.5)
        f = build_formulation(problem, FACES)
        a, b = method.solve(f, compiled), method.solve(f, plain)
        assert a.status is b.status
        if a.status is Status.OPTIMAL:
            np.testing.assert_allclose(a.forces, b.forces, atol=1e-10)


def test_warm_starts_and_trajectory_updates() -> None:
    rng = np.random.default_rng(8)
    method = get_method("dual-active-set")()
    options = method.resolve_options({})
    done = 0
    while done < 5:
        problem = random_problem(rng, 4, 0.5, True, False, 0.3)
        f = build_formulation(problem, FACES)
        cold = method.solve(f, options)
        if cold.status is not Status.OPTIMAL:
            continue
        assert cold.multipliers.shape == (f.reduced_matrix.shape[0] + f.limit_matrix.shape[0],)
        warm = method.solve(f, options, warm_start=cold.warm_state)
        assert warm.status is Status.OPTIMAL and warm.iterations <= 1
        np.testing.assert_allclose(warm.forces, cold.forces, atol=1e-10)
        step = problem.with_wrench(problem.wrench * 1.05)
        built = method.build(f, options)
        moved = f.with_wrench(step)
        assert method.update(built, moved, options)
        again = method.to_result(built, method.solve_built(built, options, cold.warm_state), options)
        fresh = method.solve(build_formulation(step, FACES), options)
        assert again.status is fresh.status
        if fresh.status is Status.OPTIMAL:
            np.testing.assert_allclose(again.forces, fresh.forces, atol=1e-9)
        done += 1


def test_the_pyramid_batch_agrees_with_the_one_problem_path() -> None:
    from graspbench.methods.native.batched import solve_batch

    rng = np.random.default_rng(12)
    problems = [random_problem(rng, 3, 0.0, True, True, float(rng.choice([0.3, 1.0]))) for _ in range(20)]
    batch = solve_batch(problems, FACES)
    method = get_method("dual-active-set")()
    options = method.resolve_options({})
    for k, problem in enumerate(problems):
        one = method.solve(build_formulation(problem, FACES), options)
        assert batch.statuses[k] is one.status
        if one.status is Status.OPTIMAL:
            np.testing.assert_allclose(batch.forces[k], one.forces, atol=1e-12)
    assert Status.OPTIMAL in batch.statuses and Status.INFEASIBLE in batch.statuses
