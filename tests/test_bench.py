"""`graspbench bench --json` reports every performance target (structure only: timings are never
pass/fail conditions in tests)."""

import json

import pytest
from graspbench.runners.cli import main

pytestmark = pytest.mark.slow  # the bench runs its targets

pytest.importorskip("numba")


def test_bench_json_lists_every_target(capsys):
    assert main(["bench", "--quick", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    names = " | ".join(r["target"] for r in rows)
    needles = ("harness overhead", "setup", "numba speed-up", "DAQP", "cold", "warm", "batched", "growth",
               "dual-exact-newton", "qp-osqp solve through graspbench / its bare call", "bare kernel call",
               "real-time whole call", "real-time trajectory step", "Clarabel's whole call, its faster form")
    for needle in needles:
        assert needle in names
    for row in rows:
        assert set(row) >= {"target", "measured", "goal", "met"}
        assert isinstance(row["met"], bool) and row["measured"] == row["measured"]  # not NaN


def test_bench_only_measures_the_groups_asked_for(capsys):
    assert main(["bench", "--quick", "--json", "--only", "realtime"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert rows and all(r["target"].startswith("real-time") for r in rows)
    assert main(["bench", "--only", "realtime,nonesuch"]) == 2
    assert "unknown bench group 'nonesuch'" in capsys.readouterr().err


def test_bench_table_replaces_only_the_generated_part_of_the_readme(tmp_path):
    from graspbench.runners.bench.readme import README_BEGIN, README_END

    rows = [
        {"target": "harness overhead", "measured": 0.1, "goal": 1.0, "met": True, "unit": "us", "detail": "null"},
        {"target": "growth of x", "measured": 0.4, "goal": None, "met": True, "unit": "", "detail": "fit"},
        {"target": "qp-x / bare call", "measured": 1.3, "goal": 1.15, "met": False, "unit": "x", "detail": "slow"},
    ]
    saved = tmp_path / "bench.json"
    saved.write_text(json.dumps(rows))
    readme = tmp_path / "README.md"
    readme.write_text(f"# top\n\nprose stays\n\n{README_BEGIN}\nold table\n{README_END}\n\nafter\n")
    assert main(["bench", "--readme", str(readme), "--from-json", str(saved)]) == 0
    text = readme.read_text()
    assert "old table" not in text and text.startswith("# top\n\nprose stays\n") and text.endswith("after\n")
    assert "| harness overhead [1] | 0.1us | <= 1us | yes |" in text
    assert "| growth of x [2] | 0.4 | reported | - |" in text and "| **no** |" in text
    assert "3. slow" in text
    once = text
    assert main(["bench", "--readme", str(readme), "--from-json", str(saved)]) == 0
    assert readme.read_text() == once  # idempotent
    readme.write_text("no markers\n")
    assert main(["bench", "--readme", str(readme), "--from-json", str(saved)]) == 2
