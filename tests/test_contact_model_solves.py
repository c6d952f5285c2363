"""Issue 22's examples (a soft-finger pinch, normal bounds that bind, joint-torque rows that bind)
solved by every method that supports them, against an independent cvxpy model written here from
the file alone: its own G (contact frames, the torsion column [0; n]), the elliptic soft cone
``(ft1^2 + ft2^2) / mu^2 + tn^2 / mu_t^2 <= fn^2``, the bounds, ``|T f| <= max_torque`` and the
objective ``sum fn^2 + ft1^2 + ft2^2 + (mu tn / mu_t)^2``. Methods that cannot express a model
answer ``unsupported``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import graspbench
import numpy as np
import pytest
from graspbench.methods import all_methods
from graspbench.problems import load_problem

EXAMPLES = Path(__file__).resolve().parents[1] / "problems" / "examples"
FILES = ["soft-pinch.json", "bounded-grasp.json", "torque-grasp.json"]


def independent_optimum(path: Path) -> tuple[float, np.ndarray, list[int]]:
    """min ||W f|| by cvxpy from the file's own numbers; (objective, f, dims)."""
    import cvxpy as cp

    doc = json.loads(path.read_text())
    blocks, dims, parts, cons = [], [], [], []
    for c in doc["contacts"]:
        p, n = np.array(c["position"]), np.array(c["normal"])
        t1, t2 = (np.array(t) for t in c["tangents"])
        r = np.column_stack([n, t1, t2])
        block = np.vstack([r, np.cross(p, r.T).T])  # moment of each column: p x column
        if "torsion" in c:
            block = np.column_stack([block, np.concatenate([np.zeros(3), n])])
        blocks.append(block)
        dims.append(block.shape[1])
    g = np.hstack(blocks)
    f = cp.Variable(g.shape[1])
    start, cost = 0, 0
    for c, d in zip(doc["contacts"], dims, strict=True):
        fi = f[start : start + d]
        mu = c.get("mu", doc.get("mu"))
        if d == 4:
            cons.append(cp.SOC(fi[0], cp.hstack([fi[1] / mu, fi[2] / mu, fi[3] / c["torsion"]])))
            cost = cost + cp.sum_squares(fi[:3]) + cp.square(mu * fi[3] / c["torsion"])
        else:
            cons.append(cp.SOC(fi[0], cp.hstack([fi[1] / mu, fi[2] / mu])))
            cost = cost + cp.sum_squares(fi)
        if "max_normal" in c:
            cons.append(fi[0] <= c["max_normal"])
        if "min_normal" in c:
            cons.append(fi[0] >= c["min_normal"])
        parts.append(fi)
        start += d
    if "torque_rows" in doc:
        cons.append(cp.abs(np.array(doc["torque_rows"]) @ f) <= np.array(doc["max_torque"]))
    cons.append(g @ f == -np.array(doc["wrench"]))
    problem = cp.Problem(cp.Minimize(cost), cons)
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    assert problem.status == "optimal"
    return math.sqrt(problem.value), np.array(f.value), dims


@pytest.fixture(scope="module")
def optima() -> dict[str, tuple[float, np.ndarray, list[int]]]:
    return {name: independent_optimum(EXAMPLES / name) for name in FILES}


@pytest.mark.parametrize("name", FILES)
def test_the_examples_use_their_model_and_its_limits_bind(name, optima) -> None:
    problem = load_problem(EXAMPLES / name)
    _, f, dims = optima[name]
    assert list(problem.grasp.dims) == dims
    if name == "soft-pinch.json":
        assert problem.features == {"soft"}
        point = json.loads((EXAMPLES / name).read_text())
        for c in point["contacts"]:
            del c["torsion"]
        assert graspbench.solve(point, "socp-clarabel").status == "infeasible"  # torsion is what holds it
    elif name == "bounded-grasp.json":
        assert problem.features == {"normal_bounds"}
        fn = f[problem.grasp.normal_indices()]
        bound = np.where(np.isfinite(problem.grasp.max_normal), problem.grasp.max_normal - fn, np.inf)
        raised = np.where(problem.grasp.min_normal > 0, fn - problem.grasp.min_normal, np.inf)
        assert bound.min() < 1e-6 and raised.min() < 1e-6  # both bind
    else:
        assert problem.features == {"soft", "torque_limits"}
        slack = problem.max_torque - np.abs(problem.torque_rows @ f)
        assert slack.min() < 1e-6  # a torque row binds


def _cases() -> list[tuple[str, str]]:
    return [(name, method) for name in FILES for method, cls in all_methods().items() if cls.available()]


@pytest.mark.parametrize("name, method", _cases())
def test_every_supporting_method_agrees_with_the_independent_model(name, method, optima) -> None:
    cls = all_methods()[method]
    problem = load_problem(EXAMPLES / name)
    value, _, _ = optima[name]
    missing = problem.features - cls.supports
    if missing:
        result = graspbench.solve(problem, method)
        assert result.status == "unsupported" and result.forces is None
        return
    for pyramid in ("outer", "inner") if str(cls.cone) == "pyramid" else ("outer",):
        result = graspbench.solve(problem, method, faces=16, pyramid=pyramid)
        assert result.status == "optimal", (pyramid, result.message)
        forces = result.forces if isinstance(result.forces, list) else list(result.forces)
        assert [len(f) for f in forces] == list(problem.grasp.dims)
        f = np.concatenate(forces)
        assert result.metrics["limit_violation"] <= 1e-5
        if str(cls.objective) != "l2":
            continue
        achieved = problem.grasp.objective(f)
        assert achieved == pytest.approx(result.objective, rel=1e-9)
        if str(cls.cone) == "exact":
            assert achieved == pytest.approx(value, rel=1e-5)
        elif pyramid == "outer":  # a relaxation: at most the exact optimum
            assert achieved <= value * (1 + 1e-5)
        else:  # a restriction: at least it
            assert achieved >= value * (1 - 1e-5)


def test_solve_json_prints_per_contact_forces_of_3_or_4_entries(capsys) -> None:
    from graspbench.runners.cli import main

    path = str(EXAMPLES / "torque-grasp.json")
    assert main(["solve", path, "--method", "socp-clarabel", "--json"]) == 0
    record = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert record["status"] == "optimal" and [len(f) for f in record["forces"]] == [4, 4, 3]
    assert record["metrics"]["limit_violation"] <= 1e-9
    assert main(["solve", path, "--method", "dual-active-set"]) == 0
    out = capsys.readouterr().out
    assert "unsupported" in out and "soft" in out


@pytest.mark.parametrize("edit, field", [
    (lambda d: d["contacts"][0].update(torsion=-0.01), "contacts[0].torsion"),
    (lambda d: d["contacts"][1].update(min_normal=50.0), "contacts[1].min_normal"),
    (lambda d: d.update(torque_rows=[row[:-1] for row in d["torque_rows"]]), "torque_rows"),
    (lambda d: d.update(max_torque=[float("nan")] * len(d["max_torque"])), "max_torque[0]"),
])  # fmt: skip
def test_bad_model_files_exit_2_with_one_line_naming_file_and_field(tmp_path, capsys, edit, field) -> None:
    from graspbench.runners.cli import main

    doc = json.loads((EXAMPLES / "torque-grasp.json").read_text())
    doc["contacts"][1]["max_normal"] = 20.0
    edit(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    assert main(["solve", str(path), "--method", "socp-clarabel"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and field in err


def test_the_docs_example_of_the_contact_models_loads_and_solves() -> None:
    import re

    from graspbench.problems import loads_problem

    text = (EXAMPLES.parents[1] / "docs" / "formats.md").read_text(encoding="utf-8")
    section = text[text.index("### Contact models") :]
    block = re.search(r"```json\n(.*?)```", section, re.S)
    assert block, "docs/formats.md's contact-model section has no JSON example"
    problem = loads_problem(block.group(1))
    assert problem.features == {"soft", "normal_bounds", "torque_limits"}
    result = graspbench.solve(problem, "socp-clarabel")
    assert result.status == "optimal" and [len(f) for f in result.forces] == [4, 4]
