"""The report's pick table (report/pick.py): the fastest setting that reaches a target on every problem."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pandas as pd
from graspbench.report import tables
from graspbench.report.pick import (
    README_BEGIN,
    README_END,
    TARGETS,
    pick_markdown,
    pick_shown,
    pick_table,
    replace_pick,
)

_spec = importlib.util.spec_from_file_location(
    "report_synthetic", Path(__file__).parent / "fixtures" / "report" / "synthetic.py")
synthetic = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(synthetic)


def _prepared(results: pd.DataFrame) -> pd.DataFrame:
    return tables.prepare(results)


def test_a_pick_reaches_its_target_on_every_problem_and_is_the_fastest_that_does() -> None:
    df = _prepared(synthetic.make_results(seed=1, problems_per_size=4))
    picks = pick_table(df)
    assert set(picks["target"]) == set(TARGETS) and set(picks["population"]) <= {"cold", "warm"}
    for row in picks[picks["method"] != ""].itertuples():
        population = df[df["trajectory_step"].isna()] if row.population == "cold" else df[df["trajectory_step"].notna()]
        at_n = population[(population["n"] == row.n) & (population["objective_kind"] == "l2")
                          & population["expected_status"].isin(["feasible", "infeasible"])]
        where = at_n["label"] == row.method
        if row.where != "exact":
            faces, pyramid = row.where.split(" ")
            where &= (at_n["faces"] == int(faces)) & (at_n["pyramid"] == pyramid)
        mine = at_n[where]
        feasible = mine[mine["expected_status"] == "feasible"]
        assert set(mine["problem_id"]) == set(at_n["problem_id"])
        assert (feasible["status"] == "optimal").all() and (feasible["cone_gap"].abs() <= row.target).all()
        per_problem = feasible.groupby("problem_id")["solve_time_median_s"].median()
        assert row.solve_median_s == per_problem.median()
    # a looser target is never slower to reach than a tighter one
    for (n, population), g in picks[picks["method"] != ""].groupby(["n", "population"]):
        medians = g.sort_values("target")["solve_median_s"].tolist()
        assert medians == sorted(medians, reverse=True), (n, population, medians)


def test_no_pick_says_why() -> None:
    df = _prepared(synthetic.make_results(seed=1, problems_per_size=1))
    picks = pick_table(df)
    assert (picks.loc[picks["method"] == "", "why"] != "").all()


ROOT = Path(__file__).resolve().parents[1]


def test_the_readme_pick_table_is_the_reference_reports() -> None:
    """The README's pick block is written by `make reference` (report --readme); a hand edit, or a
    reference regenerated without it, shows here."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    picks = pd.read_csv(ROOT / "results" / "reference" / "tables" / "pick.csv")
    assert replace_pick(readme, picks) == readme, "README pick block != reference: run make reference"
    assert pick_markdown(picks) in readme


def test_the_pick_block_is_replaced_between_its_markers_only() -> None:
    picks = pick_shown(pick_table(_prepared(synthetic.make_results(seed=2, problems_per_size=4))))
    text = f"# top\n\nprose\n\n{README_BEGIN}\nOLD-BLOCK\n{README_END}\n\nafter\n"
    new = replace_pick(text, picks)
    assert new.startswith("# top\n\nprose\n\n") and new.endswith(f"{README_END}\n\nafter\n") and "OLD-BLOCK" not in new
    assert replace_pick(new, picks) == new  # idempotent
    try:
        replace_pick("no markers", picks)
    except ValueError as err:
        assert "pick markers" in str(err)
    else:
        raise AssertionError("a text without markers was accepted")
