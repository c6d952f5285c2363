"""The report's section on the contact models beyond point contacts (issue 22): soft fingers,
normal-force bounds and joint-torque rows.

Sections 1-11 are of point-contact problems; this one holds every other contact model: the cells
per model and the ``unsupported`` ones (a method that cannot express a model is never run on it:
counted apart, never as a failure), the verdict per contact model, the soft-finger cone's
linearization error against m with its bracket, and the point-contact twins of the soft families'
grasps (how often torsion makes a grasp hold, how much it lowers the least-norm objective).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from graspbench.problems.contract import BRACKET_TOLERANCE, Status

from . import figures, tables
from . import verdict as verdict_mod
from .formats import _pct, _sci, _us
from .render import Figure, Section, Table, Text

TITLE = "12. Contact models: soft fingers, force limits, joint torques"
POINT = ("point", "")


def point_rows(df: pd.DataFrame) -> pd.DataFrame:
    """The rows sections 1-11 read: point-contact problems, without unsupported cells."""
    model = df["contact_model"] if "contact_model" in df.columns else pd.Series("point", index=df.index)
    return df[model.isin(POINT) & (df["status"] != Status.UNSUPPORTED)]


def point_refs(refs: pd.DataFrame | None, df: pd.DataFrame) -> pd.DataFrame | None:
    """The references of point-contact problems (the soft ones' bracket is this section's)."""
    if refs is None or refs.empty:
        return refs
    return refs[refs["problem_id"].isin(set(point_rows(df)["problem_id"]))]


def _model_counts(df: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for model, g in df.groupby("contact_model", sort=True):
        unsupported = g["status"] == Status.UNSUPPORTED
        run = g[~unsupported]
        rows.append({
            "contact_model": model or "point", "problems": g["problem_id"].nunique(), "cells": len(g),
            "unsupported": int(unsupported.sum()), "methods_run": run["method"].nunique(),
            "solved": float(run["solved"].mean()) if len(run) else np.nan,
        })
    return pd.DataFrame(rows)


def _unsupported(df: pd.DataFrame) -> pd.DataFrame:
    part = df[df["status"] == Status.UNSUPPORTED]
    if part.empty:
        return pd.DataFrame()
    table = part.groupby(["method", "contact_model"]).size().unstack(fill_value=0)
    return table.reset_index()


def _verdicts(df: pd.DataFrame) -> pd.DataFrame:
    parts = []
    for model, g in df[~df["contact_model"].isin(POINT) & (df["status"] != Status.UNSUPPORTED)].groupby(
        "contact_model", sort=True
    ):
        verdict = verdict_mod.verdict_table(g)
        if len(verdict):
            parts.append(verdict.assign(contact_model=model))
    if not parts:
        return pd.DataFrame()
    v = pd.concat(parts, ignore_index=True)
    return pd.DataFrame({
        "contact_model": v["contact_model"], "n": v["n"],
        "m": [("exact" if p == "exact" else str(int(f))) for f, p in zip(v["faces"], v["pyramid"], strict=True)],
        "pyramid": v["pyramid"], "accuracy": v["accuracy"],
        "problems": [f"{a} + {b} infeasible" for a, b in zip(v["feasible"], v["infeasible"], strict=True)],
        "reliable": v["reliable_methods"], "method": v["method"], "median_s": v["median_s"],
        "worst_error": v["worst_error"], "runner_up": v["runner_up"],
    })


def twin_table(df: pd.DataFrame) -> pd.DataFrame:
    """Per soft family: its grasps with and without torsion. ``twin_infeasible``: the share of
    grasps whose point-contact twin cannot hold the wrench (torsion is what holds them);
    ``median_lowering``/``largest_lowering``: 1 - J_soft / J_point over grasps both hold, J_soft the
    certified exact reference ||W f||, J_point the twin's exact optimum (Clarabel at generation)."""
    rows = df[df["point_feasible"].notna()].drop_duplicates("problem_id")
    out = []
    for family, g in rows.groupby("family", sort=True):
        infeasible = ~g["point_feasible"].astype(bool)
        both = g[g["point_feasible"].astype(bool) & (g["reference_exact_objective"] > 0) & (g["point_optimum"] > 0)]
        lowering = 1.0 - both["reference_exact_objective"] / both["point_optimum"]
        out.append({
            "family": family, "problems": len(g), "twin_infeasible": float(infeasible.mean()),
            "compared": len(both), "median_lowering": float(lowering.median()) if len(both) else np.nan,
            "largest_lowering": float(lowering.max()) if len(both) else np.nan,
        })
    return pd.DataFrame(out)


def mujoco_table(df: pd.DataFrame, refs: pd.DataFrame | None) -> pd.DataFrame:
    """Per family: (J_mujoco - J_exact) / J_exact over the soft problems with both references
    certified, and the count of grasps the exact cone holds and MuJoCo's pyramid does not."""
    if refs is None or refs.empty or "pyramid" not in refs.columns:
        return pd.DataFrame()
    mj = refs[refs["pyramid"] == "mujoco"].set_index("problem_id")
    exact = refs[refs["pyramid"] == "exact"].set_index("problem_id")
    if mj.empty:
        return pd.DataFrame()
    families = df.drop_duplicates("problem_id").set_index("problem_id")["family"]
    rows = []
    for family, ids in families[families.index.isin(mj.index)].groupby(families):
        errors, lost = [], 0
        for pid in ids.index:
            if pid not in exact.index or exact.loc[pid, "status"] != Status.OPTIMAL:
                continue
            if mj.loc[pid, "status"] == Status.INFEASIBLE:
                lost += 1
            elif mj.loc[pid, "status"] == Status.OPTIMAL:
                errors.append(float(mj.loc[pid, "objective"]) / float(exact.loc[pid, "objective"]) - 1.0)
        rows.append({"family": family, "problems": len(errors) + lost,
                     "median_error": float(np.median(errors)) if errors else np.nan,
                     "worst_error": float(np.max(errors)) if errors else np.nan, "lost": lost})  # fmt: skip
    return pd.DataFrame(rows)


def contact_model_section(df: pd.DataFrame, refs: pd.DataFrame | None) -> Section:
    s = Section("contact-models", TITLE)
    others = df[~df["contact_model"].isin(POINT) | (df["status"] == Status.UNSUPPORTED)]
    if others.empty:
        return s.add(Text("This run has only point-contact problems (families such as soft-sphere, soft-pinch, "
                          "bounded-fingertips, stance and stance-patch add the other models; docs/formats.md)."))
    s.add(Text("Sections 1-11 are of point-contact problems. Here: every contact model of the run, the cells a "
               "method could not express (unsupported: never run, not counted as failures; `graspbench list "
               "methods` shows what each supports) and the share of the others solved right."))
    s.add(Table("contact-models", _model_counts(df), formats={"solved": _pct},
                headers={"contact_model": "contact model", "methods_run": "methods run", "solved": "solved"}))
    unsupported = _unsupported(df)
    if len(unsupported):
        s.add(Text("Unsupported cells per method and contact model:"))
        s.add(Table("unsupported", unsupported))
    verdicts = _verdicts(df)
    if len(verdicts):
        s.add(Text("The verdict per contact model, as in section 1: the fastest least-norm method that solved every "
                   "feasible problem of the grid point and detected every infeasible one, among the methods that "
                   "support the model; worst error against the exact cone of the model."))
        s.add(Table("verdict-contact-models", verdicts, formats={"median_s": _us, "worst_error": _sci},
                    headers={"contact_model": "contact model", "reliable": "reliable methods",
                             "median_s": "median solve (us)", "worst_error": "worst error vs exact cone",
                             "runner_up": "runner-up"}))
    _soft_accuracy(s, df, refs)
    mujoco = mujoco_table(df, refs)
    if len(mujoco):
        s.add(Text("MuJoCo's pyramidal soft cone (edges fn e_n +- mu_i e_i, what cone=\"pyramidal\" simulates; "
                   "an inner approximation with fixed faces): the relative error of its certified least-norm "
                   "optimum against the exact soft cone's, per family, and how many grasps it cannot hold that the "
                   "exact cone holds."))
        s.add(Table("mujoco-cone", mujoco, formats={"median_error": _sci, "worst_error": _sci},
                    headers={"median_error": "median error", "worst_error": "worst error",
                             "lost": "held by the exact cone, not by MuJoCo's"}))
    twins = twin_table(df)
    if len(twins):
        s.add(Text("Point contacts against soft fingers on the same grasps: each soft family's grasp beside its "
                   "twin without torsion. How often the twin cannot hold the wrench (torsion turns it feasible), "
                   "and how much torsion lowers the least-norm objective where both hold (1 - J_soft / J_point; "
                   "J_soft certified, J_point Clarabel's at generation, uncertified)."))
        s.add(Table("point-vs-soft", twins, formats={"twin_infeasible": _pct, "median_lowering": _pct,
                                                     "largest_lowering": _pct},
                    headers={"twin_infeasible": "twin infeasible", "compared": "both hold",
                             "median_lowering": "median lowering of ||f||", "largest_lowering": "largest lowering"}))
    return s


def _soft_accuracy(s: Section, df: pd.DataFrame, refs: pd.DataFrame | None) -> None:
    soft = df[df["contact_model"].str.contains("soft") & (df["status"] != Status.UNSUPPORTED)]
    if soft.empty:
        return
    _, tolerance = tables.run_accuracy(soft)
    errors = tables.linearization_error(soft)
    ids = set(soft["problem_id"])
    bracket = tables.bracket_table(None if refs is None else refs[refs["problem_id"].isin(ids)])
    brackets = tables.bracket_summary(bracket)
    if errors.empty and bracket.empty:
        s.add(Text("The soft-finger problems of this run have no pyramid solves with reference optima: no "
                   "linearization error."))
        return
    s.add(Text(
        "Soft-finger cone: the relative error of ||W f|| of the linearized optimum against the exact soft cone's, "
        "for the outer polyhedron (a relaxation: it can only lower the optimum) and the inner one (a restriction: "
        "only raise it), at face count m (2m faces per soft contact; problems/soft_cone.py proves both). Every "
        "grasp obeys J_exact(mu R, mu_t R) <= J_outer(m) <= J_exact <= J_inner(m) <= J_exact(mu / R, mu_t / R), R "
        "the circumradius of the 2m directions' polytope; point contacts of a mixed grasp take their own factors "
        "(section 3). Its width, from exact references at the scaled coefficients, bounds the error; dashed: the "
        "worst width over problems."))
    s.add(Figure("soft-accuracy-vs-m", figures.render_png(figures.soft_accuracy_vs_faces, errors, brackets, tolerance),
                 "Soft-finger cone: linearization error against m (log-log) and the bracket's worst width"))
    if len(brackets):
        checked, held = int(brackets["checked"].sum()), int(brackets["holds"].sum())
        s.add(Text(f"The soft bracket, checked on {checked} (problem, m, polyhedron) triples to a relative "
                   f"{BRACKET_TOLERANCE:g}: it holds on {held}."))
        s.add(Table("soft-bracket", brackets, formats={"worst_error": _sci, "median_width": _sci, "worst_width": _sci},
                    headers={"faces": "m", "worst_error": "worst |error|", "median_width": "median bracket width",
                             "worst_width": "worst bracket width"}))
