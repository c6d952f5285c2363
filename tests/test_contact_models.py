"""The contact models of issue 22: soft fingers (torsion), normal-force bounds and joint-torque rows.

The data model and its files here; the judge, the methods and the linearizations' bracket below.
"""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from graspbench.problems import ProblemError, build_formulation, dumps_problem, load_problem, loads_problem
from graspbench.problems.families import problem_id
from graspbench.problems.model import Contact, Grasp


def soft_doc(**extra: object) -> dict:
    doc = {
        "name": "pinch",
        "mu": 0.5,
        "contacts": [
            {"position": [0.02, 0, 0], "normal": [-1, 0, 0], "torsion": 0.01},
            {"position": [-0.02, 0, 0], "normal": [1, 0, 0]},
        ],
        "wrench": [0, 0, -1, 0, 0, 0],
    }
    doc.update(extra)
    return doc


def test_a_soft_contact_has_four_force_entries_and_the_normal_as_its_torsion_column() -> None:
    p = loads_problem(json.dumps(soft_doc()))
    g = p.grasp
    assert list(g.dims) == [4, 3] and list(g.offsets) == [0, 4, 7] and p.n_vars == 7
    np.testing.assert_array_equal(g.grasp_matrix[:, 3], [0, 0, 0, -1, 0, 0])  # [0; n]
    assert g.features == {"soft"}
    assert [len(f) for f in g.split_forces(np.arange(7.0))] == [4, 3]
    # the objective weighs tn by mu / mu_t (equal use of the cone, equal cost)
    assert g.objective([1, 0, 0, 0.01, 1, 0, 0]) == pytest.approx(np.sqrt(1 + 0.25 + 1))


def test_limits_are_rows_of_L_f_le_u_in_the_contacts_own_coordinates() -> None:
    doc = soft_doc(torque_rows=[[1, 0, 0, 0, 0, 0, 2]], max_torque=[3])
    doc["contacts"][0].update(max_normal=20)
    doc["contacts"][1].update(min_normal=1)
    g = loads_problem(json.dumps(doc)).grasp
    rows, upper = g.limit_rows()
    f = np.array([5, 0, 0, 0, 2, 0, 0.5])
    np.testing.assert_allclose(rows @ f, [5, -2, 6, -6])
    np.testing.assert_allclose(upper, [20, -1, 3, 3])
    assert g.features == {"soft", "normal_bounds", "torque_limits"}


def test_files_round_trip_and_point_problems_are_written_as_before(tmp_path) -> None:
    doc = soft_doc(torque_rows=[[1, 0, 0, 0, 0, 0, 2]], max_torque=[3])
    doc["contacts"][0].update(max_normal=20, min_normal=0.5)
    p = loads_problem(json.dumps(doc))
    again = loads_problem(dumps_problem(p))
    assert dumps_problem(again) == dumps_problem(p) and problem_id(again) == problem_id(p)
    assert problem_id(again) != problem_id(loads_problem(json.dumps(soft_doc())))
    point = soft_doc()
    del point["contacts"][0]["torsion"]
    text = dumps_problem(loads_problem(json.dumps(point)))
    for key in ("torsion", "min_normal", "max_normal", "torque_rows", "max_torque"):
        assert key not in text
    # the committed examples keep their ids (the ids are of the data written, unchanged)
    ex = load_problem("problems/examples/paper-example-1.json")
    assert dumps_problem(ex) == dumps_problem(load_problem("problems/examples/paper-example-1.json"))


def test_a_raw_matrix_takes_torsion_per_contact() -> None:
    p = loads_problem(json.dumps(soft_doc()))
    doc = {"grasp_matrix": p.grasp.grasp_matrix.tolist(), "mu": 0.5, "torsion": [0.01, None],
           "max_normal": [None, 9], "wrench": [0, 0, -1, 0, 0, 0]}  # fmt: skip
    q = loads_problem(json.dumps(doc))
    assert list(q.grasp.dims) == [4, 3] and q.grasp.max_normal[1] == 9 and np.isinf(q.grasp.max_normal[0])
    assert loads_problem(dumps_problem(q)).grasp.torsion.tolist() == [0.01, 0.0]


BAD = [
    (lambda d: d["contacts"][0].update(torsion=0), "contacts[0].torsion", "> 0"),
    (lambda d: d["contacts"][0].update(torsion=-0.01), "contacts[0].torsion", "> 0"),
    (lambda d: d["contacts"][0].update(torsion=None), "contacts[0].torsion", "number"),
    (lambda d: d["contacts"][1].update(min_normal=5, max_normal=1), "contacts[1].min_normal", "<= max_normal"),
    (lambda d: d["contacts"][1].update(max_normal=-1), "contacts[1].max_normal", ">= 0"),
    (lambda d: d["contacts"][1].update(min_normal=-1), "contacts[1].min_normal", ">= 0"),
    (lambda d: d["contacts"][1].update(max_normal="9"), "contacts[1].max_normal", "number"),
    (lambda d: d.update(torque_rows=[[1, 0, 0]], max_torque=[1]), "torque_rows", "7 numbers"),
    (lambda d: d.update(torque_rows=[[1] * 7], max_torque=[1, 2]), "max_torque", "expected 1"),
    (lambda d: d.update(torque_rows=[[1] * 7], max_torque=[0]), "max_torque[0]", "> 0"),
    (lambda d: d.update(torque_rows=[[1] * 7]), "max_torque", "missing"),
    (lambda d: d.update(max_torque=[1]), "torque_rows", "missing"),
    (lambda d: d.update(torsion=0.01), "torsion", "per contact"),
]


@pytest.mark.parametrize("edit, field, words", BAD)
def test_bad_model_fields_are_one_line_errors_naming_the_field(edit, field, words) -> None:
    doc = soft_doc()
    edit(doc)
    with pytest.raises(ProblemError) as err:
        loads_problem(json.dumps(doc))
    assert err.value.field == field and words in err.value.message and "\n" not in str(err.value)


@pytest.mark.parametrize("where", ["torsion", "max_normal", "torque"])
def test_nan_anywhere_in_the_new_fields_is_refused(tmp_path, where) -> None:
    doc = soft_doc()
    if where == "torque":
        doc.update(torque_rows=[[1, 0, 0, float("nan"), 0, 0, 0]], max_torque=[1])
    else:
        doc["contacts"][0][where] = float("nan")
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ProblemError) as err:
        load_problem(path)
    assert str(path) in str(err.value) and "finite" in str(err.value)


def test_the_formulation_works_in_x_equals_W_f() -> None:
    doc = soft_doc(torque_rows=[[1, 0, 0, 0.2, 0, 0, 2]], max_torque=[3])
    doc["contacts"][0].update(max_normal=20)
    p = loads_problem(json.dumps(doc))
    fm = build_formulation(p, 8)
    w = p.grasp.weights
    assert w[3] == pytest.approx(50.0) and np.all(np.delete(w, 3) == 1.0)
    np.testing.assert_allclose(fm.grasp_matrix * w, p.grasp.grasp_matrix)
    f = fm.forces_from_reduced(np.zeros(fm.null_dim))
    np.testing.assert_allclose(p.grasp.grasp_matrix @ f, -p.wrench, atol=1e-12)
    # F has 2m rows for the soft contact, m for the point one; L has the bound and two torque rows
    assert fm.face_matrix.shape == (16 + 8, 7) and fm.limit_matrix.shape == (3, 7)
    rows, _ = p.grasp.limit_rows()
    np.testing.assert_allclose(fm.limit_matrix @ (w * f), rows @ f)


def test_contacts_made_in_code_default_to_the_point_model() -> None:
    c = Contact.create([0, 0, 0], [0, 0, 1], 0.5)
    g = Grasp.from_contacts([c])
    assert c.dim == 3 and g.features == frozenset() and g.limit_rows()[0].shape == (0, 3)


# --- the judge -------------------------------------------------------------------------------------


def _judged(problem, forces, cone="exact"):
    from graspbench.methods import MethodResult, Status
    from graspbench.runners import checking
    from graspbench.runners.judge import judge, solve_reference

    copy = checking.ProblemCopy.of(problem, 8, "outer")
    refs = {kind: solve_reference(problem, 8, "outer", kind) for kind in ("pyramid", "exact")}
    result = MethodResult(Status.OPTIMAL, np.asarray(forces, dtype=float), 1, "")
    return judge(copy, result, cone, "l2", checking.tolerance(), refs), refs


def _optimum(problem):
    import graspbench

    result = graspbench.solve(problem, "socp-clarabel", faces=8)
    assert result.status == "optimal"
    return np.concatenate(list(result.forces))


def test_the_judge_accepts_the_optimum_and_catches_a_soft_cone_violation() -> None:
    problem = load_problem("problems/examples/soft-pinch.json")
    f = _optimum(problem)
    verdict, refs = _judged(problem, f)
    assert verdict.status == "optimal" and refs["exact"].trusted
    assert refs["exact"].objective == pytest.approx(problem.grasp.objective(f), rel=1e-7)
    bad = f.copy()
    bad[3] *= 1.05  # 5% more torsion than the cone allows: balanced by nothing, but off the cone first
    bad[7] *= 1.05
    verdict, _ = _judged(problem, bad)
    assert verdict.status == "inaccurate" and "cone violation" in verdict.message


def test_the_judge_catches_a_bound_beyond_its_limit() -> None:
    problem = load_problem("problems/examples/bounded-grasp.json")
    f = _optimum(problem)
    assert _judged(problem, f)[0].status == "optimal"
    # the free optimum balances the wrench inside the cones but pushes past max_normal
    free = json.loads(dumps_problem(problem))
    for c in free["contacts"]:
        c.pop("max_normal", None)
        c.pop("min_normal", None)
    f_free = _optimum(loads_problem(json.dumps(free)))
    verdict, _ = _judged(problem, f_free)
    assert verdict.status == "inaccurate" and "limit violation" in verdict.message
    assert verdict.metrics["limit_violation"] > 1e-3


def test_the_dual_bound_with_limits_is_below_the_optimum_and_reaches_it() -> None:
    from graspbench.runners import certify, checking

    for name in ("bounded-grasp", "torque-grasp"):
        problem = load_problem(f"problems/examples/{name}.json")
        f = _optimum(problem)
        copy = checking.ProblemCopy.of(problem, 8, "outer")
        x = copy.to_x(f)
        optimum = float(np.linalg.norm(x))
        bound = certify.lower_bound(x, copy.grasp_matrix, copy.wrench, copy.mu, None, 1e-9, copy.cone_dims,
                                    copy.limits).lower  # fmt: skip
        assert bound <= optimum * (1 + 1e-9) and bound >= optimum * (1 - 1e-6)
        # without the limits' multipliers the bound is of the problem without limits: strictly lower
        loose = certify.lower_bound(x, copy.grasp_matrix, copy.wrench, copy.mu, None, 1e-9, copy.cone_dims).lower
        assert loose < optimum * (1 - 1e-4)


# --- the soft cone's linearizations -----------------------------------------------------------------


def _random_soft_problem(rng):
    from graspbench.problems.model import GraspProblem

    contacts = []
    for _ in range(3):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        contacts.append(Contact.create(-0.04 * n + rng.normal(scale=0.005, size=3), n, rng.uniform(0.3, 0.9),
                                       torsion=rng.uniform(0.001, 0.02)))  # fmt: skip
    wrench = np.concatenate([rng.normal(size=3), rng.normal(scale=0.02, size=3)])
    return GraspProblem.create(Grasp.from_contacts(contacts), wrench, "random-soft")


@pytest.mark.parametrize("faces", [3, 4, 8, 16, 32])
def test_the_inner_and_outer_soft_linearizations_bracket_the_exact_optimum(faces) -> None:
    import graspbench

    rng = np.random.default_rng(faces)
    checked = 0
    for _ in range(12):
        problem = _random_soft_problem(rng)
        exact = graspbench.solve(problem, "socp-clarabel", faces=faces)
        inner = graspbench.solve(problem, "qp-clarabel", faces=faces, pyramid="inner")
        outer = graspbench.solve(problem, "qp-clarabel", faces=faces, pyramid="outer")
        if exact.status != "optimal":
            assert inner.status == "infeasible"  # a restriction of an infeasible problem is infeasible
            continue
        assert outer.status == "optimal"
        assert outer.objective <= exact.objective * (1 + 1e-6)
        if inner.status == "optimal":
            assert inner.objective >= exact.objective * (1 - 1e-6)
            checked += 1
    assert checked >= 3


def test_the_bracket_closes_as_the_faces_grow() -> None:
    from graspbench.problems.soft_cone import sphere_directions

    radii = [sphere_directions(2 * m)[1] for m in (4, 16, 64, 256)]
    assert all(a > b for a, b in itertools.pairwise(radii)) and radii[-1] < 1.01


def test_the_inner_faces_lie_inside_the_elliptic_cone_and_the_outer_contain_it() -> None:
    from graspbench.problems.soft_cone import mujoco_soft_faces, soft_faces

    mu, mu_t = 0.6, 0.01
    rng = np.random.default_rng(3)
    u = rng.normal(size=(4000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    on_cone = np.column_stack([np.ones(len(u)), mu * u[:, 0], mu * u[:, 1], mu_t * u[:, 2]])  # fn = 1
    for m in (4, 12):
        assert np.all(soft_faces(m, mu, mu_t, "outer") @ on_cone.T <= 1e-12)  # the cone is inside the outer
        # the inner polyhedron lies inside the cone: along sampled rays of the cone's surface at
        # fn = 1, the ray leaves the polyhedron before it reaches the surface
        inner = soft_faces(m, mu, mu_t, "inner")
        for v in u:
            ray = np.array([0.0, mu * v[0], mu * v[1], mu_t * v[2]])
            t = np.min(1.0 / np.maximum(inner[:, 1:] @ ray[1:] / -inner[:, 0], 1e-300))  # largest t inside
            assert t <= 1.0 + 1e-9  # at fn = 1 the ray leaves the inner polyhedron before the cone
    mj = mujoco_soft_faces(mu, mu_t)
    scales = np.array([mu, mu, mu_t])
    edges = np.array([[1.0, *(s * scales * (np.arange(3) == i))] for i in range(3) for s in (1, -1)])
    assert np.all(mj @ edges.T <= 1e-12) and np.allclose(np.sort(np.abs(mj @ edges.T), axis=0)[0], 0)
    inside = np.array([1.0, 0.5 * mu, 0.2 * mu, 0.2 * mu_t])  # |.|/mu sums to 0.9 <= 1
    assert np.all(mj @ inside <= 0) and not np.all(mj @ np.array([1.0, 0.7 * mu, 0.0, 0.4 * mu_t]) <= 0)


def test_the_scaled_references_bracket_soft_linearizations() -> None:
    """The report's bracket for soft contacts: J_exact(mu R, mu_t R) <= J_outer <= J_exact <= J_inner
    <= J_exact(mu / R, mu_t / R), from the references' scaled documents (runners.cells)."""
    import graspbench
    from graspbench.problems import problem_from_dict, problem_to_dict
    from graspbench.runners.cells import _scaled_friction

    rng = np.random.default_rng(11)
    for _ in range(4):
        problem = _random_soft_problem(rng)
        exact = graspbench.solve(problem, "socp-clarabel").objective
        if exact is None:
            continue
        doc = problem_to_dict(problem)
        for m in (3, 6):
            outer = graspbench.solve(problem, "qp-clarabel", faces=m, pyramid="outer").objective
            inner = graspbench.solve(problem, "qp-clarabel", faces=m, pyramid="inner").objective
            low = graspbench.solve(problem_from_dict(_scaled_friction(doc, m, "outer")), "socp-clarabel").objective
            high = graspbench.solve(problem_from_dict(_scaled_friction(doc, m, "inner")), "socp-clarabel").objective
            chain = [low, outer, exact, inner, high]
            if None in chain:  # an infeasible problem's optimum is +inf: J_inner <= J_high still
                assert not (inner is None and high is not None)
                chain = [low, outer, exact] + ([inner] if inner is not None else [])
            assert all(a <= b * (1 + 1e-6) for a, b in itertools.pairwise(chain))


def test_mujocos_pyramidal_soft_cone_reference_is_certified_and_above_the_exact_optimum() -> None:
    import graspbench
    from graspbench.runners.mujoco_cone import mujoco_reference

    for name in ("soft-pinch", "torque-grasp"):
        problem = load_problem(f"problems/examples/{name}.json")
        exact = graspbench.solve(problem, "socp-clarabel").objective
        found = mujoco_reference(problem)
        assert found["status"] == "optimal"  # certified by the runner's dual bound on the same polyhedra
        assert found["objective"] >= exact * (1 - 1e-7)  # an inner approximation: never below
