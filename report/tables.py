"""The numbers of the report, computed from the tidy results table (one row per cell).

Pure pandas/numpy: every function takes a DataFrame (and the manifest where it needs one) and
returns a DataFrame or plain values, so the tables are testable without any figure.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd
from graspbench.problems.contract import (
    ACCURACY,
    BRACKET_TOLERANCE,
    DEFAULT_ACCURACY,
    NO_FORCES,
    RESULT_ROW,
    Column,
    Status,
)

from .stats import TIME_SHIFT_S, bootstrap_ci
from .stats import shifted_geometric_mean as _sgm

# A statistic of time, iterations or growth is drawn or tabled for a (method, grid point) only when at
# least this many optimal answers on feasible problems back it; fewer: no point, and the report says so.
MIN_TIMED_CELLS = 3
# Failed cells enter the shifted geometric mean at this multiple of the slowest solve of the run
# when the manifest gives no time limit.
FAILURE_PENALTY_FACTOR = 10.0
DEADLINES_S = (1e-3, 10e-3)
# The data profiles' fixed budgets: what a 100 kHz, 10 kHz and 1 kHz control loop leaves a solve.
BUDGETS_S = (10e-6, 100e-6, 1e-3)
# --compare: what counts as a regression of this run against the other one.
REGRESSION_TIME_RATIO = 1.5
REGRESSION_SUCCESS_DROP = 0.01
# A cell is one solve of one problem by one method setting; runs are joined on these columns.
CELL_KEY = ["problem_id", "method", "options", "accuracy", "faces", "pyramid", "trajectory_step"]
INSTANCE_KEY = ["problem_id", "faces", "pyramid", "accuracy", "trajectory_step"]



def _missing_value(column: Column) -> Any:
    """What the report reads for a column a table lacks (stores from before it existed)."""
    if column.default is not None:
        return column.default
    return "" if column.kind == "text" else np.nan


# The tidy table's columns (declared in problems.contract) and their values where a table lacks one.
CONTRACT_COLUMNS = {column.name: _missing_value(column) for column in RESULT_ROW if column.contract}
NUMERIC_COLUMNS = [c.name for c in RESULT_ROW if c.contract and c.kind in ("integer", "real")]
TEXT_COLUMNS = [c.name for c in RESULT_ROW if c.contract and c.kind == "text"]


def _compact_options(text: str, keys: list[str]) -> str:
    try:
        options = json.loads(text) if text else {}
    except (TypeError, ValueError):
        return str(text)
    if not isinstance(options, dict):
        return str(text)
    return ",".join(f"{k}={options.get(k)}" for k in keys)


def _differing_keys(option_texts: list[str]) -> list[str]:
    parsed = []
    for text in option_texts:
        try:
            value = json.loads(text) if text else {}
        except (TypeError, ValueError):
            value = {"options": text}
        parsed.append(value if isinstance(value, dict) else {"options": text})
    keys = sorted({k for p in parsed for k in p})
    return [k for k in keys if len({json.dumps(p.get(k), sort_keys=True, default=str) for p in parsed}) > 1]


def prepare(results: pd.DataFrame) -> pd.DataFrame:
    """The table with every contract column present and typed, plus derived columns:

    ``label`` (the method, with the options that differ between its settings and the accuracy when
    a run has several), ``solved`` (the right outcome: optimal on a feasible problem, infeasible on
    an infeasible one), ``claim_true`` and ``objective_error`` (the gap to the optimum of what the
    method solves: the pyramid QP for pyramid methods, the exact cone for exact ones; L2 methods only).
    """
    df = results.copy()
    for column, default in CONTRACT_COLUMNS.items():
        if column not in df.columns:
            df[column] = default
    for column in NUMERIC_COLUMNS:
        df[column] = pd.to_numeric(df[column], errors="coerce")
    for column in TEXT_COLUMNS:
        df[column] = df[column].fillna("").astype(str)
    df["warm"] = df["warm"].fillna(False).astype(bool)
    df = _one_cell_without_m(df)
    several_accuracies = df["accuracy"].nunique() > 1
    labels = {}
    for method, group in df.groupby("method", sort=True):
        texts = sorted(group["options"].unique())
        keys = _differing_keys(texts) if len(texts) > 1 else []
        for text in texts:
            labels[(method, text)] = f"{method} [{_compact_options(text, keys)}]" if keys else method
    df["label"] = [labels[(m, o)] for m, o in zip(df["method"], df["options"], strict=True)]
    if several_accuracies:
        df["label"] = df["label"] + " @" + df["accuracy"]
    # expected_status is "unknown" where the references failed: such cells count in neither the
    # success rate nor the infeasible detection, and a checked optimal answer on them is solved.
    feasible = df["expected_status"].isin(["feasible", ""])
    infeasible = df["expected_status"] == "infeasible"
    df["feasible"] = feasible
    df["infeasible"] = infeasible
    optimal = df["status"] == Status.OPTIMAL
    # No forces (infeasible, or none below a radius) is the right answer to an infeasible grasp.
    no_forces = df["status"].isin(list(NO_FORCES))
    df["solved"] = (~infeasible & optimal) | (infeasible & no_forces)
    claimed = df["claimed_status"].where(df["claimed_status"] != "", df["status"])
    df["claimed_status"] = claimed
    # The only rows any time, iteration or growth statistic is taken from: an optimal answer (after
    # the runner's check) on a problem known to be feasible. A detected infeasible grasp is a right
    # answer, but its time says nothing about solving.
    df["timed"] = (df["expected_status"] == "feasible") & optimal & df["solve_time_median_s"].notna()
    df["static"] = df["trajectory_step"].isna()
    # An optimal claim is true when the independent check kept it and the problem is not
    # infeasible; an infeasible claim when the problem is infeasible (unknown: not counted against
    # it); an admitted failure claims nothing false.
    df["claim_true"] = np.where(
        claimed == Status.OPTIMAL,
        ~infeasible & optimal,
        np.where(claimed.isin(list(NO_FORCES)), ~feasible, True),
    )
    gap = np.where(df["cone"] == "exact", df["cone_gap"], df["pyramid_gap"])
    df["objective_error"] = np.where(df["objective_kind"] == "l2", np.abs(gap), np.nan)
    return df


def _one_cell_without_m(df: pd.DataFrame) -> pd.DataFrame:
    """Exact-cone rows at faces 0, pyramid ``exact`` (m does not apply to them; a sweep solves them
    once per case). A run from before that solved each at every (m, pyramid): of each problem's
    copies (per method setting, step and warm start) the one at the smallest m, outer first, is
    kept, so no problem counts twice."""
    legacy = (df["cone"] == "exact") & (df["faces"].fillna(0) != 0)
    if not legacy.any():
        return df
    rows = df[legacy].assign(_inner=df.loc[legacy, "pyramid"] != "outer")
    key = [c for c in ("problem_id", "method", "options", "accuracy", "trajectory_step", "warm", "case")
           if c in rows.columns]
    first = rows.sort_values(["faces", "_inner"], kind="stable").drop_duplicates(
        [c for c in key], keep="first").drop(columns="_inner")
    out = pd.concat([df[~legacy], first.assign(faces=0, pyramid="exact")])
    return out.sort_index().reset_index(drop=True)


def method_labels(df: pd.DataFrame) -> list[str]:
    return sorted(df["label"].unique())


def method_families(df: pd.DataFrame) -> dict[str, str]:
    """Each method setting's family (the small multiples of the figures group by it)."""
    if df.empty:
        return {}
    first = df.drop_duplicates("label")
    return {str(k): str(v) or "other" for k, v in zip(first["label"], first["method_family"], strict=True)}


def time_penalty_s(df: pd.DataFrame, manifest: Mapping[str, Any]) -> float:
    """The time a failed cell counts as in the shifted geometric mean."""
    config = manifest.get("config") or {}
    for key in ("time_limit", "time_limit_s"):
        value = config.get(key) if isinstance(config, Mapping) else None
        if isinstance(value, int | float) and value > 0 and math.isfinite(value):
            return float(value)
    slowest = df.loc[df["timed"], "solve_time_median_s"].max()
    return FAILURE_PENALTY_FACTOR * float(slowest) if np.isfinite(slowest) and slowest > 0 else 1.0


def shifted_geometric_mean(times: np.ndarray, shift: float = TIME_SHIFT_S) -> float:
    return float(_sgm(times, shift))


SUMMARY_COLUMNS = ["method", "family", "cone", "objective", "solves", "success_rate", "infeasible_detected",
                   "claims_true", "false_optimal", "false_infeasible", "sgm_time_s", "sgm_ci_low_s", "sgm_ci_high_s",
                   "timed_solves", "median_time_s", "median_ci_low_s", "median_ci_high_s", "p90_time_s",
                   "median_iterations", "worst_objective_error"]
BUILD_COLUMN = "build_time_median_s"  # the build phase; stores from before it have none


def summary_table(df: pd.DataFrame, manifest: Mapping[str, Any]) -> pd.DataFrame:
    """Section 1: one row per method setting. The SGM runs over feasible cells (a failure at the
    penalty time); median, p90 and iterations over optimal answers on feasible problems only, and
    only where there are at least ``MIN_TIMED_CELLS`` of them. Bootstrap 95% intervals beside both."""
    penalty = time_penalty_s(df, manifest)
    has_build = BUILD_COLUMN in df.columns and df[BUILD_COLUMN].notna().any()
    rows = []
    for label, g in df.groupby("label", sort=True):
        feasible = g[g["feasible"]]
        infeasible = g[g["infeasible"]]
        timed = g[g["timed"]]
        times = timed["solve_time_median_s"].to_numpy(float)
        enough = len(timed) >= MIN_TIMED_CELLS
        sgm_times = np.where(feasible["timed"], feasible["solve_time_median_s"], penalty).astype(float)
        sgm_low, sgm_high = bootstrap_ci(sgm_times, "sgm")
        med_low, med_high = bootstrap_ci(times, "median") if enough else (np.nan, np.nan)
        errors = g.loc[(g["status"] == Status.OPTIMAL), "objective_error"].dropna()
        iterations = timed["iterations"].dropna()
        row = {
            "method": label,
            "family": g["method_family"].iloc[0],
            "cone": g["cone"].iloc[0],
            "objective": g["objective_kind"].iloc[0],
            "solves": len(g),
            "success_rate": feasible["status"].eq(Status.OPTIMAL).mean() if len(feasible) else np.nan,
            "infeasible_detected": infeasible["claimed_status"].isin(list(NO_FORCES)).mean()
            if len(infeasible) else np.nan,
            "claims_true": g["claim_true"].mean(),
            "false_optimal": int(((g["claimed_status"] == Status.OPTIMAL) & ~g["claim_true"]).sum()),
            # infeasible (or no forces below a radius) claimed where a certified optimum exists
            "false_infeasible": int((g["claimed_status"].isin(list(NO_FORCES)) & ~g["claim_true"]).sum()),
            "sgm_time_s": shifted_geometric_mean(sgm_times) if len(sgm_times) else np.nan,
            "sgm_ci_low_s": sgm_low,
            "sgm_ci_high_s": sgm_high,
            "timed_solves": len(timed),
            "median_time_s": float(np.median(times)) if enough else np.nan,
            "median_ci_low_s": med_low,
            "median_ci_high_s": med_high,
            "p90_time_s": float(np.quantile(times, 0.9)) if enough else np.nan,
            "median_iterations": iterations.median() if len(iterations) >= MIN_TIMED_CELLS else np.nan,
            "worst_objective_error": errors.max() if len(errors) else np.nan,
        }
        if has_build:
            build = pd.to_numeric(timed[BUILD_COLUMN], errors="coerce").dropna()
            row["build_median_s"] = build.median() if len(build) >= MIN_TIMED_CELLS else np.nan
        rows.append(row)
    columns = SUMMARY_COLUMNS + (["build_median_s"] if has_build else [])
    table = pd.DataFrame(rows, columns=columns)
    # ranked within a problem class (objective, cone): an LP is not faster than a QP at the QP's job
    best = table.groupby(["objective", "cone"])["sgm_time_s"].transform("min") if len(table) else np.nan
    table.insert(table.columns.get_loc("sgm_ci_high_s") + 1, "sgm_ratio", table["sgm_time_s"] / best)
    return table


def success_by_faces(df: pd.DataFrame) -> pd.DataFrame:
    """Share of feasible cells solved, per method and face count (where methods break down)."""
    feasible = df[df["feasible"] & df["faces"].notna() & (df["cone"] != "exact")]
    if feasible.empty:
        return pd.DataFrame()
    return feasible.pivot_table(index="label", columns="faces", values="solved", aggfunc="mean").sort_index()


def linearization_error(df: pd.DataFrame) -> pd.DataFrame:
    """Section 2: per (problem, m, pyramid), the relative error of the pyramid optimum's ||f||
    against the exact-cone optimum: (pyramid optimum - exact optimum) / exact optimum.

    Taken from the reference columns (one value per problem and pyramid); where those are missing,
    from the cone gap of optimal answers of pyramid L2 methods.
    """
    base = df[df["feasible"] & df["faces"].notna() & df["pyramid"].isin(["outer", "inner"])]
    ref = base[(base["reference_pyramid_objective"] > 0) & (base["reference_exact_objective"] > 0)]
    ref = ref.drop_duplicates(["problem_id", "faces", "pyramid"])
    out = ref[["problem_id", "n", "faces", "pyramid"]].copy()
    out["relative_error"] = (ref["reference_pyramid_objective"] - ref["reference_exact_objective"]) / ref[
        "reference_exact_objective"
    ]
    fallback = base[(base["cone"] == "pyramid") & (base["objective_kind"] == "l2") & (base["status"] == Status.OPTIMAL)]
    fallback = fallback[fallback["cone_gap"].notna()]
    fallback = fallback[~fallback.set_index(["problem_id", "faces", "pyramid"]).index.isin(
        out.set_index(["problem_id", "faces", "pyramid"]).index)]
    if len(fallback):
        extra = fallback.groupby(["problem_id", "faces", "pyramid"], as_index=False).agg(
            n=("n", "first"), relative_error=("cone_gap", "median"))
        out = pd.concat([out, extra], ignore_index=True)
    return out.reset_index(drop=True)


def friction_coefficient_error(faces: np.ndarray, pyramid: str) -> np.ndarray:
    """The single-contact friction-coefficient error of an m-face pyramid, relative to mu: the outer
    (circumscribed) pyramid's edges reach mu / cos(pi/m), 1/cos(pi/m) - 1 too much; the inner
    (inscribed) one's faces come down to mu cos(pi/m), 1 - cos(pi/m) too little. It describes one
    contact's cone, not a bound on a grasp's optimum (that is the bracket, ``bracket_table``)."""
    c = np.cos(np.pi / np.asarray(faces, float))
    return 1.0 / c - 1.0 if pyramid == "outer" else 1.0 - c


def faces_for_tolerance(tolerance: float, pyramid: str) -> int:
    """The smallest m whose single-contact friction-coefficient error is below ``tolerance``."""
    # outer: 1/cos(a) - 1 < tol; inner: 1 - cos(a) < tol, with a = pi/m
    angle = math.acos(1.0 / (1.0 + tolerance)) if pyramid == "outer" else math.acos(1.0 - tolerance)
    return math.floor(math.pi / angle) + 1


def accuracy_table(errors: pd.DataFrame, tolerance: float) -> pd.DataFrame:
    """Per pyramid and m: median and worst |relative error|, the single-contact friction-coefficient
    error, and whether the measured worst case is already below the solver tolerance."""
    if errors.empty:
        return pd.DataFrame()
    g = errors.assign(abs_error=errors["relative_error"].abs()).groupby(["pyramid", "faces"])["abs_error"]
    table = g.agg(problems="count", median="median", worst="max").reset_index()
    table["friction_error"] = [float(friction_coefficient_error(np.array([m]), p)[0])
                               for p, m in zip(table["pyramid"], table["faces"], strict=True)]
    table["below_tolerance"] = table["worst"] < tolerance
    return table


def threshold_faces(table: pd.DataFrame, tolerance: float) -> pd.DataFrame:
    """Per pyramid: the smallest measured m from which every larger m's worst error is below the
    tolerance (None when not reached on the grid), and the m the friction-coefficient error needs."""
    rows = []
    for pyramid in ("outer", "inner"):
        t = table[table["pyramid"] == pyramid].sort_values("faces") if len(table) else table
        measured = None
        if len(t):
            below = t["below_tolerance"].to_numpy()
            # the first m after which the error stays below the tolerance
            for i in range(len(below)):
                if below[i:].all():
                    measured = int(t["faces"].iloc[i])
                    break
        rows.append({
            "pyramid": pyramid,
            "tolerance": tolerance,
            "largest_m_measured": int(t["faces"].max()) if len(t) else None,
            "measured_m": measured,
            "friction_m": faces_for_tolerance(tolerance, pyramid),
        })
    return pd.DataFrame(rows)


# The bracket is checked to the references' own accuracy: BRACKET_TOLERANCE (problems.contract).
REFS_COLUMNS = ["problem_id", "faces", "pyramid", "status", "objective", "message"]


def _ref_value(status: object, objective: object) -> float:
    """A reference optimum as a number: +inf for an infeasible problem, NaN when unknown."""
    if status == Status.INFEASIBLE:
        return math.inf
    if status == Status.OPTIMAL and objective is not None and np.isfinite(float(objective)):
        return float(objective)
    return math.nan


def reference_certification(refs: pd.DataFrame | None) -> pd.DataFrame:
    """How the stored references fared under the runner's own dual bound, per cone: ``certified``
    (an optimum the bound proved), ``disputed`` (the reference solver's optimum and the bound
    disagree: stored ``unverified``, nothing judged against it), ``infeasible`` (the solver's claim)
    and ``failed`` (anything else)."""
    columns = ["reference", "problems", "certified", "disputed", "infeasible", "failed"]
    if refs is None or refs.empty:
        return pd.DataFrame(columns=columns)
    kind = np.where(refs["pyramid"].eq("exact"), "exact cone",
                    np.where(refs["pyramid"].astype(str).str.startswith("exact-scaled"), "exact cone, scaled mu",
                             "pyramid"))  # fmt: skip
    status = refs["status"].astype(str)
    rows = []
    for name in ("exact cone", "pyramid", "exact cone, scaled mu"):
        mine = status[kind == name]
        if mine.empty:
            continue
        rows.append({"reference": name, "problems": int(refs.loc[kind == name, "problem_id"].nunique()),
                     "certified": int(mine.eq(Status.OPTIMAL).sum()),
                     "disputed": int(mine.eq(Status.UNVERIFIED).sum()),
                     "infeasible": int(mine.eq(Status.INFEASIBLE).sum()),
                     "failed": int((~mine.isin([Status.OPTIMAL, Status.UNVERIFIED, Status.INFEASIBLE])).sum())})
    return pd.DataFrame(rows, columns=columns)


def bracket_table(refs: pd.DataFrame | None) -> pd.DataFrame:
    """Per problem and (m, pyramid) of the stored references, the bracket every grasp obeys:
    J_exact(mu / cos(pi/m)) <= J_outer(m) <= J_exact(mu) <= J_inner(m) <= J_exact(mu cos(pi/m)),
    because the outer pyramid lies inside the cone of friction mu / cos(pi/m) and the inner one
    contains the cone of mu cos(pi/m) (an infeasible problem has optimum +inf). ``holds`` checks the
    chain to ``BRACKET_TOLERANCE`` (relative); ``width`` is the bracket's relative size, the bound on
    the pyramid's |relative error| it gives for this grasp."""
    columns = ["problem_id", "faces", "pyramid", "scaled_exact", "pyramid_optimum", "exact_optimum",
               "relative_error", "width", "holds"]
    if refs is None or refs.empty:
        return pd.DataFrame(columns=columns)
    values = {(str(r.problem_id), int(r.faces), str(r.pyramid)): _ref_value(r.status, r.objective)
              for r in refs.itertuples(index=False)}
    exact = {pid: v for (pid, _f, pyr), v in values.items() if pyr == "exact"}
    rows = []
    for (pid, faces, pyramid), scaled in values.items():
        if not pyramid.startswith("exact-scaled-"):
            continue
        kind = pyramid.removeprefix("exact-scaled-")
        pyr = values.get((pid, faces, kind), math.nan)
        ex = exact.get(pid, math.nan)
        chain = [scaled, pyr, ex] if kind == "outer" else [ex, pyr, scaled]
        if any(math.isnan(v) for v in chain):
            holds = None  # a reference failed: nothing to check
        else:
            holds = all(a <= b or (math.isfinite(b) and a - b <= BRACKET_TOLERANCE * max(1.0, abs(b)))
                        for a, b in itertools.pairwise(chain))
        finite = math.isfinite(ex) and ex > 0
        rows.append({
            "problem_id": pid, "faces": faces, "pyramid": kind, "scaled_exact": scaled, "pyramid_optimum": pyr,
            "exact_optimum": ex,
            "relative_error": (pyr - ex) / ex if finite and math.isfinite(pyr) else math.nan,
            "width": abs(scaled - ex) / ex if finite and not math.isnan(scaled) else math.nan,
            "holds": holds,
        })
    return pd.DataFrame(rows, columns=columns).sort_values(["pyramid", "faces", "problem_id"]).reset_index(drop=True)


def bracket_summary(bracket: pd.DataFrame) -> pd.DataFrame:
    """Per pyramid and m: how many problems the bracket was checked on and held for, and the
    measured worst |relative error| beside the median and worst bracket width."""
    if bracket.empty:
        return pd.DataFrame()
    feasible = bracket[np.isfinite(bracket["exact_optimum"].astype(float))]
    rows = []
    for (pyramid, faces), g in bracket.groupby(["pyramid", "faces"], sort=True):
        f = feasible[(feasible["pyramid"] == pyramid) & (feasible["faces"] == faces)]
        checked = g["holds"].notna()
        rows.append({
            "pyramid": pyramid, "faces": faces, "problems": len(g), "checked": int(checked.sum()),
            "holds": int(g.loc[checked, "holds"].astype(bool).sum()),
            "worst_error": f["relative_error"].abs().max() if len(f) else np.nan,
            "median_width": f["width"].median() if len(f) else np.nan,
            "worst_width": f["width"].max() if len(f) else np.nan,
        })
    return pd.DataFrame(rows)


def outer_cone_violation(df: pd.DataFrame) -> pd.DataFrame:
    """The outer pyramid's violation of the true cone, per m, over optimal answers of pyramid methods."""
    rows = df[(df["cone"] == "pyramid") & (df["pyramid"] == "outer") & (df["status"] == Status.OPTIMAL)]
    rows = rows[rows["cone_violation"].notna() & rows["faces"].notna()]
    if rows.empty:
        return pd.DataFrame()
    return rows.groupby("faces")["cone_violation"].agg(
        median="median", q25=lambda s: s.quantile(0.25), q75=lambda s: s.quantile(0.75), worst="max"
    ).reset_index()


def grouped_quantiles(df: pd.DataFrame, keys: list[str], value: str = "solve_time_median_s") -> pd.DataFrame:
    """Per group of feasible static cells: median and interquartile range of ``value`` over its
    optimal answers (``timed`` rows), their count, the distinct problems they are of and the group's
    cell count. A group whose answers are of fewer than ``MIN_TIMED_CELLS`` distinct problems keeps
    its row with NaN statistics and ``enough`` False, so the report can say which points it left out
    and why: one grasp solved at every m is one problem, not a point (the n = 4 dip of one grasp)."""
    columns = [*keys, "median", "q25", "q75", "count", "problems", "cells", "enough"]
    base = df[df["feasible"] & df["static"]]
    base = base[base[keys].notna().all(axis=1)]
    if base.empty:
        return pd.DataFrame(columns=columns)
    rows = []
    for key, g in base.groupby(keys, sort=True):
        timed = g[g["timed"] & g[value].notna()]
        values = timed[value].to_numpy(float)
        problems = int(timed["problem_id"].nunique())
        enough = problems >= MIN_TIMED_CELLS
        stats = np.quantile(values, [0.5, 0.25, 0.75]) if enough else [np.nan] * 3
        rows.append([*(key if isinstance(key, tuple) else (key,)), *stats, len(values), problems, len(g), enough])
    return pd.DataFrame(rows, columns=columns)


def time_quantiles(df: pd.DataFrame, by: str, cone: str | None = None) -> pd.DataFrame:
    """Median and interquartile range of solve time per method and ``by`` (faces or n), over optimal
    answers on feasible static problems; ``cone`` keeps only methods of that cone."""
    rows = df if cone is None else df[df["cone"] == cone]
    if by == "n":  # only sizes the verdict accepts (and each point of distinct problems)
        rows = rows[rows["n"].isin(accepted_sizes(df))]
    q = grouped_quantiles(rows, ["label", by])
    return q[q["enough"].astype(bool)].drop(columns="enough").reset_index(drop=True)


def omitted_points(df: pd.DataFrame) -> pd.DataFrame:
    """The (method, m, n) grid points that get no time point: fewer than ``MIN_TIMED_CELLS`` optimal
    answers on feasible problems."""
    q = grouped_quantiles(df, ["label", "n", "faces"])
    q = q[~q["enough"].astype(bool)]
    return pd.DataFrame({"method": q["label"], "n": q["n"], "faces": q["faces"], "optimal_feasible": q["count"],
                         "feasible_solves": q["cells"],
                         "why": [f"{c} of {k} solves of feasible problems optimal, of {d} distinct problems (a point "
                                 f"needs {MIN_TIMED_CELLS})"
                                 for c, k, d in zip(q["count"], q["cells"], q["problems"], strict=True)]}
                        ).reset_index(drop=True)


def accepted_sizes(df: pd.DataFrame) -> set[int]:
    """The contact counts n the verdict does not refuse for too few problems: at least
    ``MIN_TIMED_CELLS`` distinct feasible static problems (figures and fits draw only these)."""
    base = df[df["static"] & (df["expected_status"] == "feasible") & df["n"].notna()]
    counts = base.groupby("n")["problem_id"].nunique()
    return {int(n) for n, c in counts.items() if c >= MIN_TIMED_CELLS}


def growth_exponent(quantiles: pd.DataFrame, by: str) -> dict[str, float]:
    """Per method: the slope of log(median time) against log(by), least squares over the grid."""
    slopes = {}
    for label, g in quantiles.groupby("label"):
        g = g[(g[by] > 0) & (g["median"] > 0)]
        if g[by].nunique() >= 2:
            slopes[label] = float(np.polyfit(np.log(g[by]), np.log(g["median"]), 1)[0])
    return slopes


def growth_table(df: pd.DataFrame) -> pd.DataFrame:
    by_m = growth_exponent(time_quantiles(df, "faces", cone="pyramid"), "faces")
    by_n = growth_exponent(time_quantiles(df, "n"), "n")
    labels = sorted(set(by_m) | set(by_n))
    return pd.DataFrame({
        "method": labels,
        "exponent_m": [by_m.get(k, np.nan) for k in labels],
        "exponent_n": [by_n.get(k, np.nan) for k in labels],
    })


def iterative_labels(df: pd.DataFrame) -> list[str]:
    """Methods whose iteration counts vary with the problem (those with a story to tell against m)."""
    it = df[df["timed"] & df["iterations"].notna() & df["static"]]
    counts = it.groupby("label")["iterations"].agg(["max", "nunique"])
    return sorted(counts[(counts["max"] > 1) & (counts["nunique"] > 1)].index)


def iteration_quantiles(df: pd.DataFrame) -> pd.DataFrame:
    labels = iterative_labels(df)
    rows = df[df["label"].isin(labels) & (df["cone"] != "exact")]
    q = grouped_quantiles(rows.assign(iterations=pd.to_numeric(rows["iterations"], errors="coerce")),
                          ["label", "faces"], "iterations")
    return q[q["enough"].astype(bool)][["label", "faces", "median", "q25", "q75"]].reset_index(drop=True)


def problem_classes(df: pd.DataFrame) -> list[tuple[str, str]]:
    """The run's problem classes, (objective kind, cone): methods are compared only within one."""
    if df.empty:
        return []
    pairs = df[["objective_kind", "cone"]].drop_duplicates()
    return sorted((str(o), str(c)) for o, c in pairs.itertuples(index=False))


def class_name(problem_class: tuple[str, str]) -> str:
    objective, cone = problem_class
    what = {"l2": "least-norm ||f||", "sum_normal": "sum of normal forces", "max_normal": "largest normal force",
            "margin_l2": "least norm with a friction margin ||f - c||"}
    return f"{what.get(objective, objective)}, {'exact cone' if cone == 'exact' else 'pyramid'}"


def instance_times(df: pd.DataFrame, problem_class: tuple[str, str] | None = None) -> pd.DataFrame:
    """Per feasible instance (rows) and method of one problem class (columns): the solve time of an
    optimal answer, inf where the method has none (a failure or no cell). An instance is (problem,
    m, pyramid, accuracy, step) for pyramid methods and (problem, accuracy, step) for exact-cone
    ones (their cells at every m are one problem: the median). ``problem_class`` None: every row."""
    df = df[df["expected_status"] == "feasible"]
    if problem_class is not None:
        df = df[(df["objective_kind"] == problem_class[0]) & (df["cone"] == problem_class[1])]
    exact = problem_class is not None and problem_class[1] == "exact"
    key = [c for c in INSTANCE_KEY if not (exact and c in ("faces", "pyramid"))]
    if df.empty:
        return pd.DataFrame()
    keyed = df.assign(**{c: df[c].fillna(-1) for c in key if df[c].dtype.kind == "f"})
    keyed["time"] = np.where(keyed["timed"], keyed["solve_time_median_s"], np.inf)
    wide = keyed.pivot_table(index=key, columns="label", values="time", aggfunc="median" if exact else "min")
    return wide.reindex(columns=method_labels(df)).fillna(np.inf)


def performance_ratios(df: pd.DataFrame, problem_class: tuple[str, str] | None = None) -> pd.DataFrame:
    """Dolan-More: per instance of ``instance_times`` and method, the solve time over the best time
    of any method of the class on that instance; inf where it has no optimal answer. Instances no
    method solved are dropped."""
    wide = instance_times(df, problem_class)
    if wide.empty:
        return wide
    best = wide.min(axis=1)
    wide = wide[np.isfinite(best)]
    best = best[np.isfinite(best)]
    return wide.div(np.maximum(best, 1e-12), axis=0)


def deadline_table(df: pd.DataFrame, budgets_s: tuple[float, ...] = BUDGETS_S) -> pd.DataFrame:
    """Per problem class and method: the share of the class's feasible instances it solves to the
    accuracy preset (an optimal answer after the runner's check) within each budget, from the
    median of the stored repeat times."""
    rows = []
    for problem_class in problem_classes(df):
        times = instance_times(df, problem_class)
        for label in times.columns:
            t = times[label].to_numpy(float)
            row = {"class": class_name(problem_class), "method": label, "instances": len(t)}
            for budget in budgets_s:
                row[f"within_{_budget_key(budget)}"] = float(np.mean(t <= budget)) if len(t) else np.nan
            row["solved"] = float(np.mean(np.isfinite(t))) if len(t) else np.nan
            rows.append(row)
    return pd.DataFrame(rows)


def _budget_key(seconds: float) -> str:
    return f"{seconds * 1e3:g}ms" if seconds >= 1e-3 else f"{seconds * 1e6:g}us"


def exact_reference_times(df: pd.DataFrame) -> pd.DataFrame:
    """Per exact-cone method: the median solve time over its optimal answers on feasible static
    problems (every m is the same problem for it): the reference line of the time-against-m figure."""
    exact = df[df["cone"] == "exact"]
    q = grouped_quantiles(exact.assign(all_m=0), ["label", "all_m"])
    q = q[q["enough"].astype(bool)][["label", "median", "q25", "q75", "count"]].reset_index(drop=True)
    # what the median rests on: its optimal answers among the method's solves of feasible static problems
    feasible = exact[exact["feasible"] & exact["static"]].groupby("label").size()
    return q.assign(feasible=q["label"].map(feasible).fillna(0).astype(int))


def profile_table(ratios: pd.DataFrame, taus: tuple[float, ...] = (1.0, 2.0, 4.0, 10.0, 100.0)) -> pd.DataFrame:
    """Share of instances each method solves within tau times the best time."""
    if ratios.empty:
        return pd.DataFrame()
    return pd.DataFrame(
        {"method": ratios.columns, **{f"tau={t:g}": [(ratios[c] <= t * (1 + 1e-12)).mean() for c in ratios.columns]
                                      for t in taus}}
    )


def run_accuracy(df: pd.DataFrame) -> tuple[str, float]:
    """The run's accuracy preset (its most common one) and that preset's tolerance."""
    accuracy = df["accuracy"].mode().iloc[0] if len(df) and df["accuracy"].ne("").any() else DEFAULT_ACCURACY
    return str(accuracy), ACCURACY.get(str(accuracy), ACCURACY[DEFAULT_ACCURACY])


def pareto_points(df: pd.DataFrame, tolerance: float | None = None) -> pd.DataFrame:
    """Section 5: per problem size n, method and m (exact-cone methods: one point, faces 0): median
    solve time and median |gap to the exact cone| over optimal answers on feasible L2 problems (the
    error a user of the forces sees against physics). The front: going from the fastest point on, a
    point joins it only when it is more accurate than every faster front point by more than
    ``tolerance`` (the accuracy preset's; gaps below it are equal, solver noise, not accuracy)."""
    if tolerance is None:
        _, tolerance = run_accuracy(df)
    rows = df[df["timed"] & (df["objective_kind"] == "l2") & df["cone_gap"].notna() & df["static"]]
    rows = rows[rows["n"].isin(accepted_sizes(df))]  # no point at a size the verdict refuses
    if rows.empty:
        return pd.DataFrame(columns=["n", "label", "faces", "time_s", "error", "pareto"])
    rows = rows.assign(abs_gap=rows["cone_gap"].abs(), faces=np.where(rows["cone"] == "exact", 0, rows["faces"]))
    points = rows.groupby(["n", "label", "faces"], dropna=False).agg(
        time_s=("solve_time_median_s", "median"), error=("abs_gap", "median"),
        count=("problem_id", "nunique")).reset_index()
    points = points[points["count"] >= MIN_TIMED_CELLS].drop(columns="count").reset_index(drop=True)
    points["pareto"] = False
    for _n, g in points.groupby("n"):
        best = np.inf
        order = g.sort_values(["time_s", "error"])
        for idx, err in zip(order.index, order["error"], strict=True):
            if not np.isfinite(best) or err < best - tolerance:
                points.loc[idx, "pareto"] = True
                best = err
    return points


def certificate_table(df: pd.DataFrame, tolerance: float) -> pd.DataFrame:
    """Per method that returns face multipliers: how many of its optimal claims on feasible
    problems its own multipliers certify (the runner's duality gap |gap| <= tolerance, with no
    reference solver), the median and worst |gap| and the worst KKT (stationarity) residual."""
    if "duality_gap" not in df.columns:
        return pd.DataFrame()
    claimed_optimal = df["claimed_status"] == Status.OPTIMAL
    rows = df[claimed_optimal & df["duality_gap"].notna() & (df["expected_status"] == "feasible")]
    out = []
    for label, g in rows.groupby("label", sort=True):
        gap = g["duality_gap"].abs()
        out.append({"method": label, "answers": len(g), "certified": float((gap <= tolerance).mean()),
                    "median_gap": gap.median(), "worst_gap": gap.max(), "worst_kkt": g["kkt_residual"].abs().max()})
    return pd.DataFrame(out)


def trajectory_rows(df: pd.DataFrame) -> pd.DataFrame:
    return df[df["trajectory_step"].notna()]


def step_latency_s(rows: pd.DataFrame) -> pd.Series:
    """What a controller waits for at a step: graspbench's setup, the method's build (or in-place
    update), its solve and its output phase (medians; a phase a store lacks counts 0)."""
    phases = ["setup_time_s", "build_time_median_s", "output_time_median_s"]
    extra = sum(pd.to_numeric(rows[c], errors="coerce").fillna(0.0) for c in phases if c in rows.columns)
    return rows["solve_time_median_s"] + extra


def trajectory_lengths(traj: pd.DataFrame) -> pd.Series:
    """Steps of the trajectory each row belongs to (by its case where the store has one, else by
    family and n): latencies are compared only between trajectories of one length."""
    key = ["case"] if "case" in traj.columns and traj["case"].notna().all() else ["family", "n"]
    return traj.groupby([*key, "label", "faces", "pyramid"], dropna=False)["trajectory_step"].transform("max") + 1


def realtime_table(df: pd.DataFrame) -> pd.DataFrame:
    """Section 6: per method, trajectory length and face count on trajectory rows, per-step latency
    (:func:`step_latency_s`, what a controller waits for each step). A step is answered when its
    outcome is the right one (``solved``: optimal on a feasible step, infeasible on an infeasible
    one, which a controller must learn as promptly); a failed step (any other outcome) never meets
    a deadline. The latency percentiles and iterations are over the optimal steps, as every time
    statistic of the report; the deadline misses over every step."""
    traj = trajectory_rows(df)
    if traj.empty:
        return pd.DataFrame()
    traj = traj.assign(trajectory_steps=trajectory_lengths(traj))
    rows = []
    for (label, length, faces), g in traj.groupby(["label", "trajectory_steps", traj["faces"].fillna(0)], sort=True):
        latency = step_latency_s(g)
        answered = g["solved"] & latency.notna()
        ok = g["timed"] & latency.notna()  # the percentiles, as every time statistic: optimal answers
        lat = latency[ok]
        row = {
            "method": label,
            "trajectory_steps": int(length),
            "faces": faces,
            "steps": len(g),
            "warm": bool(g["warm"].any()),
            "failed_steps": int((~answered).sum()),
            "infeasible_steps": int((answered & g["infeasible"]).sum()),  # answered: rightly reported infeasible
            # what the percentiles rest on: this many steps, each the median of its repeats
            "timed_steps": len(lat),
            "median_repeats": float(pd.to_numeric(g.loc[ok, "repeats"], errors="coerce").median()) if ok.any()
            else np.nan,
            "p50_s": lat.median() if len(lat) else np.nan,
            "p99_s": lat.quantile(0.99) if len(lat) else np.nan,
            "max_s": lat.max() if len(lat) else np.nan,
            "solve_p50_s": g["solve_time_median_s"][ok].median() if ok.any() else np.nan,
        }
        for deadline in DEADLINES_S:
            met = answered & (latency <= deadline)
            row[f"miss_{deadline * 1e3:g}ms"] = 1.0 - met.mean()
        row["median_iterations"] = g.loc[ok, "iterations"].median() if ok.any() else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def paper_table(paper: Mapping[str, Any] | None) -> pd.DataFrame:
    """Section 7: the paper's Examples 1-3 against ours, from ``runners.commands.reproduce.reproduce()``."""
    if not paper:
        return pd.DataFrame()
    rows = []
    for ex in paper.get("examples", []):
        theirs = ex.get("paper") or {}
        number = ex.get("example")
        rows.append({
            "example": number,
            "status": ex.get("status"),
            "steps": ex.get("steps"),
            "paper_steps": theirs.get("steps"),
            "max_steps": ex.get("max_steps"),
            "paper_max_steps": theirs.get("max_steps"),
            "objective": ex.get("objective"),
            "paper_objective": theirs.get("objective"),
            "pyramid_optimum": ex.get("pyramid_optimum"),
            "exact_optimum": ex.get("exact_optimum"),
        })
    return pd.DataFrame(rows)


def paper_forces(paper: Mapping[str, Any] | None) -> pd.DataFrame:
    if not paper:
        return pd.DataFrame()
    rows = []
    for ex in paper.get("examples", []):
        ours, theirs = ex.get("forces"), (ex.get("paper") or {}).get("forces")
        if not ours or not theirs:
            continue
        for i, (f, p) in enumerate(zip(ours, theirs, strict=False), 1):
            ours_text = " ".join(f"{round(v, 2) + 0.0:.2f}" for v in f)  # no "-0.00"
            rows.append({"example": ex.get("example"), "contact": i, "ours": ours_text,
                         "paper": " ".join(f"{v:.2f}" for v in p)})
    return pd.DataFrame(rows)


def environment_table(manifest: Mapping[str, Any]) -> pd.DataFrame:
    """Section 8: one row per provenance item (versions and config are tables of their own)."""
    keys = ["cpu", "cores", "os", "python", "blas", "git_commit", "started", "finished", "jobs",
            "harness_overhead_s"]
    # whatever else the runner records (threads, timing protocol, notes...), after the fixed items
    keys += sorted(k for k in manifest if k not in keys and k not in ("config", "versions", "paper"))
    rows = []
    for key in keys:
        value = manifest.get(key)
        if isinstance(value, Mapping | list | tuple):
            value = json.dumps(value, sort_keys=True, default=str)
        rows.append({"item": key, "value": "not recorded" if value is None else str(value)})
    return pd.DataFrame(rows)


def versions_table(manifest: Mapping[str, Any]) -> pd.DataFrame:
    versions = manifest.get("versions") or {}
    return pd.DataFrame(
        [{"package": str(k), "version": str(v)} for k, v in sorted(versions.items(), key=lambda kv: str(kv[0]))])


def machine_differences(this: Mapping[str, Any], other: Mapping[str, Any]) -> list[str]:
    """What differs between two runs' machines (their manifests) that changes every time: the CPU,
    the CPU count, the worker count; one phrase each."""
    out = []
    for key, what in (("cpu", "CPUs"), ("cores", "core counts"), ("jobs", "job counts"), ("dask", "schedulers")):
        a, b = this.get(key), other.get(key)
        if a is not None and b is not None and a != b:
            out.append(f"{what} ({a} here, {b} there)")
    return out


def compare_table(this: pd.DataFrame, other: pd.DataFrame, same_machine: bool = True) -> pd.DataFrame:
    """Section 9: per method present in either run, this run beside the other, with ratios
    (this / other) and regressions flagged. Where the machines differ (``same_machine`` False) a
    time ratio is the machines' as well: flagged as such, never as a regression."""
    merged = this.merge(other, on="method", how="outer", suffixes=("", "_other"))
    out = pd.DataFrame({"method": merged["method"]})
    for column in ("success_rate", "claims_true", "sgm_time_s", "median_time_s", "worst_objective_error"):
        out[column] = merged[column]
        out[f"{column}_other"] = merged[f"{column}_other"]
    out["sgm_time_ratio"] = merged["sgm_time_s"] / merged["sgm_time_s_other"]
    out["median_time_ratio"] = merged["median_time_s"] / merged["median_time_s_other"]
    flags = []
    for _, r in out.iterrows():
        why = []
        if pd.isna(r["success_rate"]) and pd.notna(r["success_rate_other"]):
            why.append("missing from this run")
        elif pd.isna(r["success_rate_other"]):
            why.append("new")
        else:
            if r["success_rate"] < r["success_rate_other"] - REGRESSION_SUCCESS_DROP:
                why.append("REGRESSION: success rate")
            if r["claims_true"] < r["claims_true_other"] - REGRESSION_SUCCESS_DROP:
                why.append("REGRESSION: status correctness")
            if r["sgm_time_ratio"] > REGRESSION_TIME_RATIO:
                why.append("REGRESSION: time" if same_machine else "slower (other machine: not a regression)")
            err, err_other = r["worst_objective_error"], r["worst_objective_error_other"]
            if pd.notna(err) and (pd.isna(err_other) or err > 10 * max(err_other, 1e-12)) and err > 1e-9:
                why.append("REGRESSION: objective error")
        flags.append("; ".join(why) if why else "ok")
    out["flag"] = flags
    return out.sort_values("method").reset_index(drop=True)


def newly_failed_cells(this: pd.DataFrame, other: pd.DataFrame) -> pd.DataFrame:
    """Cells the other run solved and this one does not (joined on the cell key)."""
    key = [c for c in CELL_KEY if c in this.columns and c in other.columns]
    a = this.assign(**{c: this[c].fillna(-1) for c in key if this[c].dtype.kind == "f"})
    b = other.assign(**{c: other[c].fillna(-1) for c in key if other[c].dtype.kind == "f"})
    joined = a.merge(b[[*key, "solved", "status"]], on=key, suffixes=("", "_other"))
    failed = joined[joined["solved_other"] & ~joined["solved"]]
    return failed[["label", "problem", "faces", "pyramid", "status_other", "status", "message"]].reset_index(drop=True)
