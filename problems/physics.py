"""Grasp problems from simulated hand-object states in MuJoCo (the optional extra ``physics``).

The scenes are the MJCF files of the Shadow Dexterous Hand manipulate tasks (block, egg, pen) and of
the Adroit hand's pen task, as shipped in the ``gymnasium-robotics`` wheel; they are loaded directly
with ``mujoco`` (no RL environment). One *episode* of a scene, seeded:

1. the object is placed with a small seeded offset and settles into the hand under gravity (the
   scene's initial state, fingers at rest);
2. the fingers close along a scripted ramp to seeded targets (flexion joints to 30-80 % of their
   range, the thumb and abduction joints inside the middle of theirs), then hold;
3. states are recorded along the closing; the last one is *held* when at least two hand bodies
   touch the object and it has come to rest.

Each recorded state gives a grasp: the hand-object contacts MuJoCo reports (position, contact
frame, the geom pair's sliding friction), expressed in the object's inertial frame (origin at its
centre of mass), with near-duplicates merged (:func:`merge_contacts`). The wrench is the object's
weight (mass and gravity from the model) plus a seeded disturbance. A contact of condim >= 4 keeps its
torsional coefficient (the soft-finger model of issue 22), and each state the simulator state its
contacts were computed at (:func:`state_record`: restored by :mod:`problems.physics_hand`). Only
:func:`simulate_episode`, :func:`load_scene` and :func:`scene_sha256`'s callers need MuJoCo; the rest
works on plain arrays (and is tested without it).
"""

from __future__ import annotations

import hashlib
import re
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .model import Contact, Grasp, GraspProblem

# Contacts of one hand body closer than this (m) with normals within MERGE_ANGLE_DEG are one contact:
# MuJoCo reports several points where a capsule lies on a face, a few tenths of a millimetre apart.
MERGE_DISTANCE = 2e-3
MERGE_ANGLE_DEG = 15.0
ASSET_PREFIX = "gymnasium_robotics/envs/assets/"


@dataclass(frozen=True)
class Scene:
    name: str
    xml: str  # path inside the assets folder
    object_body: str
    hand_root: str  # the hand's bodies are this body's descendants
    description: str
    palm: str = ""  # the hand's base: its contacts are passive (no finger joint behind them)


_SHADOW, _SHADOW_PALM = "robot0:forearm", "robot0:palm"
SCENES: dict[str, Scene] = {
    s.name: s
    for s in [
        Scene("shadow-block", "hand/manipulate_block.xml", "object", _SHADOW, "Shadow hand, 5 cm block", _SHADOW_PALM),
        Scene("shadow-egg", "hand/manipulate_egg.xml", "object", _SHADOW, "Shadow hand, egg (ellipsoid)", _SHADOW_PALM),
        Scene("shadow-pen", "hand/manipulate_pen.xml", "object", _SHADOW, "Shadow hand, pen (capsule)", _SHADOW_PALM),
        Scene("adroit-pen", "adroit_hand/adroit_pen.xml", "Object", "forearm", "Adroit hand, pen (cylinder)", "palm"),
    ]
}


@dataclass(frozen=True)
class RawContact:
    """One hand-object contact in the object's frame: ``normal`` points into the object."""

    position: np.ndarray
    normal: np.ndarray
    t1: np.ndarray
    t2: np.ndarray
    mu: float
    part: str  # the hand body
    condim: int = 3
    torsion: float = 0.0  # the contact's torsional coefficient (m) where condim >= 4, else 0


@dataclass
class SimState:
    time_s: float
    contacts: list[RawContact]
    gravity_object: np.ndarray  # the weight's force in the object frame (N)
    rotation: np.ndarray  # object frame -> world
    speed: float  # the object's linear speed (m/s)
    phase: str  # "initial", "closing" or "held"
    # The simulator state the contacts were computed at (before the step that reported them):
    # restoring it and calling mj_forward reproduces them (runners.simulate).
    qpos: np.ndarray | None = None
    qvel: np.ndarray | None = None
    qacc_warmstart: np.ndarray | None = None
    ctrl: np.ndarray | None = None


@dataclass
class Episode:
    scene: str
    episode: int
    seed: int
    mass: float
    size: float  # the object's bounding radius (m)
    mujoco_version: str
    states: list[SimState] = field(default_factory=list)
    held: bool = False


def object_frame_contact(
    world_position: np.ndarray,
    world_frame: np.ndarray,
    object_is_second: bool,
    mu: float,
    com: np.ndarray,
    rotation: np.ndarray,
    part: str,
    condim: int = 3,
    torsion: float = 0.0,
) -> RawContact:
    """A MuJoCo contact in the object frame. MuJoCo's frame rows are (normal, tangent, tangent),
    the normal pointing from geom1 to geom2; the force a hand body exerts on the object points into
    the object, so the inward normal is the frame's normal when the object is geom2, else its negative
    (with the second tangent negated too, keeping the frame right-handed)."""
    frame = np.asarray(world_frame, float).reshape(3, 3)
    sign = 1.0 if object_is_second else -1.0
    normal, t1, t2 = sign * frame[0], frame[1], sign * frame[2]
    to_object = np.asarray(rotation, float).T
    position = to_object @ (np.asarray(world_position, float) - np.asarray(com, float))
    return RawContact(
        position, to_object @ normal, to_object @ t1, to_object @ t2, float(mu), part, int(condim), float(torsion)
    )


def merge_contacts(
    contacts: Sequence[RawContact], distance: float = MERGE_DISTANCE, angle_deg: float = MERGE_ANGLE_DEG
) -> list[RawContact]:
    """Merge near-duplicates: contacts of the same hand body within ``distance`` of a cluster's first
    contact, normals within ``angle_deg`` of it. A merged contact is at the mean position with the
    mean normal, its first tangent the first contact's made orthogonal to that normal, and the
    smallest friction coefficient of the cluster (the conservative choice; likewise its condim and
    torsional coefficient)."""
    cos_limit = np.cos(np.radians(angle_deg))
    clusters: list[list[RawContact]] = []
    for contact in contacts:
        for cluster in clusters:
            head = cluster[0]
            if (
                head.part == contact.part
                and np.linalg.norm(head.position - contact.position) <= distance
                and float(head.normal @ contact.normal) >= cos_limit
            ):
                cluster.append(contact)
                break
        else:
            clusters.append([contact])
    merged = []
    for cluster in clusters:
        if len(cluster) == 1:
            merged.append(cluster[0])
            continue
        normal = np.mean([c.normal for c in cluster], axis=0)
        normal /= np.linalg.norm(normal)
        t1 = cluster[0].t1 - (cluster[0].t1 @ normal) * normal
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(normal, t1)
        position = np.mean([c.position for c in cluster], axis=0)
        merged.append(
            RawContact(
                position, normal, t1, t2, min(c.mu for c in cluster), cluster[0].part,
                min(c.condim for c in cluster), min(c.torsion for c in cluster),
            )
        )
    return merged


def _rounded_unit(v: np.ndarray, decimals: int) -> np.ndarray:
    return np.round(v / np.linalg.norm(v), decimals)


def grasp_from_contacts(contacts: Sequence[RawContact], torsion: bool = False) -> Grasp:
    """The grasp of merged contacts, rounded for small files (positions to 0.1 um, frames to 1e-9,
    well inside the loader's 1e-6 frame check); the frame is re-orthonormalized after rounding and
    negative zeros written as zeros (their sign is not reproducible across builds). With ``torsion``,
    a contact of condim >= 4 carries its torsional coefficient (the soft-finger model, issue 22)."""
    built = []
    for c in contacts:
        normal = _rounded_unit(c.normal, 9) + 0.0
        t1 = c.t1 - (c.t1 @ normal) * normal
        t1 = _rounded_unit(t1, 9) + 0.0
        t2 = np.round(np.cross(normal, t1), 9) + 0.0
        extra = {"torsion": round(c.torsion, 6)} if torsion and c.condim >= 4 and c.torsion > 0 else {}
        built.append(Contact.create(np.round(c.position, 7) + 0.0, normal, round(c.mu, 6), [t1, t2], **extra))
    return Grasp.from_contacts(built)


def disturbance(
    rng: np.random.Generator, weight: float, size: float, force_scale: float, torque_scale: float
) -> np.ndarray:
    """A seeded disturbance wrench (world frame): a force up to ``force_scale`` times the weight and
    a torque up to ``torque_scale`` times weight x the object's size, in random directions."""
    force = rng.standard_normal(3)
    torque = rng.standard_normal(3)
    force *= weight * force_scale * rng.uniform(0.2, 1.0) / np.linalg.norm(force)
    torque *= weight * size * torque_scale * rng.uniform(0.2, 1.0) / np.linalg.norm(torque)
    return np.concatenate([force, torque])


def state_wrench(state: SimState, world_disturbance: np.ndarray) -> np.ndarray:
    """The external wrench in the object frame: the weight at the centre of mass (no torque about
    it) plus the disturbance turned into the object frame."""
    to_object = state.rotation.T
    force = state.gravity_object + to_object @ world_disturbance[:3]
    torque = to_object @ world_disturbance[3:]
    return np.round(np.concatenate([force, torque]), 9)


def state_record(state: SimState, scene: Mapping[str, Any]) -> dict[str, Any]:
    """The simulator state a problem was taken from, as its metadata's ``state``: ``scene`` (the
    MJCF path inside the assets, its ``scene_sha256``, the object, hand-root and palm bodies) and
    the arrays (full precision: restoring them and calling mj_forward reproduces the contacts)."""
    arrays = {
        key: [float(v) for v in getattr(state, key)]
        for key in ("qpos", "qvel", "qacc_warmstart", "ctrl")
        if getattr(state, key) is not None
    }
    return {**dict(scene), "time_s": float(state.time_s), **arrays}


def problem_from_state(
    state: SimState,
    world_disturbance: np.ndarray,
    name: str,
    metadata: dict[str, Any],
    scene: Mapping[str, Any] | None = None,
    torsion: bool = False,
) -> GraspProblem:
    """One problem of a recorded state; ``scene`` (see :func:`state_record`) stores the state with it."""
    contacts = merge_contacts(state.contacts)
    meta = {
        **metadata,
        "contact_parts": [c.part for c in contacts],
        "contact_condim": [c.condim for c in contacts],
        "contact_torsion_m": [round(c.torsion, 6) for c in contacts],
        "reported_contacts": len(state.contacts),
        "time_s": round(state.time_s, 4),
        "object_speed": float(f"{state.speed:.3g}"),
    }
    if scene is not None and state.qpos is not None:
        meta["state"] = state_record(state, scene)
    return GraspProblem.create(
        grasp_from_contacts(contacts, torsion), state_wrench(state, world_disturbance), name, meta
    )


# --- MuJoCo ----------------------------------------------------------------------------------------


def check_assets(assets: Path) -> None:
    """Raise FileNotFoundError (or zipfile.BadZipFile) unless ``assets`` is a gymnasium-robotics
    wheel or an unpacked assets folder; reads only the wheel's table of contents."""
    assets = Path(assets)
    if assets.is_file() and assets.suffix == ".whl":
        with zipfile.ZipFile(assets) as wheel:
            if not any(name.startswith(ASSET_PREFIX) for name in wheel.namelist()):
                raise FileNotFoundError(f"{assets} holds no {ASSET_PREFIX} (not a gymnasium-robotics wheel?)")
        return
    if not any((c / "hand").is_dir() and (c / "adroit_hand").is_dir() for c in (assets, assets / ASSET_PREFIX)):
        raise FileNotFoundError(
            f"{assets}: no hand/ and adroit_hand/ asset folders (give the wheel or its unpacked root)"
        )


def assets_folder(assets: Path, scratch: Path) -> Path:
    """The folder holding ``hand/`` and ``adroit_hand/``: given directly, as the wheel's unpacked
    root, or unpacked from the wheel (.whl) into ``scratch``."""
    assets = Path(assets)
    if assets.is_file() and assets.suffix == ".whl":
        with zipfile.ZipFile(assets) as wheel:
            members = [name for name in wheel.namelist() if name.startswith(ASSET_PREFIX)]
            if not members:
                raise FileNotFoundError(f"{assets} holds no {ASSET_PREFIX} (not a gymnasium-robotics wheel?)")
            wheel.extractall(scratch, members)
        return scratch / ASSET_PREFIX
    for candidate in (assets, assets / ASSET_PREFIX):
        if (candidate / "hand").is_dir() and (candidate / "adroit_hand").is_dir():
            return candidate
    raise FileNotFoundError(f"{assets}: no hand/ and adroit_hand/ asset folders (give the wheel or its unpacked root)")


_INCLUDE = re.compile(r"<include\s+file\s*=\s*[\"']([^\"']+)[\"']")


def scene_sha256(folder: Path, xml: str) -> str:
    """The sha256 of a scene: its MJCF file and every MJCF file it includes (recursively, each as
    its path inside ``folder`` and its bytes, in the order first met); meshes and textures are not
    part of it (the wheel's own sha256 in the set's manifest covers them)."""
    digest = hashlib.sha256()
    seen: set[Path] = set()
    pending = [Path(folder) / xml]
    root = Path(folder).resolve()
    while pending:
        path = pending.pop(0).resolve()
        if path in seen:
            continue
        seen.add(path)
        data = path.read_bytes()  # FileNotFoundError: a missing scene or include
        digest.update(str(path.relative_to(root)).encode() + b"\0" + data)
        pending.extend(path.parent / name for name in _INCLUDE.findall(data.decode("utf-8", "replace")))
    return digest.hexdigest()


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def load_scene(folder: Path, scene: Scene) -> Any:
    import mujoco

    return mujoco.MjModel.from_xml_path(str(folder / scene.xml))


def _descendants(model: Any, root: int) -> set[int]:
    out = {root}
    for body in range(model.nbody):  # parents precede children in MuJoCo's body order
        if int(model.body_parentid[body]) in out and body != 0:
            out.add(body)
    return out


def _body(model: Any, name: str) -> int:
    import mujoco

    index = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    if index < 0:
        raise KeyError(f"the scene has no body {name!r}")
    return int(index)


def closing_targets(model: Any, rng: np.random.Generator) -> np.ndarray:
    """Seeded finger targets. Flexion actuators (a range from 0 up to at least 0.7 rad, not the
    thumb) close to 30-80 % of it; the thumb's and the abduction actuators go to a point in the
    middle 40 % of their range; the wrist stays where it is (0, or the range's nearest end)."""
    targets = np.zeros(model.nu)
    for a in range(model.nu):
        lo, hi = (float(v) for v in model.actuator_ctrlrange[a])
        name = model.actuator(a).name
        if "WRJ" in name:
            targets[a] = min(max(0.0, lo), hi)
        elif "TH" not in name and lo >= 0.0 and hi >= 0.7:
            targets[a] = lo + rng.uniform(0.5, 1.0) * (hi - lo)
        else:
            targets[a] = lo + rng.uniform(0.3, 0.7) * (hi - lo)
    return targets


def _object_offset(model: Any, data: Any, object_body: int, rng: np.random.Generator) -> None:
    """Shift the object's start by up to 5 mm in x and y (a free joint's position, or slide joints)."""
    import mujoco

    offset = rng.uniform(-5e-3, 5e-3, 2)
    for j in range(model.njnt):
        if int(model.jnt_bodyid[j]) != object_body:
            continue
        adr = int(model.jnt_qposadr[j])
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            data.qpos[adr : adr + 2] += offset
        elif model.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE:
            axis = np.asarray(model.jnt_axis[j])
            data.qpos[adr] += float(axis[:2] @ offset)


def _hand_contacts(model: Any, data: Any, object_body: int, hand: set[int]) -> list[RawContact]:
    import mujoco

    com = data.xipos[object_body].copy()
    rotation = data.ximat[object_body].reshape(3, 3).copy()
    force = np.zeros(6)
    out = []
    for i in range(data.ncon):
        contact = data.contact[i]
        b1, b2 = int(model.geom_bodyid[contact.geom1]), int(model.geom_bodyid[contact.geom2])
        if object_body == b2 and b1 in hand:
            part, second = b1, True
        elif object_body == b1 and b2 in hand:
            part, second = b2, False
        else:
            continue
        mujoco.mj_contactForce(model, data, i, force)
        if contact.dist > 0.0 and force[0] <= 0.0:
            continue  # inside the margin but neither touching nor pushing
        out.append(
            object_frame_contact(
                contact.pos,
                contact.frame,
                second,
                float(contact.friction[0]),
                com,
                rotation,
                model.body(part).name,
                int(contact.dim),
                # MuJoCo's contact friction is (slide, slide, spin, roll, roll): the spin is the geoms'
                # friction[1], the torsional coefficient (m), in force only where condim >= 4.
                float(contact.friction[2]) if int(contact.dim) >= 4 else 0.0,
            )
        )
    return out


def _before_step(data: Any) -> tuple[np.ndarray, ...]:
    """The state a step starts from: its forward pass computes the contacts and frames the step
    leaves in ``data`` (the integration then moves qpos past them)."""
    return data.qpos.copy(), data.qvel.copy(), data.qacc_warmstart.copy(), data.ctrl.copy()


def _state(
    model: Any, data: Any, object_body: int, hand: set[int], mass: float, phase: str, before: tuple[np.ndarray, ...]
) -> SimState:
    import mujoco

    rotation = data.ximat[object_body].reshape(3, 3).copy()
    velocity = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, object_body, velocity, 0)
    return SimState(
        float(data.time),
        _hand_contacts(model, data, object_body, hand),
        rotation.T @ (mass * np.asarray(model.opt.gravity, float)),
        rotation,
        float(np.linalg.norm(velocity[3:])),
        phase,
        *before,
    )


def simulate_episode(
    model: Any,
    scene: Scene,
    episode: int,
    seed: int,
    settle_s: float = 0.5,
    close_s: float = 0.6,
    hold_s: float = 0.4,
    record_every_s: float = 0.05,
) -> Episode:
    """One seeded episode: settle, scripted closing, hold; states recorded every ``record_every_s``
    from the end of settling (the first is the ``initial`` state)."""
    import mujoco

    rng = np.random.default_rng([seed, episode, sum(scene.name.encode())])
    data = mujoco.MjData(model)
    object_body = _body(model, scene.object_body)
    hand = _descendants(model, _body(model, scene.hand_root))
    mass = float(model.body_subtreemass[object_body])
    size = float(max(model.geom_rbound[g] for g in range(model.ngeom) if model.geom_bodyid[g] == object_body))
    _object_offset(model, data, object_body, rng)
    rest = np.clip(np.zeros(model.nu), model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1])
    targets = closing_targets(model, rng)
    data.ctrl[:] = rest
    mujoco.mj_forward(model, data)
    out = Episode(scene.name, episode, seed, mass, size, mujoco.__version__)
    dt = float(model.opt.timestep)
    for _ in range(round(settle_s / dt)):
        before = _before_step(data)
        mujoco.mj_step(model, data)
    out.states.append(_state(model, data, object_body, hand, mass, "initial", before))
    every = max(1, round(record_every_s / dt))
    total = round((close_s + hold_s) / dt)
    for k in range(1, total + 1):
        ramp = min(1.0, k * dt / close_s)
        data.ctrl[:] = rest + ramp * (targets - rest)
        before = _before_step(data)
        mujoco.mj_step(model, data)
        if k % every == 0:
            out.states.append(_state(model, data, object_body, hand, mass, "closing", before))
    last = out.states[-1]
    parts = {c.part for c in last.contacts}
    out.held = len(parts) >= 2 and last.speed < 0.05
    if out.held:
        last.phase = "held"
    return out


__all__ = [
    "MERGE_ANGLE_DEG",
    "MERGE_DISTANCE",
    "SCENES",
    "Episode",
    "RawContact",
    "Scene",
    "SimState",
    "assets_folder",
    "check_assets",
    "closing_targets",
    "disturbance",
    "file_sha256",
    "grasp_from_contacts",
    "load_scene",
    "merge_contacts",
    "object_frame_contact",
    "problem_from_state",
    "scene_sha256",
    "simulate_episode",
    "state_record",
    "state_wrench",
]
