"""The data model, problem files, pyramids and formulations (issue 2, section 2)."""

import json

import numpy as np
import pytest
from graspbench.problems import (
    Contact,
    Grasp,
    GraspProblem,
    ProblemError,
    build_formulation,
    default_tangents,
    dumps_problem,
    load_problem,
    loads_problem,
    pyramid_faces,
    save_problem,
)
from graspbench.problems.paper import paper_example

from .grasps import pinch_problem, sphere_problem
from .paper_facts import CONTACTS, MU, PRINTED_G, WRENCH_1


def paper_problem_from_facts(wrench=WRENCH_1) -> GraspProblem:
    contacts = [Contact.create(p, n, MU, [t1, t2]) for p, n, t1, t2 in CONTACTS]
    return GraspProblem.create(Grasp.from_contacts(contacts), wrench)


def test_grasp_matrix_matches_the_printed_one_to_its_two_decimals():
    g = paper_problem_from_facts().grasp.grasp_matrix
    assert np.max(np.abs(g - PRINTED_G)) < 0.01
    # and the package's own copy of the example is the same grasp
    assert np.array_equal(paper_example(1).grasp.grasp_matrix, g)


def test_contact_three_is_left_handed_and_kept_as_given():
    c3 = paper_problem_from_facts().grasp.contacts[2]
    assert np.allclose(np.cross(c3.normal, c3.t1), -c3.t2)


def test_default_tangents_are_deterministic_and_right_handed():
    rng = np.random.default_rng(0)
    for _ in range(20):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        t1, t2 = default_tangents(n)
        frame = np.column_stack([n, t1, t2])
        assert np.allclose(frame.T @ frame, np.eye(3))
        assert np.allclose(np.cross(n, t1), t2)
        assert np.array_equal(default_tangents(n)[0], t1)
    t1, t2 = default_tangents(np.array([0.0, 0.0, 1.0]))
    assert np.allclose(t1, [1, 0, 0]) and np.allclose(t2, [0, 1, 0])


def test_dataclasses_are_frozen_and_arrays_read_only():
    p = paper_example(1)
    with pytest.raises(AttributeError):
        p.name = "x"  # type: ignore[misc]
    with pytest.raises(ValueError):
        p.wrench[0] = 1.0
    with pytest.raises(ValueError):
        p.grasp.grasp_matrix[0, 0] = 1.0


@pytest.mark.parametrize("faces", [3, 4, 7, 12, 64])
def test_pyramids_bracket_the_cone(faces):
    """inner inside the cone inside outer; outer faces touch the cone, inner edges lie on it."""
    mu = 0.4
    outer = pyramid_faces(faces, mu, "outer")
    inner = pyramid_faces(faces, mu, "inner")
    rng = np.random.default_rng(faces)
    phi = rng.uniform(0, 2 * np.pi, 500)
    on_cone = np.column_stack([np.ones_like(phi), mu * np.cos(phi), mu * np.sin(phi)])
    assert np.all(on_cone @ outer.T <= 1e-12)  # the cone lies in the outer pyramid
    # points of the inner pyramid's boundary lie inside the cone: its edges are on the cone
    theta = 2 * np.pi * (np.arange(faces) + 0.5) / faces
    edges = np.column_stack([np.ones(faces), mu * np.cos(theta), mu * np.sin(theta)])
    assert np.allclose(np.max(edges @ inner.T, axis=1), 0.0, atol=1e-12)
    # every outer face is tangent to the cone along th_j: the cone point there has face value 0
    th = 2 * np.pi * np.arange(faces) / faces
    tangent = np.column_stack([np.ones(faces), mu * np.cos(th), mu * np.sin(th)])
    assert np.allclose(np.diag(tangent @ outer.T), 0.0, atol=1e-12)
    # inner pyramid points (convex hull of its edges) are inside the cone
    weights = rng.dirichlet(np.ones(faces), 200)
    inside = weights @ edges
    assert np.all(np.linalg.norm(inside[:, 1:], axis=1) <= mu * inside[:, 0] + 1e-12)


def test_null_space_reduction_is_orthogonal():
    for seed in range(5):
        f = build_formulation(sphere_problem(seed, n=5), 8)
        n = f.null_space.basis
        assert n.shape == (15, 9)
        assert np.allclose(n.T @ n, np.eye(9))
        assert np.allclose(f.grasp_matrix @ n, 0.0, atol=1e-12)
        h = np.random.default_rng(seed).normal(size=9)
        force = f.forces_from_reduced(h)
        assert abs(f.particular @ (n @ h)) < 1e-10
        assert np.isclose(force @ force, f.particular @ f.particular + h @ h)
        assert np.allclose(f.grasp_matrix @ f.particular, -f.problem.wrench)
        assert np.allclose(f.reduced_matrix @ h + f.reduced_offset, f.face_matrix @ force)
        assert np.allclose(f.dual_hessian, -f.reduced_matrix @ f.reduced_matrix.T / 4)


def test_rank_deficient_pinch_has_a_larger_null_space():
    f = build_formulation(pinch_problem(), 8)
    assert f.rank == 5
    assert f.null_dim == 1
    assert f.equilibrium_feasible
    twisted = pinch_problem().with_wrench([0, 0, 0, 1.0, 0, 0])  # torque about the finger axis
    assert not build_formulation(twisted, 8).equilibrium_feasible


def test_json_round_trip_is_exact(tmp_path):
    for problem in (paper_example(2), sphere_problem(3)):
        path = tmp_path / "p.json"
        save_problem(problem, path)
        again = load_problem(path)
        assert again.name == problem.name
        assert np.array_equal(again.grasp.grasp_matrix, problem.grasp.grasp_matrix)
        assert np.array_equal(again.wrench, problem.wrench)
        assert dumps_problem(again) == dumps_problem(problem)


def test_raw_grasp_matrix_files():
    doc = {"name": "raw", "grasp_matrix": PRINTED_G.tolist(), "mu": [0.3, 0.4, 0.5], "wrench": WRENCH_1}
    p = loads_problem(json.dumps(doc))
    assert p.grasp.contacts is None
    assert p.grasp.mu.tolist() == [0.3, 0.4, 0.5]
    assert json.loads(dumps_problem(p)) == doc


def test_contact_mu_overrides_the_top_level_one():
    doc = {
        "mu": 0.3,
        "contacts": [
            {"position": [0, 0, 1], "normal": [0, 0, -1], "mu": 0.8},
            {"position": [0, 0, -1], "normal": [0, 0, 1]},
        ],
        "wrench": [0, 0, 0, 0, 0, 0],
    }
    assert loads_problem(json.dumps(doc)).grasp.mu.tolist() == [0.8, 0.3]


GOOD = {
    "name": "g",
    "mu": 0.5,
    "contacts": [{"position": [0, 0, 1], "normal": [0, 0, -1], "tangents": [[1, 0, 0], [0, 1, 0]]}],
    "wrench": [0, 0, 0, 0, 0, 0],
}


@pytest.mark.parametrize(
    ("patch", "field"),
    [
        ({"wrench": [0, 0, 0]}, "wrench"),
        ({"wrench": None}, "wrench"),
        ({"mu": 0.0}, "contacts[0].mu"),
        ({"mu": -1}, "contacts[0].mu"),
        ({"contacts": [{"position": [0, 0, 1], "normal": [0, 0, -2]}]}, "contacts[0].normal"),
        ({"contacts": [{"position": [0, 0, 1], "normal": [0, 0, 0]}]}, "contacts[0].normal"),
        ({"contacts": [{"position": [0, 0], "normal": [0, 0, -1]}]}, "contacts[0].position"),
        ({"contacts": [{"position": [0, 0, 1], "normal": [0, 0, -1], "tangents": [[1, 0, 0], [1, 0, 0]]}]},
         "contacts[0].tangents"),
        ({"contacts": [{"position": [0, 0, 1], "normal": [0, 0, -1], "tangents": [[1, 0, 0.1], [0, 1, 0]]}]},
         "contacts[0].tangents"),
        ({"contacts": []}, "contacts"),
        ({"colour": 1}, "colour"),
        ({"wrench": ["a", 0, 0, 0, 0, 0]}, "wrench"),
        ({"wrench": [True, 0, 0, 0, 0, 0]}, "wrench"),
    ],
)
def test_bad_documents_name_the_field(patch, field):
    doc = {**GOOD, **patch}
    with pytest.raises(ProblemError) as err:
        loads_problem(json.dumps(doc))
    assert err.value.field == field
    assert "\n" not in str(err.value)


def test_nan_and_malformed_json_are_rejected():
    with pytest.raises(ProblemError, match="NaN"):
        loads_problem(json.dumps(GOOD).replace('"wrench": [0', '"wrench": [NaN'))
    with pytest.raises(ProblemError, match="malformed JSON"):
        loads_problem("{")
    with pytest.raises(ProblemError, match="exactly one"):
        loads_problem(json.dumps({**GOOD, "grasp_matrix": PRINTED_G.tolist()}))


def test_with_wrench_equals_a_fresh_build():
    """Along a trajectory only f_p and b change; the shortcut must equal a full rebuild."""
    p = sphere_problem(4, n=4)
    f = build_formulation(p, 8, "inner")
    q = p.with_wrench([0.1, -0.3, 0.2, 0.0, 0.05, -0.02])
    fast, full = f.with_wrench(q), build_formulation(q, 8, "inner")
    for name in ("particular", "reduced_offset", "reduced_matrix", "face_matrix"):
        assert np.allclose(getattr(fast, name), getattr(full, name), atol=1e-14)
    assert fast.problem is q and fast.equilibrium_feasible
    with pytest.raises(ValueError):
        f.with_wrench(sphere_problem(5, n=4))


def _setup_cases():
    from graspbench.problems import Grasp

    yield sphere_problem(1, n=4), 8
    yield sphere_problem(2, n=3), 4
    yield sphere_problem(3, n=5), 16
    yield pinch_problem(), 8
    yield paper_example(2), 12
    yield GraspProblem.create(Grasp.from_matrix(np.eye(6), 0.5), [0.1, 0, 0, 0, 0, 0]), 4


@pytest.mark.parametrize("interpreted", [False, True])
def test_compiled_setup_agrees_with_the_svd(interpreted, monkeypatch):
    """The pivoted-QR setup (compiled, or its interpreted twin) equals numpy's SVD path."""
    from graspbench.problems import setup_kernel

    if interpreted:
        monkeypatch.setattr(setup_kernel, "compiled_setup", lambda: setup_kernel.python_null_space_setup)
        fallback = setup_kernel.python_null_space_setup
        monkeypatch.setattr("graspbench.problems.formulation.compiled_setup", lambda: fallback)
    elif setup_kernel.compiled_setup() is None:
        pytest.skip("numba not installed")
    for problem, faces in _setup_cases():
        fast, svd = build_formulation(problem, faces), build_formulation(problem, faces, compiled=False)
        assert fast.rank == svd.rank
        n_fast, n_svd = fast.null_space.basis, svd.null_space.basis
        assert np.allclose(n_fast.T @ n_fast, np.eye(fast.null_dim), atol=1e-12)
        assert np.allclose(n_fast @ n_fast.T, n_svd @ n_svd.T, atol=1e-12)  # the same null space
        assert np.allclose(fast.particular, svd.particular, atol=1e-12)
        assert np.allclose(fast.reduced_offset, svd.reduced_offset, atol=1e-12)
        assert np.allclose(fast.reduced_matrix @ fast.reduced_matrix.T, svd.reduced_matrix @ svd.reduced_matrix.T)
        e, t = fast.null_space.equality_matrix, fast.null_space.equality_map
        assert np.linalg.matrix_rank(e) == fast.rank
        assert np.allclose(e @ fast.particular, -(t @ problem.wrench))
        if fast.rank == 6:
            assert np.allclose(fast.null_space.pseudo_inverse, np.linalg.pinv(problem.grasp.grasp_matrix))


@pytest.mark.parametrize("compiled", [True, False])
def test_built_formulations_have_every_field(compiled):
    """build_formulation fills the frozen dataclasses without their __init__ (for speed): every
    field is set, nothing else (but cached views), and they stay frozen."""
    import dataclasses
    import functools

    from graspbench.problems import Formulation
    from graspbench.problems.formulation import NullSpace

    f = build_formulation(sphere_problem(1, n=4), 8, compiled=compiled)
    step = f.with_wrench(f.problem.with_wrench(f.wrench * 0.5))
    for obj, cls in ((f, Formulation), (f.null_space, NullSpace), (step, Formulation)):
        cached = {name for name, value in vars(cls).items() if isinstance(value, functools.cached_property)}
        assert set(vars(obj)) - cached == {field.name for field in dataclasses.fields(cls)}
        with pytest.raises(dataclasses.FrozenInstanceError):
            obj.rank = 0
    assert not f.particular.flags.writeable and not f.null_space.pseudo_inverse.flags.writeable
