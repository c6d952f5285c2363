"""Exchange formats: qpbenchmark's Parquet problem list and CBF, written by ``graspbench
export-problems``, read back to the same arrays and the same grasps, with the same optima (solved
by this project's methods and, independently, by Clarabel on the read-back arrays)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp
from graspbench.methods import Status, get_method
from graspbench.problems import GraspProblem, build_formulation
from graspbench.problems.exchange import (
    ConicData,
    ExchangeError,
    exact_socp_cbf,
    load_cbf,
    problem_from_cbf,
    problem_from_qp,
    pyramid_qp,
    read_cbf,
    read_qp_parquet,
)
from graspbench.problems.families import problem_id
from graspbench.problems.paper import paper_example
from graspbench.runners.cli import main
from graspbench.runners.sweep import apply_overrides, expand_cases, load_config

# A committed set of point contacts (the physics sets carry soft contacts and torque rows since issue 22:
# the exchange formats skip them, test_soft_problems_are_skipped).
EXPORT = ["--families", "paper,pinch,infeasible,ill-conditioned", "--set", "paper-published", "--set-cases", "4"]
EXPORT += ["--n", "4", "--problems-per-cell", "1"]


def _norm(problem: GraspProblem, method: str, faces: int, pyramid: str) -> tuple[Status, float | None]:
    cls = get_method(method)
    options = cls.resolve_options({"accuracy": "high"} if "accuracy" in cls.options else {})
    result = cls().solve(build_formulation(problem, faces, pyramid), options)
    return result.status, (float(np.linalg.norm(result.forces)) if result.status is Status.OPTIMAL else None)


def _originals() -> dict[str, GraspProblem]:
    config = apply_overrides(
        load_config("quick"),
        {"families": "paper,pinch,infeasible,ill-conditioned", "sets": ["paper-published"], "set_cases": 4, "n": "4",
         "problems_per_cell": 1},
    )  # fmt: skip
    return {pid: p for case in expand_cases(config) for p, pid in zip(case.problems, case.ids, strict=True)}


def _clarabel(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray, cones: list) -> tuple[str, np.ndarray]:
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-9
    solution = clarabel.DefaultSolver(sp.csc_matrix(p), q, sp.csc_matrix(a), b, cones, settings).solve()
    return str(solution.status), np.array(solution.x)


def solve_qp_arrays(qp: dict) -> tuple[str, float | None]:
    """The read-back QP solved as given (min 1/2 x'Px + q'x, Gx <= h, Ax = b): no graspbench code."""
    a = np.vstack([qp["A"], qp["G"]])
    b = np.concatenate([qp["b"], qp["h"]])
    cones = [clarabel.ZeroConeT(qp["A"].shape[0]), clarabel.NonnegativeConeT(qp["G"].shape[0])]
    status, x = _clarabel(qp["P"], qp["q"], a, b, cones)
    return status, (0.5 * x @ qp["P"] @ x + qp["q"] @ x if status == "Solved" else None)


def solve_conic_arrays(data: ConicData) -> tuple[str, float | None]:
    """A CBF instance solved as given (A x + b in K, x free): s = A x + b, so -A x + s = b."""
    assert data.var_cones == (("F", data.c.size),) and data.sense == "MIN"
    kinds = {"L=": clarabel.ZeroConeT, "Q": clarabel.SecondOrderConeT, "L+": clarabel.NonnegativeConeT}
    cones = [kinds[name](dim) for name, dim in data.con_cones]
    n = data.c.size
    status, x = _clarabel(np.zeros((n, n)), data.c, -data.a, data.b, cones)
    return status, (float(data.c @ x + data.c0) if status == "Solved" else None)


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("exchange")
    parquet, cbf = out / "gfo.parquet", out / "cbf"
    assert main(["export-problems", "--format", "qpbenchmark", "--out", str(parquet), *EXPORT]) == 0
    assert main(["export-problems", "--format", "cbf", "--out", str(cbf), *EXPORT]) == 0
    return {"parquet": parquet, "cbf": cbf}


def test_the_parquet_problem_list_reads_back_to_the_same_qps_and_grasps(exported: dict[str, Path]) -> None:
    originals = _originals()
    index = json.loads(exported["parquet"].with_suffix(".index.json").read_text())
    qps = read_qp_parquet(exported["parquet"])
    config = load_config("quick")
    assert len(qps) == len(originals) * len(config["faces"]) * len(config["pyramids"]) == len(index)
    # (paper-published's problems are the paper family's, the same ids: exported once, as "paper")
    assert {row["family"] for row in index} >= {"paper", "pinch", "infeasible"}
    checked = {"optimal": 0, "infeasible": 0}
    for qp, row in zip(qps, index, strict=True):
        assert qp["name"] == row["name"] and qp["lb"] is None and qp["ub"] is None
        original = originals[row["problem_id"]]
        expected = pyramid_qp(original, row["faces"], row["pyramid"], qp["name"].rsplit("-m", 1)[0])
        for key in ("P", "q", "G", "h", "A", "b"):
            np.testing.assert_array_equal(qp[key], expected[key])  # bit for bit
        back = problem_from_qp(qp)
        np.testing.assert_array_equal(back.grasp.grasp_matrix, original.grasp.grasp_matrix)
        np.testing.assert_allclose(back.grasp.mu, original.grasp.mu, rtol=1e-15)
        np.testing.assert_array_equal(back.wrench, original.wrench)
        if row["faces"] not in (4, 16):
            continue  # the same optimum, checked on part of the grid to keep the test fast
        ours = _norm(original, "qp-clarabel", row["faces"], row["pyramid"])
        again = _norm(back, "dual-active-set", row["faces"], row["pyramid"])
        status, cost = solve_qp_arrays(qp)
        assert ours[0] == again[0], (row, ours, again)
        if ours[0] is Status.OPTIMAL:
            assert again[1] == pytest.approx(ours[1], rel=1e-7)
            assert status == "Solved" and cost == pytest.approx(ours[1] ** 2, rel=1e-6)  # P = 2I: cost ||f||^2
            checked["optimal"] += 1
        else:
            assert ours[0] is Status.INFEASIBLE and status in ("PrimalInfeasible", "AlmostPrimalInfeasible")
            checked["infeasible"] += 1
    assert checked["optimal"] >= 10 and checked["infeasible"] >= 4


def test_qpbenchmark_reads_the_problem_list_with_its_own_reader(exported: dict[str, Path]) -> None:
    pytest.importorskip("qpbenchmark")
    from qpbenchmark.parquet_test_set import ParquetTestSet

    class GfoTestSet(ParquetTestSet):  # the test-set metadata qpbenchmark asks of a subclass
        title = "graspbench export"
        description = "grasping-force problems"
        sparse_only = False

    problems = list(GfoTestSet(exported["parquet"]))
    mine = read_qp_parquet(exported["parquet"])
    assert [p.name for p in problems] == [qp["name"] for qp in mine]
    for problem, qp in zip(problems, mine, strict=True):
        for key in ("P", "q", "G", "h", "A", "b"):
            np.testing.assert_array_equal(getattr(problem, key), qp[key])
        assert problem.lb is None and problem.ub is None


def test_cbf_files_read_back_to_the_same_grasps_and_exact_optima(exported: dict[str, Path]) -> None:
    originals = _originals()
    index = json.loads((exported["cbf"] / "index.json").read_text())
    assert len(index) == len(originals) == len(list(exported["cbf"].glob("*.cbf")))
    statuses = set()
    for row in index:
        original = originals[row["problem_id"]]
        data = load_cbf(exported["cbf"] / row["file"])
        back = problem_from_cbf(data, row["name"])
        np.testing.assert_array_equal(back.grasp.grasp_matrix, original.grasp.grasp_matrix)
        np.testing.assert_array_equal(back.grasp.mu, original.grasp.mu)
        np.testing.assert_array_equal(back.wrench, original.wrench)
        assert problem_id(GraspProblem.create(original.grasp, original.wrench)) == row["problem_id"]
        ours = _norm(original, "socp-clarabel", 8, "outer")
        again = _norm(back, "socp-clarabel", 8, "outer")
        status, t = solve_conic_arrays(data)
        assert ours[0] == again[0]
        statuses.add(ours[0])
        if ours[0] is Status.OPTIMAL:
            assert again[1] == pytest.approx(ours[1], rel=1e-9)
            assert status == "Solved" and t == pytest.approx(ours[1], rel=1e-6)  # t = ||f|| at the optimum
        else:
            assert status in ("PrimalInfeasible", "AlmostPrimalInfeasible")
    assert statuses == {Status.OPTIMAL, Status.INFEASIBLE}


def test_the_cbf_text_follows_the_format() -> None:
    text = exact_socp_cbf(paper_example(1))
    lines = text.splitlines()
    keywords = [line for line in lines if line.isalpha() and line.isupper() and line != "MIN"]
    assert keywords == ["VER", "OBJSENSE", "VAR", "CON", "OBJACOORD", "ACOORD", "BCOORD"]
    assert lines[lines.index("VER") + 1] == "3" and lines[lines.index("OBJSENSE") + 1] == "MIN"
    data = read_cbf(text)
    assert data.con_cones == (("L=", 6), ("Q", 10), ("Q", 3), ("Q", 3), ("Q", 3))
    np.testing.assert_array_equal(data.b[:6], paper_example(1).wrench)
    assert data.c.tolist() == [1.0] + [0.0] * 9


BAD_CBF = [
    ("OBJSENSE\nMIN\n", "no VER block"),
    ("VER\n3\nPSDVAR\n1\n2\n", "unsupported keyword 'PSDVAR'"),
    ("VER\n3\nVAR\n3 1\nEXP 3\n", "unsupported cone line 'EXP 3'"),
    ("VER\n3\nVAR\n3 1\nF 2\n", "add up to 2, not 3"),
    ("VER\n3\nVAR\n2 1\nF 2\nCON\n1 1\nL= 1\nACOORD\n1\n0 5 1.0\n", "ACOORD: entry (0, 5) out of range"),
    ("VER\n3\nVAR\n2 1\nF 2\nOBJACOORD\n2\n0 1.0\n", "ends early"),
    ("VER\n3\nVAR\n2 1\nF 2\nBCOORD\n1\n0 nan\n", "finite"),
]


@pytest.mark.parametrize(("text", "expected"), BAD_CBF)
def test_a_bad_cbf_file_is_a_one_line_error(text: str, expected: str) -> None:
    with pytest.raises(ExchangeError, match=re.escape(expected)) as err:
        read_cbf(text, "bad.cbf")
    assert "\n" not in str(err.value)


def test_bad_exchange_input_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    not_parquet = tmp_path / "x.parquet"
    not_parquet.write_text("hello")
    with pytest.raises(ExchangeError, match="not a readable Parquet file"):
        read_qp_parquet(not_parquet)
    with pytest.raises(ExchangeError, match="not a graspbench"):
        problem_from_cbf(read_cbf("VER\n3\nVAR\n2 1\nF 2\n"))
    cases = [
        (["--format", "qpbenchmark", "--out", str(tmp_path), "--families", "paper"], "is a folder"),
        (["--format", "cbf", "--out", str(not_parquet), "--families", "paper"], "is a file"),
        (["--format", "cbf", "--out", str(tmp_path / "c"), "--set", str(tmp_path / "nowhere")], "no problem-set"),
        (["--format", "cbf", "--out", str(tmp_path / "c"), "--families", "nope"], "unknown family"),
    ]
    for args, expected in cases:
        assert main(["export-problems", *args]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and expected in err, err
    assert not (tmp_path / "c").exists()


def test_soft_problems_are_skipped(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """A soft-contact set (shadow-block: condim 4, torque rows) is not written as a point-contact QP."""
    out = tmp_path / "cbf"
    argv = ["export-problems", "--format", "cbf", "--out", str(out), "--families", "paper", "--n", "4"]
    assert main([*argv, "--problems-per-cell", "1", "--set", "shadow-block", "--set-cases", "2"]) == 0
    captured = capsys.readouterr()
    assert "skipped" in captured.err and "point contacts only" in captured.err
    index = json.loads((out / "index.json").read_text())
    assert index and all(row["family"] != "shadow-block" for row in index)
