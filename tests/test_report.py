"""The comparison report (issue 5): sections, figures, escaping, --compare, and the HTML in Chromium."""

from __future__ import annotations

import base64
import contextlib
import importlib.util
import io
import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from graspbench.report import SECTION_TITLES, Run, tables, write_report
from graspbench.report import figures as report_figures
from graspbench.report import verdict as verdict_mod
from matplotlib import image as mpimg

_spec = importlib.util.spec_from_file_location(
    "report_synthetic", Path(__file__).parent / "fixtures" / "report" / "synthetic.py")
synthetic = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(synthetic)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
EXPECTED_FIGURES = {"success-vs-m", "accuracy-vs-m", "time-vs-m", "time-vs-n", "iterations-vs-m",
                    "performance-profile", "data-profile", "pareto", "trajectory-latency"}
HOSTILE_METHOD = "<script>alert(1)</script>"
HOSTILE_MESSAGE = "<img src=x onerror=alert(1)>"


@pytest.fixture(scope="module")
def results() -> pd.DataFrame:
    return synthetic.make_results(seed=1, problems_per_size=1)


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory, results) -> Path:
    out = tmp_path_factory.mktemp("report")
    write_report(Run(results, synthetic.make_manifest(), "synthetic", synthetic.make_refs(results)), out)
    return out


def _with_hostile_rows(results: pd.DataFrame) -> pd.DataFrame:
    hostile = results[results["method"] == "qp-daqp"].head(40).copy()
    hostile["method"] = HOSTILE_METHOD
    hostile["options"] = '{"note": "<b>bold</b> $x$ | pipe"}'
    hostile.loc[hostile.index[:5], ["status", "claimed_status", "message"]] = ["error", "error", HOSTILE_MESSAGE]
    return pd.concat([results, hostile], ignore_index=True)


# ------------------------------------------------------------------ contents


def test_every_section_is_in_both_outputs(report_dir):
    md = (report_dir / "report.md").read_text()
    html = (report_dir / "report.html").read_text()
    for anchor, title in SECTION_TITLES.items():
        assert f"## {title.replace('_', chr(92) + '_')}" in md
        assert f'<section id="{anchor}">' in html
    # a few facts each section must state
    for needle in ("shift 10 us", "SGM / best", "1 - cos(pi/m)", "1/cos(pi/m) - 1",
                   "single-contact friction-coefficient error is below the tolerance from", "J_exact(mu/cos(pi/m))",
                   "worst bracket width",
                   "time ~ m^k", "time ~ n^k", "Dolan-More", "front", "More and Wild", "within 100 us", "p99 (us)",
                   "miss 1 ms", "miss 10 ms",
                   "steps (paper)", "Synthetic CPU", "clarabel", "time_limit = 1.0", "No other run given"):
        assert needle in html, needle


def test_figures_are_non_empty_pngs(report_dir):
    pngs = {p.stem: p for p in (report_dir / "figures").glob("*.png")}
    assert set(pngs) == EXPECTED_FIGURES
    for path in pngs.values():
        data = path.read_bytes()
        assert data.startswith(PNG_SIGNATURE)
        pixels = mpimg.imread(io.BytesIO(data), format="png")
        assert pixels.shape[0] > 100 and pixels.shape[1] > 100
        assert pixels[..., :3].std() > 0.01  # not a blank canvas
    total = sum(p.stat().st_size for p in report_dir.rglob("*") if p.is_file())
    assert total < 5 * 2**20  # the committed reference report must stay under 5 MB


def test_markdown_image_links_resolve(report_dir):
    md = (report_dir / "report.md").read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert {Path(link).stem for link in links} == EXPECTED_FIGURES
    for link in links:
        assert (report_dir / link).is_file(), link


def test_html_is_self_contained(report_dir):
    html = (report_dir / "report.html").read_text()
    sources = re.findall(r'<img src="([^"]+)"', html)
    assert len(sources) == len(EXPECTED_FIGURES)
    files = {p.read_bytes() for p in (report_dir / "figures").glob("*.png")}
    for src in sources:
        assert src.startswith("data:image/png;base64,")
        data = base64.b64decode(src.split(",", 1)[1], validate=True)
        is_a_figure_file = data in files  # the very bytes of a figure file, which decode (test above)
        assert is_a_figure_file
        assert mpimg.imread(io.BytesIO(data), format="png").size > 0
    assert "<script" not in html.lower()
    assert not re.search(r'(src|href)="(https?:)?//', html)


def test_summary_csv_matches_the_fixture(report_dir, results):
    summary = pd.read_csv(report_dir / "tables" / "summary.csv").set_index("method")
    assert set(summary.index) == set(results["method"])
    # every infeasible grasp is detected by the QP solvers, never by the dual first-order methods
    assert summary.loc["qp-clarabel", "infeasible_detected"] == 1.0
    assert summary.loc["paper-dual", "infeasible_detected"] == 0.0
    # paper-dual diverges for m >= 32 in the fixture: its success rate is below 1
    assert summary.loc["paper-dual", "success_rate"] < 1.0
    assert summary.loc["qp-daqp", "sgm_ratio"] == pytest.approx(1.0)
    assert (summary["sgm_ratio"] >= 1.0 - 1e-12).all()
    paper = pd.read_csv(report_dir / "tables" / "paper.csv")
    assert paper["example"].tolist() == [1, 2, 3]
    assert paper["steps"].tolist() == [732, 890, 180.5] and paper["paper_steps"].tolist() == [730, 888, 216]
    realtime = pd.read_csv(report_dir / "tables" / "realtime.csv")
    assert set(realtime["method"]) == {"qp-daqp", "paper-dual", "socp-clarabel"}
    assert ((realtime["miss_1ms"] >= 0) & (realtime["miss_1ms"] <= 1)).all()
    assert (realtime["p50_s"] <= realtime["p99_s"]).all() and (realtime["p99_s"] <= realtime["max_s"]).all()
    for name in ("accuracy-vs-m", "growth", "profile", "realtime", "paper", "environment", "versions"):
        assert (report_dir / "tables" / f"{name}.csv").stat().st_size > 0


# ------------------------------------------------------------------ escaping


def test_plugin_text_is_escaped(tmp_path, results):
    write_report(Run(_with_hostile_rows(results), synthetic.make_manifest(), "hostile"), tmp_path)
    html = (tmp_path / "report.html").read_text()
    md = (tmp_path / "report.md").read_text()
    for raw in (HOSTILE_METHOD, HOSTILE_MESSAGE, "<b>bold</b>"):
        assert raw not in html
        assert raw not in md
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert "&lt;img src=x onerror=alert(1)&gt;" in html
    assert "<script" not in html.lower() and "<img src=x" not in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in md and "&lt;img src=x onerror=alert(1)&gt;" in md
    # a pipe in a plugin's text must not split a Markdown table row
    rows = [line for line in md.splitlines() if line.startswith("| ") and "script" in line]
    assert rows and all(r"\|" in row or "pipe" not in row for row in rows)


# ------------------------------------------------------------------ empty and partial runs


def test_empty_sections_say_so(tmp_path):
    plain = synthetic.make_results(seed=2, problems_per_size=1, trajectory=False)
    write_report(Run(plain, synthetic.make_manifest(paper=False), "plain"), tmp_path)
    md = (tmp_path / "report.md").read_text()
    assert "no trajectory rows" in md
    assert "no reproduction of the paper" in md
    assert not (tmp_path / "figures" / "trajectory-latency.png").exists()


def test_a_run_without_rows_still_gives_every_section(tmp_path):
    files = write_report(Run(pd.DataFrame(), {}, "empty"), tmp_path)
    md = files.markdown.read_text()
    for title in SECTION_TITLES.values():
        assert title.split(". ", 1)[1].replace("'", "'") in md
    assert "no result rows" in md
    assert files.figures == []


# ------------------------------------------------------------------ --compare


def _regressed(results: pd.DataFrame) -> pd.DataFrame:
    worse = results.copy()
    slow = worse["method"] == "qp-daqp"
    for column in ("solve_time_min_s", "solve_time_median_s", "solve_time_p90_s"):
        worse.loc[slow, column] *= 4.0
    broken = (worse["method"] == "qp-clarabel") & (worse["faces"] >= 64) & (worse["expected_status"] == "feasible")
    worse.loc[broken, ["status", "claimed_status", "message"]] = ["numerical_error", "numerical_error", "NaN in KKT"]
    return worse


@pytest.fixture(scope="module")
def compared(tmp_path_factory, results) -> tuple[Path, str]:
    """``graspbench report NEW --out DIR --compare OLD``, NEW a regressed copy of OLD: (DIR, stdout)."""
    from graspbench.runners import cli
    from graspbench.runners.commands import report as report_cmd

    base = tmp_path_factory.mktemp("compare")
    new = synthetic.save_run(base / "new", _regressed(results), synthetic.make_manifest())
    old = synthetic.save_run(base / "old", results, synthetic.make_manifest())
    out = io.StringIO()
    with pytest.MonkeyPatch.context() as patch, contextlib.redirect_stdout(out):
        patch.setattr(report_cmd, "load_run", synthetic.load_run)  # the fixture store, not runners.store
        assert cli.main(["report", str(new), "--out", str(base / "out"), "--compare", str(old)]) == 0
    return base / "out", out.getvalue()


def test_compare_flags_regressions(compared):
    out_dir, stdout = compared
    compared_table = pd.read_csv(out_dir / "tables" / "comparison.csv").set_index("method")
    assert "REGRESSION: time" in compared_table.loc["qp-daqp", "flag"]
    assert compared_table.loc["qp-daqp", "sgm_time_ratio"] > 3.0
    assert "REGRESSION: success rate" in compared_table.loc["qp-clarabel", "flag"]
    assert compared_table.loc["socp-clarabel", "flag"] == "ok"
    assert compared_table.loc["socp-clarabel", "sgm_time_ratio"] == pytest.approx(1.0)
    failed = pd.read_csv(out_dir / "tables" / "newly-failed.csv")
    assert set(failed["method"]) == {"qp-clarabel"}
    html = (out_dir / "report.html").read_text()
    assert 'class="flag-bad"' in html and "Regressions flagged: 2" in html
    assert "regression: qp-daqp" in stdout and "regression: qp-clarabel" in stdout
    assert (out_dir / "report.md").is_file()


def test_footer_command_runs_as_printed(compared):
    import shlex

    from graspbench.runners import cli

    out_dir, _ = compared
    md = (out_dir / "report.md").read_text()
    intro = md.split("\n\n")[1]
    assert re.search(r"\d+ cells \(\d+ solves", intro) and "method settings of" in intro
    command = re.search(r"^(graspbench report .+)$", md, flags=re.M).group(1)
    words = shlex.split(command)
    args = cli.build_parser().parse_args(words[1:])
    assert Path(args.out) == out_dir and Path(args.run).is_dir() and Path(args.compare).is_dir()


def test_a_kept_run_is_compared_with(tmp_path, results, capsys):
    """``report --keep-run`` keeps the run in OUT/run/ (small), and ``report X --compare OUT`` reads it."""
    from graspbench.runners import cli
    from graspbench.runners.commands import report as report_cmd

    refs = synthetic.make_refs(results)
    reference = tmp_path / "reference"
    kept = report_cmd.keep_run(results, refs, synthetic.make_manifest(), reference)
    assert sum(p.stat().st_size for p in kept.iterdir()) < 2 * 2**20
    mine = tmp_path / "mine"
    report_cmd.keep_run(_regressed(results), refs, synthetic.make_manifest(), mine)
    out = tmp_path / "out"
    assert cli.main(["report", str(mine), "--out", str(out), "--compare", str(reference)]) == 0
    assert "regression: qp-daqp" in capsys.readouterr().out
    table = pd.read_csv(out / "tables" / "comparison.csv").set_index("method")
    assert table.loc["socp-clarabel", "sgm_time_ratio"] == pytest.approx(1.0)
    assert (out / "tables" / "bracket.csv").is_file()  # the kept references came back too
    loaded, manifest = report_cmd.load_run(reference)
    assert len(loaded) == len(results) and manifest["cpu"] == "Synthetic CPU @ 2.0GHz"


def test_report_command_rejects_a_missing_run(tmp_path, capsys):
    from graspbench.runners import cli

    assert cli.main(["report", str(tmp_path / "missing")]) == 2
    assert "no run folder" in capsys.readouterr().err


# ------------------------------------------------------------------ the numbers


def _cell(method: str, status: str, time_s: float, claimed: str | None = None, expected: str = "feasible",
          problem: str = "p1") -> dict:
    return {"problem_id": problem, "method": method, "faces": 8, "pyramid": "outer", "n": 3, "status": status,
            "claimed_status": claimed or status, "expected_status": expected, "solve_time_median_s": time_s,
            "cone": "pyramid", "objective_kind": "l2"}


def test_summary_statistics_by_hand():
    rows = pd.DataFrame([
        _cell("a", "optimal", 10e-6, problem="p1"),
        _cell("a", "optimal", 40e-6, problem="p2"),
        _cell("a", "inaccurate", 5e-6, claimed="optimal", problem="p3"),  # a false optimal claim
        _cell("a", "infeasible", 3e-6, expected="infeasible", problem="p4"),
        _cell("a", "optimal", 7e-6, expected="unknown", problem="p5"),  # references failed: no verdict
        _cell("a", "optimal", 12e-6, problem="p6"),
        _cell("b", "optimal", 20e-6, problem="p1"),
        _cell("b", "optimal", 20e-6, problem="p2"),
        _cell("b", "optimal", 20e-6, problem="p3"),
        _cell("b", "iteration_limit", 9e-6, expected="infeasible", problem="p4"),
        _cell("c", "infeasible", 1e-6, expected="infeasible", problem="p4"),  # only a detection: no time
        _cell("c", "optimal", 2e-6, problem="p1"),
    ])
    df = tables.prepare(rows)
    summary = tables.summary_table(df, {"config": {"time_limit": 1e-3}}).set_index("method")
    assert summary.loc["a", "success_rate"] == pytest.approx(3 / 4)
    assert summary.loc["a", "infeasible_detected"] == 1.0
    assert summary.loc["a", "claims_true"] == pytest.approx(5 / 6)
    assert summary.loc["a", "false_optimal"] == 1
    assert summary.loc["b", "infeasible_detected"] == 0.0
    assert summary.loc["b", "claims_true"] == 1.0  # an admitted failure is not a false claim
    shift = tables.TIME_SHIFT_S
    # the SGM runs over feasible cells only: p1, p2, p6 and p3 (failed, at the time limit)
    expected_a = math.exp(np.mean(np.log(np.array([10e-6, 40e-6, 1e-3, 12e-6]) + shift))) - shift
    assert summary.loc["a", "sgm_time_s"] == pytest.approx(expected_a)
    assert summary.loc["a", "sgm_ci_low_s"] <= summary.loc["a", "sgm_time_s"] <= summary.loc["a", "sgm_ci_high_s"]
    # median over optimal answers on feasible problems only: 10, 40, 12 us (not p4's 3 or p5's 7)
    assert summary.loc["a", "timed_solves"] == 3
    assert summary.loc["a", "median_time_s"] == pytest.approx(12e-6)
    assert 10e-6 <= summary.loc["a", "median_ci_low_s"] <= 12e-6 <= summary.loc["a", "median_ci_high_s"] <= 40e-6
    # c has one timed cell: below MIN_TIMED_CELLS, no median (its 1 us detection does not count)
    assert summary.loc["c", "timed_solves"] == 1 and math.isnan(summary.loc["c", "median_time_s"])
    ratios = tables.performance_ratios(df)
    assert list(ratios.index.get_level_values("problem_id")) == ["p1", "p2", "p3", "p6"]  # feasible ones
    assert ratios["a"].tolist() == pytest.approx([5.0, 2.0, math.inf, 1.0])
    assert ratios["b"].tolist() == pytest.approx([10.0, 1.0, 1.0, math.inf])


def _statistics(df: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Every time, iteration and growth statistic the report draws or tables."""
    manifest = {"config": {"time_limit": 1.0}}
    summary = tables.summary_table(df, manifest)
    return {
        "summary": summary.drop(columns=["solves", "success_rate", "infeasible_detected", "claims_true",
                                         "false_optimal", "false_infeasible", "worst_objective_error"]),
        "time-m": tables.time_quantiles(df, "faces"),
        "time-n": tables.time_quantiles(df, "n"),
        "growth": tables.growth_table(df),
        "iterations": tables.iteration_quantiles(df),
        "profile": tables.performance_ratios(df),
        "pareto": tables.pareto_points(df),
        "realtime": tables.realtime_table(df),
        "verdict": verdict_mod.verdict_table(df),
        "deadlines": tables.deadline_table(df),
    }


def test_every_time_statistic_comes_from_optimal_answers_on_feasible_problems(results):
    """Poison every row that is not an optimal answer on a feasible problem (huge times and iteration
    counts): no time, iteration or growth statistic may move."""
    df = tables.prepare(results)
    eligible = (df["expected_status"] == "feasible") & (df["status"] == "optimal")
    assert (~eligible).sum() > 100 and (df["infeasible"] & (df["status"] == "infeasible")).any()
    poisoned = results.copy()
    # on the input rows (prepare folds the exact cone's copies at every m into one)
    eligible = ((results["expected_status"] == "feasible") & (results["status"] == "optimal")).to_numpy()
    for column in ("solve_time_min_s", "solve_time_median_s", "solve_time_p90_s", "setup_time_s"):
        poisoned.loc[~eligible, column] = 1234.5
    poisoned.loc[~eligible, "iterations"] = 10**9
    before, after = _statistics(df), _statistics(tables.prepare(poisoned))
    for name in before:
        pd.testing.assert_frame_equal(before[name], after[name], check_dtype=False, obj=name)
    # and the paper-dual of the issue: 0% success at m >= 32 in a cell gets no time point there
    q = tables.grouped_quantiles(df, ["label", "faces"])
    assert q["enough"].eq(q["count"] >= tables.MIN_TIMED_CELLS).all()


def test_friction_coefficient_error_and_threshold_m():
    m = np.array([4.0, 8.0, 128.0])
    # the outer pyramid's edges reach mu / cos(pi/m); the inner one's faces mu cos(pi/m)
    assert tables.friction_coefficient_error(m, "outer") == pytest.approx(1 / np.cos(np.pi / m) - 1)
    assert tables.friction_coefficient_error(m, "inner") == pytest.approx(1 - np.cos(np.pi / m))
    for pyramid in ("outer", "inner"):
        for tol in (1e-3, 1e-6):
            k = tables.faces_for_tolerance(tol, pyramid)
            assert tables.friction_coefficient_error(np.array([k]), pyramid)[0] < tol
            assert tables.friction_coefficient_error(np.array([k - 1]), pyramid)[0] >= tol


def test_bracket_by_hand():
    refs = pd.DataFrame([
        ("p", 0, "exact", "optimal", 2.0), ("p", 8, "outer", "optimal", 1.9),
        ("p", 8, "exact-scaled-outer", "optimal", 1.8),
        ("p", 8, "inner", "optimal", 2.1), ("p", 8, "exact-scaled-inner", "optimal", 2.05),  # broken: 2.1 > 2.05
        ("q", 0, "exact", "infeasible", None), ("q", 4, "outer", "optimal", 3.0),
        ("q", 4, "exact-scaled-outer", "optimal", 2.5), ("q", 4, "inner", "infeasible", None),
        ("q", 4, "exact-scaled-inner", "infeasible", None),
        ("r", 0, "exact", "optimal", 1.0), ("r", 4, "outer", "error", None),
        ("r", 4, "exact-scaled-outer", "optimal", 0.9),
    ], columns=["problem_id", "faces", "pyramid", "status", "objective"])
    b = tables.bracket_table(refs).set_index(["problem_id", "faces", "pyramid"])
    assert b.loc[("p", 8, "outer"), "holds"] and b.loc[("p", 8, "outer"), "width"] == pytest.approx(0.1)
    assert b.loc[("p", 8, "inner"), "holds"] is False or not b.loc[("p", 8, "inner"), "holds"]
    assert b.loc[("q", 4, "outer"), "holds"] and b.loc[("q", 4, "inner"), "holds"]  # +inf <= +inf
    assert b.loc[("r", 4, "outer"), "holds"] is None  # a failed reference: nothing checked
    summary = tables.bracket_summary(tables.bracket_table(refs)).set_index(["pyramid", "faces"])
    assert summary.loc[("inner", 8), "holds"] == 0 and summary.loc[("outer", 4), "checked"] == 1


def test_growth_exponent_recovers_a_power_law():
    m = np.array([4, 8, 16, 32, 64])
    q = pd.DataFrame({"label": "x", "faces": m, "median": 3e-6 * m**1.5})
    assert tables.growth_exponent(q, "faces")["x"] == pytest.approx(1.5)


def test_colors_are_stable_per_method():
    a = report_figures.color_map(["zeta", "alpha", "mid"])
    b = report_figures.color_map(["mid", "zeta", "alpha"])
    assert a == b and len(set(a.values())) == 3
    assert report_figures.plot_text("$x$") == r"\$x\$"


# ------------------------------------------------------------------ the HTML in a browser

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]
# Added to a copy of the report only: marks every image that failed to decode.
IMAGE_PROBE = ("<script>window.addEventListener('load',function(){var im=document.images,bad=0;"
               "for(var i=0;i<im.length;i++){if(!im[i].complete||im[i].naturalWidth===0){bad++;"
               "im[i].setAttribute('data-broken','1');}}"
               "document.body.setAttribute('data-images',im.length+':'+bad);});</script>")


@pytest.mark.skipif(shutil.which("chromium") is None, reason="chromium not installed (apt-get install chromium)")
@pytest.mark.slow  # a browser
def test_html_renders_in_headless_chromium(report_dir, tmp_path):
    chromium = shutil.which("chromium")
    flags = [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}"]
    shot = tmp_path / "shot.png"
    subprocess.run([*flags, f"--screenshot={shot}", "--window-size=1280,2000",
                    (report_dir / "report.html").as_uri()], capture_output=True, timeout=600, check=False)
    assert shot.is_file() and shot.stat().st_size > 0
    pixels = mpimg.imread(shot)
    assert pixels.shape[:2] == (2000, 1280)
    assert pixels[..., :3].std() > 0.02  # text, tables and a figure, not a blank page

    probe = tmp_path / "probe.html"
    probe.write_text((report_dir / "report.html").read_text().replace("</body>", IMAGE_PROBE + "</body>"))
    dom = subprocess.run([*flags, "--run-all-compositor-stages-before-draw", "--virtual-time-budget=5000",
                          "--dump-dom", probe.as_uri()], capture_output=True, text=True, timeout=600, check=False)
    found = re.search(r'data-images="(\d+):(\d+)"', dom.stdout)
    assert found, dom.stderr[-2000:]
    assert int(found.group(1)) == len(EXPECTED_FIGURES)
    assert int(found.group(2)) == 0  # no broken image


def test_reference_command_parses():
    from graspbench.report import REFERENCE_COMMAND
    from graspbench.runners import cli

    run_part, report_part = (part.split() for part in REFERENCE_COMMAND.split(" && "))
    assert run_part[0] == report_part[0] == "graspbench"
    args = cli.build_parser().parse_args(report_part[1:])
    assert (args.command, args.run, args.out) == ("report", "results/reference-run", "results/reference")
    assert cli.build_parser().parse_args(run_part[1:]).command == "run"


# ------------------------------------------------------------------ the bracket on a real sweep


@pytest.mark.slow  # a sweep
def test_bracket_holds_on_every_problem_of_a_sweep():
    """The references of a small sweep (every static family, both pyramids, m = 3..16, n = 3 and 5):
    J_exact(mu/cos(pi/m)) <= J_outer <= J_exact(mu) <= J_inner <= J_exact(mu cos(pi/m)) on every problem,
    to the references' tolerance."""
    from graspbench.runners import cells, sweep

    config = sweep.apply_overrides(sweep.load_config("quick"), {
        "families": "paper,sphere,box,fingertips,pinch,infeasible,ill-conditioned", "faces": "3,4,8,16",
        "n": "3,5", "problems_per_cell": 1})
    config["sets"] = []  # the generated families only (a committed set's grasps may need no friction)
    tasks = sweep.reference_tasks(config, sweep.expand_cases(config), set())
    refs = pd.DataFrame([row for task in tasks for row in cells.reference_rows(task)])
    assert {"exact-scaled-outer", "exact-scaled-inner"} <= set(refs["pyramid"])
    bracket = tables.bracket_table(refs)
    assert len(bracket) == 8 * len(tasks)  # every (problem, m, pyramid)
    checked = bracket[bracket["holds"].notna()]
    assert len(checked) == len(bracket), bracket[bracket["holds"].isna()]
    assert checked["holds"].astype(bool).all(), checked[~checked["holds"].astype(bool)]
    # both sides are exercised: infeasible problems, and finite brackets that are not trivially wide
    assert np.isinf(bracket["exact_optimum"]).any()
    finite = bracket[np.isfinite(bracket["width"])]
    assert (finite["relative_error"].abs() <= finite["width"] + tables.BRACKET_TOLERANCE).all()
    assert (finite["width"] > 0).all()


# ------------------------------------------------------------------ like with like


def test_pareto_ties_below_the_tolerance_are_equal():
    rows = []
    for k in range(3):  # three problems per point
        for label, cone, faces, t, gap in (("fast-exact", "exact", 8, 100e-6, 1e-8),
                                           ("slow-exact", "exact", 8, 300e-6, 1e-10),
                                           ("pyr", "pyramid", 8, 10e-6, 1e-2), ("pyr", "pyramid", 16, 20e-6, 3e-3)):
            rows.append({**_cell(label, "optimal", t, problem=f"p{k}"), "cone": cone, "faces": faces, "cone_gap": gap})
    points = tables.pareto_points(tables.prepare(pd.DataFrame(rows)), tolerance=1e-6).set_index(["label", "faces"])
    assert points.loc[("fast-exact", 0), "pareto"] and not points.loc[("slow-exact", 0), "pareto"]
    assert points.loc[("pyr", 8), "pareto"] and points.loc[("pyr", 16), "pareto"]
    # with a tolerance below the gap, the slower exact solver is more accurate beyond it
    tight = tables.pareto_points(tables.prepare(pd.DataFrame(rows)), tolerance=1e-12).set_index(["label", "faces"])
    assert tight.loc[("slow-exact", 0), "pareto"]


def test_profiles_and_rankings_stay_within_a_problem_class(results):
    df = tables.prepare(results)
    classes = tables.problem_classes(df)
    assert ("l2", "exact") in classes and ("l2", "pyramid") in classes and ("sum_normal", "pyramid") in classes
    exact = tables.performance_ratios(df, ("l2", "exact"))
    assert list(exact.columns) == ["socp-clarabel"] and "faces" not in exact.index.names
    pyramid = tables.performance_ratios(df, ("l2", "pyramid"))
    assert "socp-clarabel" not in pyramid.columns and "lp-highs" not in pyramid.columns
    summary = tables.summary_table(df, {"config": {"time_limit": 1.0}}).set_index("method")
    # each class has its own best: the LP and the exact cone are 1.00x of themselves
    assert summary.loc["lp-highs", "sgm_ratio"] == pytest.approx(1.0)
    assert summary.loc["socp-clarabel", "sgm_ratio"] == pytest.approx(1.0)
    # exact-cone methods are not a series over m
    assert "socp-clarabel" not in set(tables.time_quantiles(df, "faces", cone="pyramid")["label"])
    reference = tables.exact_reference_times(df)
    assert list(reference["label"]) == ["socp-clarabel"]
    # the reference line says what its median rests on: optimal answers among the feasible solves
    assert (reference["feasible"] >= reference["count"]).all() and (reference["count"] > 0).all()


def test_latency_is_kept_apart_per_trajectory_length(results):
    short = results[results["trajectory_step"] < 8].copy()
    short["problem_id"] = short["problem_id"] + "-short"
    short["family"] = "short-trajectory"
    table = tables.realtime_table(tables.prepare(pd.concat([results, short], ignore_index=True)))
    assert set(table["trajectory_steps"]) == {8, 24}
    assert (table.groupby(["method", "trajectory_steps"]).size() == 1).all()


def test_a_step_rightly_reported_infeasible_is_an_answer_not_a_missed_deadline(results):
    traj = results[results["trajectory_step"].notna() & (results["method"] == "qp-daqp")].copy()
    traj = traj[traj["status"] == "optimal"]
    steps = sorted(traj["trajectory_step"].unique())
    infeasible_step, failed_step = steps[1], steps[2]
    at = traj["trajectory_step"] == infeasible_step
    traj.loc[at, ["expected_status", "status", "claimed_status"]] = "infeasible"  # rightly detected
    failed = traj["trajectory_step"] == failed_step
    traj.loc[failed, ["status", "claimed_status"]] = "iteration_limit"  # a wrong outcome
    table = tables.realtime_table(tables.prepare(traj))
    assert table["infeasible_steps"].sum() == at.sum() > 0
    assert table["failed_steps"].sum() == failed.sum() > 0
    # only the wrong outcome counts against the deadlines (every answered step here is far below 1 ms)
    expected_miss = table["failed_steps"] / table["steps"]
    assert np.allclose(table["miss_1ms"], expected_miss)


def _many_methods(results: pd.DataFrame, copies: int = 4) -> pd.DataFrame:
    """The fixture with every method copied under new names: 24 method settings, many per family."""
    parts = [results]
    for k in range(1, copies):
        part = results.copy()
        part["method"] = part["method"] + f"-v{k}"
        parts.append(part)
    return pd.concat(parts, ignore_index=True)


def test_figures_have_few_lines_per_panel_unique_colours_and_no_overlaps(results):
    many = _many_methods(results)
    df = tables.prepare(many)
    labels = tables.method_labels(df)
    styles = report_figures.method_styles(labels)
    colours = [style["color"] for style in styles.values()]
    assert len(set(colours)) == len(labels) == 24  # never reused
    families = tables.method_families(df)
    for _title, members in report_figures.family_panels(labels, families):
        assert 1 <= len(members) <= report_figures.MAX_LINES
    drawn = _draw_every_figure(df, styles, families)
    assert len(drawn) >= 8
    for name, fig in drawn.items():
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        texts, areas = [], [ax.get_window_extent(renderer) for ax in fig.axes]
        for ax in fig.axes:
            legend = ax.get_legend()
            if legend is not None:
                assert len(legend.get_texts()) <= report_figures.MAX_LINES + 1, name  # + the front or a reference
                texts.append(legend.get_window_extent(renderer))
            if ax.get_title():
                texts.append(ax.title.get_window_extent(renderer))
            if ax.get_xlabel():
                texts.append(ax.xaxis.label.get_window_extent(renderer))
        for i, box in enumerate(texts):  # titles and legends overlap neither each other nor any plotting area
            assert not any(box.overlaps(other) for other in texts[i + 1:]), name
            assert not any(box.overlaps(area) for area in areas), name


def _draw_every_figure(df: pd.DataFrame, styles: dict, families: dict) -> dict:
    f = report_figures
    classes = tables.problem_classes(df)
    return {
        "success": f.success_vs_faces(tables.success_by_faces(df), styles, families),
        "time-m": f.time_vs_faces(tables.time_quantiles(df, "faces", cone="pyramid"),
                                  tables.exact_reference_times(df), styles, families),
        "time-n": f.time_vs_contacts(tables.time_quantiles(df, "n"), styles, families),
        "iterations": f.iterations_vs_faces(tables.iteration_quantiles(df), styles, families),
        "profile": f.performance_profile({c: tables.performance_ratios(df, c) for c in classes}, styles, families),
        "data": f.data_profile({c: tables.instance_times(df, c) for c in classes}, styles, families,
                               tables.BUDGETS_S),
        "pareto": f.pareto(tables.pareto_points(df), styles, families),
        "latency": f.trajectory_latency(tables.trajectory_rows(df), styles, families),
    }


def test_deadline_shares_by_hand():
    rows = pd.DataFrame([
        _cell("a", "optimal", 5e-6, problem="p1"), _cell("a", "optimal", 50e-6, problem="p2"),
        _cell("a", "optimal", 500e-6, problem="p3"), _cell("a", "optimal", 5e-3, problem="p4"),
        _cell("a", "iteration_limit", 1e-6, problem="p5"),  # fast, but no answer: never within a budget
        _cell("a", "infeasible", 1e-6, expected="infeasible", problem="p6"),  # not a feasible instance
    ])
    table = tables.deadline_table(tables.prepare(rows)).set_index("method")
    assert table.loc["a", "instances"] == 5
    assert [table.loc["a", c] for c in ("within_10us", "within_100us", "within_1ms", "solved")] == pytest.approx(
        [0.2, 0.4, 0.6, 0.8])
    times = tables.instance_times(tables.prepare(rows), ("l2", "pyramid"))
    assert np.isinf(times["a"]).sum() == 1 and len(times) == 5


# ------------------------------------------------------------------ the verdict


def _verdict_rows(build: bool) -> pd.DataFrame:
    rows = []
    times = {"steady": [10e-6, 11e-6, 12e-6, 13e-6], "twin": [10.5e-6, 11.5e-6, 12.5e-6, 13.5e-6],
             "blind": [2e-6] * 4, "slow": [100e-6, 110e-6, 120e-6, 130e-6]}
    for label, ts in times.items():
        for k, t in enumerate(ts):
            row = {**_cell(label, "optimal", t, problem=f"p{k}"), "cone_gap": 1e-3 * (k + 1)}
            if build:
                row["build_time_median_s"] = 2e-6
            rows.append(row)
        # the infeasible grasp: "blind" calls it optimal (the check demotes it), the others detect it
        status = "inaccurate" if label == "blind" else "infeasible"
        rows.append({**_cell(label, status, 1e-6, claimed="optimal" if label == "blind" else status,
                             expected="infeasible", problem="bad"), **({"build_time_median_s": 2e-6} if build else {})})
    for k in range(4):  # an exact-cone method, the same problems at two m: one time per problem
        for faces in (8, 16):
            rows.append({**_cell("cone", "optimal", 300e-6 + k * 1e-6, problem=f"p{k}"), "cone": "exact",
                         "faces": faces, "cone_gap": 1e-9})
        rows.append({**_cell("cone", "infeasible", 1e-6, expected="infeasible", problem="bad"), "cone": "exact"})
    return pd.DataFrame(rows)


def test_verdict_picks_the_fastest_reliable_method_and_words_ties_as_ties():
    for build in (False, True):
        df = tables.prepare(_verdict_rows(build))
        verdict = verdict_mod.verdict_table(df).set_index("pyramid")
        pyr = verdict.loc["outer"]
        # "blind" is fastest but missed the infeasible grasp: not a candidate
        assert pyr["method"] == "steady" and pyr["runner_up"] == "twin" and pyr["reliable_methods"] == "3 of 4"
        assert pyr["versus_runner_up"].startswith("not distinguishable")  # overlapping intervals
        assert pyr["median_s"] == pytest.approx(11.5e-6) and pyr["worst_error"] == pytest.approx(4e-3)
        assert pyr["median_ci_low_s"] <= pyr["median_s"] <= pyr["median_ci_high_s"]
        assert pyr["p99_ci_low_s"] <= pyr["p99_s"] <= pyr["p99_ci_high_s"]
        assert ("build_solve_median_s" in verdict.columns) is build
        if build:
            assert pyr["build_solve_median_s"] == pytest.approx(13.5e-6)
        exact = verdict.loc["exact"]
        assert exact["method"] == "cone" and exact["faces"] == 0 and exact["median_s"] == pytest.approx(301.5e-6)
        sentences = verdict_mod.exact_cone_sentences(verdict_mod.verdict_table(df), 1e-6)
        assert len(sentences) == 1 and "beats every pyramid at equal error" in sentences[0]
        assert "ignoring error, it is faster than the best pyramid method at no m" in sentences[0]
    # without the twin, the slow one is the runner-up and the gap is real
    df = tables.prepare(_verdict_rows(False).query("method != 'twin'"))
    pyr = verdict_mod.verdict_table(df).set_index("pyramid").loc["outer"]
    assert pyr["runner_up"] == "slow" and pyr["versus_runner_up"].startswith("faster (")


def test_report_opens_with_the_verdict(report_dir):
    md = (report_dir / "report.md").read_text()
    sections = re.findall(r"^## (.+)$", md, flags=re.M)
    assert sections[0].startswith("1. Verdict")
    verdict = pd.read_csv(report_dir / "tables" / "verdict.csv")
    assert {"method", "median_s", "median_ci", "p99_s", "runner_up", "versus_runner_up"} <= set(verdict.columns)
    assert "exact" in set(verdict["pyramid"])


def test_the_report_works_with_issue_11_build_columns(tmp_path, results):
    """With build_time_median_s in the store (issue 11), the verdict and summary show build and
    build + solve beside the solve time; without it (the fixture above) they do not."""
    with_build = results.assign(build_time_median_s=3e-6, solver_time_s=results["solve_time_median_s"] * 0.8,
                                solve_mode="cold")
    write_report(Run(with_build, synthetic.make_manifest(), "built"), tmp_path)
    verdict = pd.read_csv(tmp_path / "tables" / "verdict.csv")
    assert {"build_median_s", "build_solve_median_s"} <= set(verdict.columns)
    chosen = verdict[verdict["method"].notna()]
    assert len(chosen) and (chosen["build_solve_median_s"] > chosen["median_s"]).all()
    assert "build_median_s" in pd.read_csv(tmp_path / "tables" / "summary.csv").columns
    assert "build + solve (us)" in (tmp_path / "report.md").read_text()


def test_without_build_columns_there_are_none(report_dir):
    assert "build_median_s" not in pd.read_csv(report_dir / "tables" / "verdict.csv").columns
