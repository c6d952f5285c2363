"""The hand behind a physics problem: its recorded simulator state restored, and the map from the
problem's contact forces to the hand's joint torques (``tau = J_c^T f``).

A physics problem's metadata ``state`` (see :func:`problems.physics.state_record`) holds the MuJoCo
state its contacts were computed at; :func:`restore` puts it back and runs ``mj_forward``, which
reproduces the contacts (:func:`problems.physics._hand_contacts`, then the same merge).

Joints. The hand's *finger* dofs are the dofs of the hand subtree that are not on the palm's own
chain (the wrist); a contact on a body with no finger dof behind it (the palm, the forearm) is
*passive*: no joint of the fingers can push it, its force is whatever the palm's support gives.
A contact's world force is ``R_i f_i`` with ``R_i = rotation [n t1 t2]`` (the problem's frame
turned into the world), its torsional moment (a soft-finger contact's ``tn``) ``tn rotation n``;
the joint torque that pushes it is ``Jp(p_i)^T R_i f_i + Jr^T rotation n tn`` (``mj_jac`` at the
contact point on the hand body). Only :func:`restore`, :func:`contact_jacobians` and
:func:`hand_joints` need MuJoCo; they import it on first use.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .model import GraspProblem

STATE_ARRAYS = ("qpos", "qvel", "qacc_warmstart", "ctrl")
STATE_TEXT = ("scene", "scene_sha256", "object_body", "hand_root", "palm")


class StateError(ValueError):
    """A problem's recorded state is missing or does not fit the scene: one line naming the field."""


def problem_state(problem: GraspProblem, where: str = "") -> dict[str, Any]:
    """The problem's metadata ``state``, checked for its fields (not yet against a model)."""
    state = problem.metadata.get("state")
    label = where or problem.name
    if not isinstance(state, Mapping):
        raise StateError(f"{label}: metadata.state: missing (the set was made before states were recorded)")
    for key in STATE_TEXT:
        if not isinstance(state.get(key), str):
            raise StateError(f"{label}: metadata.state.{key}: missing or not a string")
    for key in ("qpos", "qvel"):
        value = state.get(key)
        if not isinstance(value, list) or not all(isinstance(v, int | float) for v in value):
            raise StateError(f"{label}: metadata.state.{key}: missing or not a list of numbers")
    parts = problem.metadata.get("contact_parts")
    if not isinstance(parts, list) or len(parts) != problem.grasp.n_contacts:
        raise StateError(f"{label}: metadata.contact_parts: must name the hand body of every contact")
    return dict(state)


def restore(model: Any, data: Any, state: Mapping[str, Any], where: str = "state") -> None:
    """Put a recorded state into ``data`` and run ``mj_forward`` (contacts, frames, forces)."""
    import mujoco

    sizes = {"qpos": model.nq, "qvel": model.nv, "qacc_warmstart": model.nv, "ctrl": model.nu}
    mujoco.mj_resetData(model, data)
    for key in STATE_ARRAYS:
        if key not in state:
            continue
        value = np.asarray(state[key], float)
        if value.shape != (sizes[key],):
            raise StateError(f"{where}.{key}: {value.size} values, the scene has {sizes[key]}")
        getattr(data, key)[:] = value
    data.time = float(state.get("time_s", 0.0))
    mujoco.mj_forward(model, data)


def body_id(model: Any, name: str) -> int:
    import mujoco

    index = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    if index < 0:
        raise StateError(f"the scene has no body {name!r}")
    return int(index)


def _chain_dofs(model: Any, body: int) -> set[int]:
    """The dofs that move ``body``: its own joints' and its ancestors'."""
    out: set[int] = set()
    while body > 0:
        start, count = int(model.body_dofadr[body]), int(model.body_dofnum[body])
        out.update(range(start, start + count))
        body = int(model.body_parentid[body])
    return out


@dataclass(frozen=True)
class HandJoints:
    finger_dofs: np.ndarray  # dof indices the fingers' torques act on (sorted)
    palm_dofs: np.ndarray  # the palm chain's dofs (the wrist): held by the scene's own servos
    names: list[str]  # the finger dofs' joint names
    max_torque: np.ndarray  # per finger dof: its actuators' limit (inf where none is stated)


def hand_joints(model: Any, state: Mapping[str, Any]) -> HandJoints:
    """The finger and palm dofs of the hand, and each finger dof's torque limit: the sum over the
    actuators that drive it of |moment| x the actuator's force limit (``forcerange`` where force
    limited; ``ctrlrange`` x gain for a motor, whose force is gain x ctrl; none for a position servo
    without a force range: inf)."""
    import mujoco

    root, palm = body_id(model, state["hand_root"]), body_id(model, state["palm"])
    hand_dofs: set[int] = set()
    for body in range(1, model.nbody):
        b = body
        while b > 0 and b != root:
            b = int(model.body_parentid[b])
        if b == root:
            start = int(model.body_dofadr[body])
            hand_dofs.update(range(start, start + int(model.body_dofnum[body])))
    palm_dofs = _chain_dofs(model, palm)
    finger = np.array(sorted(hand_dofs - palm_dofs), dtype=int)
    limits = np.zeros(model.nv)
    unlimited = np.zeros(model.nv, dtype=bool)
    moment = actuator_moment(model)
    for a in range(model.nu):
        if model.actuator_forcelimited[a]:
            bound = float(np.max(np.abs(model.actuator_forcerange[a])))
        elif model.actuator_biasprm[a, 1] == 0 and model.actuator_ctrllimited[a]:  # a motor: force = gain ctrl
            bound = float(np.max(np.abs(model.actuator_ctrlrange[a])) * abs(model.actuator_gainprm[a, 0]))
        else:
            unlimited |= moment[a] != 0
            continue
        limits += np.abs(moment[a]) * bound
    limits[unlimited] = np.inf
    limits[limits == 0] = np.inf  # a dof no actuator drives has no stated limit
    names = [model.joint(int(model.dof_jntid[d])).name for d in finger]
    del mujoco
    return HandJoints(finger, np.array(sorted(palm_dofs & hand_dofs), dtype=int), names, limits[finger])


def actuator_moment(model: Any) -> np.ndarray:
    """The actuators' dense moment matrix (nu x nv) at the current state (``mj_forward`` first on a
    data object; the model alone gives each joint or tendon transmission's gear)."""
    import mujoco

    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return dense_moment(model, data)


def dense_moment(model: Any, data: Any) -> np.ndarray:
    import mujoco

    dense = np.zeros((model.nu, model.nv))
    moment = np.asarray(data.actuator_moment)
    if moment.shape == (model.nu, model.nv):
        return moment.copy()
    mujoco.mju_sparse2dense(dense, moment, data.moment_rownnz, data.moment_rowadr, data.moment_colind)
    return dense


@dataclass(frozen=True)
class ContactJacobians:
    bodies: list[int]  # the hand body of each contact
    points: np.ndarray  # n x 3 world points
    frames: np.ndarray  # n x 3 x 3 world frames, columns [n t1 t2]
    jp: np.ndarray  # n x 3 x nv translational Jacobians at the points
    jr: np.ndarray  # n x 3 x nv rotational Jacobians of the bodies


def contact_jacobians(model: Any, data: Any, problem: GraspProblem, state: Mapping[str, Any]) -> ContactJacobians:
    """The world point, frame and Jacobians of each problem contact (on its hand body), from the
    object's pose in ``data`` (the problem's contacts are in its inertial frame)."""
    import mujoco

    obj = body_id(model, state["object_body"])
    com = np.asarray(data.xipos[obj], float)
    rotation = np.asarray(data.ximat[obj], float).reshape(3, 3)
    parts = problem.metadata["contact_parts"]
    n = problem.grasp.n_contacts
    bodies, points = [], np.zeros((n, 3))
    frames = np.zeros((n, 3, 3))
    jp, jr = np.zeros((n, 3, model.nv)), np.zeros((n, 3, model.nv))
    for i, contact in enumerate(problem.grasp.contacts):
        body = body_id(model, parts[i])
        bodies.append(body)
        points[i] = com + rotation @ np.asarray(contact.position)
        frames[i] = rotation @ contact.frame
        mujoco.mj_jac(model, data, jp[i], jr[i], points[i], body)
    return ContactJacobians(bodies, points, frames, jp, jr)


def force_widths(problem: GraspProblem) -> list[int]:
    """Each contact's force length: 4 for a soft-finger contact (a ``torsion`` field), else 3."""
    return [4 if getattr(c, "torsion", None) else 3 for c in problem.grasp.contacts]


def torque_map(jac: ContactJacobians, widths: list[int], dofs: np.ndarray) -> np.ndarray:
    """The rows T (len(dofs) x sum(widths)) with ``tau[dofs] = T f``: each contact's force in its
    own coordinates [fn, ft1, ft2(, tn)] turned into the joint torques that push it."""
    blocks = []
    for i, width in enumerate(widths):
        block = jac.jp[i][:, dofs].T @ jac.frames[i]  # len(dofs) x 3
        if width == 4:
            block = np.hstack([block, (jac.jr[i][:, dofs].T @ jac.frames[i][:, 0])[:, None]])
        blocks.append(block)
    return np.hstack(blocks) if blocks else np.zeros((len(dofs), 0))


def torque_rows(
    model: Any, data: Any, problem: GraspProblem, state: Mapping[str, Any]
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The joint-torque limit rows of a problem (issue 22's ``torque_rows``/``max_torque``): one
    per finger dof that some contact loads and some actuator limits; passive contacts have zero
    columns (no finger joint pushes them)."""
    joints = hand_joints(model, state)
    jac = contact_jacobians(model, data, problem, state)
    rows = torque_map(jac, force_widths(problem), joints.finger_dofs)
    keep = np.isfinite(joints.max_torque) & (np.abs(rows).max(axis=1, initial=0.0) > 0)
    return rows[keep], joints.max_torque[keep], [name for name, k in zip(joints.names, keep, strict=True) if k]


__all__ = [
    "ContactJacobians",
    "HandJoints",
    "StateError",
    "actuator_moment",
    "contact_jacobians",
    "dense_moment",
    "force_widths",
    "hand_joints",
    "problem_state",
    "restore",
    "torque_map",
    "torque_rows",
]
