"""Batched solving (issue 6, target 5): the compiled batch loop gives the per-grasp answers."""

import numpy as np
import pytest
from graspbench.methods import Status, get_method
from graspbench.problems import build_formulation
from graspbench.runners.scoring import score

from .grasps import cannot_hold_problem, pinch_problem, sphere_problem

pytest.importorskip("numba")
from graspbench.methods.native.batched import prepare_batch, solve_batch


@pytest.fixture(scope="module", autouse=True)
def compiled():
    prepare_batch()


@pytest.mark.parametrize(("faces", "pyramid"), [(4, "outer"), (8, "inner"), (16, "outer")])
def test_batch_matches_the_pyramid_reference(faces, pyramid):
    problems = [sphere_problem(seed, n=4) for seed in range(60)]
    result = solve_batch(problems, faces, pyramid)
    ref = get_method("qp-clarabel")
    solved = 0
    for problem, forces, status in zip(problems, result.forces, result.statuses, strict=True):
        f = build_formulation(problem, faces, pyramid)
        expected = ref().solve(f, ref.resolve_options())
        if expected.status is Status.OPTIMAL:
            solved += 1
            assert status is Status.OPTIMAL
            assert np.linalg.norm(forces) == pytest.approx(np.linalg.norm(expected.forces), rel=1e-7)
            metrics = score(f, forces)
            assert metrics.equilibrium_residual < 1e-9 and metrics.pyramid_violation < 1e-9
        else:
            assert status is Status.INFEASIBLE
            assert np.all(np.isnan(forces))
    assert 10 < solved < 60  # the sample has both kinds


def test_batch_handles_rank_deficiency_and_infeasibility():
    twisted = pinch_problem().with_wrench([0, 0, 0, 1.0, 0, 0])  # outside range(G)
    result = solve_batch([pinch_problem(), twisted, pinch_problem()], 8)
    assert [str(s) for s in result.statuses] == ["optimal", "infeasible", "optimal"]
    assert np.array_equal(result.forces[0], result.forces[2])
    assert solve_batch([cannot_hold_problem()], 8).statuses == [Status.INFEASIBLE]


def test_batch_needs_one_size():
    with pytest.raises(ValueError, match="one size"):
        solve_batch([sphere_problem(0, n=3), sphere_problem(0, n=4)], 8)


def test_solve_batch_cli_matches_single_solves(tmp_path, capsys):
    import json

    from graspbench.problems import save_problem
    from graspbench.runners.cli import main

    paths = []
    for seed in range(6):
        path = tmp_path / f"p{seed}.json"
        save_problem(sphere_problem(seed, n=4), path)
        paths.append(str(path))
    assert main(["solve", *paths, "--batch", "--faces", "8", "--json"]) == 0
    batched = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert main(["solve", *paths, "--method", "qp-clarabel", "--faces", "8", "--json"]) == 0
    single = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["status"] for r in batched] == [r["status"] for r in single]
    for b, s in zip(batched, single, strict=True):
        if s["status"] == "optimal":
            assert b["objective"] == pytest.approx(s["objective"], rel=1e-7)
            assert b["metrics"]["equilibrium_residual"] < 1e-9
    mixed = tmp_path / "n3.json"
    save_problem(sphere_problem(0, n=3), mixed)
    assert main(["solve", paths[0], str(mixed), "--batch"]) == 2
    assert "one number of contacts" in capsys.readouterr().err


def _rank_five_problem():
    """Four contacts whose grasp matrix lost its last torque row: rank 5, a null space of 7."""
    from graspbench.problems import Grasp, GraspProblem

    base = sphere_problem(3, n=4)
    g = np.array(base.grasp.grasp_matrix)
    g[5] = 0.0
    wrench = np.array(base.wrench)
    wrench[5] = 0.0
    return GraspProblem.create(Grasp.from_matrix(g, base.grasp.mu), wrench)


def test_batch_blocks_threads_and_single_solves_agree(monkeypatch):
    """Grasps go LANES at a time through the lane setup, one at a time where a block holds a
    rank-deficient grasp or at the end of a share; every path, and every thread count, gives the
    single-grasp dual-active-set answer."""
    from graspbench.methods.compiled.setup_lanes import LANES
    from graspbench.methods.native import batched

    problems = [sphere_problem(seed, n=4) for seed in range(3 * LANES + 3)]
    problems[LANES + 2] = _rank_five_problem()  # the second block falls back to one at a time
    assert build_formulation(problems[LANES + 2], 8).rank == 5
    assert solve_batch(problems, 8).threads == 1  # too few grasps to wake a second thread
    monkeypatch.setattr(batched, "MIN_GRASPS_PER_THREAD", 1)
    results = [solve_batch(problems, 8, threads=threads) for threads in range(1, batched.max_threads() + 1)]
    assert [r.threads for r in results] == list(range(1, batched.max_threads() + 1))
    for other in results[1:]:
        assert np.array_equal(other.codes, results[0].codes)
        assert np.array_equal(other.forces, results[0].forces, equal_nan=True)
    single = get_method("dual-active-set")()
    options = single.resolve_options()
    single.prepare(options)
    statuses = results[0].statuses
    assert statuses[LANES + 2] is Status.OPTIMAL
    for problem, forces, status in zip(problems, results[0].forces, statuses, strict=True):
        expected = single.solve(build_formulation(problem, 8), options)
        assert status == expected.status
        if status is Status.OPTIMAL:
            np.testing.assert_allclose(forces, expected.forces, rtol=0, atol=1e-9 * np.linalg.norm(expected.forces))


def test_threads_must_fit_the_pool(tmp_path, capsys):
    import json

    from graspbench.methods.native.batched import check_threads, max_threads
    from graspbench.problems import save_problem
    from graspbench.runners.cli import main

    for bad in (0, -1, max_threads() + 1, 1.5, True):
        with pytest.raises(ValueError, match="threads must be an integer"):
            check_threads(bad)
    path = tmp_path / "p.json"
    save_problem(sphere_problem(0, n=4), path)
    assert main(["solve", str(path), "--batch", "--threads", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--threads: threads must be an integer" in err and "\n" not in err
    assert main(["solve", str(path), "--method", "qp-clarabel", "--threads", "2"]) == 2
    assert "--threads goes with --batch" in capsys.readouterr().err
    assert main(["solve", str(path), "--batch", "--threads", "1", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["status"] == "optimal" and record["threads"] == 1 and record["batched"]
