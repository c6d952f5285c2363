"""Careless input, second round: a FIFO swapped in after the loader's check, names no terminal
can print (a lone surrogate, escape bytes), and run_sweep in a script with no __main__ guard."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from graspbench.problems import ProblemError, load_problem, problem_to_dict
from graspbench.problems.paper import paper_example

ROOT = Path(__file__).resolve().parents[1]


def test_a_fifo_swapped_in_after_the_check_is_refused_not_waited_on(tmp_path, monkeypatch) -> None:
    regular = tmp_path / "regular.json"
    regular.write_text(json.dumps(problem_to_dict(paper_example(1))))
    fifo = tmp_path / "problem.json"
    os.mkfifo(fifo)
    real_stat = os.stat

    def stat_before_the_swap(path, *args, **kwargs):  # what a check of the path saw a moment earlier
        return real_stat(regular if os.fspath(path) == os.fspath(fifo) else path, *args, **kwargs)

    monkeypatch.setattr(os, "stat", stat_before_the_swap)
    outcome: list[object] = []

    def load() -> None:
        try:
            outcome.append(load_problem(fifo))
        except ProblemError as err:
            outcome.append(err)

    thread = threading.Thread(target=load, daemon=True)
    thread.start()
    thread.join(60)
    if thread.is_alive():  # blocked in open(): give it a writer so the thread ends, then fail
        with open(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK), "w") as writer:
            writer.write("{}")
        thread.join(60)
        pytest.fail("the loader waited on a FIFO")
    assert isinstance(outcome[0], ProblemError) and "not a regular file" in str(outcome[0])


@pytest.mark.parametrize("name", ["bad\ud800name", "evil\x1b[31mred\x07\u009b2J"])
def test_solve_prints_any_problem_name_escaped(tmp_path, name) -> None:
    doc = problem_to_dict(paper_example(1))
    doc["name"] = name
    path = tmp_path / "p.json"
    path.write_text(json.dumps(doc))
    for extra in ([], ["--json"]):
        proc = subprocess.run(
            [sys.executable, "-m", "graspbench.runners.cli", "solve", str(path), "--method", "qp-clarabel", *extra],
            cwd=ROOT, capture_output=True, timeout=600,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr.decode(errors="replace")
        assert b"Traceback" not in proc.stderr
        out = proc.stdout + proc.stderr
        assert b"\x1b" not in out and b"\x07" not in out and "\u009b".encode() not in out
        assert out.decode("utf-8")  # printable text, no surrogate escaped as raw bytes


def _script(tmp_path: Path, guarded: bool) -> Path:
    call = 'frame = run_sweep("quick", methods="qp-clarabel", families="paper", faces="4", pyramids="outer", repeats=1)'
    guard = 'if __name__ == "__main__":\n'
    body = f"{guard}    {call}\n    print(len(frame))\n" if guarded else f"{call}\nprint(len(frame))\n"
    script = tmp_path / ("guarded.py" if guarded else "unguarded.py")
    script.write_text("from graspbench import run_sweep\n" + body)
    return script


def test_run_sweep_without_a_main_guard_raises_one_clear_error(tmp_path) -> None:
    proc = subprocess.run([sys.executable, str(_script(tmp_path, guarded=False))], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode != 0
    assert "MainGuardError" in proc.stderr and 'if __name__ == "__main__":' in proc.stderr


def test_run_sweep_under_a_main_guard_runs(tmp_path) -> None:
    proc = subprocess.run([sys.executable, str(_script(tmp_path, guarded=True))], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "2"


def test_a_sweep_stores_a_surrogate_or_escape_name_escaped(tmp_path) -> None:
    from graspbench.runners.cli import main
    from graspbench.runners.store import load_results

    folder = tmp_path / "odd"
    folder.mkdir()
    doc = problem_to_dict(paper_example(1))
    doc["name"], doc["metadata"] = "bad\ud800\x1b[2Jname", {"case": "c\ud800"}
    (folder / "a.json").write_text(json.dumps(doc))
    manifest = {"format": "graspbench-problem-set/1", "name": "odd", "description": "d", "source": "s",
                "citation": "c", "licence": "MIT", "command": "t", "problems": ["a.json"],
                "references": []}  # fmt: skip
    (folder / "manifest.json").write_text(json.dumps(manifest))
    argv = ["run", "--methods", "qp-clarabel", "--set", str(folder), "--faces", "4", "--pyramids", "outer"]
    assert main([*argv, "--repeats", "1", "--out", str(tmp_path / "run"), "--quiet"]) == 0
    frame, _ = load_results(tmp_path / "run")
    assert list(frame["problem"]) == ["bad\\ud800\\x1b[2Jname"] and list(frame["case"]) == ["odd/c\\ud800"]
