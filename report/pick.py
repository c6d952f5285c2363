"""The pick table: the question a user brings, answered on the first screen.

For each contact count n, each accuracy target (the error of ||f|| to the exact-cone optimum, the
pyramid's linearization included) and each population (cold solves of static problems; warm steps
along trajectories), the fastest method setting (a method, its options and, on a pyramid, its m)
that reaches the target on every problem of that n and population: every feasible problem optimal
after the runner's check with |gap to the exact optimum| <= target, every infeasible one detected.
Its median and p99 of the solve phase and of build + solve (what a new grasp pays), and whether that
p99 fits 1 ms, 100 us and 10 us budgets.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
from graspbench.problems.contract import NO_FORCES, Status

from .formats import _sci, _us
from .render import Section, Table, Text

TARGETS = (1e-3, 1e-6, 1e-9)
BUDGETS_S = (1e-3, 1e-4, 1e-5)
MIN_PROBLEMS = 3  # a p99 over fewer problems is their maximum, and says so no better
POPULATIONS = ("cold", "warm")


def _population(df: pd.DataFrame, population: str) -> pd.DataFrame:
    if population == "cold":
        return df[df["trajectory_step"].isna()]
    return df[df["trajectory_step"].notna() & df["warm"].astype(bool)]


def _setting_key(df: pd.DataFrame) -> pd.Series:
    m = np.where(df["cone"] == "exact", "exact", df["faces"].astype("Int64").astype(str) + " " + df["pyramid"])
    return df["label"] + " | " + pd.Series(m, index=df.index)


def _reaches(g: pd.DataFrame, target: float, problems: set[str]) -> bool:
    """Every problem of the population answered right by this setting (every row of it), to the target."""
    if set(g["problem_id"]) != problems:
        return False
    feasible = g[g["expected_status"] == "feasible"]
    infeasible = g[g["expected_status"] == "infeasible"]
    gaps = pd.to_numeric(feasible["cone_gap"], errors="coerce").abs()
    return bool(feasible["status"].eq(Status.OPTIMAL).all() and gaps.notna().all() and (gaps <= target).all()
                and infeasible["status"].isin(list(NO_FORCES)).all())


def pick_table(df: pd.DataFrame) -> pd.DataFrame:
    """One row per (n, target, population) of the run (``df`` as ``tables.prepare`` leaves it)."""
    base = df[(df["objective_kind"] == "l2") & df["n"].notna() & df["expected_status"].isin(["feasible", "infeasible"])]
    rows: list[dict[str, Any]] = []
    for population in POPULATIONS:
        part = _population(base, population)
        if part.empty:
            continue
        part = part.assign(setting=_setting_key(part))
        for n, at_n in part.groupby("n", sort=True):
            # A feasible problem without a certified exact optimum measures no one's error: left out, counted.
            reference = pd.to_numeric(at_n["reference_exact_objective"], errors="coerce")
            unmeasured = set(at_n.loc[(at_n["expected_status"] == "feasible") & reference.isna(), "problem_id"])
            at_n = at_n[~at_n["problem_id"].isin(unmeasured)]
            problems = set(at_n["problem_id"])
            feasible = int(at_n.loc[at_n["expected_status"] == "feasible", "problem_id"].nunique())
            for target in TARGETS:
                row: dict[str, Any] = {"n": int(n), "target": target, "population": population,
                                       "problems": len(problems), "feasible": feasible,
                                       "unreferenced": len(unmeasured)}
                best: tuple[float, str, pd.DataFrame] | None = None
                if len(problems) >= MIN_PROBLEMS:
                    for setting, g in at_n.groupby("setting", sort=True):
                        if not _reaches(g, target, problems):
                            continue
                        # one time per problem (an exact-cone method may have solved it at every m)
                        columns = [c for c in ("solve_time_median_s", "build_time_median_s") if c in g.columns]
                        solved = g[g["status"] == Status.OPTIMAL].groupby("problem_id")[columns].median()
                        median = float(solved["solve_time_median_s"].median()) if len(solved) else np.inf
                        if best is None or median < best[0]:
                            best = (median, str(setting), solved)
                if best is None:
                    row["method"] = ""
                    row["why"] = (f"too few problems ({len(problems)}; a pick needs {MIN_PROBLEMS})"
                                  if len(problems) < MIN_PROBLEMS else "no setting reaches it on every problem")
                else:
                    median, setting, solved = best
                    method, where = setting.split(" | ", 1)
                    solve = solved["solve_time_median_s"].astype(float)
                    build = pd.to_numeric(solved.get("build_time_median_s", 0.0), errors="coerce").fillna(0.0)
                    whole = solve + build
                    row.update(method=method, where=where, solve_median_s=median,
                               solve_p99_s=float(solve.quantile(0.99)), whole_median_s=float(whole.median()),
                               whole_p99_s=float(whole.quantile(0.99)), why="")
                    for budget in BUDGETS_S:
                        row[f"fits_{budget * 1e6:g}us"] = bool(row["whole_p99_s"] <= budget)
                rows.append(row)
    return pd.DataFrame(rows)


def pick_shown(picks: pd.DataFrame) -> pd.DataFrame:
    """The pick table as the report writes it (``tables/pick.csv``): the budgets as yes/no."""
    yes = {True: "yes", False: "no"}
    shown = pd.DataFrame({
        "n": picks["n"], "target": picks["target"], "population": picks["population"],
        "problems": picks["problems"], "unreferenced": picks.get("unreferenced", 0), "method": picks["method"],
        "m": picks.get("where", ""),
        "solve_median_s": picks.get("solve_median_s", np.nan), "solve_p99_s": picks.get("solve_p99_s", np.nan),
        "whole_median_s": picks.get("whole_median_s", np.nan), "whole_p99_s": picks.get("whole_p99_s", np.nan),
    })
    for budget in ("1000", "100", "10"):
        column = picks.get(f"fits_{budget}us")
        shown[f"fits_{budget}"] = ["" if pd.isna(v) else yes[bool(v)] for v in column] if column is not None else ""
    shown["why"] = picks["why"]
    return shown


def add_pick(s: Section, df: pd.DataFrame) -> None:
    """The pick table (``report.pick``), first on the report's first screen."""
    picks = pick_table(df)
    if picks.empty:
        return
    s.add(Text(
        "Pick: for each n, accuracy target (|error of ||f|| to the exact-cone optimum|, the pyramid's "
        "linearization included) and population (cold: static problems solved from scratch; warm: trajectory "
        "steps, warm-started), the fastest method setting that reaches the target on every problem of that n "
        "and population (every feasible one optimal within the target, every infeasible one detected), by the "
        "median solve time. Whole call: build + solve, what a new grasp pays; the budgets are met when the "
        "whole call's p99 fits them. The p99 rests on the number of problems shown. A feasible problem whose exact "
        "optimum the reference could not certify measures no one's error: it is left out (column \"without a certified "
        "optimum\"), its answers judged in the other tables."))
    shown = pick_shown(picks)
    s.add(Table("pick", shown, formats={"target": _sci, "solve_median_s": _us, "solve_p99_s": _us,
                                        "whole_median_s": _us, "whole_p99_s": _us},
                headers={"target": "error target", "unreferenced": "without a certified optimum", "m": "m, pyramid",
                         "solve_median_s": "solve median (us)",
                         "solve_p99_s": "solve p99 (us)", "whole_median_s": "whole call median (us)",
                         "whole_p99_s": "whole call p99 (us)", "fits_1000": "fits 1 ms", "fits_100": "fits 100 us",
                         "fits_10": "fits 10 us", "why": "no pick because"}))


README_BEGIN = "<!-- pick:begin (from results/reference/tables/pick.csv; a test keeps the two equal) -->"
README_END = "<!-- pick:end -->"


def pick_markdown(picks: pd.DataFrame) -> str:
    """The pick table as the README shows it (from a report's ``tables/pick.csv``)."""
    lines = ["| n | error target | population | problems | method | m, pyramid | solve median (us) "
             "| whole call p99 (us) | fits 1 ms / 100 us / 10 us |", "|---|---|---|---|---|---|---|---|---|"]
    for row in picks.itertuples(index=False):
        left_out = int(getattr(row, "unreferenced", 0) or 0)
        problems = f"{row.problems}" + (f" (+{left_out} without a certified optimum)" if left_out else "")
        if not isinstance(row.method, str) or not row.method:
            why = row.why if isinstance(row.why, str) else ""
            lines.append(f"| {row.n} | {row.target:.0e} | {row.population} | {problems} | none: {why} | | | | |")
            continue
        fits = " / ".join(str(getattr(row, f"fits_{b}")) for b in ("1000", "100", "10"))
        lines.append(f"| {row.n} | {row.target:.0e} | {row.population} | {problems} | {row.method} | {row.m} "
                     f"| {row.solve_median_s * 1e6:.3g} | {row.whole_p99_s * 1e6:.3g} | {fits} |")
    return "\n".join(lines)


def replace_pick(text: str, picks: pd.DataFrame) -> str:
    """``text`` (the README) with the part between the pick markers replaced by the pick table."""
    start, end = text.find(README_BEGIN), text.find(README_END)
    if start < 0 or end < start:
        raise ValueError(f"no pick markers ({README_BEGIN} ... {README_END})")
    return text[: start + len(README_BEGIN)] + "\n" + pick_markdown(picks) + "\n" + text[end:]
