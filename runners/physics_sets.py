"""The physics-engine sets: one problem set per MuJoCo scene (``graspbench make-set physics``).

Per scene and seeded episode (see :mod:`problems.physics`): the settled ``initial`` state under the
weight plus a small disturbance; the last state of the closing under three disturbances of growing
size (the ``held`` state when the object has come to rest between two or more hand bodies); and the
closing itself as a trajectory case (up to ``TRAJECTORY_STEPS`` recorded states, one disturbance
fixed in the world frame). Each problem's exact-cone and m = 8 outer-pyramid optima are stored as
references where two independent methods agree (:mod:`runners.set_refs`).
"""

from __future__ import annotations

import importlib.metadata
import tempfile
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from graspbench.problems import GraspProblem
from graspbench.problems.model import Grasp
from graspbench.problems.physics import (
    SCENES,
    Episode,
    Scene,
    assets_folder,
    disturbance,
    file_sha256,
    load_scene,
    problem_from_state,
    scene_sha256,
    simulate_episode,
)

from .set_refs import computed_reference, write_set

TRAJECTORY_STEPS = 8
HELD_DISTURBANCES = (0.25, 0.5, 1.0)  # force (x weight) and torque (x weight x size) scales
INITIAL_DISTURBANCE = 0.25
TRAJECTORY_DISTURBANCE = 0.25
REFERENCE_GRID = (("exact", None), ("outer", 8))
# Issue 22's fields: a condim >= 4 contact's "torsion" (its torsional coefficient, m) and the hand's
# joint-torque limits ("torque_rows"/"max_torque", through the contact Jacobian at the state).
TORSION = True
TORQUE_ROWS = True
CITATIONS = {
    "shadow": "Plappert et al. (2018), 'Multi-Goal Reinforcement Learning: Challenging Robotics Environments and "
    "Request for Research', arXiv:1802.09464 (the Shadow Dexterous Hand manipulate scenes); Gymnasium-Robotics, "
    "Farama Foundation",
    "adroit": "Rajeswaran et al. (2018), 'Learning Complex Dexterous Manipulation with Deep Reinforcement Learning "
    "and Demonstrations', RSS (the Adroit hand scenes); Gymnasium-Robotics, Farama Foundation",
}
LICENCE = (
    "hand models: Apache-2.0 (Vikash Kumar; the ShadowHand model adapted by OpenAI), shipped in gymnasium-robotics "
    "(MIT, Farama Foundation); the contact data derived here: MIT (graspbench)"
)


def _wheel_version(assets: Path) -> str:
    if assets.is_file() and assets.suffix == ".whl":
        with zipfile.ZipFile(assets) as wheel:
            for name in wheel.namelist():
                if name.endswith(".dist-info/METADATA"):
                    for line in wheel.read(name).decode("utf-8", "replace").splitlines():
                        if line.startswith("Version:"):
                            return line.split(":", 1)[1].strip()
    for info in sorted(Path(assets).glob("gymnasium_robotics-*.dist-info")):
        return info.name.removesuffix(".dist-info").split("-", 1)[1]
    return "unknown"


def episode_problems(
    episode: Episode, set_name: str, scene: Mapping[str, Any] | None = None, torsion: bool = False
) -> list[tuple[str, GraspProblem]]:
    """The problems of one episode, with file names (cases: initial, end under three disturbances,
    the closing as a trajectory); ``scene`` (the MJCF path, its hash, the bodies) stores each
    state's simulator state in its problem's metadata, ``torsion`` the soft-finger contacts."""
    rng = np.random.default_rng([episode.seed, episode.episode, 7, sum(set_name.encode())])
    weight = float(np.linalg.norm(episode.states[0].gravity_object))
    prefix = f"{set_name}-e{episode.episode:02d}"
    base = {"family": set_name, "expected": "unknown"}
    params = {"scene": episode.scene, "episode": episode.episode, "seed": episode.seed, "mass_kg": episode.mass}
    out: list[tuple[str, GraspProblem]] = []

    def add(case: str, state: Any, scale: float) -> None:
        push = disturbance(rng, weight, episode.size, scale, scale)
        meta = {**base, "case": case, "params": {**params, "state": state.phase, "disturbance_scale": scale}}
        out.append((f"{case}.json", problem_from_state(state, push, case, meta, scene, torsion)))

    first, last = episode.states[0], episode.states[-1]
    if first.contacts:
        add(f"{prefix}-initial", first, INITIAL_DISTURBANCE)
    if last.contacts:
        for k, scale in enumerate(HELD_DISTURBANCES):
            add(f"{prefix}-{last.phase}-d{k}", last, scale)
    closing = [s for s in episode.states[1:] if s.contacts]
    if len(closing) >= 2:
        picks = np.unique(np.linspace(0, len(closing) - 1, min(TRAJECTORY_STEPS, len(closing))).round().astype(int))
        push = disturbance(rng, weight, episode.size, TRAJECTORY_DISTURBANCE, TRAJECTORY_DISTURBANCE)
        case = f"{prefix}-closing"
        for step, index in enumerate(picks):
            state = closing[int(index)]
            name = f"{case}-step{step:02d}"
            meta = {
                **base,
                "case": case,
                "step": step,
                "params": {**params, "state": state.phase, "disturbance_scale": TRAJECTORY_DISTURBANCE},
            }
            out.append((f"{name}.json", problem_from_state(state, push, name, meta, scene, torsion)))
    return out


def scene_record(folder: Path, scene: Scene) -> dict[str, str]:
    """What a problem's state names of its scene: the MJCF path inside the assets and its hash
    (:func:`problems.physics.scene_sha256`), the object, hand-root and palm bodies."""
    return {
        "scene": scene.xml,
        "scene_sha256": scene_sha256(folder, scene.xml),
        "object_body": scene.object_body,
        "hand_root": scene.hand_root,
        "palm": scene.palm,
    }


def with_torque_rows(model: Any, problem: GraspProblem) -> GraspProblem:
    """The problem with the hand's joint-torque limits (issue 22's ``torque_rows``/``max_torque``,
    through the contact Jacobian at its recorded state); needs the data model's fields."""
    import mujoco
    from graspbench.problems.physics_hand import problem_state, restore, torque_rows

    state = problem_state(problem)
    data = mujoco.MjData(model)
    restore(model, data, state)
    rows, limits, names = torque_rows(model, data, problem, state)
    if not len(rows):
        return problem
    meta = {**problem.metadata, "torque_joints": names}
    grasp = Grasp.from_contacts(problem.grasp.contacts, np.round(rows, 9) + 0.0, np.round(limits, 9))
    return GraspProblem.create(grasp, problem.wrench, problem.name, meta)


def make_physics_sets(
    assets: Path,
    out: Path,
    episodes: int,
    seed: int,
    scenes: Sequence[Scene] | None = None,
    torsion: bool = TORSION,
    torques: bool = TORQUE_ROWS,
    references: bool = True,
) -> list[Path]:
    """Simulate every scene and write one set folder per scene under ``out``."""
    import mujoco

    folders = []
    assets = Path(assets)
    version = _wheel_version(assets)
    asset_record = {"file": assets.name, "mujoco": mujoco.__version__}
    if assets.is_file():
        asset_record["sha256"] = file_sha256(assets)
    with tempfile.TemporaryDirectory() as scratch:
        # A given list of scenes may come from any folder (the tests' own scene); the default ones from the wheel.
        folder = assets if scenes is not None and assets.is_dir() else assets_folder(assets, Path(scratch))
        for scene in scenes or SCENES.values():
            model = load_scene(folder, scene)
            record = scene_record(folder, scene)
            problems: list[tuple[str, GraspProblem]] = []
            held = 0
            for e in range(episodes):
                episode = simulate_episode(model, scene, e, seed)
                held += episode.held
                problems += episode_problems(episode, scene.name, record, torsion)
            if torques:
                problems = [(file, with_torque_rows(model, problem)) for file, problem in problems]
            stored = []
            for file, problem in problems if references else []:
                for cone, faces in REFERENCE_GRID:
                    entry = computed_reference(problem, file, cone, faces)
                    if entry is not None:
                        stored.append(entry)
            hand = scene.name.split("-")[0]
            fields = {
                "name": scene.name,
                "description": (
                    f"MuJoCo physics: {scene.description}; settled, scripted seeded closing "
                    f"({held}/{episodes} episodes end held), weight + seeded disturbances"
                ),
                "source": (
                    f"gymnasium-robotics {version} wheel, gymnasium_robotics/envs/assets/{scene.xml}, simulated with "
                    f"mujoco {mujoco.__version__} (graspbench {_own_version()}, problems/physics.py)"
                ),
                "citation": CITATIONS.get(hand, "graspbench's own test scene"),
                "licence": LICENCE if hand in CITATIONS else "MIT (graspbench)",
                "command": (
                    f"pip download gymnasium-robotics=={version} --no-deps -d /tmp/gr && graspbench make-set physics "
                    f"--assets /tmp/gr/gymnasium_robotics-{version}-py3-none-any.whl "
                    f"--episodes {episodes} --seed {seed}"
                ),
                "assets": asset_record,
            }
            folders.append(write_set(out / scene.name, fields, problems, stored))
    return folders


def _own_version() -> str:
    try:
        return importlib.metadata.version("graspbench")
    except importlib.metadata.PackageNotFoundError:
        return "source"


__all__ = ["compare_sets", "episode_problems", "make_physics_sets", "scene_record", "with_torque_rows"]


# A stored reference objective is a solver's answer: equal to its last bits only on the same BLAS and
# solver build (regenerated under mujoco 3.3.7 here: the simulated data equal, the objectives within
# 2.3e-16 relative). The problem data must be equal (as numbers: 0.0 == -0.0).
OBJECTIVE_RTOL = 1e-9


def _differences(a: Any, b: Any, where: str, out: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if key not in a or key not in b:
                out.append(f"{where}.{key}: only in the {'regenerated' if key in b else 'committed'} file")
            else:
                _differences(a[key], b[key], f"{where}.{key}", out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{where}: {len(a)} entries committed, {len(b)} regenerated")
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            _differences(x, y, f"{where}[{i}]", out)
    elif where.endswith(".objective") and isinstance(a, float) and isinstance(b, float):
        if abs(a - b) > OBJECTIVE_RTOL * max(abs(a), abs(b)):
            out.append(f"{where}: {a!r} committed, {b!r} regenerated")
    elif where.endswith(".source") and isinstance(a, str) and isinstance(b, str):
        if a.split(" (graspbench ")[0] != b.split(" (graspbench ")[0]:  # the package's version may move
            out.append(f"{where}: {a!r} committed, {b!r} regenerated")
    elif a != b or (type(a) is not type(b) and not (isinstance(a, float | int) and isinstance(b, float | int))):
        out.append(f"{where}: {a!r} committed, {b!r} regenerated")


def compare_sets(committed: Path, regenerated: Path) -> list[str]:
    """The differences between a committed set folder and a regeneration of it (empty: reproduced)."""
    import json

    out: list[str] = []
    names = sorted({p.name for p in committed.glob("*.json")} | {p.name for p in regenerated.glob("*.json")})
    for name in names:
        a, b = committed / name, regenerated / name
        if not a.exists() or not b.exists():
            out.append(f"{name}: only in the {'regenerated' if b.exists() else 'committed'} set")
            continue
        _differences(json.loads(a.read_text()), json.loads(b.read_text()), name, out)
    return out
