"""``graspbench simulate`` end to end on the project's own small scene (tests/fixtures/physics/gripper.xml:
a two-finger slide gripper on a fixed palm, a 4 cm box), and the state and torque machinery under it.
Needs mujoco (the physics extra); the set is generated here, never read from the network or /tmp."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from graspbench.problems import load_problem  # noqa: E402
from graspbench.problems.physics import Scene  # noqa: E402
from graspbench.problems.physics_hand import (  # noqa: E402
    contact_jacobians,
    force_widths,
    hand_joints,
    problem_state,
    restore,
    torque_map,
)
from graspbench.runners.cli import main  # noqa: E402
from graspbench.runners.physics_sets import compare_sets, episode_problems, make_physics_sets  # noqa: E402
from graspbench.runners.set_refs import write_set  # noqa: E402
from graspbench.runners.simulate import SUMMARY_KEYS, check_reproduced  # noqa: E402

FIXTURES = Path(__file__).parent / "fixtures" / "physics"
SCENE = Scene("gripper", "gripper.xml", "object", "mount", "two-finger gripper, 4 cm box", "palm")


@pytest.fixture(scope="module")
def gripper_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sets")
    (folder,) = make_physics_sets(FIXTURES, out, episodes=2, seed=0, scenes=[SCENE], references=False)
    return folder


def _settled(folder: Path) -> list[Path]:
    return sorted(p for p in folder.glob("gripper-e*-*.json") if "closing" not in p.name)


def test_a_state_restores_its_contacts_and_maps_forces_to_the_slide_joints(gripper_set: Path) -> None:
    model = mujoco.MjModel.from_xml_path(str(FIXTURES / "gripper.xml"))
    data = mujoco.MjData(model)
    problem = load_problem(gripper_set / "gripper-e01-held-d0.json")
    state = problem_state(problem)
    restore(model, data, state)
    check_reproduced(model, data, problem, state, "held")  # raises where the contacts differ
    joints = hand_joints(model, state)
    assert joints.names == ["left_slide", "right_slide"] and list(joints.palm_dofs) == []
    assert np.allclose(joints.max_torque, 10.0)  # the servos' force range x gear 1
    jac = contact_jacobians(model, data, problem, state)
    rows = torque_map(jac, force_widths(problem), joints.finger_dofs)
    # A slide joint's generalized force is the contact force along its axis (left +x, right -x), in
    # world coordinates; the palm's contacts load neither.
    rng = np.random.default_rng(0)
    offsets = problem.grasp.offsets
    f = rng.standard_normal(int(offsets[-1]))
    world = [jac.frames[i] @ f[offsets[i] : offsets[i] + 3] for i in range(problem.grasp.n_contacts)]
    parts = problem.metadata["contact_parts"]
    left = sum(w[0] for w, p in zip(world, parts, strict=True) if p == "left")
    right = sum(-w[0] for w, p in zip(world, parts, strict=True) if p == "right")
    assert np.allclose(rows @ f, [left, right])
    assert "palm" in parts and "left" in parts and "right" in parts


def test_the_set_carries_torsion_and_the_joint_torque_limits(gripper_set: Path) -> None:
    """Issue 22: a condim 4 contact's torsion is the geoms' friction[1]; the torque rows are the slide
    joints' (the palm's contacts load neither), limited by the servos' force range."""
    problem = load_problem(gripper_set / "gripper-e01-held-d0.json")
    assert all(c.torsion == pytest.approx(0.005) for c in problem.grasp.contacts)
    assert problem.metadata["contact_condim"] == [4] * problem.grasp.n_contacts
    assert problem.metadata["torque_joints"] == ["left_slide", "right_slide"]
    rows = np.asarray(problem.torque_rows)
    assert rows.shape == (2, int(problem.grasp.offsets[-1])) and np.allclose(problem.max_torque, 10.0)
    parts = problem.metadata["contact_parts"]
    for i, part in enumerate(parts):
        block = rows[:, problem.grasp.offsets[i] : problem.grasp.offsets[i + 1]]
        assert np.any(block) == (part != "palm")


def test_simulate_json_rows_have_exactly_the_issue_keys(gripper_set: Path, capsys: pytest.CaptureFixture) -> None:
    argv = ["simulate", "--set", str(gripper_set), "--assets", str(FIXTURES)]
    argv += ["--methods", "qp-clarabel,socp-clarabel", "--faces", "4", "--pyramids", "outer,inner"]
    argv += ["--safety", "1,0.8", "--json"]
    assert main(argv) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 3 * 2 * 2  # (outer m=4, inner m=4, exact) x 2 safeties x 2 contact models
    grasps = len(_settled(gripper_set))
    for row in rows:
        assert set(row) == set(SUMMARY_KEYS)
        assert row["grasps"] == grasps
        assert row["feasible_held"] + row["feasible_dropped"] == row["predicted_feasible"]
        assert row["predicted_feasible"] + row["infeasible_held"] + row["infeasible_dropped"] == grasps
        assert row["held"] == row["feasible_held"]
        if row["predicted_feasible"]:
            assert row["hold_rate"] == pytest.approx(row["held"] / row["predicted_feasible"])
    # The box rests on the palm and is pinched: every answer is feasible, and the exact cone's least-norm
    # answer, commanded through the slide joints, holds it under the seeded disturbances.
    exact = [r for r in rows if r["method"] == "socp-clarabel"]
    assert all(r["predicted_feasible"] == grasps for r in exact)
    assert all(r["held"] >= 1 for r in exact)


def test_simulate_writes_per_grasp_records(gripper_set: Path, tmp_path: Path) -> None:
    out = tmp_path / "run.json"
    argv = ["simulate", "--set", str(gripper_set), "--assets", str(FIXTURES), "--methods", "socp-clarabel"]
    assert main([*argv, "--safety", "1", "--contact-models", "scene", "--grasps", "2", "--out", str(out)]) == 0
    document = json.loads(out.read_text())
    assert len(document["grasps"]) == 2 and len(document["rows"]) == 1
    initial, held = document["grasps"]  # the settled initial state (on the palm only), then the pinch
    assert initial["problem"].endswith("initial.json") and initial["passive_contacts"] == initial["contacts"]
    assert initial["force_error"] is None  # nothing commanded to a finger
    assert held["commanded"] and 1 <= held["passive_contacts"] < held["contacts"]  # the palm's and the pads'
    assert held["force_error"] >= 0 and held["drift_m"] >= 0
    # The report's section reads the document alone.
    from graspbench.report.render import Figure, Table
    from graspbench.report.simulate import simulate_section

    section = simulate_section(document)
    names = {b.name for b in section.blocks if isinstance(b, Table | Figure)}
    assert {"simulate-hold", "simulate-confusion", "simulate-forces"} <= names
    hold = next(b for b in section.blocks if isinstance(b, Table) and b.name == "simulate-hold").data
    assert hold.iloc[0]["s = 1"] == f"{document['rows'][0]['held']}/2 ({document['rows'][0]['held'] / 2:.0%})"


def _error(argv: list[str], capsys: pytest.CaptureFixture) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err
    return err


def test_bad_input_is_one_line(gripper_set: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    on_set = ["simulate", "--set", str(gripper_set), "--safety", "1", "--methods", "socp-clarabel"]
    assert "no-such-method" in _error([*on_set, "--assets", str(FIXTURES), "--methods", "no-such-method"], capsys)
    # A scene file that differs from the one the set recorded.
    changed = tmp_path / "assets"
    changed.mkdir()
    text = (FIXTURES / "gripper.xml").read_text().replace('kp="200"', 'kp="300"')
    (changed / "gripper.xml").write_text(text)
    assert "scene_sha256" in _error([*on_set, "--assets", str(changed)], capsys)
    # A missing scene file.
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "missing" in _error([*on_set, "--assets", str(empty)], capsys)
    # A set without states.
    model = mujoco.MjModel.from_xml_path(str(FIXTURES / "gripper.xml"))
    from graspbench.problems.physics import simulate_episode

    problems = episode_problems(simulate_episode(model, SCENE, 0, 0), "gripper-nostate")
    fields = {k: "x" for k in ("description", "source", "citation", "licence", "command")}
    folder = write_set(tmp_path / "gripper-nostate", {"name": "gripper-nostate", **fields}, problems, [])
    assert "state" in _error(
        ["simulate", "--set", str(folder), "--assets", str(FIXTURES), "--methods", "socp-clarabel"], capsys
    )
    assert "--safety" in _error([*on_set, "--assets", str(FIXTURES), "--safety", "1.5"], capsys)


def test_a_regeneration_reproduces_the_set(gripper_set: Path, tmp_path: Path) -> None:
    (again,) = make_physics_sets(FIXTURES, tmp_path, episodes=2, seed=0, scenes=[SCENE], references=False)
    assert compare_sets(gripper_set, again) == []
    copy = tmp_path / "copy"
    shutil.copytree(gripper_set, copy)
    victim = next(copy.glob("gripper-e00-held-d0.json"))
    victim.write_text(victim.read_text().replace('"mu":1.0', '"mu":0.9', 1))
    assert any("mu" in line for line in compare_sets(copy, again))
