"""One story across the report's tables: per population (cold static solves, warm trajectory steps)
every section that names a fastest method names the same one; the verdict's stability between the
halves of the repeats; --compare across machines flags no time regression."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from graspbench.report import Run, tables, write_report
from graspbench.report import verdict as verdict_mod

_spec = importlib.util.spec_from_file_location(
    "report_synthetic_story", Path(__file__).parent / "fixtures" / "report" / "synthetic.py")
synthetic = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(synthetic)

# cold: "fast-cold" is faster; warm steps: "fast-warm" is (as socp-ipm was against dual-exact-newton)
COLD_S = {"fast-cold": 10e-6, "fast-warm": 40e-6}
WARM_S = {"fast-cold": 30e-6, "fast-warm": 5e-6}


def _row(method: str, pid: str, n: int, seconds: float, step: float | None, family: str) -> dict:
    return {
        "problem_id": pid, "problem": pid, "case": pid if step is None else f"{family}-n{n}", "family": family,
        "n": n, "mu": 0.5, "faces": 0, "pyramid": "exact", "method": method, "method_family": "newton",
        "cone": "exact", "objective_kind": "l2", "options": "{}", "accuracy": "mid", "status": "optimal",
        "claimed_status": "optimal", "expected_status": "feasible", "status_correct": True, "message": "",
        "objective": 1.0, "reference_exact_objective": 1.0, "cone_gap": 1e-9, "cone_violation": 0.0,
        "equilibrium_residual": 1e-12, "solve_time_min_s": seconds * 0.9, "solve_time_median_s": seconds,
        "solve_time_p90_s": seconds * 1.1, "solve_time_half_a_s": seconds, "solve_time_half_b_s": seconds,
        "setup_time_s": 1e-6, "repeats": 20, "iterations": 5, "warm": step is not None and step > 0,
        "trajectory_step": step, "worker_jobs": 1,
    }


def _results() -> pd.DataFrame:
    rng = np.random.default_rng(0)
    rows = []
    for n in (3, 4):
        for k in range(6):
            for method, seconds in COLD_S.items():
                rows.append(_row(method, f"s{n}-{k}", n, seconds * rng.uniform(0.95, 1.05), None, "sphere"))
    for step in range(12):
        for method, seconds in WARM_S.items():
            rows.append(_row(method, f"t-{step}", 4, seconds * rng.uniform(0.95, 1.05), float(step), "trajectory"))
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def story(tmp_path_factory: pytest.TempPathFactory) -> dict[str, pd.DataFrame]:
    out = tmp_path_factory.mktemp("story")
    write_report(Run(_results(), synthetic.make_manifest(), "story"), out)
    return {p.stem: pd.read_csv(p) for p in (out / "tables").glob("*.csv")}


def _best(summary: pd.DataFrame) -> set[str]:
    return set(summary.loc[summary["sgm_ratio"] == summary["sgm_ratio"].min(), "method"])


def test_every_section_names_one_winner_per_population(story: dict[str, pd.DataFrame]) -> None:
    cold = {
        "summary": _best(story["summary"]),
        "verdict": set(story["verdict"]["method"]),
        "pick": set(story["pick"].loc[story["pick"]["population"] == "cold", "method"]),
        "profile": set(story["profile"].loc[story["profile"]["tau=1"] == story["profile"]["tau=1"].max(), "method"]),
    }
    warm = {
        "summary-warm": _best(story["summary-warm"]),
        "verdict-warm": set(story["verdict-warm"]["method"]),
        "pick": set(story["pick"].loc[story["pick"]["population"] == "warm", "method"]),
    }
    assert all(names == {"fast-cold"} for names in cold.values()), cold
    assert all(names == {"fast-warm"} for names in warm.values()), warm
    assert set(story["verdict-warm"]["family"]) == {"trajectory"}


def test_label_agreement_counts_the_rows_whose_halves_agree() -> None:
    df = tables.prepare(_results())
    agreement = verdict_mod.label_agreement(df)
    assert len(agreement) == 2 and agreement["agree"].all()
    # at n = 4 the second half of the repeats reverses the order: that row's label is not supported
    results = _results()
    swap = (results["n"] == 4) & results["trajectory_step"].isna()
    results.loc[swap & (results["method"] == "fast-cold"), "solve_time_half_b_s"] = 80e-6
    agreement = verdict_mod.label_agreement(tables.prepare(results)).set_index("n")
    assert bool(agreement.loc[3, "agree"]) and not bool(agreement.loc[4, "agree"])
    assert agreement.loc[4, "method_b"] == "fast-warm"
    assert verdict_mod.agreement_summary(agreement.reset_index())["agree"].tolist() == [1, 0]


def test_a_store_without_halves_has_no_agreement() -> None:
    df = tables.prepare(_results().drop(columns=list(verdict_mod.HALF_COLUMNS)))
    assert verdict_mod.label_agreement(df).empty


def test_compare_across_machines_flags_no_time_regression() -> None:
    df = tables.prepare(_results())
    summary = tables.summary_table(df[df["static"]], {"config": {"time_limit": 1.0}})
    slower = tables.prepare(_results().assign(solve_time_median_s=lambda d: d["solve_time_median_s"] * 3))
    other = tables.summary_table(slower[slower["static"]], {"config": {"time_limit": 1.0}})
    # this run 3x slower than the other
    same = tables.compare_table(other, summary, same_machine=True)
    assert same["flag"].str.contains("REGRESSION: time").all()
    moved = tables.compare_table(other, summary, same_machine=False)
    assert not moved["flag"].str.contains("REGRESSION").any()
    assert moved["flag"].str.contains("not a regression").all()
    assert tables.machine_differences({"cpu": "A", "jobs": 1}, {"cpu": "B", "jobs": 2}) == [
        "CPUs (A here, B there)", "job counts (1 here, 2 there)"]
    assert tables.machine_differences({"cpu": "A", "jobs": 1}, {"cpu": "A", "jobs": 1}) == []
