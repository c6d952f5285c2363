"""dual-exact-newton on soft-finger contacts and normal bounds (methods.compiled.contact_newton)
against an independent cvxpy/Clarabel model (tests/contact_cases.py): optima, infeasible grasps
(bounds that put the wrench out of reach), both backends, warm starts, the unsupported torque rows."""

from __future__ import annotations

import numpy as np
import pytest
from graspbench.methods import Status, get_method
from graspbench.problems import build_formulation
from graspbench.problems.model import Contact, Grasp, GraspProblem

from .contact_cases import objective, random_problem, reference

NO_FORCES = (Status.INFEASIBLE, Status.FORCES_UNBOUNDED)


def solve(problem: GraspProblem, **options: object):
    method = get_method("dual-exact-newton")()
    resolved = method.resolve_options(options)
    return method.solve(build_formulation(problem, 4), resolved)


def check_against_reference(problem: GraspProblem, result) -> str:
    status, _, value = reference(problem)
    if status == "optimal":
        assert result.status is Status.OPTIMAL, (result.status, result.message)
        f = np.asarray(result.forces)
        g = problem.grasp
        assert np.linalg.norm(g.grasp_matrix @ f + problem.wrench) <= 1e-7 * max(1.0, np.linalg.norm(problem.wrench))
        for i, fi in enumerate(g.split_forces(f)):
            mu, mu_t = g.mu[i], g.torsion[i]
            tangential = np.hypot(fi[1] / mu, fi[2] / mu)
            use = np.hypot(tangential, fi[3] / mu_t) if mu_t > 0 else tangential
            assert use <= fi[0] * (1 + 1e-9) + 1e-10
            assert g.min_normal[i] * (1 - 1e-9) - 1e-10 <= fi[0] <= g.max_normal[i] * (1 + 1e-9) + 1e-10
        assert objective(problem, f) == pytest.approx(value, rel=1e-6, abs=1e-9)
    elif status == "infeasible":
        assert result.status in NO_FORCES, (result.status, result.message)
    return status


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_soft_and_bounded_problems_agree_with_an_independent_model(backend: str) -> None:
    rng = np.random.default_rng(22)
    seen: dict[str, int] = {}
    count = 60 if backend == "numba" else 15
    for _ in range(count):
        problem = random_problem(rng, int(rng.integers(2, 6)), load=float(rng.choice([0.3, 1.0, 3.0])))
        status = check_against_reference(problem, solve(problem, backend=backend))
        seen[status] = seen.get(status, 0) + 1
    assert seen.get("optimal", 0) >= count // 4 and seen.get("infeasible", 0) >= count // 8, seen


def test_soft_contacts_without_bounds_and_point_contacts_with_bounds() -> None:
    rng = np.random.default_rng(5)
    for k in range(30):
        soft_only = k % 2 == 0
        problem = random_problem(rng, int(rng.integers(2, 5)), soft=0.8 if soft_only else 0.0, bounds=not soft_only)
        check_against_reference(problem, solve(problem))


def test_a_pinch_holds_a_twist_only_through_torsion() -> None:
    # two opposed fingers, a moment about their axis: infeasible with point contacts
    def pinch(torsion: float | None, max_normal: float | None = None) -> GraspProblem:
        contacts = [
            Contact.create([0.02, 0, 0], [-1, 0, 0], 0.5, None, "a", torsion, None, max_normal),
            Contact.create([-0.02, 0, 0], [1, 0, 0], 0.5, None, "b", torsion, None, max_normal),
        ]
        return GraspProblem.create(Grasp.from_contacts(contacts), [0, 0, -1.0, 0.01, 0, 0])

    assert solve(pinch(0.01)).status is Status.OPTIMAL
    check_against_reference(pinch(0.01), solve(pinch(0.01)))
    # the same with a force limit below what the moment needs: out of reach, certified
    limited = pinch(0.01, max_normal=0.6)
    assert reference(limited)[0] == "infeasible"
    assert solve(limited).status is Status.INFEASIBLE


def test_a_warm_start_reaches_the_same_answer() -> None:
    rng = np.random.default_rng(9)
    method = get_method("dual-exact-newton")()
    options = method.resolve_options({})
    done = 0
    while done < 5:
        problem = random_problem(rng, 4, load=0.5)
        cold = method.solve(build_formulation(problem, 4), options)
        if cold.status is not Status.OPTIMAL:
            continue
        warm = method.solve(build_formulation(problem, 4), options, warm_start=cold.warm_state)
        assert warm.status is Status.OPTIMAL and warm.iterations <= 1
        np.testing.assert_allclose(warm.forces, cold.forces, atol=1e-8)
        done += 1


def test_torque_rows_are_declared_unsupported() -> None:
    method = get_method("dual-exact-newton")()
    assert {"soft", "normal_bounds"} <= method.supports and "torque_limits" not in method.supports
    problem = random_problem(np.random.default_rng(1), 3, torque=True)
    assert solve(problem).status is Status.UNSUPPORTED


def test_the_exact_batch_agrees_with_the_one_problem_path() -> None:
    from graspbench.methods.native.batched_exact import solve_exact_batch

    rng = np.random.default_rng(31)
    # one contact layout: soft, point, soft (bounds drawn per grasp)
    problems = []
    while len(problems) < 40:
        p = random_problem(rng, 3, soft=0.7, load=float(rng.choice([0.3, 1.0, 3.0])))
        if list(p.grasp.dims) == [4, 3, 4]:
            problems.append(p)
    batch = solve_exact_batch(problems)
    statuses = batch.statuses
    for k, problem in enumerate(problems):
        one = solve(problem)
        if one.status is Status.OPTIMAL:
            assert statuses[k] is Status.OPTIMAL
            np.testing.assert_allclose(batch.forces[k], one.forces, atol=1e-7 * max(1.0, np.linalg.norm(one.forces)))
        else:
            assert (statuses[k] in NO_FORCES) == (one.status in NO_FORCES), (statuses[k], one.status)
    assert Status.OPTIMAL in statuses and Status.INFEASIBLE in statuses
    with pytest.raises(ValueError, match="layout"):
        solve_exact_batch([problems[0], random_problem(rng, 3, soft=0.0)])


def test_the_realtime_solver_agrees_with_the_one_problem_path() -> None:
    from graspbench.methods.realtime import RealtimeSolver

    rng = np.random.default_rng(41)
    torsion, lo, hi = [0.01, None, 0.02, None], [None, 0.1, None, None], [3.0, None, 2.5, None]
    solver = RealtimeSolver("dual-exact-newton", 4, torsion=torsion, min_normal=lo, max_normal=hi)
    seen = set()
    for _ in range(30):
        contacts = []
        for i in range(4):
            p = rng.normal(size=3)
            p *= 0.05 / np.linalg.norm(p)
            contacts.append(Contact.create(p, -p / 0.05, 0.6, None, f"c{i}", torsion[i], lo[i], hi[i]))
        wrench = rng.normal(size=6) * rng.choice([0.2, 0.5, 2.0])
        wrench[3:] *= 0.03
        problem = GraspProblem.create(Grasp.from_contacts(contacts), wrench)
        status, f = solver.solve(problem.grasp.grasp_matrix, problem.wrench, 0.6)
        one = solve(problem)
        seen.add(one.status)
        assert (status is Status.OPTIMAL) == (one.status is Status.OPTIMAL), (status, one.status)
        if status is Status.OPTIMAL:
            np.testing.assert_allclose(f, one.forces, atol=1e-7 * max(1.0, np.linalg.norm(one.forces)))
            status, f = solver.step(problem.wrench * 0.98)
            again = solve(problem.with_wrench(problem.wrench * 0.98))
            assert status is again.status
            if status is Status.OPTIMAL:
                np.testing.assert_allclose(f, again.forces, atol=1e-7 * max(1.0, np.linalg.norm(again.forces)))
        else:
            assert (status in NO_FORCES) == (one.status in NO_FORCES)
    assert Status.OPTIMAL in seen
    with pytest.raises(ValueError, match="6 x 14"):
        solver.solve(np.zeros((6, 12)), np.zeros(6), 0.6)
    with pytest.raises(ValueError, match="min_normal"):
        RealtimeSolver("dual-exact-newton", 2, min_normal=[2.0, None], max_normal=[1.0, None])


def test_bounds_far_above_the_forces_change_nothing() -> None:
    # max_normal = 1e9 N on a 1 N load: the support functions are huge, the certificate must not be
    rng = np.random.default_rng(77)
    done = 0
    while done < 10:
        free = random_problem(rng, 4, soft=0.5, bounds=False, load=0.5)
        first = solve(free)
        if first.status is not Status.OPTIMAL:
            continue
        contacts = [
            Contact.create(c.position, c.normal, c.mu, (c.t1, c.t2), f"c{i}", c.torsion, None, 1e9)
            for i, c in enumerate(free.grasp.contacts)
        ]
        capped = GraspProblem.create(Grasp.from_contacts(contacts), free.wrench)
        second = solve(capped)
        assert second.status is Status.OPTIMAL, second.message
        np.testing.assert_allclose(second.forces, first.forces, atol=1e-8)
        done += 1


@pytest.mark.parametrize("cone", ["exact", "pyramid"])
def test_solve_batch_takes_contact_models(cone: str, capsys) -> None:
    import json
    from pathlib import Path

    from graspbench.runners.cli import main

    pinch = str(Path(__file__).resolve().parents[1] / "problems" / "examples" / "soft-pinch.json")
    assert main(["solve", "--batch", pinch, pinch, "--cone", cone, "--json"]) == 0
    records = [json.loads(line) for line in capsys.readouterr().out.strip().splitlines()]
    assert [r["status"] for r in records] == ["optimal", "optimal"]
    assert [len(f) for f in records[0]["forces"]] == [4, 4]
