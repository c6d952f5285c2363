"""Problem sets: the manifest's validation (one-line errors, exit 2), loading cases and
trajectories, ``run --set``, ``list families`` and the stored references' marks."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
from graspbench.problems import load_problem, problem_to_dict
from graspbench.problems.paper import paper_example, paper_rotation
from graspbench.problems.sets import SETS_DIR, committed_sets, find_set, load_set, pick_cases
from graspbench.runners.cli import main
from graspbench.runners.store import load_results
from graspbench.runners.sweep import apply_overrides, expand_cases, load_config

PAPER_SET = SETS_DIR / "paper-published"


def _manifest(**changes: object) -> dict:
    manifest = {
        "format": "graspbench-problem-set/1",
        "name": "tiny",
        "description": "two problems and a three-step trajectory",
        "source": "the paper's grasp",
        "citation": "none",
        "licence": "MIT",
        "command": "tests/test_sets.py",
        "problems": ["a.json", "rot-0.json", "rot-1.json", "rot-2.json"],
        "references": [
            {"problem": "a.json", "cone": "exact", "status": "optimal", "objective": 2.538167561928809,
             "mark": "verified", "source": "socp-clarabel and socp-scs"},
        ],
    }  # fmt: skip
    manifest.update(changes)
    return manifest


def _write_set(folder: Path, manifest: dict) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    doc = problem_to_dict(paper_example(1))
    doc["metadata"] = {"case": "a"}
    (folder / "a.json").write_text(json.dumps(doc))
    for k, problem in enumerate(paper_rotation(3)):
        doc = problem_to_dict(problem)
        doc["metadata"] = {"case": "rot", "step": k}
        (folder / f"rot-{k}.json").write_text(json.dumps(doc))
    (folder / "manifest.json").write_text(json.dumps(manifest))
    return folder


def test_a_set_loads_its_cases_and_trajectories(tmp_path: Path) -> None:
    problem_set = load_set(_write_set(tmp_path / "tiny", _manifest()))
    assert problem_set.name == "tiny" and problem_set.problem_count == 4
    assert [(c.name, c.trajectory, len(c.problems)) for c in problem_set.cases] == [("a", False, 1), ("rot", True, 3)]
    assert [p.metadata["step"] for p in problem_set.cases[1].problems] == [0, 1, 2]
    assert problem_set.contact_range() == (3, 3)
    assert pick_cases(problem_set, 1) == problem_set.cases[:1]
    assert pick_cases(problem_set, 0) == problem_set.cases


def test_pick_cases_spreads_over_the_set(tmp_path: Path) -> None:
    problem_set = find_set("paper-published")
    assert len(pick_cases(problem_set, 2)) == 2
    assert len(pick_cases(problem_set, 5)) == len(problem_set.cases)


BAD_MANIFESTS = [
    ({"licence": None}, "licence"),
    ({"format": "v2"}, "format"),
    ({"extra": 1}, "extra: unknown field"),
    ({"name": "Bad Name"}, "name"),
    ({"name": "sphere"}, "generated family"),
    ({"problems": []}, "problems"),
    ({"problems": ["../escape.json"]}, "problems[0]"),
    ({"problems": ["a.json", "a.json"]}, "listed twice"),
    ({"problems": ["a.json", "missing.json"]}, "'missing.json' is listed but not in"),
    ({"problems": ["a.json", "rot-0.json", "rot-1.json"], "references": [{"problem": "zzz.json"}]}, "references[0]"),
    ({"references": [{**_manifest()["references"][0], "mark": "maybe"}]}, "mark"),
    ({"references": [{**_manifest()["references"][0], "objective": None}]}, "objective"),
    ({"references": [{**_manifest()["references"][0], "cone": "outer"}]}, "faces"),
    ({"references": [{**_manifest()["references"][0], "status": "infeasible"}]}, "objective null"),
]


@pytest.mark.parametrize(("change", "expected"), BAD_MANIFESTS)
def test_a_bad_manifest_is_a_one_line_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], change: dict, expected: str
) -> None:
    manifest = _manifest()
    for key, value in change.items():
        if value is None:
            manifest.pop(key)
        else:
            manifest[key] = value
    folder = _write_set(tmp_path / "bad", manifest)
    capsys.readouterr()
    assert main(["check-set", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("graspbench: error: ") and expected in err, err
    out = tmp_path / "run"
    assert main(["run", "--set", str(folder), "--methods", "qp-daqp", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expected in err, err
    assert not out.exists()


def test_bad_problem_files_and_folders_are_one_line_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = _write_set(tmp_path / "s", _manifest())
    (folder / "rot-1.json").write_text('{"wrench": [0, 0, 0, 0, 0, 0], "mu": 0.3, "contacts": [{"position": [0]}]}')
    cases = [
        ([str(folder)], "rot-1.json: contacts[0].normal"),
        ([str(tmp_path / "nowhere")], "no problem-set folder"),
        ([str(tmp_path)], "no manifest.json"),
    ]
    for args, expected in cases:
        assert main(["check-set", *args]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and expected in err, err
    (folder / "manifest.json").write_text('{"name": ')
    assert main(["check-set", str(folder)]) == 2
    assert "malformed JSON" in capsys.readouterr().err
    # a trajectory needs distinct integer steps
    folder = _write_set(tmp_path / "t", _manifest())
    doc = json.loads((folder / "rot-2.json").read_text())
    doc["metadata"]["step"] = 1
    (folder / "rot-2.json").write_text(json.dumps(doc))
    assert main(["check-set", str(folder)]) == 2
    assert "distinct integer step" in capsys.readouterr().err


def test_run_set_is_its_own_family_with_trajectories(tmp_path: Path) -> None:
    folder = _write_set(tmp_path / "tiny", _manifest())
    out = tmp_path / "run"
    args = ["run", "--set", str(folder), "--methods", "dual-active-set,socp-clarabel", "--faces", "8"]
    assert main([*args, "--pyramids", "outer", "--jobs", "1", "--out", str(out), "--quiet"]) == 0
    frame, manifest = load_results(out)
    assert set(frame["family"]) == {"tiny"}
    assert manifest["config"]["families"] == [] and manifest["config"]["sets"] == [str(folder)]
    steps = frame[frame["case"] == "tiny/rot"]
    assert sorted(steps["trajectory_step"].dropna().astype(int).unique()) == [0, 1, 2]
    assert (frame["status"] == "optimal").all() and (frame["expected_status"] == "feasible").all()
    exact = frame[(frame["method"] == "socp-clarabel") & (frame["case"] == "tiny/a")]
    assert exact["objective"].iloc[0] == pytest.approx(2.538167561928809, rel=1e-6)
    # the report shows the set as its own family
    assert main(["report", str(out), "--out", str(tmp_path / "report")]) == 0
    families = pd.read_csv(tmp_path / "report" / "tables" / "families.csv")
    row = families[families["family"] == "tiny"].iloc[0]
    assert row["kind"] == "set" and row["problems"] == 4 and row["cases"] == 2 and row["n"] == "3..3"
    assert row["right_outcome"] == 1.0 and row["fastest_all_right"] in ("dual-active-set", "socp-clarabel")
    assert "## Problem families" in (tmp_path / "report" / "report.md").read_text()


def test_the_default_sweep_includes_the_committed_sets_a_few_cases_each() -> None:
    config = load_config("quick")
    assert set(config["sets"]) == set(committed_sets())
    cases = expand_cases(apply_overrides(config, {"families": "paper"}))
    by_set = {}
    for case in cases:
        by_set[case.family] = by_set.get(case.family, 0) + 1
    for name in committed_sets():
        assert 1 <= by_set[name] <= config["set_cases"]


def test_list_families_shows_sets_with_contact_ranges(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["list", "families"]) == 0
    out = capsys.readouterr().out
    for name in committed_sets():
        line = next(line for line in out.splitlines() if line.startswith(f"{name}  (set: "))
        lo, hi = find_set(name).contact_range()
        assert f"n {lo}..{hi}" in line
    assert main(["list", "families", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["name"] for r in rows if r.get("kind") == "set"} == set(committed_sets())


def test_paper_set_marks_the_printed_optima_disputed_and_ours_verified(capsys: pytest.CaptureFixture[str]) -> None:
    problem_set = find_set("paper-published")
    refs = problem_set.references()
    disputed = [r for r in refs if r["mark"] == "disputed"]
    assert [r["objective"] for r in disputed] == [2.4867, 12.5725]  # as printed in the paper
    assert main(["check-set", "paper-published", "--verify"]) == 0
    out = capsys.readouterr().out
    assert "6 verified references reproduced, 0 not, 2 disputed" in out


def test_a_verified_value_that_does_not_reproduce_fails_check(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    refs = [{**_manifest()["references"][0], "objective": 2.6}]
    folder = _write_set(tmp_path / "wrong", _manifest(references=refs))
    assert main(["check-set", str(folder), "--verify"]) == 1
    assert "NOT REPRODUCED" in capsys.readouterr().out


def test_committed_set_files_are_what_the_loader_reads(tmp_path: Path) -> None:
    # every committed problem file is a valid problem file by itself (graspbench solve reads it)
    for name in committed_sets():
        problem_set = find_set(name)
        file = problem_set.cases[0].files[0]
        assert load_problem(problem_set.path / file).n_contacts == problem_set.cases[0].problems[0].n_contacts
    copy = tmp_path / "copy"
    shutil.copytree(PAPER_SET, copy)
    assert load_set(copy).name == "paper-published"


def test_set_and_families_flags_select_what_runs() -> None:
    from graspbench.runners.cli import build_parser
    from graspbench.runners.commands.run import _resolve_config

    def resolved(*flags: str) -> dict:
        return _resolve_config(build_parser().parse_args(["run", *flags]), {})

    default = resolved()
    assert default["sets"] == committed_sets_in_quick() and default["set_cases"] == 2 and default["families"]
    only_set = resolved("--set", "paper-published")
    assert only_set["families"] == [] and only_set["sets"] == ["paper-published"] and only_set["set_cases"] == 0
    only_families = resolved("--families", "sphere")
    assert only_families["families"] == ["sphere"] and only_families["sets"] == []
    both = resolved("--families", "sphere", "--set", "paper-published", "--set-cases", "1")
    assert both["families"] == ["sphere"] and both["sets"] == ["paper-published"] and both["set_cases"] == 1


def committed_sets_in_quick() -> list[str]:
    return load_config("quick")["sets"]
