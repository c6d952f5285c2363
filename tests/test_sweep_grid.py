"""The sweep's grid: methods m does not apply to run once per case, per-method budgets, mu drawn
from a range, per-n and per-family case counts, and the reference configuration's coverage."""

from __future__ import annotations

from collections import Counter

import pytest
from graspbench.problems.families import FAMILIES, FEASIBLE
from graspbench.runners.sweep import (
    NO_FACES,
    ConfigError,
    cell_tasks,
    expand_cases,
    load_config,
    validate_config,
)


def _config(**changes: object) -> dict:
    base = {"methods": ["qp-daqp", "socp-ipm"], "families": ["sphere", "fingertips"], "faces": [4, 8],
            "pyramids": ["outer", "inner"], "n": [3], "problems_per_cell": 3}
    return validate_config({**base, **changes})


def test_a_method_m_does_not_apply_to_runs_once_per_case() -> None:
    config = _config()
    cases = expand_cases(config)
    tasks = cell_tasks(config, cases, ["qp-daqp", "socp-ipm"])
    exact = [t for t in tasks if t.method == "socp-ipm"]
    assert len(exact) == len(cases) == 6
    assert {(t.faces, t.pyramid) for t in exact} == {NO_FACES}
    pyramid = [t for t in tasks if t.method == "qp-daqp"]
    assert len(pyramid) == 4 * len(cases) and {t.faces for t in pyramid} == {4, 8}


def test_budgets_cap_cases_repeats_and_limits() -> None:
    config = _config(method_budgets={"qp-*": {"max_cases": 1, "repeats": 3, "time_limit": 0.5}}, repeats=20)
    tasks = cell_tasks(config, expand_cases(config), ["qp-daqp", "socp-ipm"])
    capped = [t for t in tasks if t.method == "qp-daqp"]
    assert Counter(t.family for t in capped) == {"sphere": 4, "fingertips": 4}  # one case each, at 4 grid points
    assert {(t.repeats, t.time_limit) for t in capped} == {(3, 0.5)}
    assert {t.repeats for t in tasks if t.method == "socp-ipm"} == {20}
    config = _config(n=[3, 5], method_budgets={"qp-daqp": {"max_n": 4}})
    tasks = cell_tasks(config, expand_cases(config), ["qp-daqp", "socp-ipm"])
    assert {t.n for t in tasks if t.method == "qp-daqp"} == {3} and {t.n for t in tasks} == {3, 5}


def test_mu_range_and_counts() -> None:
    config = _config(mu_range=[0.2, 1.0], n=[2, 3], problems_per_n={"2": 5}, family_counts={"sphere": 2})
    cases = expand_cases(config)
    counts = Counter((c.family, c.n) for c in cases)
    assert counts == {("fingertips", 2): 5, ("fingertips", 3): 3, ("sphere", 3): 2}
    mus = [c.mu for c in cases]
    assert all(0.2 <= mu <= 1.0 for mu in mus) and len(set(mus)) == len(mus)
    assert all(min(c.problems[0].grasp.mu) == c.mu for c in cases)


@pytest.mark.parametrize("changes, message", [
    ({"mu_range": [1.0, 0.2]}, "mu_range must have 0 < lo <= hi"),
    ({"mu_range": [0.5]}, "mu_range must be"),
    ({"problems_per_n": {"two": 3}}, "not a contact count"),
    ({"problems_per_n": {"2": 0}}, r"problems_per_n\.2 must be an integer"),
    ({"family_counts": {"nope": 2}}, "unknown family"),
    ({"method_budgets": {"qp-daqp": {"repeat": 2}}}, "unknown budget key"),
    ({"method_budgets": {"qp-daqp": {"time_limit": -1}}}, "must be a number of seconds"),
])
def test_bad_grid_extras_are_one_line_errors(changes: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        _config(**changes)


def test_the_reference_has_30_feasible_static_problems_at_every_size() -> None:
    """By construction, before any solve: the cases labelled feasible of every (n, m) point."""
    config = load_config("reference")
    assert config["n"] == [2, 3, 4, 5, 6, 8, 12, 16] and config["faces"] == [4, 8, 16, 32, 64]
    assert config["pyramids"] == ["outer", "inner"] and config["set_cases"] == 0
    feasible = Counter()
    for case in expand_cases(config):
        if not case.trajectory and case.expected == FEASIBLE and case.family in FAMILIES:
            feasible[case.n] += len(set(case.ids))
    assert all(feasible[n] >= 30 for n in config["n"]), feasible
    assert feasible[2] > 30 and feasible[3] > 30
