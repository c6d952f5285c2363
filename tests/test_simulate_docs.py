"""The README's and docs/simulate.md's numbers on the closed-loop run are the committed run's
(results/reference/simulate/shadow-block.json): a rerun that changes them fails here until the prose
follows."""

from __future__ import annotations

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUN = ROOT / "results" / "reference" / "simulate" / "shadow-block.json"


def _rows() -> dict[tuple[str, str, float, str], dict]:
    rows = json.loads(RUN.read_text())["rows"]
    return {(r["method"], json.dumps(r["options"], sort_keys=True), r["safety"], r["contact_model"]): r for r in rows}


def _text(path: Path) -> str:
    return re.sub(r"\s+", " ", path.read_text())


EXACT, OUTER4 = "{}", json.dumps({"faces": 4, "pyramid": "outer"}, sort_keys=True)


def test_the_readme_quotes_the_committed_run() -> None:
    rows = _rows()
    readme = _text(ROOT / "README.md")
    commanded = rows[("socp-clarabel", EXACT, 1.0, "scene")]["predicted_feasible"]
    assert f"On the {commanded} settled grasps every method commands" in readme
    assert all(r["predicted_feasible"] == commanded for r in rows.values())
    held = rows[("socp-clarabel", EXACT, 1.0, "elliptic")]["held"]
    outer = rows[("qp-clarabel", OUTER4, 1.0, "elliptic")]["held"]
    assert f"exact-cone least-norm answer holds all {held}" in readme and held == commanded
    assert f"outer 4-face pyramid's {outer}" in readme
    grasps = json.loads(RUN.read_text())["grasps"]
    outside = sum(
        g["commanded"] and g["commanded_margin"] < -1e-9
        for g in grasps
        if g["method"] == "qp-clarabel" and g["options"] == {"faces": 4, "pyramid": "outer"}
        and g["safety"] == 1.0 and g["contact_model"] == "scene"
    )  # fmt: skip
    assert f"({outside} of its answers leave the true cone)" in readme
    plain = [rows[("socp-clarabel", EXACT, s, "scene")]["held"] for s in (1.0, 0.8)]
    margin = [rows[("socp-margin", EXACT, s, "scene")]["held"] for s in (1.0, 0.8)]
    assert f"least-norm answer holds {plain[0]} at s = 1 and {plain[1]} at s = 0.8" in readme
    assert f"the margin objective (`socp-margin`) {margin[0]} and {margin[1]}" in readme
    errors = [r["median_force_error"] for r in rows.values() if r["safety"] == 1.0]
    assert f"a median {round(100 * min(errors))}-{round(100 * max(errors))} %" in readme


def test_docs_simulate_quotes_the_committed_run() -> None:
    rows = _rows()
    doc = _text(ROOT / "docs" / "simulate.md")
    plain = [rows[("socp-clarabel", EXACT, s, "scene")]["held"] for s in (1.0, 0.9, 0.8)]
    n = rows[("socp-clarabel", EXACT, 1.0, "scene")]["predicted_feasible"]
    assert f"holds {plain[0]}/{n} at s = 1, {plain[1]}/{n} at 0.9, {plain[2]}/{n} at 0.8" in doc
    outer = [rows[("qp-clarabel", OUTER4, s, "elliptic")]["held"] for s in (1.0, 0.8)]
    assert f"holds {outer[0]}/{n} at m = 4" in doc and f"s = 0.8 ({outer[1]}/{n})" in doc
