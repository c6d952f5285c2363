"""Hostile input to the problem loader and to ``graspbench solve`` (issue 7 point 1; issue 2 section 6).

Every bad input gets exactly one line on stderr, ``graspbench: error: FILE: field: message``, exit
status 2, nothing on stdout and no file written; valid but hard input gets a status, and an
``optimal`` one is checked here with the scorer (equilibrium, pyramid or cone).
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import graspbench.problems.io as problems_io
import numpy as np
import pytest
from graspbench.methods import Status
from graspbench.problems import GraspProblem, ProblemError, build_formulation, load_problem, loads_problem
from graspbench.problems.model import MAX_CONTACTS, MAX_MAGNITUDE, MIN_MAGNITUDE
from graspbench.runners.cli import main
from graspbench.runners.scoring import score, wrench_scale
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

SETTINGS = settings(
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
S3 = math.sqrt(3.0)
# The paper's Example 1 grasp (exact contacts; contact 3 is left-handed); feasible at m = 12.
GOOD: dict[str, Any] = {
    "name": "hostile",
    "mu": 0.3,
    "contacts": [
        {"position": [0.5, 1.5 * S3, 0], "normal": [-S3 / 2, -0.5, 0], "tangents": [[0.5, -S3 / 2, 0], [0, 0, 1]]},
        {"position": [-1.0, 0.0, 0.0], "normal": [1.0, 0.0, 0.0], "tangents": [[0, 1, 0], [0, 0, 1]]},
        {"position": [0.5, -1.5 * S3, 0], "normal": [-S3 / 2, 0.5, 0], "tangents": [[0.5, S3 / 2, 0], [0, 0, 1]]},
    ],
    "wrench": [0.0, 0.0, -1.0, 0.0, 0.0, 0.0],
}
# ||f|| optima of GOOD at m = 12, outer pyramid (checked facts about the paper's Example 1, 6 digits).
EXAMPLE_1_OPTIMA = {"socp-clarabel": 2.53817, "qp-clarabel": 2.48723, "socp-ipm": 2.53817}
# Scorer tolerances for a claimed optimum (the references run at accuracy=high).
RESIDUAL_TOL = 1e-6
VIOLATION_TOL = 1e-6
METHODS = ("socp-clarabel", "qp-clarabel", "socp-ipm")
# What a method may answer, and the two the runner's check adds (never crashed, unavailable, ...).
STATUSES = {str(s) for s in Status if not s.runner_only} | {"inaccurate", "unverified"}


def good(**changes: Any) -> dict[str, Any]:
    doc = copy.deepcopy(GOOD)
    doc.update(changes)
    return doc


def write(path: Path, content: str | bytes | dict) -> str:
    if isinstance(content, dict):
        content = json.dumps(content)
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    return str(path)


def solve(capsys: pytest.CaptureFixture, *args: str) -> tuple[int, str, str]:
    """``graspbench solve ARGS --json`` in-process; (exit status, stdout, stderr)."""
    capsys.readouterr()  # drop anything an earlier example left
    rc = main(["solve", *args, "--json"])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def assert_bad_input(result: tuple[int, str, str], prefix: str) -> str:
    """Exit 2, nothing on stdout, one line on stderr starting ``graspbench: error: PREFIX``."""
    rc, out, err = result
    assert rc == 2, (rc, out, err)
    assert out == ""
    assert "Traceback" not in err
    assert err.endswith("\n") and err.count("\n") == 1, err
    assert err.startswith(f"graspbench: error: {prefix}"), err
    return err


def root(field: str) -> str:
    """The top-level key of a field path such as ``contacts[1].normal``."""
    return field.split(".")[0].split("[")[0]


def assert_correct_result(result: tuple[int, str, str], path: str, method: str, faces: int = 12,
                          pyramid: str = "outer") -> dict:
    """A valid file: exit 0, one record; an ``optimal`` record's forces pass the scorer."""
    rc, out, err = result
    assert rc == 0, (rc, out, err)
    assert "Traceback" not in err
    (line,) = out.splitlines()
    record = json.loads(line)
    assert record["status"] in STATUSES
    if record["status"] == Status.OPTIMAL:
        formulation = build_formulation(load_problem(path), faces, pyramid)
        forces = np.asarray(record["forces"], float).ravel()
        assert np.all(np.isfinite(forces))
        metrics = score(formulation, forces)
        # G f is exact only to round-off ~ eps ||G|| ||f||: lever arms of 1e10 leave 1e-5 at best.
        attainable = np.linalg.norm(formulation.grasp_matrix, 2) * np.linalg.norm(forces) / wrench_scale(formulation)
        assert metrics.equilibrium_residual <= RESIDUAL_TOL * max(1.0, attainable), metrics
        if method in ("socp-clarabel", "socp-ipm"):
            assert metrics.cone_violation <= VIOLATION_TOL, metrics
        else:
            assert metrics.pyramid_violation <= VIOLATION_TOL, metrics
    elif record["status"] not in ("inaccurate", "unverified"):  # demoted records keep the forces judged
        assert record["forces"] is None
    return record


# --- strategies --------------------------------------------------------------------------------

hostile_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**400), max_value=10**400),
    st.sampled_from([0, -0.0, 1e-300, 5e-324, -1e-300, 1e300, -1e300, 1e13, MAX_MAGNITUDE, 1.0, -1.0, 0.5]),
)
json_scalars = st.one_of(st.none(), st.booleans(), hostile_numbers, st.text(max_size=6))
json_values = st.recursive(
    json_scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=7), st.dictionaries(st.text(max_size=6), inner, max_size=4)),
    max_leaves=20,
)
# Wrong-but-plausible values: right-length vectors with one bad entry, wrong lengths, ragged matrices.
vectors = st.lists(hostile_numbers, min_size=0, max_size=7)
matrices = st.lists(st.lists(hostile_numbers, min_size=0, max_size=4), min_size=0, max_size=7)
hostile_values = st.one_of(hostile_numbers, vectors, matrices, json_values)


def leaf_paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path into the document, to containers and to leaves."""
    paths = [prefix] if prefix else []
    if isinstance(doc, dict):
        for key, value in doc.items():
            paths += leaf_paths(value, (*prefix, key))
    elif isinstance(doc, list):
        for i, value in enumerate(doc):
            paths += leaf_paths(value, (*prefix, i))
    return paths


GOOD_PATHS = leaf_paths(GOOD)


def replaced(doc: dict, path: tuple, value: Any) -> dict:
    out = copy.deepcopy(doc)
    target = out
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return out


# --- the loader --------------------------------------------------------------------------------


@SETTINGS
@given(doc=json_values)
def test_random_json_documents_load_or_fail_on_one_line(doc: Any) -> None:
    try:
        problem = loads_problem(json.dumps(doc))
    except ProblemError as err:
        assert "\n" not in str(err) and str(err).startswith(err.field)
    else:
        assert isinstance(problem, GraspProblem)


@SETTINGS
@given(text=st.one_of(st.text(max_size=40), st.text(alphabet='{}[]":,0123456789.eE-+ NaInfity', max_size=40)))
def test_random_text_loads_or_fails_on_one_line(text: str) -> None:
    try:
        loads_problem(text)
    except ProblemError as err:
        assert "\n" not in str(err)


@SETTINGS
@given(keys=st.dictionaries(st.sampled_from(sorted(problems_io.TOP_LEVEL_KEYS)), json_values, max_size=6))
def test_random_documents_with_the_real_keys_fail_naming_a_real_field(keys: dict) -> None:
    try:
        loads_problem(json.dumps(keys))
    except ProblemError as err:
        assert root(err.field) in problems_io.TOP_LEVEL_KEYS | {"document"}, err
        assert "\n" not in str(err)


# --- one field made hostile, through the command line ------------------------------------------


@settings(SETTINGS, max_examples=150)
@given(path=st.sampled_from(GOOD_PATHS), value=hostile_values, method=st.sampled_from(METHODS))
def test_one_hostile_field_is_named_or_solved_correctly(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                        path: tuple, value: Any, method: str) -> None:
    file = write(tmp_path / "p.json", replaced(GOOD, path, value))
    result = solve(capsys, file, "--method", method)
    if result[0] == 2:
        err = assert_bad_input(result, f"{file}: ")
        field = err[len(f"graspbench: error: {file}: ") :].split(": ")[0]
        # The named field is the one changed (a top-level mu is checked as each contact's mu).
        allowed = {root(str(path[0]))} | ({"contacts"} if path[0] == "mu" else set())
        assert root(field) in allowed, (path, err)
    else:
        assert_correct_result(result, file, method)


@SETTINGS
@given(
    log_position=st.floats(-300.0, 300.0),
    log_wrench=st.floats(-300.0, 300.0),
    method=st.sampled_from(METHODS),
)
def test_huge_and_tiny_magnitudes_are_refused_or_solved_correctly(
    tmp_path: Path, capsys: pytest.CaptureFixture, log_position: float, log_wrench: float, method: str
) -> None:
    scale_p, scale_w = 10.0**log_position, 10.0**log_wrench
    doc = good(wrench=[scale_w * x for x in GOOD["wrench"]])
    for contact in doc["contacts"]:
        contact["position"] = [scale_p * x for x in contact["position"]]
    file = write(tmp_path / "p.json", doc)
    result = solve(capsys, file, "--method", method)
    if not MIN_MAGNITUDE <= scale_p <= MAX_MAGNITUDE / 3:  # the largest coordinate is 1.5 sqrt(3) scale_p
        assert_bad_input(result, f"{file}: contacts[0].position: ")
    elif not MIN_MAGNITUDE <= scale_w <= MAX_MAGNITUDE:
        assert_bad_input(result, f"{file}: wrench: ")
    else:
        record = assert_correct_result(result, file, method)
        # A pure force: the same forces, scaled, balance it at every object size.
        if scale_p >= 1e-6:
            assert record["status"] == Status.OPTIMAL
            assert record["objective"] / scale_w == pytest.approx(EXAMPLE_1_OPTIMA[method], abs=6e-6)
        else:  # far smaller objects lose their torque rows to G's rank tolerance: the check, relative
            # to the lever arms, sees the unbalanced moment (or, just below, still none)
            assert record["status"] == Status.OPTIMAL or "equilibrium residual" in record["message"], record


def test_positions_of_1e300_are_a_clear_error_not_inf_in_the_grasp_matrix(tmp_path, capsys):
    doc = good()
    doc["contacts"][1]["position"] = [1e300, 0.0, 0.0]
    file = write(tmp_path / "p.json", doc)
    err = assert_bad_input(solve(capsys, file, "--method", "socp-clarabel"), f"{file}: contacts[1].position: ")
    assert "out of range" in err
    with pytest.raises(ProblemError) as caught:
        loads_problem(json.dumps(doc))
    assert caught.value.field == "contacts[1].position"


@pytest.mark.parametrize("tiny", [1e-155, 1e-300, 5e-324])
def test_vanishing_positions_and_wrenches_are_a_clear_error(tmp_path, capsys, tiny):
    """Below 1e-100 squares underflow: the SVD gave NaN and a false 'infeasible' (positions of 1e-155),
    the norms 0 and so objective 0 (a wrench of 1e-300). Zero itself and round-off entries stay valid."""
    doc = good()
    doc["contacts"][2]["position"] = [tiny, 0.0, -tiny]
    file = write(tmp_path / "p.json", doc)
    assert_bad_input(solve(capsys, file, "--method", "socp-clarabel"), f"{file}: contacts[2].position: ")
    file = write(tmp_path / "w.json", good(wrench=[0.0, 0.0, -tiny, 0.0, 0.0, 0.0]))
    assert_bad_input(solve(capsys, file, "--method", "socp-clarabel"), f"{file}: wrench: ")
    doc = good(wrench=[tiny, 0.0, -1.0, 0.0, 0.0, 0.0])
    doc["contacts"][1]["normal"] = [1.0, tiny, 0.0]
    doc["contacts"][1]["position"] = [-1.0, 0.0, 0.0]
    file = write(tmp_path / "ok.json", doc)
    assert assert_correct_result(solve(capsys, file, "--method", "socp-clarabel"), file, "socp-clarabel")[
        "objective"] == pytest.approx(EXAMPLE_1_OPTIMA["socp-clarabel"], abs=6e-6)


@pytest.mark.parametrize(
    ("literal", "field"),
    [("NaN", "wrench"), ("Infinity", "wrench"), ("-Infinity", "wrench"), ("1e999", "wrench"), ("-1e999", "wrench")],
)
def test_nan_and_inf_literals_name_the_field(tmp_path, capsys, literal, field):
    text = json.dumps(GOOD).replace('"wrench": [0.0', f'"wrench": [{literal}')
    file = write(tmp_path / "p.json", text)
    err = assert_bad_input(solve(capsys, file, "--method", "qp-clarabel"), f"{file}: {field}: ")
    assert "finite" in err


def test_nan_in_a_contact_and_in_metadata_name_the_field(tmp_path, capsys):
    text = json.dumps(GOOD).replace('"normal": [1.0', '"normal": [NaN', 1)
    file = write(tmp_path / "p.json", text)
    assert_bad_input(solve(capsys, file, "--method", "qp-clarabel"), f"{file}: contacts[1].normal: ")
    file = write(tmp_path / "m.json", json.dumps(good(metadata={"a": [1, 2]})).replace("[1, 2]", "[1, Infinity]"))
    assert_bad_input(solve(capsys, file, "--method", "qp-clarabel"), f"{file}: metadata.a[1]: ")


# --- contacts: frames, normals, mu, duplicates ---------------------------------------------------


@SETTINGS
@given(index=st.integers(0, 2), factor=st.one_of(st.just(0.0), st.floats(0.0, 0.99999), st.floats(1.00001, 1e6)))
def test_zero_and_non_unit_normals_are_refused(tmp_path, capsys, index: int, factor: float) -> None:
    doc = good()
    doc["contacts"][index]["normal"] = [factor * x for x in doc["contacts"][index]["normal"]]
    file = write(tmp_path / "p.json", doc)
    err = assert_bad_input(solve(capsys, file, "--method", "socp-clarabel"), f"{file}: contacts[{index}].normal: ")
    assert "unit" in err


@SETTINGS
@given(
    index=st.integers(0, 2),
    row=st.integers(0, 1),
    delta=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(lambda d: max(map(abs, d)) > 1e-4),
)
def test_non_orthonormal_frames_are_refused(tmp_path, capsys, index: int, row: int, delta: list[float]) -> None:
    doc = good()
    contact = doc["contacts"][index]
    tangent = np.array(contact["tangents"][row]) + np.array(delta)
    contact["tangents"][row] = tangent.tolist()
    frame = np.column_stack([contact["normal"], *contact["tangents"]])
    if np.max(np.abs(frame.T @ frame - np.eye(3))) < 1e-5:  # the change happened to keep it orthonormal
        return
    file = write(tmp_path / "p.json", doc)
    err = assert_bad_input(solve(capsys, file, "--method", "qp-clarabel"), f"{file}: contacts[{index}].tangents: ")
    assert "orthonormal" in err


@SETTINGS
@given(
    mu=st.one_of(st.floats(max_value=0.0), st.just(-0.0), st.integers(max_value=0)),
    where=st.sampled_from(["top", 0, 2]),
)
def test_mu_at_most_zero_is_refused(tmp_path, capsys, mu: float, where: Any) -> None:
    doc = good()
    if where == "top":
        doc["mu"] = mu
        field = "contacts[0].mu"  # the top-level mu is each contact's
    else:
        doc["contacts"][where]["mu"] = mu
        field = f"contacts[{where}].mu"
    file = write(tmp_path / "p.json", json.dumps(doc))
    assert_bad_input(solve(capsys, file, "--method", "qp-clarabel"), f"{file}: {field}: ")


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"mu": [0.3, 0.3, 0.3]}, "mu"),  # a list belongs to a grasp_matrix document
        ({"mu": "0.3"}, "contacts[0].mu"),
        ({"mu": True}, "contacts[0].mu"),
        ({"mu": 10**400}, "contacts[0].mu"),
        ({"mu": 1e13}, "contacts[0].mu"),
    ],
)
def test_mu_in_the_wrong_form_is_refused(tmp_path, capsys, change, field):
    file = write(tmp_path / "p.json", good(**change))
    assert_bad_input(solve(capsys, file, "--method", "qp-clarabel"), f"{file}: {field}: ")


def test_mu_as_a_list_inside_a_contact_and_a_bad_unused_top_level_mu(tmp_path, capsys):
    doc = good()
    doc["contacts"][1]["mu"] = [0.3]
    file = write(tmp_path / "p.json", doc)
    assert_bad_input(solve(capsys, file, "--method", "qp-clarabel"), f"{file}: contacts[1].mu: ")
    doc = good(mu="abc")
    for contact in doc["contacts"]:
        contact["mu"] = 0.3
    file = write(tmp_path / "q.json", doc)  # every contact has its own mu: the top-level one is still checked
    assert_bad_input(solve(capsys, file, "--method", "qp-clarabel"), f"{file}: mu: ")


@pytest.mark.parametrize("copies", [2, 3])
def test_duplicate_contacts_share_the_load(tmp_path, capsys, copies):
    """k copies of every contact: the unique min-norm optimum splits each force into k equal parts."""
    single = write(tmp_path / "one.json", GOOD)
    dup = write(tmp_path / "dup.json", good(contacts=GOOD["contacts"] * copies))
    for method in METHODS:
        base = assert_correct_result(solve(capsys, single, "--method", method), single, method)
        record = assert_correct_result(solve(capsys, dup, "--method", method), dup, method)
        assert base["status"] == record["status"] == Status.OPTIMAL
        forces = np.asarray(record["forces"]).reshape(copies, 3, 3)
        np.testing.assert_allclose(forces, np.broadcast_to(np.asarray(base["forces"]) / copies, forces.shape),
                                   atol=1e-5)
        assert record["objective"] == pytest.approx(base["objective"] / math.sqrt(copies), rel=1e-7)


@SETTINGS
@given(index=st.integers(0, 2), method=st.sampled_from(METHODS))
def test_one_duplicated_contact_gives_a_correct_status(tmp_path, capsys, index: int, method: str) -> None:
    file = write(tmp_path / "p.json", good(contacts=[*GOOD["contacts"], GOOD["contacts"][index]]))
    assert assert_correct_result(solve(capsys, file, "--method", method), file, method)["status"] == Status.OPTIMAL


@pytest.mark.parametrize(
    "contacts",
    [
        [{"position": [0, 0, 0], "normal": [0, 0, 1]}] * 3,  # one point: rank 3, no torque
        [{"position": [1, 0, 0], "normal": [-1, 0, 0]}, {"position": [-1, 0, 0], "normal": [1, 0, 0]}],  # pinch
        [{"position": [1e-90, 0, 0], "normal": [-1, 0, 0]}, {"position": [-1e-90, 0, 0], "normal": [1, 0, 0]}],
    ],
)
@pytest.mark.parametrize("wrench", [[0, 0, 0, 0, 0, 0], [0, 0, -0.1, 0, 0, 0], [0, 0, 0, 1, 0, 0]])
def test_degenerate_but_valid_grasps_get_a_correct_status(tmp_path, capsys, contacts, wrench):
    file = write(tmp_path / "p.json", good(contacts=contacts, wrench=wrench))
    for method in METHODS:
        record = assert_correct_result(solve(capsys, file, "--method", method), file, method)
        if not any(wrench):  # the optimum is f = 0: optimal exactly where ||f|| (not its square) is within
            # the check's tolerance of 0 (an interior point reaches the apex only to ||f||^2 ~ its own tolerance)
            assert (record["status"] == Status.OPTIMAL) == (record["objective"] <= 1e-5), record


# --- shapes and types ----------------------------------------------------------------------------

G_ROWS = [[float(i == j or i == j + 3) for j in range(6)] for i in range(6)]  # 6 x 6: two contacts


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        ({"grasp_matrix": [[1, 2, 3]] * 5, "mu": 0.5, "wrench": [0] * 6}, "grasp_matrix"),  # 5 rows
        ({"grasp_matrix": [[1, 2]] * 6, "mu": 0.5, "wrench": [0] * 6}, "grasp_matrix"),  # 2 columns
        ({"grasp_matrix": [[1, 2, 3]] * 5 + [[1, 2]], "mu": 0.5, "wrench": [0] * 6}, "grasp_matrix"),  # ragged
        ({"grasp_matrix": [[1, "2", 3]] * 6, "mu": 0.5, "wrench": [0] * 6}, "grasp_matrix"),
        ({"grasp_matrix": [[1, True, 3]] * 6, "mu": 0.5, "wrench": [0] * 6}, "grasp_matrix"),
        ({"grasp_matrix": [[[1], [2], [3]]] * 6, "mu": 0.5, "wrench": [0] * 6}, "grasp_matrix"),
        ({"grasp_matrix": [[1e300, 0, 0]] * 6, "mu": 0.5, "wrench": [0] * 6}, "grasp_matrix"),
        ({"grasp_matrix": "G", "mu": 0.5, "wrench": [0] * 6}, "grasp_matrix"),
        ({"grasp_matrix": G_ROWS, "mu": [0.5], "wrench": [0] * 6}, "mu"),
        ({"grasp_matrix": G_ROWS, "mu": [0.5, -1], "wrench": [0] * 6}, "mu[1]"),
        ({"grasp_matrix": G_ROWS, "mu": [0.5, [1]], "wrench": [0] * 6}, "mu[1]"),
        ({"grasp_matrix": G_ROWS, "mu": {"a": 1}, "wrench": [0] * 6}, "mu"),
        ({"grasp_matrix": G_ROWS, "wrench": [0] * 6}, "mu"),
        ({"grasp_matrix": G_ROWS, "mu": 0.5, "wrench": [0] * 5}, "wrench"),
        ({"grasp_matrix": G_ROWS, "mu": 0.5, "wrench": [[0] * 6]}, "wrench"),
        ({"grasp_matrix": G_ROWS, "mu": 0.5, "wrench": 0}, "wrench"),
        ({"grasp_matrix": G_ROWS, "mu": 0.5}, "wrench"),
        ({"grasp_matrix": [[0.0] * 3 * (MAX_CONTACTS + 1)] * 6, "mu": 0.5, "wrench": [0] * 6}, "grasp_matrix"),
        ({**GOOD, "contacts": [{"position": [0, 0, 1], "normal": [0, 0, -1]}] * (MAX_CONTACTS + 1)}, "contacts"),
        ({**GOOD, "contacts": [{"position": [0, 0], "normal": [0, 0, -1]}]}, "contacts[0].position"),
        ({**GOOD, "contacts": [{"position": [[0, 0, 1]], "normal": [0, 0, -1]}]}, "contacts[0].position"),
        ({**GOOD, "contacts": [{"position": [0, 0, 1], "normal": [0, 0, -1], "tangents": None}]},
         "contacts[0].tangents"),
        ({**GOOD, "contacts": [{"position": [0, 0, 1], "normal": [0, 0, -1], "tangents": [[1, 0, 0]]}]},
         "contacts[0].tangents"),
        ({**GOOD, "contacts": [{"position": [0, 0, 1], "normal": [False, 0, -1]}]}, "contacts[0].normal"),
        ({**GOOD, "contacts": [{"position": [0, 0, 1]}]}, "contacts[0].normal"),
        ({**GOOD, "contacts": [{"position": [0, 0, 1], "normal": [0, 0, -1], "colour": 1}]}, "contacts[0].colour"),
        ({**GOOD, "contacts": [[0, 0, 1]]}, "contacts[0]"),
        ({**GOOD, "contacts": {}}, "contacts"),
        ({**GOOD, "name": 7}, "name"),
        ({**GOOD, "metadata": [1]}, "metadata"),
        ([GOOD], "document"),
    ],
)
def test_wrong_shapes_and_types_name_the_field(tmp_path, capsys, doc, field):
    file = write(tmp_path / "p.json", json.dumps(doc))
    assert_bad_input(solve(capsys, file, "--method", "qp-clarabel"), f"{file}: {field}: ")


# --- the command line: faces, pyramid, methods and options ----------------------------------------


@SETTINGS
@given(faces=st.one_of(st.integers(-(10**12), 2), st.integers(4097, 10**12), st.text(max_size=5)))
def test_absurd_face_counts_are_refused(tmp_path, capsys, faces: Any) -> None:
    file = write(tmp_path / "p.json", GOOD)
    text = str(faces)
    rc, out, err = solve(capsys, file, "--method", "qp-clarabel", f"--faces={text}")
    try:
        int(text)
    except ValueError:
        assert_bad_input((rc, out, err), "argument --faces: ")
    else:
        assert_bad_input((rc, out, err), "faces: ")


@SETTINGS
@given(faces=st.integers(3, 64), pyramid=st.sampled_from(["outer", "inner"]))
def test_every_valid_face_count_solves_correctly(tmp_path, capsys, faces: int, pyramid: str) -> None:
    file = write(tmp_path / "p.json", GOOD)
    result = solve(capsys, file, "--method", "qp-clarabel", "--faces", str(faces), "--pyramid", pyramid)
    assert assert_correct_result(result, file, "qp-clarabel", faces, pyramid)["status"] == Status.OPTIMAL


def test_a_face_matrix_too_large_for_memory_is_refused_naming_the_file(tmp_path, capsys):
    small = write(tmp_path / "small.json", GOOD)
    contacts = [{"position": [0, 0, 1], "normal": [0, 0, -1]}] * 600
    big = write(tmp_path / "big.json", good(contacts=contacts))
    # The small file is valid: still nothing may be printed for it when a later file is bad.
    err = assert_bad_input(solve(capsys, small, big, "--method", "qp-clarabel", "--faces", "4096"), f"{big}: faces: ")
    assert "fewer faces" in err


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--method", "no-such-method"], "unknown method 'no-such-method'"),
        (["--method", ""], "unknown method ''"),
        (["--method", "paper-dual", "--option", "colour=red"], "no option 'colour'"),
        (["--method", "paper-dual", "--option", "alpha=-1"], "'alpha'"),
        (["--method", "paper-dual", "--option", "alpha=0"], "'alpha'"),
        (["--method", "paper-dual", "--option", "alpha=nan"], "'alpha'"),
        (["--method", "paper-dual", "--option", "alpha=inf"], "'alpha'"),
        (["--method", "paper-dual", "--option", "alpha=1e999"], "'alpha'"),
        (["--method", "paper-dual", "--option", "eps=abc"], "'eps'"),
        (["--method", "paper-dual", "--option", "max_iter=1.5"], "'max_iter'"),
        (["--method", "paper-dual", "--option", "max_iter=0"], "'max_iter'"),
        (["--method", "paper-dual", "--option", "max_iter=true"], "'max_iter'"),
        (["--method", "paper-dual", "--option", "backend=cuda"], "'backend'"),
        (["--method", "paper-dual", "--option", "alpha"], "KEY=VALUE"),
        (["--method", "paper-dual", "--option", "=1"], "KEY=VALUE"),
        (["--method", "socp-clarabel", "--option", "accuracy=extreme"], "'accuracy'"),
        (["--method", "socp-clarabel", "--option", "max_iter=-3"], "'max_iter'"),
        (["--method", "qp-clarabel", "--pyramid", "square"], "pyramid: "),
        (["--method", "qp-clarabel", "--frobnicate"], "unrecognized arguments"),
        (["--faces", "12"], "the following arguments are required: --method"),
    ],
)
def test_bad_methods_and_options_are_one_line_errors(tmp_path, capsys, args, expected):
    file = write(tmp_path / "p.json", GOOD)
    err = assert_bad_input(solve(capsys, file, *args), "")
    assert expected in err


def test_an_option_value_with_a_newline_stays_on_one_line(tmp_path, capsys):
    file = write(tmp_path / "p.json", GOOD)
    assert_bad_input(solve(capsys, file, "--method", "paper-dual", "--option", "eps=1\n2"), "")
    assert_bad_input(solve(capsys, file, "--method", "no\nsuch"), "")


# --- files ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("content", "field", "words"),
    [
        (b"", "json", "malformed JSON"),
        (b"   \n", "json", "malformed JSON"),
        (b"{", "json", "malformed JSON"),
        (b"\xff\xfe{}", "", "not UTF-8"),
        (b'{"name": "\xe9t\xe9"}', "", "not UTF-8"),  # latin-1, not UTF-8
        (b"\xef\xbb\xbf{}", "json", "BOM"),
        (b"[" * 100_000 + b"]" * 100_000, "json", "nested too deeply"),
        (b'{"wrench": ' + b"9" * 5000 + b"}", "json", "too many digits"),
        (json.dumps(GOOD).replace('"wrench"', '"wrench": 1, "wrench"').encode(), "wrench", "duplicate key"),
        (json.dumps(good(**{"bad\nkey": 1})).encode(), "bad\\nkey", "unknown field"),
        (json.dumps(good(wrench="W")).replace('"W"', "[" * 900 + "1" + "]" * 900).encode(), "wrench", "shape 6"),
    ],
)
def test_bad_files_are_one_line_errors(tmp_path, capsys, content, field, words):
    file = write(tmp_path / "p.json", content)
    prefix = f"{file}: {field}: " if field else f"{file}: "
    err = assert_bad_input(solve(capsys, file, "--method", "qp-clarabel"), prefix)
    assert words in err


def test_missing_files_and_directories_are_one_line_errors(tmp_path, capsys):
    missing = str(tmp_path / "missing.json")
    assert "No such file" in assert_bad_input(solve(capsys, missing, "--method", "qp-clarabel"), f"{missing}: ")
    assert "directory" in assert_bad_input(solve(capsys, str(tmp_path), "--method", "qp-clarabel"), f"{tmp_path}: ")


def test_unreadable_files_are_one_line_errors(tmp_path, capsys, monkeypatch):
    """A permission error (simulated: CI runs as root, which reads any file) is one line."""
    import os

    file = write(tmp_path / "p.json", GOOD)
    real_open = os.open  # the loader opens the file itself (non-blocking), then checks what it opened

    def refuse(path, *args, **kwargs):
        if os.fspath(path) == os.fspath(file):
            raise PermissionError(13, "Permission denied", os.fspath(path))
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr(os, "open", refuse)
    assert "ermission" in assert_bad_input(solve(capsys, file, "--method", "qp-clarabel"), f"{file}: ")


def test_endless_and_oversized_files_are_refused(tmp_path, capsys, monkeypatch):
    if Path("/dev/zero").exists():
        # an endless device is not even opened: only regular files are read
        err = assert_bad_input(solve(capsys, "/dev/zero", "--method", "qp-clarabel"), "/dev/zero: ")
        assert "not a regular file" in err
    monkeypatch.setattr(problems_io, "MAX_FILE_BYTES", 100)
    file = write(tmp_path / "p.json", GOOD)
    assert "too large" in assert_bad_input(solve(capsys, file, "--method", "qp-clarabel"), f"{file}: ")


def test_a_file_name_with_a_newline_stays_on_one_line(tmp_path, capsys):
    file = write(tmp_path / "a\nb.json", "{")
    assert_bad_input(solve(capsys, file, "--method", "qp-clarabel"), f"{tmp_path}/a\\nb.json: json: ")


@pytest.mark.parametrize(
    "args",
    [
        ["GOOD", "BAD", "--method", "qp-clarabel"],  # the good file is not solved and printed first
        ["GOOD", "--method", "qp-clarabel", "--faces", "2"],
        ["GOOD", "--method", "nope"],
        ["GOOD", "BAD", "--method", "paper-dual", "--option", "alpha=2"],
    ],
)
def test_bad_input_prints_and_writes_nothing(tmp_path, capsys, monkeypatch, args):
    monkeypatch.chdir(tmp_path)
    files = {"GOOD": write(tmp_path / "good.json", GOOD), "BAD": write(tmp_path / "bad.json", good(mu=-1))}
    before = sorted(p.name for p in tmp_path.rglob("*"))
    assert_bad_input(solve(capsys, *[files.get(a, a) for a in args]), "")
    assert sorted(p.name for p in tmp_path.rglob("*")) == before


def test_the_good_document_itself_solves(tmp_path, capsys):
    """Guard against vacuous tests: the base document every mutation starts from is valid and optimal."""
    file = write(tmp_path / "p.json", GOOD)
    for method in METHODS:
        record = assert_correct_result(solve(capsys, file, "--method", method), file, method)
        assert record["status"] == Status.OPTIMAL
    assert solve(capsys, file, "--method", "paper-dual")[0] == 0
