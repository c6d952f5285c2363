"""Assembling the report: sections 1-11 (the verdict first) from a results table, its references and
its manifest, written as
``report.html`` (self-contained), ``report.md`` with ``figures/*.png`` and ``tables/*.csv``."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
from graspbench.problems.contract import BRACKET_TOLERANCE
from graspbench.problems.owned import MARKER, claim, record, write_atomic

from . import contact_models, figures, stats, tables
from . import verdict as verdict_mod
from .families import family_section
from .formats import _ci, _exp, _int, _missing, _pct, _ratio, _sci, _us
from .pick import add_pick
from .render import Figure, Pre, Section, Table, Text, format_value, to_html, to_markdown
from .simulate import simulate_section

SECTION_TITLES = {
    "verdict": "1. Verdict: which method, at which size",
    "summary": "2. Summary per method",
    "accuracy": "3. Accuracy against the face count m",
    "timing": "4. Time against m and n",
    "profiles": "5. Performance profiles",
    "deadlines": "6. Deadlines: data profiles",
    "pareto": "7. Accuracy against time",
    "realtime": "8. Real time along trajectories",
    "paper": "9. The paper's table",
    "environment": "10. Environment and provenance",
    "comparison": "11. Comparison with another run",
    "contact-models": contact_models.TITLE,
    "simulation": "13. Does it hold? The answers closed-loop in MuJoCo",
}
FIGURE_DIR = "figures"
TABLE_DIR = "tables"


@dataclass
class Run:
    """A results table and its manifest; ``name`` is how the report refers to it."""

    results: pd.DataFrame
    manifest: Mapping[str, Any] = field(default_factory=dict)
    name: str = "run"
    # the store's references (problem_id, faces, pyramid, status, objective, message), for the bracket
    refs: pd.DataFrame | None = None
    # the command that wrote this report, as the report's footer prints it (runnable as printed)
    command: str | None = None
    simulation: Mapping[str, Any] | None = None  # a 'graspbench simulate --out' document (section 13)


@dataclass
class ReportFiles:
    html: Path
    markdown: Path
    figures: list[Path]
    tables: list[Path]
    regressions: list[str] = field(default_factory=list)  # "method: why", from --compare


def repeats_text(df: pd.DataFrame, manifest: Mapping[str, Any]) -> str:
    """How many timed repeats the medians rest on, and which solves got fewer than configured
    (a method slower than the cell's timing budget: its median is of fewer samples)."""
    configured = (manifest.get("config") or {}).get("repeats")
    timed = df[pd.to_numeric(df["repeats"], errors="coerce") > 0]
    if timed.empty:
        return "Repeats: no solve of this run was timed."
    repeats = pd.to_numeric(timed["repeats"], errors="coerce")
    text = f"Repeats: each timed solve's median is of {int(repeats.median())} timed repeats (median over solves"
    text += f"; {configured} configured)." if isinstance(configured, int) else ")."
    short = timed[timed["repeats_limited_by"].astype(str) == "timing_budget"]
    if short.empty:
        return text + " Every solve got its configured repeats."
    by_method = short.groupby("method").size().sort_values(ascending=False)
    names = ", ".join(f"{method} ({count})" for method, count in by_method.head(6).items())
    more = f" and {len(by_method) - 6} more methods" if len(by_method) > 6 else ""
    return (f"{text} {len(short)} of {len(timed)} solves stopped early at the cell's timing budget "
            f"(max_timing_s), so their medians are of fewer samples: {names}{more}.")


def budgets_text(manifest: Mapping[str, Any]) -> str | None:
    """The run's per-method budgets (``method_budgets``), as a sentence; None where it has none."""
    budgets = (manifest.get("config") or {}).get("method_budgets") or {}
    if not isinstance(budgets, Mapping) or not budgets:
        return None
    words = {"repeats": "{} repeats", "time_limit": "a {} s limit a solve", "max_timing_s": "{} s of timing a cell",
             "max_cases": "a cap of {} cases of each family (or set) and n", "max_n": "no case above n = {}"}
    parts = [f"{name}: " + ", ".join(words[k].format(v) for k, v in budget.items() if k in words)
             for name, budget in sorted(budgets.items()) if isinstance(budget, Mapping)]
    return ("Per-method budgets of this run (slow methods; every other method has the configuration's): "
            + "; ".join(parts) + ". A method whose cases were capped is ranked in the verdict only where it "
            "covers every problem of the grid point.")


def calibration_text(calibration: Any) -> str:
    """What the workers' calibration solves say about the machine's speed during the run."""
    if not isinstance(calibration, Mapping) or not isinstance(calibration.get("max_abs_drift"), int | float):
        return "Calibration: not recorded for this run (no statement about the machine's speed drift)."
    drift, limit = float(calibration["max_abs_drift"]), float(calibration.get("limit", 0.2))
    workers = calibration.get("workers") or []
    text = (f"Calibration: each of {len(workers)} workers timed a fixed solve ({calibration.get('solve', '?')}) "
            f"at its start and after its cells; the largest change was {drift:.0%}.")
    if calibration.get("flagged") or drift > limit:
        return (f"Warning: {text} That is more than {limit:.0%}: the machine's speed changed during the run, so "
                "its timings are not comparable across methods timed at different moments.")
    return text + f" (within {limit:.0%}: the machine's speed held)."


def _verdict_section(df: pd.DataFrame) -> Section:
    s = Section("verdict", SECTION_TITLES["verdict"])
    add_pick(s, df)
    verdict = verdict_mod.verdict_table(df)
    if verdict.empty:
        return s.add(Text("This run has no least-norm solves of feasible problems: no verdict."))
    _, tolerance = tables.run_accuracy(df)
    has_build = "build_median_s" in verdict.columns
    s.add(Text(
        "Point-contact problems (the other contact models: section 12). "
        "For each contact count n, face count m, pyramid and accuracy preset of this run, and for the exact cone "
        "(m: none), the fastest least-norm method that solved every feasible problem of the grid point (optimal after "
        "the runner's check) and detected every infeasible one, ranked by the median over problems of the median "
        "solve time; 95% bootstrap confidence intervals in brackets. Where the winner's and the runner-up's "
        "intervals overlap this run cannot tell them apart: read them as equal. Worst error: the largest |gap| "
        "of the winner's ||f|| to the exact-cone optimum (the pyramid's linearization error included)."
        + (" Build: the method's one-off build phase (median), and build + solve." if has_build else "")))
    s.add(Text("Population: cold solves of static problems (each solved from scratch), as the summary and the "
               "profiles; the warm verdict below is of warm-started trajectory steps."))
    s.add(verdict_mod.verdict_display("verdict", verdict))
    for sentence in verdict_mod.exact_cone_sentences(verdict, tolerance):
        s.add(Text(sentence))
    verdict_mod.add_warm_and_stability(s, df)
    return s


def _summary_shown(name: str, summary: pd.DataFrame) -> Table:
    """A summary table (``tables.summary_table``) with its intervals shown in brackets."""
    shown = summary.copy()
    shown.insert(shown.columns.get_loc("sgm_time_s") + 1, "sgm_ci", [
        _ci(lo, hi) for lo, hi in zip(summary["sgm_ci_low_s"], summary["sgm_ci_high_s"], strict=True)])
    shown.insert(shown.columns.get_loc("median_time_s") + 1, "median_ci", [
        _ci(lo, hi) for lo, hi in zip(summary["median_ci_low_s"], summary["median_ci_high_s"], strict=True)])
    shown = shown.drop(columns=["sgm_ci_low_s", "sgm_ci_high_s", "median_ci_low_s", "median_ci_high_s"])
    return Table(name, shown, headers={
        "solves": "solves", "success_rate": "success rate", "infeasible_detected": "infeasible detected",
        "claims_true": "claims true", "false_optimal": "false optimal",
        "false_infeasible": "false infeasible", "sgm_time_s": "SGM time (us)",
        "sgm_ci": "SGM 95% CI (us)", "sgm_ratio": "SGM / best", "timed_solves": "timed solves",
        "median_time_s": "median time (us)", "median_ci": "median 95% CI (us)", "p90_time_s": "p90 time (us)",
        "median_iterations": "median iterations", "worst_objective_error": "worst objective error",
        "build_median_s": "build median (us)"},
        formats={"success_rate": _pct, "infeasible_detected": _pct, "claims_true": _pct, "sgm_time_s": _us,
                 "sgm_ratio": _ratio, "median_time_s": _us, "p90_time_s": _us, "median_iterations": _int,
                 "worst_objective_error": _sci, "build_median_s": _us})


def _summary_section(df: pd.DataFrame, manifest: Mapping[str, Any], styles: dict,
                     families: Mapping[str, str]) -> tuple[Section, pd.DataFrame]:
    s = Section("summary", SECTION_TITLES["summary"])
    # Two populations, never pooled (the verdict's and the profiles' too): cold solves of static
    # problems, and warm-started steps along trajectories, where a method's ranking can differ.
    cold, warm = df[df["static"]], df[~df["static"] & df["warm"].astype(bool)]
    summary = tables.summary_table(cold, manifest)
    penalty = tables.time_penalty_s(df, manifest)
    s.add(Text("Population: cold solves of static problems (each solved from scratch), as in the verdict and the "
               "profiles; warm-started trajectory steps are summarized apart below, never pooled with them."))
    s.add(Text(
        "Success rate: share of solves of feasible problems whose status is optimal after the runner's independent "
        "check "
        "(equilibrium, pyramid or cone violation and objective gap within the accuracy preset). Infeasible "
        "detected: share of infeasible grasps the method called infeasible. Claims true: share of solves whose "
        "claimed status is true (an optimal claim the check kept on a feasible problem, an infeasible claim on "
        "an infeasible one; an admitted failure claims nothing false); false optimal counts the claims of "
        "optimal that were wrong."))
    s.add(Text(
        f"Time: shifted geometric mean (SGM) of the median solve time (over its repeats) of each solve of a feasible "
        f"problem, shift "
        f"{tables.TIME_SHIFT_S * 1e6:g} us, a solve without an optimal answer counted at "
        f"{penalty * 1e6:,.0f} us; "
        "ratio to the best method of the same problem class (objective and cone). Median and p90 solve time and "
        "median iterations only over optimal answers on "
        f"feasible problems (timed solves; a detected infeasible grasp is a right answer but no solve time), and only "
        f"where there are at least {tables.MIN_TIMED_CELLS} of them. Brackets: bootstrap 95% confidence intervals "
        f"({stats.BOOTSTRAP_RESAMPLES} seeded resamples of the solves); two methods whose intervals overlap are not "
        "told apart by this run. Worst objective error: the largest |relative gap| of an "
        "optimal answer to the optimum of the problem the method solves (pyramid QP or exact cone), for "
        "methods minimizing ||f|| (others minimize another objective: blank)."))
    overhead = manifest.get("harness_overhead_s")
    if isinstance(overhead, int | float) and math.isfinite(overhead):
        s.add(Text(f"Harness overhead (a null method timed through the runner): {overhead * 1e6:.3g} us median, "
                   "included in every solve time."))
    jobs = manifest.get("jobs")
    parallel = manifest.get("parallel_timing")
    if parallel is True or (parallel is None and isinstance(jobs, int | float) and jobs > 1):
        s.add(Text(f"Warning: timings were taken with {jobs} parallel workers; they compete for cores, "
                   "so absolute times are inflated and noisier than a one-job run."))
    s.add(Text(calibration_text(manifest.get("calibration"))))
    s.add(Text(repeats_text(df, manifest)))
    if budgets_text(manifest):
        s.add(Text(str(budgets_text(manifest))))
    if summary.empty:
        s.add(Text("This run has no result rows."))
        return s, summary
    s.add(_summary_shown("summary", summary))
    if len(warm):
        s.add(Text("Warm-started trajectory steps (each step starts from the method's previous answer): the same "
                   "columns over these steps alone."))
        s.add(_summary_shown("summary-warm", tables.summary_table(warm, manifest)))
    success = tables.success_by_faces(df)
    if not success.empty and success.shape[1] >= 1:
        s.add(Figure("success-vs-m", figures.render_png(figures.success_vs_faces, success, styles, families),
                     "Share of solves of feasible problems optimal against the face count m, pyramid methods by "
                     "family"))
        wide = success.reset_index().rename(columns={"label": "method"})
        wide.columns = [c if c == "method" else f"m={int(c)}" for c in wide.columns]
        s.add(Table("success-by-m", wide, formats={c: _pct for c in wide.columns if c != "method"}))
    failures = df[~df["solved"]]
    if len(failures):
        counts = failures.groupby(["label", "status"]).size().unstack(fill_value=0).reset_index()
        counts = counts.rename(columns={"label": "method"})
        s.add(Text("Solves without the right answer, by status (after the runner's check):"), Table("failures", counts))
        with_message = failures[failures["message"] != ""].drop_duplicates(["label", "message"])
        examples = with_message.groupby("label", sort=True).head(3)
        if len(examples):
            s.add(Text("Examples of failure messages:"), Table(
                "failure-messages", examples[["label", "problem", "faces", "pyramid", "status", "message"]]
                .rename(columns={"label": "method"})))
    return s, summary


def _accuracy_section(df: pd.DataFrame, refs: pd.DataFrame | None) -> Section:
    s = Section("accuracy", SECTION_TITLES["accuracy"])
    accuracy, tolerance = tables.run_accuracy(df)
    errors = tables.linearization_error(df)
    violation = tables.outer_cone_violation(df)
    bracket = tables.bracket_table(refs)
    brackets = tables.bracket_summary(bracket)
    if errors.empty and violation.empty and bracket.empty:
        return s.add(Text("This run has no pyramid solves with reference optima: nothing to show."))
    s.add(Text(
        "Relative error of ||f|| of the pyramid QP optimum against the exact-cone optimum, "
        "(pyramid - exact) / exact, for the outer (circumscribed) pyramid, which can only lower the optimum, "
        "and the inner (inscribed) one, which can only raise it; median with interquartile band and min-max "
        "spread over problems. What bounds it for every grasp is the bracket "
        "J_exact(mu/cos(pi/m)) <= J_outer(m) <= J_exact(mu) <= J_inner(m) <= J_exact(mu cos(pi/m)): the outer "
        "pyramid lies inside the cone of friction mu/cos(pi/m), the inner one contains the cone of mu cos(pi/m). "
        "Its relative width, computed per problem from exact-cone references at the scaled mu, bounds that "
        "problem's error; dashed: the worst width over problems. Dotted: the single-contact friction-coefficient "
        "error 1/cos(pi/m) - 1 (outer) and 1 - cos(pi/m) (inner), which describes one contact's cone and is not "
        "a bound on a grasp's optimum (an inner pyramid can even make a feasible grasp infeasible). Right: how far "
        "optimal answers on the outer pyramid violate the true friction cone."))
    s.add(Figure("accuracy-vs-m", figures.render_png(figures.accuracy_vs_faces, errors, violation, tolerance,
                                                     brackets),
                 "Linearization error against m (log-log) and the outer pyramid's cone violation"))
    if len(brackets):
        checked, held = int(brackets["checked"].sum()), int(brackets["holds"].sum())
        broken = bracket[bracket["holds"].eq(False)]
        s.add(Text(f"The bracket, checked on {checked} (problem, m, pyramid) triples to a relative "
                   f"{BRACKET_TOLERANCE:g}: it holds on {held}"
                   + (f"; broken on {len(broken)} (listed below: a reference solve is wrong)." if len(broken) else
                      ".")))
        s.add(Table("bracket", brackets, formats={"worst_error": _sci, "median_width": _sci, "worst_width": _sci},
                    headers={"faces": "m", "problems": "problems", "checked": "checked", "holds": "holds",
                             "worst_error": "worst |error|", "median_width": "median bracket width",
                             "worst_width": "worst bracket width"}))
        if len(broken):
            s.add(Table("bracket-broken", broken))
    else:
        s.add(Text("This run stores no exact-cone references at the scaled friction coefficient (a run from "
                   "before they were computed): no bracket."))
    certified = tables.reference_certification(refs)
    if len(certified):
        s.add(Text("References are trusted only as certified optima: the runner's own Lagrange dual bound over the "
                   "six equalities, found from the reference's forces, must come within 1e-7 of its objective. "
                   "A reference the bound contradicts is disputed and stored unverified, and no answer is judged "
                   "against it (answers there certify themselves or are unverified). Solves of each reference "
                   "(one per (m, pyramid) for the pyramid QP):"))
        s.add(Table("reference-certification", certified))
    certificates = tables.certificate_table(df, tolerance)
    if len(certificates):
        s.add(Text("Dual certificates: for every method that returns the multipliers lam >= 0 of the pyramid's face "
                   "rows, the runner computes the paper's dual bound d(lam) = ||f_p||^2 + b.lam - ||R^T lam||^2 / 4 "
                   "on its private copy of the problem (any lam >= 0 bounds min ||f||^2 from below) and the relative "
                   "duality gap (||f||^2 - d(lam)) / ||f||^2 of the answer, and the stationarity residual "
                   "||2 h + R^T lam|| (relative). A gap within the preset's tolerance certifies the answer optimal "
                   "without a reference solver (the check uses it where the reference is missing); a negative gap "
                   "means forces slightly outside the pyramid."))
        s.add(Table("certificates", certificates,
                    formats={"certified": _pct, "median_gap": _sci, "worst_gap": _sci, "worst_kkt": _sci},
                    headers={"answers": "optimal claims with multipliers",
                             "certified": f"certified (|gap| <= {tolerance:g})", "median_gap": "median |gap|",
                             "worst_gap": "worst |gap|", "worst_kkt": "worst KKT residual"}))
    table = tables.accuracy_table(errors, tolerance)
    if len(table):
        s.add(Table("accuracy-vs-m", table, formats={"median": _sci, "worst": _sci, "friction_error": _sci},
                    headers={"median": "median |error|", "worst": "worst |error|",
                             "friction_error": "single-contact friction-coefficient error",
                             "below_tolerance": f"worst below {tolerance:g}"}))
    thresholds = tables.threshold_faces(table, tolerance)
    for _, r in thresholds.iterrows():
        largest = format_value(r["largest_m_measured"])
        measured = (f"falls below the solver tolerance from m = {int(r['measured_m'])} on" if pd.notna(r["measured_m"])
                    else f"stays above the solver tolerance on the whole grid (m up to {largest})")
        s.add(Text(f"{r['pyramid'].capitalize()} pyramid, accuracy {accuracy} (tolerance {tolerance:g}): the worst "
                   f"measured linearization error {measured}; the single-contact friction-coefficient error is "
                   f"below the tolerance from m = {r['friction_m']}."))
    if len(violation):
        s.add(Table("outer-cone-violation", violation, formats={c: _sci for c in ("median", "q25", "q75", "worst")}))
    return s


def _timing_section(df: pd.DataFrame, styles: dict, families: Mapping[str, str]) -> Section:
    s = Section("timing", SECTION_TITLES["timing"])
    by_faces = tables.time_quantiles(df, "faces", cone="pyramid")
    exact = tables.exact_reference_times(df)
    by_n = tables.time_quantiles(df, "n")
    if by_faces.empty and by_n.empty:
        return s.add(Text("No optimal answers on feasible problems with timings: nothing to show."))
    s.add(Text("Population: cold solves of static problems. Median over optimal answers on feasible problems of each "
               "solve's median solve time, with the interquartile band, log scale; a point needs such answers on at "
               f"least {tables.MIN_TIMED_CELLS} distinct problems (one grasp solved at every m is one problem), and "
               "against n only the sizes the verdict accepts are drawn. Exact-cone methods are solved once a "
               "problem: against m they are a dashed reference line (their median over all their solves), not a "
               "series. The growth exponent is the least-squares slope of log(median time) against log(m) (pyramid "
               "methods) and against log(n) over those points."))
    if len(by_faces) or len(exact):
        s.add(Figure("time-vs-m", figures.render_png(figures.time_vs_faces, by_faces, exact, styles, families),
                     "Solve time against the face count m, by method family; exact cone as reference lines"))
    if len(by_n):
        s.add(Figure("time-vs-n", figures.render_png(figures.time_vs_contacts, by_n, styles, families),
                     "Solve time against the contact count n, by method family"))
    growth = tables.growth_table(df)
    if len(growth):
        s.add(Table("growth", growth, formats={"exponent_m": _exp, "exponent_n": _exp},
                    headers={"exponent_m": "time ~ m^k: k", "exponent_n": "time ~ n^k: k"}))
    omitted = tables.omitted_points(df)
    if len(omitted):
        s.add(Text(f"Grid points (method, n, m) with fewer than {tables.MIN_TIMED_CELLS} optimal answers on feasible "
                   f"problems ({len(omitted)}): they get no time statistic of their own (and no verdict); the curves "
                   "pooled over n or m use only the optimal answers they do have, and drop a pooled point with "
                   "fewer than that as well."),
              Table("omitted-points", omitted))
    iterations = tables.iteration_quantiles(df)
    if iterations.empty:
        s.add(Text("No iterative method in this run: no iterations plot."))
    else:
        s.add(Text("Iterations against m for the methods whose iteration counts vary (iterative methods): the "
                   "paper claims more faces cost no more iterations; an exponent near 0 supports it."))
        s.add(Figure("iterations-vs-m", figures.render_png(figures.iterations_vs_faces, iterations, styles, families),
                     "Iterations against the face count m (median, IQR band), by method family"))
        slopes = tables.growth_exponent(iterations, "faces")
        if slopes:
            s.add(Table("iteration-growth", pd.DataFrame({"method": list(slopes), "exponent_m": list(slopes.values())}),
                        formats={"exponent_m": _exp}, headers={"exponent_m": "iterations ~ m^k: k"}))
    return s


def _profile_section(df: pd.DataFrame, styles: dict, families: Mapping[str, str]) -> Section:
    s = Section("profiles", SECTION_TITLES["profiles"])
    df = df[df["static"]]  # the cold population, as the summary's first table and the verdict
    by_class = {c: tables.performance_ratios(df, c) for c in tables.problem_classes(df)}
    alone = [tables.class_name(c) for c, r in by_class.items() if r.shape[1] == 1]
    by_class = {c: r for c, r in by_class.items() if not r.empty and r.shape[1] > 1}
    if alone:
        s.add(Text(f"Classes with a single method, nothing to rank it against (see the data profiles): "
                   f"{'; '.join(alone)}."))
    if not by_class:
        return s.add(Text("No problem class with two methods and a solved feasible instance: no profile."))
    s.add(Text("Dolan-More profile of cold solves (static problems; warm trajectory steps are not pooled in), "
               "within each problem class (objective kind and cone: least-norm pyramid QPs are "
               "not ranked against LPs or the exact cone): for each method, the share of the class's feasible "
               "instances it solves within tau times the fastest method's time on that instance. An instance is "
               "(problem, m, pyramid, accuracy, trajectory step) for pyramid methods and (problem, accuracy, step) "
               "for exact-cone ones. A failure or a missing solve counts as never solved. Left end: how often a "
               "method is the fastest; right end: how often it solves at all."))
    s.add(Figure("performance-profile", figures.render_png(figures.performance_profile, by_class, styles, families),
                 "Performance profiles of solve time, per problem class and method family"))
    profile = pd.concat([tables.profile_table(r).assign(problem_class=tables.class_name(c))
                         for c, r in by_class.items()], ignore_index=True)
    profile = profile[["problem_class", *[c for c in profile.columns if c != "problem_class"]]]
    s.add(Table("profile", profile, formats={c: _pct for c in profile.columns if c.startswith("tau")},
                headers={"problem_class": "class"}))
    return s


def _deadline_section(df: pd.DataFrame, styles: dict, families: Mapping[str, str]) -> Section:
    s = Section("deadlines", SECTION_TITLES["deadlines"])
    df = df[df["static"]]  # the cold population, as the verdict, the summary and the profiles
    by_class = {c: tables.instance_times(df, c) for c in tables.problem_classes(df)}
    by_class = {c: t for c, t in by_class.items() if not t.empty}
    if not by_class:
        return s.add(Text("No feasible instance in this run: no data profile."))
    budgets = ", ".join(figures.budget_text(b) for b in tables.BUDGETS_S)
    s.add(Text("Population: cold solves of static problems (trajectory steps are in the real-time section). "
               "Data profiles (More and Wild): for each method, the share of its problem class's feasible instances "
               "it solves to the accuracy preset (an optimal answer after the runner's check) within a time budget, "
               "against the budget; the time is the median of the stored repeats of the solve. Unlike the "
               "performance profile it needs no other method: it answers whether a solve fits a control loop. "
               f"The table gives the share within {budgets} (a 100 kHz, 10 kHz and 1 kHz loop)."))
    s.add(Figure("data-profile", figures.render_png(figures.data_profile, by_class, styles, families,
                                                    tables.BUDGETS_S),
                 "Data profiles: share of feasible problems solved within a time budget"))
    table = tables.deadline_table(df)
    s.add(Table("deadlines", table, formats={c: _pct for c in table.columns if c.startswith("within") or c == "solved"},
                headers={**{f"within_{tables._budget_key(b)}": f"within {figures.budget_text(b)}"
                            for b in tables.BUDGETS_S}, "solved": "solved at all"}))
    return s


def _pareto_section(df: pd.DataFrame, styles: dict, families: Mapping[str, str]) -> Section:
    s = Section("pareto", SECTION_TITLES["pareto"])
    accuracy, tolerance = tables.run_accuracy(df)
    points = tables.pareto_points(df, tolerance)
    if points.empty:
        return s.add(Text("No optimal answers with an exact-cone reference: no accuracy-time plot."))
    s.add(Text("Population: cold solves of static problems, at the sizes n the verdict accepts (a point of at least "
               f"{tables.MIN_TIMED_CELLS} distinct problems). "
               "Each point is one method at one face count m (an exact-cone method: one point): median solve time "
               "against the median |gap| of ||f|| to the exact-cone optimum (the error a user sees against the true "
               "friction cone), over optimal answers on feasible problems of n contacts. The front, from the fastest "
               f"point on: a point joins it only when it is more accurate than every faster front point by more than "
               f"the accuracy preset's tolerance ({accuracy}: {tolerance:g}); smaller gaps are solver noise, not "
               "accuracy, and count as equal. Panels: the three sizes with the most points across, method "
               "families down; the grey line is the front of all methods. The table lists the front for every size."))
    s.add(Figure("pareto", figures.render_png(figures.pareto, points, styles, families),
                 "Accuracy against time per problem size n and method family"))
    front = points[points["pareto"]].drop(columns="pareto").rename(columns={"label": "method"})
    s.add(Table("pareto-front", front.sort_values(["n", "time_s"]), formats={"time_s": _us, "error": _sci},
                headers={"time_s": "median time (us)", "error": "median |gap to exact|", "faces": "m (0: exact)"}))
    return s


def _realtime_section(df: pd.DataFrame, styles: dict, families: Mapping[str, str]) -> Section:
    s = Section("realtime", SECTION_TITLES["realtime"])
    traj = tables.trajectory_rows(df)
    if traj.empty:
        return s.add(Text("This run has no trajectory rows: no real-time figures."))
    s.add(Text("Trajectory families, solved step by step in order, warm-started from the previous step where the "
               "method supports it. Latency is setup, build (or in-place update), solve and output time per step "
               "(what a controller waits for). A step is answered when its outcome is right: optimal on a "
               "feasible step, or infeasible on a step whose grasp cannot hold its wrench (a controller must learn "
               "that as promptly; such steps are counted apart); a failed step (any other outcome) misses every "
               "deadline. The latency percentiles and iterations are over the optimal steps, the deadline misses "
               "over every step. Each step's latency is of repeated timings: the median of its timed repeats for "
               "each phase, the setup (or in-place update) repeated like the solve; a p99 rests on the table's "
               "'timed steps', each a median of 'repeats' timings (below 100 timed steps a p99 lies between "
               "the two largest steps). Trajectories of different lengths are kept apart (one row of "
               "panels, one table row each): a longer trajectory has more steps to warm-start from."))
    s.add(Figure("trajectory-latency", figures.render_png(figures.trajectory_latency, traj, styles, families),
                 "Per-step latency along trajectories, per trajectory length and method family, with 1 ms and 10 ms "
                 "deadlines"))
    table = tables.realtime_table(df)
    formats = {c: _us for c in ("p50_s", "p99_s", "max_s", "solve_p50_s")}
    formats.update({c: _pct for c in table.columns if c.startswith("miss_")})
    formats["median_iterations"] = formats["median_repeats"] = _int
    s.add(Table("realtime", table, formats=formats, headers={
        "p50_s": "p50 (us)", "p99_s": "p99 (us)", "max_s": "max (us)", "solve_p50_s": "solve only p50 (us)",
        "miss_1ms": "miss 1 ms", "miss_10ms": "miss 10 ms", "failed_steps": "failed steps", "faces": "m",
        "infeasible_steps": "steps rightly infeasible", "timed_steps": "timed steps", "median_repeats": "repeats",
        "median_iterations": "median iterations", "trajectory_steps": "trajectory length (steps)"}))
    return s


def _paper_section(manifest: Mapping[str, Any]) -> Section:
    s = Section("paper", SECTION_TITLES["paper"])
    paper = manifest.get("paper")
    table = tables.paper_table(paper if isinstance(paper, Mapping) else None)
    if table.empty:
        return s.add(Text("This run has no reproduction of the paper's examples (the manifest has no 'paper' "
                          "entry); 'graspbench reproduce-paper' prints it."))
    s.add(Text(f"Cornella et al. (2006), m = {paper.get('faces')} {paper.get('pyramid', 'outer')} pyramid, "
               f"mu = {paper.get('mu')}, step alpha = {paper.get('alpha')}, stop eps = {paper.get('eps')}. Example "
               "3 is a 100-step rotation warm-started from the previous step; its steps are the mean (and max) over "
               "the steps, its ||f|| the largest over the steps, and its starting pose is not given in the paper, "
               "so no match is claimed."))
    s.add(Table("paper", table, formats={
        "steps": _steps, "paper_steps": _steps, "max_steps": _steps, "paper_max_steps": _steps,
        "objective": _fixed(4), "paper_objective": _fixed(4), "pyramid_optimum": _fixed(5),
        "exact_optimum": _fixed(5)}, headers={
        "steps": "steps (ours)", "paper_steps": "steps (paper)", "max_steps": "max steps (ours)",
        "paper_max_steps": "max steps (paper)", "objective": "||f|| (ours)", "paper_objective": "||f|| (paper)",
        "pyramid_optimum": "pyramid QP optimum", "exact_optimum": "exact-cone optimum"}))
    forces = tables.paper_forces(paper)
    if len(forces):
        s.add(Text("Contact forces [fn ft1 ft2], ours against the paper's:"), Table("paper-forces", forces))
    for ex in paper.get("examples", []):
        pose = str(ex.get("starting_pose") or "")
        if pose:
            s.add(Text(pose if pose.startswith("Example") else f"Example {ex.get('example')}: {pose}"))
    return s


def _fixed(digits: int) -> Callable[[object], str]:
    def fmt(value: object) -> str:
        return "" if _missing(value) else f"{float(value):.{digits}f}"

    return fmt


def _steps(value: object) -> str:
    if _missing(value):
        return ""
    v = float(value)
    return f"{v:.0f}" if v.is_integer() else f"{v:.1f}"


def _environment_section(manifest: Mapping[str, Any], run: Run) -> Section:
    s = Section("environment", SECTION_TITLES["environment"])
    s.add(Table("environment", tables.environment_table(manifest)))
    versions = tables.versions_table(manifest)
    if len(versions):
        s.add(Text("Solver and library versions:"), Table("versions", versions))
    else:
        s.add(Text("The manifest records no package versions."))
    config = manifest.get("config")
    if isinstance(config, Mapping) and config:
        text = "\n".join(f"{key} = {json.dumps(value, default=str)}" for key, value in sorted(config.items()))
    else:
        text = json.dumps(config, default=str) if config else "(not recorded)"
    s.add(Text("The run's configuration:"), Pre(text))
    if run.command:
        s.add(Text("This report was generated with:"), Pre(run.command))
    else:
        s.add(Text(f"This report was generated from the run '{run.name}' by report.write_report (not from the "
                   "command line); 'graspbench report RUN_FOLDER --out REPORT_FOLDER' writes one."))
    return s


def _comparison_section(this: pd.DataFrame, this_summary: pd.DataFrame, other: Run | None, run: Run) -> Section:
    s = Section("comparison", SECTION_TITLES["comparison"])
    if other is None:
        return s.add(Text("No other run given (graspbench report RUN --compare OTHER_RUN puts two runs side by side)."))
    other_df = tables.prepare(other.results)
    other_summary = tables.summary_table(other_df[other_df["static"]], other.manifest)  # cold, as this summary
    differences = tables.machine_differences(run.manifest, other.manifest)
    compared = tables.compare_table(this_summary, other_summary, same_machine=not differences)
    flagged = compared[compared["flag"].str.contains("REGRESSION")]
    this_name = run.name
    if differences:
        s.add(Text(f"The runs differ in {', '.join(differences)}: their time ratios compare machines and loads as "
                   "well as code, so none is flagged as a regression of time (success, claims and errors still "
                   "are). Compare times only between runs of one machine and one job count."))
    s.add(Text(f"This run '{this_name}' against '{other.name}'. Ratios are this / other. A regression is a drop of "
               f"more than {tables.REGRESSION_SUCCESS_DROP * 100:g} percentage point(s) in success rate or claims "
               f"true, a shifted-geometric-mean time ratio above {tables.REGRESSION_TIME_RATIO:g}, or a worst "
               f"objective error 10 times larger. Regressions flagged: {len(flagged)}."))
    if this_summary.empty and other_summary.empty:
        return s.add(Text("Neither run has result rows."))
    s.add(Table("comparison", compared, formats={
        "success_rate": _pct, "success_rate_other": _pct, "claims_true": _pct, "claims_true_other": _pct,
        "sgm_time_s": _us, "sgm_time_s_other": _us, "median_time_s": _us, "median_time_s_other": _us,
        "worst_objective_error": _sci, "worst_objective_error_other": _sci, "sgm_time_ratio": _ratio,
        "median_time_ratio": _ratio}, headers={
        "success_rate": "success", "success_rate_other": "success (other)", "claims_true": "claims true",
        "claims_true_other": "claims true (other)", "sgm_time_s": "SGM (us)", "sgm_time_s_other": "SGM other (us)",
        "median_time_s": "median (us)", "median_time_s_other": "median other (us)",
        "worst_objective_error": "worst error", "worst_objective_error_other": "worst error (other)",
        "sgm_time_ratio": "SGM ratio", "median_time_ratio": "median ratio"}))
    failed = tables.newly_failed_cells(this, other_df)
    if len(failed):
        s.add(Text(f"Cells the other run solved and this one does not: {len(failed)} (first 20):"),
              Table("newly-failed", failed.head(20).rename(columns={"label": "method"})))
    else:
        s.add(Text("No problem solved by the other run fails in this one."))
    return s


def build_sections(run: Run, other: Run | None = None) -> tuple[list[Section], dict[str, pd.DataFrame]]:
    """All sections, in order, and the summary table."""
    every = tables.prepare(run.results)
    df = contact_models.point_rows(every)  # sections 1-11: point contacts; the other models: section 12
    refs = contact_models.point_refs(run.refs, every)
    labels = tables.method_labels(df)
    if other is not None:
        labels = sorted(set(labels) | set(tables.method_labels(tables.prepare(other.results))))
    styles = figures.method_styles(labels)
    families = tables.method_families(df)
    summary_section, summary = _summary_section(df, run.manifest, styles, families)
    sections = [
        _verdict_section(df),
        summary_section,
        family_section(df, run.manifest),
        _accuracy_section(df, refs),
        _timing_section(df, styles, families),
        _profile_section(df, styles, families),
        _deadline_section(df, styles, families),
        _pareto_section(df, styles, families),
        _realtime_section(df, styles, families),
        _paper_section(run.manifest),
        _environment_section(run.manifest, run),
        _comparison_section(df, summary, other, run),
        contact_models.contact_model_section(every, run.refs),
        simulate_section(run.simulation),
    ]
    return sections, {"summary": summary}


def count_cells(df: pd.DataFrame) -> int:
    """Cells as ``graspbench run`` counts them: one per (case, method setting, m, pyramid), a
    trajectory's steps being one cell (the store's task key where it has one)."""
    if df.empty:
        return 0
    if "task_key" in df.columns and df["task_key"].notna().all():
        return int(df["task_key"].nunique())
    static = df[df["trajectory_step"].isna()] if "trajectory_step" in df.columns else df
    steps = df[df["trajectory_step"].notna()] if "trajectory_step" in df.columns else df.iloc[:0]
    key = [c for c in ("family", "n", "method", "options", "faces", "pyramid") if c in df.columns]
    return len(static) + (len(steps.drop_duplicates(key)) if len(steps) else 0)


def _intro(run: Run) -> list[str]:
    df = run.results
    m = run.manifest
    parts = [f"Run '{run.name}': {count_cells(df)} cells ({len(df)} solves: one per problem, one per trajectory "
             "step; a cell is one case, method setting, m and pyramid)"]
    if "method" in df.columns and len(df):
        settings = df[["method", "options"]].drop_duplicates() if "options" in df.columns else df[["method"]]
        parts.append(f"{len(settings)} method settings of {df['method'].nunique()} methods")
    if "problem_id" in df.columns:
        parts.append(f"{df['problem_id'].nunique()} problems")
    when = m.get("finished") or m.get("started")
    text = ", ".join(parts) + (f"; finished {when}" if when else "") + "."
    return [text, "Sections: verdict, summary, accuracy against m, timing, performance profiles, deadlines, accuracy "
                  "against time, real time, the paper's table, environment, comparison."]


REPORT_WRITER = "report"
LEGACY_HEAD = b'<title>graspbench report</title>'


def _adopt_legacy(out: Path, outputs: Mapping[str, Any]) -> None:
    """A report folder written before the marker existed (its report.html is graspbench's): the
    files of the names this report writes are taken as the report's own. Nothing else in the
    folder is, so nothing else is removed."""
    html = out / "report.html"
    if (out / MARKER).exists() or not html.is_file():
        return
    try:
        with html.open("rb") as handle:
            head = handle.read(4096)
    except OSError:
        return
    if head.startswith(b"<!DOCTYPE html>") and LEGACY_HEAD in head:
        record(out, REPORT_WRITER, [name for name in outputs if (out / name).is_file()])


def write_report(run: Run, out_dir: str | Path, other: Run | None = None) -> ReportFiles:
    """Write report.html, report.md, figures/*.png and tables/*.csv under ``out_dir``. Only files
    an earlier report recorded in the folder's marker are replaced or removed: anything else the
    report would overwrite is an ``OwnershipError``, before a file is written."""
    out = Path(out_dir)
    sections, _ = build_sections(run, other)
    title = "graspbench report"
    intro = _intro(run)
    outputs: dict[str, str | bytes] = {}
    figure_paths, table_paths, regressions = [], [], []
    for section in sections:
        for block in section.blocks:
            if isinstance(block, Table) and block.name == "comparison":
                flagged = block.data[block.data["flag"].str.contains("REGRESSION")]
                regressions += [f"{m}: {why}" for m, why in zip(flagged["method"], flagged["flag"], strict=True)]
            if isinstance(block, Figure):
                name = f"{FIGURE_DIR}/{block.name}.png"
                outputs[name] = block.png
                figure_paths.append(out / name)
            elif isinstance(block, Table):
                name = f"{TABLE_DIR}/{block.name}.csv"
                outputs[name] = block.data.to_csv(index=False)
                table_paths.append(out / name)
    outputs["report.html"] = to_html(title, intro, sections)
    outputs["report.md"] = to_markdown(title, intro, sections, FIGURE_DIR)
    _adopt_legacy(out, outputs)
    before = claim(out, REPORT_WRITER, outputs)
    (out / FIGURE_DIR).mkdir(parents=True, exist_ok=True)
    (out / TABLE_DIR).mkdir(parents=True, exist_ok=True)
    for name, data in outputs.items():
        write_atomic(out / name, data)
    # figures and tables of an earlier report into this folder that this one no longer has
    record(out, REPORT_WRITER, outputs, before)
    return ReportFiles(out / "report.html", out / "report.md", figure_paths, table_paths, regressions)


__all__ = ["SECTION_TITLES", "ReportFiles", "Run", "build_sections", "write_report"]
