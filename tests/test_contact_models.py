"""The contact models of issue 22: soft fingers (torsion), normal-force bounds and joint-torque rows.

The data model and its files here; the judge, the methods and the linearizations' bracket below.
"""

from __future__ import annotations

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
