"""Batched exact cones (issue 13): the compiled batch of dual-exact-newton gives the single solves' answers."""

from __future__ import annotations

import json

import numpy as np
import pytest
from graspbench.methods import Status, get_method
from graspbench.problems import Grasp, GraspProblem, build_formulation, save_problem
from graspbench.problems.contract import NO_FORCES
from graspbench.runners.cli import main

from tests.grasps import cannot_hold_problem, pinch_problem, sphere_problem

pytest.importorskip("numba")

from graspbench.methods.native.batched_exact import prepare_exact_batch, solve_exact_batch


@pytest.fixture(scope="module", autouse=True)
def compiled():
    prepare_exact_batch()


def single(problem: GraspProblem):
    cls = get_method("dual-exact-newton")
    return cls().solve(build_formulation(problem, 4), cls.resolve_options())


def square_problem(forces: list[float]) -> GraspProblem:
    """A full-rank 6 x 6 grasp matrix: no null space, f = f_p."""
    g = np.random.default_rng(3).normal(size=(6, 6))
    return GraspProblem.create(Grasp.from_matrix(g, 0.5), -g @ np.array(forces), "square")


def test_batch_matches_single_solves_on_every_path():
    twisted = pinch_problem().with_wrench([0.0, 0.0, -0.2, 0.3, 0.0, 0.0])  # outside range(G)
    problems = [sphere_problem(seed, n=4) for seed in range(12)]
    result = solve_exact_batch(problems, threads=1)
    for k, problem in enumerate(problems):
        expected = single(problem)
        # the batch keeps no ray to tell an exact Farkas certificate from a radius: forces_unbounded
        assert result.statuses[k] is expected.status or (
            expected.status in NO_FORCES and result.statuses[k] is Status.FORCES_UNBOUNDED)
        if expected.status is Status.OPTIMAL:
            np.testing.assert_allclose(result.forces[k], expected.forces, atol=1e-9)
        else:
            assert np.all(np.isnan(result.forces[k]))
    pinch = solve_exact_batch([pinch_problem(), twisted, pinch_problem()])
    assert pinch.statuses == [Status.OPTIMAL, Status.FORCES_UNBOUNDED, Status.OPTIMAL]
    np.testing.assert_allclose(pinch.forces[0], single(pinch_problem()).forces, atol=1e-9)
    assert solve_exact_batch([cannot_hold_problem()]).statuses == [Status.FORCES_UNBOUNDED]
    inside, outside = [1.0, 0.1, -0.2, 2.0, 0.3, 0.3], [1.0, 0.9, 0.0, 2.0, 0.3, 0.3]
    square = solve_exact_batch([square_problem(inside), square_problem(outside)])
    assert square.statuses == [Status.OPTIMAL, Status.FORCES_UNBOUNDED]
    np.testing.assert_allclose(square.forces[0], inside, atol=1e-9)


def test_batch_threads_agree(monkeypatch):
    import graspbench.methods.native.batched as batched  # the thread sharing both batches use

    problems = [sphere_problem(seed, n=3) for seed in range(40)]
    one = solve_exact_batch(problems, threads=1)
    most = batched.max_threads()
    if most == 1:
        pytest.skip("one core: no second thread to compare")
    monkeypatch.setattr(batched, "MIN_GRASPS_PER_THREAD", 1)
    many = solve_exact_batch(problems, threads=most)
    assert many.threads == most
    assert many.statuses == one.statuses
    np.testing.assert_array_equal(np.nan_to_num(many.forces), np.nan_to_num(one.forces))


def test_batch_needs_one_size():
    with pytest.raises(ValueError, match="one size"):
        solve_exact_batch([sphere_problem(0, n=3), sphere_problem(0, n=4)])


def test_solve_batch_cone_exact_cli(tmp_path, capsys):
    paths = []
    for seed in range(5):
        path = tmp_path / f"p{seed}.json"
        save_problem(sphere_problem(seed, n=4), path)
        paths.append(str(path))
    assert main(["solve", *paths, "--batch", "--cone", "exact", "--json"]) == 0
    batched = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert main(["solve", *paths, "--method", "socp-clarabel", "--json"]) == 0
    reference = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    no_forces = {str(s) for s in NO_FORCES}
    pairs = list(zip(batched, reference, strict=True))
    same = [b["status"] == r["status"] or {b["status"], r["status"]} <= no_forces for b, r in pairs]
    assert all(same), [(b["status"], r["status"]) for b, r in zip(batched, reference, strict=True)]
    for b, r in zip(batched, reference, strict=True):
        assert b["method"] == "dual-exact-newton" and b["batched"]
        if r["status"] == "optimal":
            assert b["objective"] == pytest.approx(r["objective"], rel=1e-8)
            assert b["metrics"]["cone_violation"] <= 1e-9
    assert main(["solve", paths[0], "--cone", "exact"]) == 2
    assert "--cone goes with --batch" in capsys.readouterr().err
    assert main(["solve", paths[0], "--batch", "--cone", "exact", "--method", "qp-daqp"]) == 2
    assert "dual-exact-newton" in capsys.readouterr().err


def test_batch_takes_the_methods_fallback_and_refuses_the_numpy_backend(tmp_path, capsys):
    near = sphere_problem(18, n=3)  # the Newton method gives up on it
    assert solve_exact_batch([near]).statuses == [Status.OPTIMAL]
    assert solve_exact_batch([near], fallback=False).statuses == [Status.ITERATION_LIMIT]
    path = tmp_path / "near.json"
    save_problem(near, path)
    assert main(["solve", str(path), "--batch", "--cone", "exact", "--option", "fallback=off", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["status"] == "iteration_limit"
    assert main(["solve", str(path), "--batch", "--cone", "exact", "--option", "backend=numpy"]) == 2
    assert "backend=numpy does not apply to a batch" in capsys.readouterr().err
