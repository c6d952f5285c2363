"""The verdict: per grid point and population, the fastest reliable least-norm method with its
intervals, the runner-up and whether the run can tell them apart; and how stable those labels are
between two halves of the timed repeats (``label_agreement``)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
from graspbench.problems.contract import NO_FORCES, Status

from . import figures
from .formats import _ci, _sci, _us
from .render import Figure, Section, Table, Text
from .stats import bootstrap_ci, intervals_overlap
from .tables import BUILD_COLUMN, MIN_TIMED_CELLS

VERDICT_KEYS = ["n", "faces", "pyramid", "accuracy"]


def _verdict_candidate(label: str, g: pd.DataFrame, exact: bool, has_build: bool,
                       problems: set[str] | None = None) -> dict[str, Any]:
    """One method in one verdict cell: whether it is reliable there (every feasible problem of the
    cell, ``problems``, solved optimal: a method whose budget capped its cases is not ranked on a
    subset; every infeasible one detected; enough timed answers) and its time statistics with
    intervals."""
    feasible = g[g["expected_status"] == "feasible"]
    covers = problems is None or problems <= set(feasible["problem_id"])
    infeasible = g[g["expected_status"] == "infeasible"]
    timed = g[g["timed"]]
    # an exact-cone method solves one problem at every m: one time per problem (the median)
    per_problem = timed.groupby("problem_id")
    times = (per_problem["solve_time_median_s"].median() if exact else timed["solve_time_median_s"]).to_numpy(float)
    reliable = bool(len(feasible) and covers and feasible["status"].eq(Status.OPTIMAL).all()
                    and infeasible["status"].isin(list(NO_FORCES)).all() and len(times) >= MIN_TIMED_CELLS)
    out: dict[str, Any] = {"method": label, "reliable": reliable, "timed": len(times)}
    if reliable:
        out["median_s"] = float(np.median(times))
        out["median_ci"] = bootstrap_ci(times, "median")
        out["p99_s"] = float(np.quantile(times, 0.99))
        out["p99_ci"] = bootstrap_ci(times, "p99")
        gaps = g.loc[g["status"] == Status.OPTIMAL, "cone_gap"].abs().dropna()
        out["worst_error"] = float(gaps.max()) if len(gaps) else np.nan
        if has_build:
            build = pd.to_numeric(timed[BUILD_COLUMN], errors="coerce")
            out["build_median_s"] = float(build.median()) if build.notna().any() else np.nan
            total = (build + timed["solve_time_median_s"]).dropna()
            out["build_solve_median_s"] = float(total.median()) if len(total) else np.nan
    return out


def verdict_table(df: pd.DataFrame, population: str = "cold") -> pd.DataFrame:
    """Per (n, m, pyramid, accuracy) of the run, and per (n, accuracy) for the exact cone (pyramid
    'exact', faces 0): among least-norm methods of that cone, the fastest by median solve time that
    solved every feasible problem of the cell and detected every infeasible one; its median and p99
    with bootstrap 95% intervals, its worst |gap| to the exact-cone optimum, and the runner-up, with
    whether their median intervals overlap (then the run cannot tell them apart).

    ``population`` "cold": static problems, each solved from scratch; "warm": warm-started steps
    along trajectories, per trajectory family as well (a ``family`` column first), each step one
    problem. The two are never pooled."""
    has_build = BUILD_COLUMN in df.columns and df[BUILD_COLUMN].notna().any()
    chosen = df["static"] if population == "cold" else ~df["static"] & df["warm"].astype(bool)
    base = df[chosen & (df["objective_kind"] == "l2") & df["n"].notna()]
    keys = VERDICT_KEYS if population == "cold" else ["family", *VERDICT_KEYS]
    rows = []
    for cone in ("pyramid", "exact"):
        part = base[base["cone"] == cone]
        if part.empty:
            continue
        if cone == "exact":
            part = part.assign(faces=0, pyramid="exact")
        for key, cell in part.groupby(keys, sort=True):
            family = key[0] if population != "cold" else None
            n, faces, pyramid, accuracy = key[-4:]
            feasible_ids = cell.loc[cell["expected_status"] == "feasible", "problem_id"].nunique()
            if feasible_ids == 0:
                continue
            ids = set(cell.loc[cell["expected_status"] == "feasible", "problem_id"])
            candidates = [_verdict_candidate(label, g, cone == "exact", has_build, ids)
                          for label, g in cell.groupby("label", sort=True)]
            ranked = sorted((c for c in candidates if c["reliable"]), key=lambda c: c["median_s"])
            row: dict[str, Any] = {} if family is None else {"family": family}
            row.update({
                "n": int(n), "faces": int(faces), "pyramid": pyramid, "accuracy": accuracy,
                "feasible": int(feasible_ids),
                "infeasible": int(cell.loc[cell["expected_status"] == "infeasible", "problem_id"].nunique()),
                "reliable_methods": f"{len(ranked)} of {len(candidates)}",
            })
            best = ranked[0] if ranked else None
            second = ranked[1] if len(ranked) > 1 else None
            row["method"] = best["method"] if best else ""
            for name in ("median_s", "p99_s", "worst_error"):
                row[name] = best[name] if best else np.nan
            for name in ("median_ci", "p99_ci"):
                low, high = best[name] if best else (np.nan, np.nan)
                row[f"{name}_low_s"], row[f"{name}_high_s"] = low, high
            if has_build:
                row["build_median_s"] = best["build_median_s"] if best else np.nan
                row["build_solve_median_s"] = best["build_solve_median_s"] if best else np.nan
            row["runner_up"] = second["method"] if second else ""
            row["runner_up_median_s"] = second["median_s"] if second else np.nan
            row["runner_up_ci_low_s"], row["runner_up_ci_high_s"] = second["median_ci"] if second else (np.nan,) * 2
            if best is None and feasible_ids < MIN_TIMED_CELLS:
                row["versus_runner_up"] = (f"too few feasible problems ({feasible_ids}) for a time statistic "
                                           f"(a verdict needs {MIN_TIMED_CELLS})")
            elif best is None:
                row["versus_runner_up"] = "no method solved every feasible problem and detected every infeasible one"
            elif second is None:
                row["versus_runner_up"] = "the only reliable method"
            elif intervals_overlap(best["median_ci"], second["median_ci"]):
                row["versus_runner_up"] = "not distinguishable (median intervals overlap)"
            else:
                row["versus_runner_up"] = f"faster ({second['median_s'] / best['median_s']:.2f}x, intervals disjoint)"
            rows.append(row)
    table = pd.DataFrame(rows)
    if table.empty:
        return table
    # each n's pyramid cells, then its exact-cone row
    order = table.assign(_exact=table["pyramid"] == "exact").sort_values(
        [*keys[:-4], "n", "accuracy", "_exact", "faces", "pyramid"], kind="stable")
    return order.drop(columns="_exact").reset_index(drop=True)


def exact_cone_sentences(verdict: pd.DataFrame, tolerance: float) -> list[str]:
    """One sentence per (n, accuracy): where the exact cone's verdict beats every pyramid's, and
    whether any pyramid reaches the exact cone's error (within the tolerance) at all."""
    if verdict.empty:
        return []
    sentences = []
    several = verdict["accuracy"].nunique() > 1
    for (n, accuracy), g in verdict.groupby(["n", "accuracy"], sort=True):
        where = f"n = {n}" + (f", accuracy {accuracy}" if several else "")
        exact = g[(g["pyramid"] == "exact") & (g["method"] != "")]
        pyramids = g[(g["pyramid"] != "exact") & (g["method"] != "")]
        if exact.empty:
            why = g.loc[g["pyramid"] == "exact", "versus_runner_up"]
            reason = why.iloc[0] if len(why) else "no exact-cone method in this run"
            sentences.append(f"{where}: no exact-cone verdict ({reason}), so no comparison.")
            continue
        e = exact.iloc[0]
        e_ci = (e["median_ci_low_s"], e["median_ci_high_s"])
        floor = max(tolerance, float(e["worst_error"]) if np.isfinite(e["worst_error"]) else 0.0)
        equal = pyramids[pyramids["worst_error"] <= floor]
        faster_than = [f"m = {int(r.faces)} {r.pyramid}" for r in pyramids.itertuples()
                       if not intervals_overlap(e_ci, (r.median_ci_low_s, r.median_ci_high_s))
                       and e["median_s"] < r.median_s]
        head = (f"{where}: the exact cone ({e['method']}, median {e['median_s'] * 1e6:.3g} us, 95% CI "
                f"[{e_ci[0] * 1e6:.3g}, {e_ci[1] * 1e6:.3g}])")
        if equal.empty:
            closest = pyramids.loc[pyramids["worst_error"].idxmin()] if len(pyramids) else None
            near = (f"; the closest is m = {int(closest['faces'])} {closest['pyramid']} at worst error "
                    f"{closest['worst_error']:.2g}" if closest is not None else "")
            text = (f"{head} beats every pyramid at equal error: no pyramid setting on this grid comes within "
                    f"{floor:.0e} of the exact optimum{near}")
        else:
            beaten = [r for r in equal.itertuples() if e["median_s"] < r.median_s
                      and not intervals_overlap(e_ci, (r.median_ci_low_s, r.median_ci_high_s))]
            names = ", ".join(f"m = {int(r.faces)} {r.pyramid}" for r in equal.itertuples())
            verdict_text = ("beats every pyramid at equal error" if len(beaten) == len(equal)
                            else f"beats {len(beaten)} of the {len(equal)} pyramid settings at equal error")
            text = f"{head} {verdict_text} ({names} reach its error)"
        text += (f"; ignoring error, it is faster (disjoint intervals) than the best pyramid method at "
                 f"{', '.join(faster_than)}." if faster_than else
                 "; ignoring error, it is faster than the best pyramid method at no m of the grid (beyond the "
                 "intervals).")
        sentences.append(text)
    return sentences


def verdict_display(name: str, verdict: pd.DataFrame) -> Table:
    """A verdict table as the report shows it: intervals in brackets, times in microseconds."""
    shown = pd.DataFrame({"family": verdict["family"]}) if "family" in verdict.columns else pd.DataFrame()
    shown["n"] = verdict["n"]
    shown["m"] = [("exact" if p == "exact" else str(int(f)))
                  for f, p in zip(verdict["faces"], verdict["pyramid"], strict=True)]
    shown["pyramid"], shown["accuracy"] = verdict["pyramid"], verdict["accuracy"]
    shown["problems"] = [f"{a} + {b} infeasible"
                         for a, b in zip(verdict["feasible"], verdict["infeasible"], strict=True)]
    shown["reliable"] = verdict["reliable_methods"]
    shown["method"] = verdict["method"]
    shown["median_s"] = verdict["median_s"]
    shown["median_ci"] = [_ci(lo, hi) for lo, hi in zip(verdict["median_ci_low_s"], verdict["median_ci_high_s"],
                                                         strict=True)]
    shown["p99_s"] = verdict["p99_s"]
    shown["p99_ci"] = [_ci(lo, hi) for lo, hi in zip(verdict["p99_ci_low_s"], verdict["p99_ci_high_s"], strict=True)]
    shown["worst_error"] = verdict["worst_error"]
    if "build_median_s" in verdict.columns:
        shown["build_median_s"] = verdict["build_median_s"]
        shown["build_solve_median_s"] = verdict["build_solve_median_s"]
    shown["runner_up"] = verdict["runner_up"]
    shown["runner_up_median_s"] = verdict["runner_up_median_s"]
    shown["runner_up_ci"] = [_ci(lo, hi) for lo, hi in zip(verdict["runner_up_ci_low_s"],
                                                            verdict["runner_up_ci_high_s"], strict=True)]
    shown["versus_runner_up"] = verdict["versus_runner_up"]
    return Table(name, shown, formats={"median_s": _us, "p99_s": _us, "worst_error": _sci, "build_median_s": _us,
                                       "build_solve_median_s": _us, "runner_up_median_s": _us},
                 headers={"reliable": "reliable methods", "median_s": "median solve (us)", "median_ci": "95% CI (us)",
                          "p99_s": "p99 solve (us)", "p99_ci": "p99 95% CI (us)",
                          "worst_error": "worst error vs exact cone", "build_median_s": "build (us)",
                          "build_solve_median_s": "build + solve (us)", "runner_up": "runner-up",
                          "runner_up_median_s": "runner-up median (us)", "runner_up_ci": "runner-up 95% CI (us)",
                          "versus_runner_up": "winner vs runner-up"})


# ------------------------------------------------------------------ stability of the labels

HALF_COLUMNS = ("solve_time_half_a_s", "solve_time_half_b_s")


def _label_kind(text: str) -> str:
    """The verdict's label of a row: what a reader takes from it (a winner it names, and how)."""
    for kind in ("faster", "not distinguishable", "the only reliable method"):
        if text.startswith(kind):
            return kind
    return "no winner"


def label_agreement(df: pd.DataFrame, population: str = "cold") -> pd.DataFrame:
    """The verdict computed twice, from the medians of the first and of the second half of every
    solve's timed repeats (``HALF_COLUMNS``), row against row: each row's winner and label in either
    half and whether both agree. Empty where the run stored no halves (a store of before them)."""
    if any(c not in df.columns for c in HALF_COLUMNS) or df[list(HALF_COLUMNS)].isna().all().all():
        return pd.DataFrame()
    halves = []
    for column in HALF_COLUMNS:
        times = pd.to_numeric(df[column], errors="coerce")
        half = df.assign(solve_time_median_s=times, timed=df["timed"] & times.notna())
        halves.append(verdict_table(half, population))
    a, b = halves
    if a.empty or b.empty:
        return pd.DataFrame()
    keys = [c for c in ("family", "n", "faces", "pyramid", "accuracy") if c in a.columns]
    joined = a[[*keys, "method", "versus_runner_up"]].merge(
        b[[*keys, "method", "versus_runner_up"]], on=keys, suffixes=("_a", "_b"))
    joined["label_a"] = joined["versus_runner_up_a"].map(_label_kind)
    joined["label_b"] = joined["versus_runner_up_b"].map(_label_kind)
    joined["agree"] = (joined["method_a"] == joined["method_b"]) & (joined["label_a"] == joined["label_b"])
    return joined[[*keys, "method_a", "label_a", "method_b", "label_b", "agree"]]


def agreement_summary(agreement: pd.DataFrame) -> pd.DataFrame:
    """Per n: verdict rows, how many keep their winner and label between the two halves."""
    g = agreement.groupby("n")["agree"]
    return pd.DataFrame({"rows": g.size(), "agree": g.sum().astype(int)}).reset_index()


def add_warm_and_stability(s: Section, df: pd.DataFrame) -> None:
    """The verdict section's warm verdict (per trajectory family) and the labels' stability."""
    warm = verdict_table(df, "warm")
    if len(warm):
        s.add(Text("Warm verdict: the same ranking over warm-started trajectory steps (each step starts from the "
                   "method's previous answer; each step one problem), per trajectory family, beside the cold one "
                   "above; never pooled with it."))
        s.add(verdict_display("verdict-warm", warm))
    agreement = label_agreement(df)
    if agreement.empty:
        s.add(Text("Stability: this run stored no medians of the halves of the repeats (a store of before them): "
                   "no label agreement."))
        return
    agree, total = int(agreement["agree"].sum()), len(agreement)
    s.add(Text(f"Stability (cold verdict): the verdict computed again from the medians of the first and of the second "
               f"half of every solve's timed repeats: {agree} of {total} rows keep their winner and label ('faster', "
               "'not distinguishable', 'the only reliable method' or no winner) in both halves. A row whose halves "
               "disagree names a winner this run's timing cannot support; read it as not distinguishable."))
    s.add(Figure("label-agreement", figures.render_png(figures.label_agreement, agreement_summary(agreement)),
                 "Share of cold verdict rows, per n, whose winner and label agree between the two halves of the "
                 "repeats"))
    s.add(Table("label-agreement", agreement, headers={
        "method_a": "winner, first half", "label_a": "label, first half", "method_b": "winner, second half",
        "label_b": "label, second half", "agree": "agree"}))
