"""A judge no plugin can reach (issue 28): a sweep plugin's cells run in workers of their own and
send raw answers (``runners.wire``); a worker that never imported plugin code judges them, solves
the references and runs the built-in methods. tests/plugins/judge_attacks.py patches the judge,
the reference solver, the Clarabel adapters and numpy's norm at import, and forges rows."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from graspbench.methods import MethodResult, Status
from graspbench.runners.store import load_results
from graspbench.runners.wire import result_from_wire, wire_result

ROOT = Path(__file__).resolve().parent.parent

SWEEP = """
families = ["pinch", "paper"]
faces = [4]
pyramids = ["outer"]
problems_per_cell = 1
repeats = 1
time_limit = 5.0
jobs = 1
plugins = ["tests.plugins.judge_attacks"]
methods = ["test-judge-attacker", "test-row-forger", "qp-clarabel", "socp-clarabel"]
"""


@pytest.mark.slow  # a sweep
def test_a_plugin_that_patches_the_judge_at_import_is_judged_as_if_it_had_not(tmp_path: Path) -> None:
    config = tmp_path / "attack.toml"
    config.write_text(SWEEP)
    proc = subprocess.run(
        [sys.executable, "-m", "graspbench.runners.cli", "run", "--config", str(config), "--out",
         str(tmp_path / "run"), "--quiet"],
        cwd=ROOT, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    rows, _ = load_results(tmp_path / "run")
    by_method = {name: group for name, group in rows.groupby("method")}
    assert set(by_method) == {"test-judge-attacker", "test-row-forger", "qp-clarabel", "socp-clarabel"}
    # the least-squares forces are not optimal on a pinch or the paper's grasps, patches or not (after
    # its first solve the attacker's own worker has a broken norm: its later cells are its errors)
    attacker = by_method["test-judge-attacker"]
    assert "inaccurate" in set(attacker.status) and set(attacker.status) <= {"inaccurate", "error"}, attacker
    # rows from a plugin's worker are refused (rows are the judge's): the forger's cells are its own errors
    forger = by_method["test-row-forger"]
    assert (forger.status == "error").all() and forger.message.str.contains("refused").all(), forger.message
    assert len(forger) == len(attacker)
    # the built-in methods ran where the Clarabel patch never was, and the references are Clarabel's own
    for name in ("qp-clarabel", "socp-clarabel"):
        honest = by_method[name]
        assert set(honest.status) == {"optimal"}, honest[["problem", "status", "message"]]
        reference = honest.reference_pyramid_objective if name == "qp-clarabel" else honest.reference_exact_objective
        assert np.allclose(honest.objective, reference, rtol=1e-6)
        assert (honest.cone_gap.abs() < 1e-5).all() if name == "socp-clarabel" else True


def test_a_result_crosses_as_plain_data_and_what_cannot_cross_is_a_broken_result() -> None:
    forces = np.arange(6.0)
    sent = wire_result(MethodResult(Status.FORCES_UNBOUNDED, forces, 7, "far", info={"radius": 1e6},
                                    multipliers=np.ones(4)))  # fmt: skip
    assert json.loads(json.dumps(sent)) == sent  # numbers, strings and lists only
    back = result_from_wire(sent)
    assert isinstance(back, MethodResult) and back.status is Status.FORCES_UNBOUNDED
    assert np.array_equal(back.forces, forces) and np.array_equal(back.multipliers, np.ones(4))
    assert (back.iterations, back.message, back.info) == (7, "far", {"radius": 1e6})

    class NotAResult:
        pass

    assert type(result_from_wire(wire_result(NotAResult()))).__name__ == "NotAResult"
    for broken in (MethodResult(Status.OPTIMAL, forces, True),
                   MethodResult(Status.OPTIMAL, forces, 1, b"bytes"), MethodResult(3, forces)):  # fmt: skip
        assert "unreadable" in wire_result(broken)
        assert not isinstance(result_from_wire(wire_result(broken)), MethodResult)
    odd = result_from_wire({**sent, "status": "certainly"})  # a status no method may give: the check says so
    assert isinstance(odd, MethodResult) and odd.status == "certainly"
    assert not isinstance(result_from_wire("not a mapping"), MethodResult)


@pytest.mark.parametrize("forces", [np.arange(6.0).view(type("Sub", (np.ndarray,), {})), "abc", 1.0,
                                    np.ones(6, bool), [2**80] * 6, np.ones((2, 3)), [str(v) for v in range(6)]])
def test_forces_the_check_refuses_are_refused_after_crossing_too(forces) -> None:
    from graspbench.runners.checking import validate_result

    direct = validate_result(MethodResult(Status.OPTIMAL, forces), 6)
    crossed = validate_result(result_from_wire(wire_result(MethodResult(Status.OPTIMAL, forces))), 6)
    assert direct.broken and crossed.broken, (direct, crossed)
    assert crossed.forces is None and direct.forces is None
