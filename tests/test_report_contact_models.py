"""The report's contact-model section (report/contact_models.py): sections 1-11 read point-contact
rows only; unsupported cells are counted apart, never as failures; the point-vs-soft twins."""

from __future__ import annotations

import numpy as np
import pandas as pd
from graspbench.report import contact_models, tables


def _rows() -> pd.DataFrame:
    base = {"n": 3, "mu": 0.5, "faces": 8, "pyramid": "outer", "accuracy": "mid", "cone": "pyramid",
            "objective_kind": "l2", "expected_status": "feasible", "options": "{}", "warm": False,
            "solve_time_median_s": 1e-5}  # fmt: skip
    rows = []
    for i in range(4):
        rows.append({**base, "problem_id": f"p{i}", "family": "sphere", "contact_model": "point",
                     "method": "qp-daqp", "status": "optimal"})  # fmt: skip
        rows.append({**base, "problem_id": f"s{i}", "family": "soft-sphere", "contact_model": "soft",
                     "method": "qp-daqp", "status": "optimal", "point_feasible": i != 0,
                     "point_optimum": None if i == 0 else 2.0, "reference_exact_objective": 1.5 + 0.1 * i})  # fmt: skip
        rows.append({**base, "problem_id": f"s{i}", "family": "soft-sphere", "contact_model": "soft",
                     "method": "dual-active-set", "status": "unsupported"})  # fmt: skip
    return tables.prepare(pd.DataFrame(rows))


def test_sections_1_to_11_see_point_rows_only() -> None:
    df = _rows()
    point = contact_models.point_rows(df)
    assert set(point["problem_id"]) == {"p0", "p1", "p2", "p3"} and "unsupported" not in set(point["status"])


def test_unsupported_cells_are_counted_apart_and_not_as_failures() -> None:
    counts = contact_models._model_counts(_rows()).set_index("contact_model")
    assert counts.loc["soft", "unsupported"] == 4 and counts.loc["soft", "solved"] == 1.0
    assert contact_models._unsupported(_rows()).set_index("method").loc["dual-active-set", "soft"] == 4


def test_the_twin_table_counts_point_infeasible_grasps_and_the_lowering() -> None:
    twins = contact_models.twin_table(_rows()).set_index("family")
    row = twins.loc["soft-sphere"]
    assert row["problems"] == 4 and row["twin_infeasible"] == 0.25 and row["compared"] == 3
    assert np.isclose(row["median_lowering"], 1 - 1.7 / 2.0) and np.isclose(row["largest_lowering"], 1 - 1.6 / 2.0)


def test_the_section_renders_without_references() -> None:
    section = contact_models.contact_model_section(_rows(), None)
    names = [getattr(b, "name", None) for b in section.blocks]
    assert "contact-models" in names and "unsupported" in names and "point-vs-soft" in names
