"""The compiled dual active set's entry points (methods.compiled.kernels): on R (``dual_active_set``), on
the grasp's faces (``dual_active_set_grasp``) and in a prepared workspace (``solve_prepared``)
agree on statuses and forces; the faces path keeps rank-deficient G, null_dim = 0 and Farkas
certificates exact; a reused workspace gives the answers of a fresh one (trajectories, and a
workspace moved to another grasp)."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from graspbench.methods import Status, get_method
from graspbench.methods.native.dual_active_set import DEPENDENCE_TOLERANCE, NO_ACTIVE_SET
from graspbench.methods.native.reduced_dual import CERTIFICATE_RADIUS, farkas_radius, force_scale
from graspbench.problems import Grasp, GraspProblem, build_formulation
from graspbench.runners.scoring import score

from .grasps import cannot_hold_problem, pinch_problem, sphere_problem

pytestmark = pytest.mark.skipif(importlib.util.find_spec("numba") is None, reason="numba not installed")

ACCURACY = 1e-9
MAX_ITER = 10_000


@pytest.fixture(scope="module")
def kernels():
    from graspbench.methods.compiled import kernels as _kernels

    return _kernels


def reference(formulation):
    cls = get_method("qp-clarabel")
    return cls().solve(formulation, cls.resolve_options({"accuracy": "high"}))


def every_path(kernels, formulation, warm=NO_ACTIVE_SET) -> dict[str, tuple[int, int, np.ndarray, np.ndarray]]:
    """(code, iterations, forces, dual) from each entry point, the prepared one both ways."""
    arrays = kernels.grasp_arrays(formulation)
    out = {}
    forces, dual, _, its, code = kernels.dual_active_set(*arrays[:5], warm, ACCURACY, MAX_ITER, DEPENDENCE_TOLERANCE)
    out["dense"] = (code, its, forces, dual)
    forces, dual, _, its, code = kernels.dual_active_set_grasp(
        *arrays[:5], warm, ACCURACY, MAX_ITER, DEPENDENCE_TOLERANCE, *arrays[5:]
    )
    out["grasp"] = (code, its, forces, dual)
    solve = kernels.prepared_entry()
    for structured in (True, False):
        grasp, wrench, work, iwork = prepare(kernels, formulation, structured)
        code = solve(grasp, wrench, work, iwork, warm)
        forces, dual, _ = kernels.prepared_results(work, iwork)
        out[f"prepared structured={structured}"] = (code, iwork[kernels.HEADER_ITERATIONS], forces.copy(), dual.copy())
    return out


def prepare(kernels, formulation, structured: bool, reuse: bool = True) -> tuple[np.ndarray, ...]:
    return kernels.prepare_grasp(
        formulation, ACCURACY, MAX_ITER, DEPENDENCE_TOLERANCE, reuse=reuse, structured=structured
    )


def sphere_cases() -> list[tuple[GraspProblem, int, str]]:
    return [
        (sphere_problem(seed, n), m, pyramid)
        for seed, n in enumerate((3, 4, 6, 9, 12))
        for m in (4, 8, 16)
        for pyramid in ("outer", "inner")
    ]


@pytest.mark.parametrize(("problem", "faces", "pyramid"), sphere_cases())
def test_every_path_agrees_with_the_reference(kernels, problem, faces, pyramid) -> None:
    formulation = build_formulation(problem, faces, pyramid)
    expected = reference(formulation)
    for name, (code, _, forces, dual) in every_path(kernels, formulation).items():
        if expected.status is Status.OPTIMAL:
            assert code == kernels.AS_OPTIMAL, name
            scored = score(formulation, forces)
            assert scored.objective == pytest.approx(score(formulation, expected.forces).objective, rel=1e-6), name
            assert scored.pyramid_violation <= 1e-8 and scored.equilibrium_residual <= 1e-9, name
            assert np.all(dual >= 0.0), name
        else:
            assert code == kernels.AS_INFEASIBLE, name
            assert farkas_radius(formulation, dual) > CERTIFICATE_RADIUS * force_scale(formulation), name


def test_faces_and_dense_forces_agree_to_rounding(kernels) -> None:
    for seed in range(6):
        formulation = build_formulation(sphere_problem(100 + seed, 8), 16)
        paths = every_path(kernels, formulation)
        codes = {code for code, _, _, _ in paths.values()}
        assert len(codes) == 1
        if codes == {kernels.AS_OPTIMAL}:
            first = paths["dense"][2]
            for name, (_, _, forces, _) in paths.items():
                np.testing.assert_allclose(
                    forces, first, rtol=0, atol=1e-9 * max(1.0, np.linalg.norm(first)), err_msg=name
                )


def test_rank_deficient_pinch_on_the_faces(kernels) -> None:
    formulation = build_formulation(pinch_problem(), 8)
    assert formulation.rank == 5
    expected = reference(formulation)
    assert expected.status is Status.OPTIMAL
    for name, (code, _, forces, _) in every_path(kernels, formulation).items():
        assert code == kernels.AS_OPTIMAL, name
        assert np.linalg.norm(formulation.grasp_matrix @ forces + formulation.wrench) <= 1e-9, name
        assert score(formulation, forces).objective == pytest.approx(
            score(formulation, expected.forces).objective, rel=1e-6
        ), name


@pytest.mark.parametrize("inside", [True, False])
def test_null_dim_zero_on_the_faces(kernels, inside: bool) -> None:
    """An invertible 6 x 6 G: f_p is the only balancing force; E is all of R^6."""
    rng = np.random.default_rng(11)
    g = rng.normal(size=(6, 6)) + 3.0 * np.eye(6)
    force = np.array([1.0, 0.1, -0.2, 2.0, 0.3, 0.4]) if inside else np.array([1.0, 0.9, 0.0, 2.0, 0.0, 0.0])
    formulation = build_formulation(GraspProblem.create(Grasp.from_matrix(g, 0.5), -g @ force), 8)
    assert formulation.null_dim == 0
    for name, (code, _, forces, dual) in every_path(kernels, formulation).items():
        if inside:
            assert code == kernels.AS_OPTIMAL, name
            np.testing.assert_allclose(forces, formulation.particular, atol=1e-9, err_msg=name)
        else:
            assert code == kernels.AS_INFEASIBLE, name
            assert farkas_radius(formulation, dual) > CERTIFICATE_RADIUS * force_scale(formulation), name


@pytest.mark.parametrize("faces", [4, 8])
def test_infeasible_certificates_on_the_faces(kernels, faces: int) -> None:
    formulation = build_formulation(cannot_hold_problem(), faces)
    assert formulation.equilibrium_feasible
    for name, (code, _, _, dual) in every_path(kernels, formulation).items():
        assert code == kernels.AS_INFEASIBLE, name
        assert farkas_radius(formulation, dual) > CERTIFICATE_RADIUS * force_scale(formulation), name


def test_prepared_workspace_along_a_trajectory(kernels) -> None:
    """One workspace for a whole trajectory: every warm step equals a cold solve in a fresh
    workspace, a repeated step takes no iteration, and the workspace moved to another grasp of
    the same size (kept factorization invalid) still gives that grasp's answer."""
    solve = kernels.solve_prepared  # through numba's dispatch here, the entry point in every_path
    problem = sphere_problem(3, 8)
    for structured in (True, False):
        grasp, _, work, iwork = prepare(kernels, build_formulation(problem, 16), structured)
        forces, _, active = kernels.prepared_results(work, iwork)
        warm = NO_ACTIVE_SET
        rng = np.random.default_rng(5)
        for _ in range(6):
            problem = problem.with_wrench(problem.wrench + rng.normal(size=6) * 0.01)
            formulation = build_formulation(problem, 16)
            code = solve(grasp, kernels.prepared_wrench(formulation), work, iwork, warm)
            k = iwork[kernels.HEADER_K]
            fresh = every_path(kernels, formulation)[f"prepared structured={structured}"]
            assert code == fresh[0] == kernels.AS_OPTIMAL
            np.testing.assert_allclose(forces, fresh[2], rtol=0, atol=1e-9)
            warm = active[:k].copy()
            again = solve(grasp, kernels.prepared_wrench(formulation), work, iwork, warm)
            assert iwork[kernels.HEADER_ITERATIONS] == 0 and again == kernels.AS_OPTIMAL
            np.testing.assert_allclose(forces, fresh[2], rtol=0, atol=1e-9)
        other = build_formulation(sphere_problem(4, 8), 16)
        other_grasp, other_wrench, _, _ = prepare(kernels, other, structured)
        code = solve(other_grasp, other_wrench, work, iwork, warm)
        fresh = every_path(kernels, other)[f"prepared structured={structured}"]
        assert code == fresh[0]
        if code == kernels.AS_OPTIMAL:
            np.testing.assert_allclose(forces, fresh[2], rtol=0, atol=1e-9)


def test_warm_active_sets_on_the_faces(kernels) -> None:
    formulation = build_formulation(sphere_problem(8, 6), 8)
    cold = kernels.dual_active_set_grasp(
        *kernels.grasp_arrays(formulation)[:5],
        NO_ACTIVE_SET,
        ACCURACY,
        MAX_ITER,
        DEPENDENCE_TOLERANCE,
        *kernels.grasp_arrays(formulation)[5:],
    )
    assert cold[4] == kernels.AS_OPTIMAL
    # its own active set, a reversed one with out-of-range and repeated rows: the same answer
    rows = formulation.reduced_matrix.shape[0]
    for warm in (cold[2], np.concatenate([cold[2][::-1], [rows + 3, -1], cold[2][:1]]).astype(np.int64)):
        for name, (code, its, forces, _) in every_path(kernels, formulation, warm).items():
            assert code == kernels.AS_OPTIMAL, name
            np.testing.assert_allclose(forces, cold[0], rtol=0, atol=1e-9, err_msg=name)
            if warm is cold[2]:
                assert its == 0, name


def test_interpreted_faces_path_same_answer(kernels) -> None:
    formulation = build_formulation(sphere_problem(2, 8), 16)
    arrays = kernels.grasp_arrays(formulation)
    assert kernels.uses_structure(*formulation.reduced_matrix.shape, formulation.n_vars)
    args = (*arrays[:5], NO_ACTIVE_SET, ACCURACY, MAX_ITER, DEPENDENCE_TOLERANCE, *arrays[5:])
    compiled = kernels.dual_active_set_grasp(*args)
    fallback = kernels.interpreted(kernels.dual_active_set_grasp)(*args)
    assert compiled[4] == fallback[4] == kernels.AS_OPTIMAL
    assert compiled[3] == fallback[3]
    np.testing.assert_allclose(fallback[0], compiled[0], rtol=0, atol=1e-9)


def test_structured_choice_on_the_grid(kernels) -> None:
    """R for the smallest grasps, the faces from n = 8 (m >= 16) and n = 12 on."""
    for n, m in ((8, 16), (8, 32), (12, 4), (16, 4), (32, 4), (32, 32)):
        assert kernels.uses_structure(n * m, 3 * n - 6, 3 * n), (n, m)
    for n, m in ((3, 4), (3, 32), (5, 16), (5, 32), (8, 4)):
        assert not kernels.uses_structure(n * m, 3 * n - 6, 3 * n), (n, m)


def test_faces_core_on_one_dense_block_is_the_reduced_problem(kernels) -> None:
    """active_set_core on R as one block (no E, x = h) solves what givens_core solves."""
    formulation = build_formulation(sphere_problem(6, 5), 8)
    r, b, basis, f_p, w, _, _ = kernels.grasp_arrays(formulation)
    rows, dim = r.shape
    qt, t, vectors, c, dual, active, is_active = kernels.active_set_workspace(rows, dim)
    tol = ACCURACY * max(1.0, np.linalg.norm(w))
    k, _, code = kernels.active_set_core(
        r.reshape(1, rows, dim),
        b,
        0,
        NO_ACTIVE_SET,
        0,
        tol,
        MAX_ITER,
        DEPENDENCE_TOLERANCE,
        qt,
        t,
        vectors,
        c,
        dual,
        active,
        is_active,
    )
    expected = kernels.dual_active_set(r, b, basis, f_p, w, NO_ACTIVE_SET, ACCURACY, MAX_ITER, DEPENDENCE_TOLERANCE)
    assert code == expected[4] == kernels.AS_OPTIMAL
    np.testing.assert_allclose(f_p + basis @ vectors[1, :dim], expected[0], rtol=0, atol=1e-9)
    assert sorted(active[:k]) == sorted(expected[2])


def test_prepared_entry_point_and_settings(kernels) -> None:
    """The entry point (no type dispatch) and the dispatcher give the same answer; a workspace
    prepared with reuse off keeps nothing (its warm set is factorized again, and a repeated solve
    takes the cold solve's iterations), and max_iter from the workspace caps the solve."""
    formulation = build_formulation(sphere_problem(7, 5), 8)
    entry = kernels.prepared_entry()
    for structured in (True, False):
        reused = prepare(kernels, formulation, structured)
        cold = prepare(kernels, formulation, structured, reuse=False)
        assert entry(*cold, NO_ACTIVE_SET) == kernels.solve_prepared(*reused, NO_ACTIVE_SET) == kernels.AS_OPTIMAL
        np.testing.assert_allclose(kernels.prepared_results(*cold[2:])[0], kernels.prepared_results(*reused[2:])[0])
        iterations = cold[3][kernels.HEADER_ITERATIONS]
        assert iterations > 1
        k = cold[3][kernels.HEADER_K]
        warm = kernels.prepared_results(*cold[2:])[2][:k].copy()
        assert entry(*cold, warm) == kernels.AS_OPTIMAL
        assert cold[3][kernels.HEADER_STATE] == kernels.STATE_NONE
        assert entry(*reused, warm) == kernels.AS_OPTIMAL and reused[3][kernels.HEADER_ITERATIONS] == 0
        capped = kernels.prepare_grasp(formulation, ACCURACY, 1, DEPENDENCE_TOLERANCE, structured=structured)
        assert entry(*capped, NO_ACTIVE_SET) == kernels.AS_CAPPED


def test_scaled_choice_keeps_zero_rows(kernels) -> None:
    """The face that enters on R: the largest violation per unit normal; a zero row of R (scale 0)
    is still chosen when it is the only violated one (its face then certifies infeasibility)."""
    scale = np.array([0.0, 1.0, 0.25])
    assert kernels._scaled_worst(np.array([0.5, 2.0, 4.0]), scale, 1e-9) == 1
    assert kernels._scaled_worst(np.array([0.5, 2.0, 12.0]), scale, 1e-9) == 2
    assert kernels._scaled_worst(np.array([0.5, -1.0, 0.0]), scale, 1e-9) == 0
    assert kernels._scaled_worst(np.array([1e-10, -1.0, 0.0]), scale, 1e-9) == -1
