"""Does it hold? A GFO answer commanded to the hand in MuJoCo, closed loop (``graspbench simulate``).

For each settled grasp state of a physics set (a problem whose metadata carries the simulator state,
see :mod:`problems.physics_hand`) and each method setting and safety factor ``s``:

1. the problem is solved at ``mu * s`` (and ``mu_t * s`` for soft contacts) through the runner's
   judged path (:func:`runners.api.solve`, the references solved and certified): only an answer the
   runner's check calls ``optimal`` is *commanded*; any other status is *not commanded* (never
   "dropped");
2. the state is restored (``mj_forward`` reproduces the problem's contacts: checked), the finger
   actuators are switched off (gain and bias zero: no position servo) and the finger joints get
   ``tau = J_c^T f + qfrc_bias`` every step (the contact Jacobian of each contact on its hand body at
   the start, gravity and bias compensated at the current state); a contact on a body with no finger
   dof behind it (the palm) is passive: no joint pushes it, the wrist keeps the scene's own servo at
   its recorded target;
3. the problem's disturbance (its wrench less the object's weight, which the simulator applies
   itself) is applied to the object, fixed in the world frame, for ``HOLD_S``, with the scene's own
   contact model (condim, cone and impratio as in the file) and once more with elliptic cones.

Held: the object's centre of mass moved less than ``DRIFT_M`` and it turned less than ``DRIFT_RAD``
at the end. The realized contact forces (``mj_contactForce`` of the hand-object contacts at the last
step, each assigned to the nearest problem contact on the same hand body, in that contact's frame as
it moved with the object) are compared with the commanded ones (actuated contacts only; relative
error ||f_real - f_cmd|| / ||f_cmd||), and the friction margin of both at the true mu is
``min_i (mu_i fn_i - ||ft_i||) / ||f||``. A *baseline* run per grasp keeps the scene's own servos at
their recorded targets under the same disturbance: it fills the confusion table's row of grasps a
method calls infeasible (would the hand, as the set recorded it, have held them?).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from graspbench.problems import GraspProblem, problem_from_dict, problem_to_dict
from graspbench.problems.physics_hand import (
    StateError,
    body_id,
    contact_jacobians,
    dense_moment,
    force_widths,
    hand_joints,
    problem_state,
    restore,
    torque_map,
)

HOLD_S = 0.5  # the disturbance acts this long (s)
DRIFT_M = 5e-3  # held: the centre of mass moved less than this (m; a tenth of the block's 5 cm)...
DRIFT_RAD = 0.1  # ... and the object turned less than this (rad, 5.7 degrees)
MATCH_M = 1e-2  # a realized contact within this of a problem contact (same hand body) is its force
CONTACT_MODELS = ("scene", "elliptic")
SETTLED = ("initial", "held")  # the recorded states that are at rest (not the closing's steps)
REPRODUCE_M = 1e-6  # a restored state's contacts must be where the problem's are (positions, m)


class SimulateError(ValueError):
    """Bad input to ``simulate``: one line, exit 2."""


def settled_problems(problems: Iterable[tuple[str, GraspProblem]]) -> list[tuple[str, GraspProblem]]:
    """The set's settled grasp states: cases at rest (not trajectory steps), with a state."""
    out = []
    for file, problem in problems:
        params = problem.metadata.get("params", {})
        if "step" in problem.metadata or not isinstance(params, Mapping) or params.get("state") not in SETTLED:
            continue
        out.append((file, problem))
    return out


def scaled_friction(problem: GraspProblem, safety: float) -> GraspProblem:
    """The problem with every friction coefficient (and torsional coefficient) times ``safety``."""
    if safety == 1.0:
        return problem
    data = problem_to_dict(problem)
    for contact in data.get("contacts", []):
        contact["mu"] = contact["mu"] * safety
        if contact.get("torsion"):
            contact["torsion"] = contact["torsion"] * safety
    return problem_from_dict(data)


def solved_model(problem: GraspProblem, torsion: bool = True, torque_limits: bool = False) -> GraspProblem:
    """The problem the methods solve: without its joint-torque rows unless ``torque_limits`` (the
    simulation applies the torques directly, past the actuators' force ranges), and as point
    contacts where ``torsion`` is off (the sets before issue 22)."""
    data = problem_to_dict(problem)
    changed = False
    if not torque_limits and "torque_rows" in data:
        data.pop("torque_rows")
        data.pop("max_torque", None)
        changed = True
    if not torsion:
        for contact in data.get("contacts", []):
            changed |= contact.pop("torsion", None) is not None
    return problem_from_dict(data) if changed else problem


def margin(forces: np.ndarray, widths: Sequence[int], mu: np.ndarray, torsion: np.ndarray | None = None) -> float:
    """The grasp's friction margin: ``min_i mu_i (fn_i - sqrt(||ft_i||^2 / mu_i^2 + tn_i^2 / mu_t,i^2)) / ||f||``
    (``mu fn - ||ft||`` for a point contact) over the contacts that carry force (negative: outside a
    cone; a contact that lost touch carries none and is not in it)."""
    parts = np.split(np.asarray(forces, float), np.cumsum(widths)[:-1])
    total = float(np.linalg.norm(forces))
    loaded = [i for i, f in enumerate(parts) if np.linalg.norm(f) > 1e-9 * max(total, 1e-300)]
    if total == 0.0 or not loaded:
        return math.nan

    def one(i: int) -> float:
        f = parts[i]
        use = np.linalg.norm(f[1:3]) / mu[i]
        if len(f) == 4 and torsion is not None and torsion[i] > 0:
            use = float(np.hypot(use, f[3] / torsion[i]))
        return float(mu[i] * (f[0] - use))

    return min(one(i) for i in loaded) / total


def lost_contacts(forces: np.ndarray, widths: Sequence[int], mask: np.ndarray) -> int:
    """How many of the contacts in ``mask`` carry no force."""
    parts = np.split(np.asarray(forces, float), np.cumsum(widths)[:-1])
    return sum(1 for i, f in enumerate(parts) if mask[i] and not np.any(f))


@dataclass
class Scenes:
    """The scene models of one assets folder, loaded once per (scene, contact model, mode)."""

    folder: Path
    models: dict[tuple[str, str, str], Any]
    checked: dict[str, str]

    @classmethod
    def of(cls, folder: Path) -> Scenes:
        return cls(Path(folder), {}, {})

    def check(self, state: Mapping[str, Any], where: str) -> None:
        from graspbench.problems.physics import scene_sha256

        xml = state["scene"]
        if xml not in self.checked:
            if not (self.folder / xml).is_file():
                raise SimulateError(f"{where}: metadata.state.scene: {self.folder / xml} is missing")
            try:
                self.checked[xml] = scene_sha256(self.folder, xml)
            except FileNotFoundError as err:
                raise SimulateError(f"{where}: metadata.state.scene: {err}") from None
        if self.checked[xml] != state["scene_sha256"]:
            raise SimulateError(
                f"{where}: metadata.state.scene_sha256: {xml} in {self.folder} hashes to {self.checked[xml][:16]}..., "
                f"the set recorded {state['scene_sha256'][:16]}... (another version of the assets)"
            )

    def model(self, xml: str, contact_model: str, mode: str, state: Mapping[str, Any]) -> Any:
        """The scene with ``contact_model`` (``scene``: as in the file; ``elliptic``: elliptic cones)
        and, in mode ``torque``, the actuators that drive a finger dof switched off."""
        import mujoco

        key = (xml, contact_model, mode)
        if key not in self.models:
            model = mujoco.MjModel.from_xml_path(str(self.folder / xml))
            if contact_model == "elliptic":
                model.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
            if mode == "torque":
                joints = hand_joints(model, state)
                data = mujoco.MjData(model)
                mujoco.mj_forward(model, data)
                moment = dense_moment(model, data)
                for a in range(model.nu):
                    if np.any(moment[a, joints.finger_dofs] != 0):
                        model.actuator_gainprm[a, :] = 0.0
                        model.actuator_biasprm[a, :] = 0.0
            self.models[key] = model
        return self.models[key]


def check_reproduced(model: Any, data: Any, problem: GraspProblem, state: Mapping[str, Any], where: str) -> None:
    """The restored state must give the problem's contacts (a state of another MuJoCo build may not)."""
    import mujoco
    from graspbench.problems.physics import _descendants, _hand_contacts, grasp_from_contacts, merge_contacts

    obj = body_id(model, state["object_body"])
    hand = _descendants(model, body_id(model, state["hand_root"]))
    grasp = grasp_from_contacts(merge_contacts(_hand_contacts(model, data, obj, hand)))
    same = grasp.n_contacts == problem.grasp.n_contacts and all(
        np.max(np.abs(np.asarray(a.position) - np.asarray(b.position))) <= REPRODUCE_M
        for a, b in zip(grasp.contacts, problem.grasp.contacts, strict=True)
    )
    if not same:
        raise SimulateError(
            f"{where}: metadata.state: restored in mujoco {mujoco.__version__}, the state gives {grasp.n_contacts} "
            f"contacts, not the problem's {problem.grasp.n_contacts} where they are (the set's MuJoCo differs?)"
        )


@dataclass
class Hold:
    held: bool
    drift_m: float
    rotation_rad: float
    realized: np.ndarray  # the realized forces in the problem's contact coordinates


def _rotation_angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(a.T @ b) - 1.0) / 2.0, -1.0, 1.0)))


def run_hold(
    model: Any, problem: GraspProblem, state: Mapping[str, Any], forces: np.ndarray | None, hold_s: float = HOLD_S
) -> Hold:
    """One closed-loop run: ``forces`` commanded through the finger joints (None: the scene's own
    servos at the recorded targets, the baseline), the disturbance on the object for ``hold_s``."""
    import mujoco

    data = mujoco.MjData(model)
    restore(model, data, state)
    obj = body_id(model, state["object_body"])
    p0, r0 = data.xipos[obj].copy(), data.ximat[obj].reshape(3, 3).copy()
    widths = force_widths(problem)
    mass = float(model.body_subtreemass[obj])
    wrench = np.asarray(problem.wrench, float)
    data.xfrc_applied[obj, :3] = r0 @ wrench[:3] - mass * np.asarray(model.opt.gravity, float)
    data.xfrc_applied[obj, 3:] = r0 @ wrench[3:]
    dofs = np.zeros(0, dtype=int)
    tau = np.zeros(0)
    if forces is not None:
        dofs = hand_joints(model, state).finger_dofs
        jac = contact_jacobians(model, data, problem, state)
        tau = torque_map(jac, widths, dofs) @ np.asarray(forces, float)
    for _ in range(max(1, round(hold_s / float(model.opt.timestep)))):
        mujoco.mj_step1(model, data)
        if forces is not None:
            data.qfrc_applied[dofs] = tau + data.qfrc_bias[dofs]
        mujoco.mj_step2(model, data)
    mujoco.mj_forward(model, data)  # the contacts and forces at the final state
    drift = float(np.linalg.norm(data.xipos[obj] - p0))
    turn = _rotation_angle(r0, data.ximat[obj].reshape(3, 3))
    realized = realized_forces(model, data, problem, state, widths)
    return Hold(drift <= DRIFT_M and turn <= DRIFT_RAD, drift, turn, realized)


def realized_forces(
    model: Any, data: Any, problem: GraspProblem, state: Mapping[str, Any], widths: Sequence[int]
) -> np.ndarray:
    """The hand-object contact forces now, summed onto the problem contacts (nearest, same hand body,
    within ``MATCH_M``), in each contact's frame as it moved with the object."""
    import mujoco

    obj = body_id(model, state["object_body"])
    jac = contact_jacobians(model, data, problem, state)
    parts = problem.metadata["contact_parts"]
    starts = np.concatenate([[0], np.cumsum(widths)])
    out = np.zeros(int(starts[-1]))
    force = np.zeros(6)
    for k in range(data.ncon):
        contact = data.contact[k]
        b1, b2 = int(model.geom_bodyid[contact.geom1]), int(model.geom_bodyid[contact.geom2])
        if obj not in (b1, b2) or b1 == b2:
            continue
        other = b1 if b2 == obj else b2
        sign = 1.0 if b2 == obj else -1.0  # the force on geom2 is +frame^T f
        candidates = [i for i, name in enumerate(parts) if jac.bodies[i] == other and name]
        if not candidates:
            continue
        distances = [float(np.linalg.norm(jac.points[i] - contact.pos)) for i in candidates]
        nearest = candidates[int(np.argmin(distances))]
        if min(distances) > MATCH_M:
            continue
        mujoco.mj_contactForce(model, data, k, force)
        frame = np.asarray(contact.frame).reshape(3, 3)
        world = sign * frame.T @ force[:3]
        i = nearest
        out[starts[i] : starts[i] + 3] += jac.frames[i].T @ world
        if widths[i] == 4:
            out[starts[i] + 3] += float(jac.frames[i][:, 0] @ (sign * frame.T @ force[3:]))
    return out


def actuated(problem: GraspProblem, model: Any, data: Any, state: Mapping[str, Any]) -> np.ndarray:
    """Per contact: True where some finger dof pushes it (False: passive, e.g. on the palm)."""
    jac = contact_jacobians(model, data, problem, state)
    dofs = hand_joints(model, state).finger_dofs
    return np.array([np.abs(jac.jp[i][:, dofs]).max(initial=0.0) > 0 for i in range(problem.grasp.n_contacts)])


def options_key(options: Mapping[str, Any]) -> str:
    return hashlib.sha256(repr(sorted(options.items())).encode()).hexdigest()[:8]


@dataclass(frozen=True)
class Setting:
    method: str
    options: dict[str, Any]  # faces and pyramid for a pyramid method; {} for an exact-cone one

    @property
    def label(self) -> str:
        if not self.options:
            return self.method
        return f"{self.method} {self.options['pyramid']} m={self.options['faces']}"


def _median(values: Sequence[float]) -> float | None:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.median(finite)) if finite else None


def simulate_grasps(
    problems: Sequence[tuple[str, GraspProblem]],
    scenes: Scenes,
    settings: Sequence[Setting],
    safeties: Sequence[float],
    contact_models: Sequence[str] = CONTACT_MODELS,
    hold_s: float = HOLD_S,
    torsion: bool = True,
    torque_limits: bool = False,
) -> list[dict[str, Any]]:
    """One record per (grasp, setting, safety, contact model); see the module's docstring (``torsion``,
    ``torque_limits``: :func:`solved_model`)."""
    import mujoco

    from .api import solve as judged_solve

    records = []
    for file, stored in problems:
        problem = solved_model(stored, torsion, torque_limits)
        try:
            state = problem_state(problem, file)
        except StateError as err:
            raise SimulateError(str(err)) from None
        scenes.check(state, file)
        xml = state["scene"]
        base = scenes.model(xml, "scene", "servo", state)
        data = mujoco.MjData(base)
        restore(base, data, state, f"{file}: metadata.state")
        check_reproduced(base, data, problem, state, file)
        pushed = actuated(problem, base, data, state)
        widths = force_widths(problem)
        mu = np.asarray(problem.grasp.mu, float)
        mu_t = np.asarray(problem.grasp.torsion, float)
        act = np.repeat(pushed, widths)
        baseline = {
            cm: run_hold(scenes.model(xml, cm, "servo", state), problem, state, None, hold_s) for cm in contact_models
        }
        for setting in settings:
            for safety in safeties:
                result = judged_solve(
                    scaled_friction(problem, safety), setting.method, verify=True, **_solve_args(setting)
                )
                commanded = result.status == "optimal" and result.forces is not None
                forces = np.concatenate([np.ravel(f) for f in result.forces]) if commanded else None
                for cm in contact_models:
                    record: dict[str, Any] = {
                        "problem": file,
                        "method": setting.method,
                        "options": dict(setting.options),
                        "safety": safety,
                        "contact_model": cm,
                        "status": result.status,
                        "commanded": commanded,
                        "contacts": problem.grasp.n_contacts,
                        "passive_contacts": int((~pushed).sum()),
                        "baseline_held": baseline[cm].held,
                    }
                    if commanded:
                        hold = run_hold(scenes.model(xml, cm, "torque", state), problem, state, forces, hold_s)
                        cmd = forces[act]
                        error = (
                            float(np.linalg.norm(hold.realized[act] - cmd) / np.linalg.norm(cmd))
                            if np.any(cmd)
                            else None
                        )
                        record.update(
                            held=hold.held,
                            drift_m=hold.drift_m,
                            rotation_rad=hold.rotation_rad,
                            force_error=error,
                            commanded_margin=margin(forces, widths, mu, mu_t),
                            realized_margin=margin(hold.realized, widths, mu, mu_t),
                            lost_contacts=lost_contacts(hold.realized, widths, pushed),
                            objective=result.objective,
                        )
                    records.append(record)
    return records


def _solve_args(setting: Setting) -> dict[str, Any]:
    return {"faces": setting.options["faces"], "pyramid": setting.options["pyramid"]} if setting.options else {}


SUMMARY_KEYS = (
    "method",
    "options",
    "safety",
    "contact_model",
    "grasps",
    "held",
    "hold_rate",
    "median_drift_m",
    "median_force_error",
    "predicted_feasible",
    "feasible_held",
    "feasible_dropped",
    "infeasible_held",
    "infeasible_dropped",
)


def summarize(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (method setting, safety, contact model), the keys of ``SUMMARY_KEYS``: ``held``
    and ``hold_rate`` of the commanded grasps (those the method's answer, checked, calls feasible),
    the drift's median over them, the force error's over those held; the confusion table's
    infeasible row counts the baseline (the scene's own servos) holding or not."""
    groups: dict[tuple[str, str, float, str], list[dict[str, Any]]] = {}
    for r in records:
        key = (r["method"], repr(sorted(r["options"].items())), r["safety"], r["contact_model"])
        groups.setdefault(key, []).append(r)
    rows = []
    for group in groups.values():
        first = group[0]
        feasible = [r for r in group if r["commanded"]]
        held = [r for r in feasible if r["held"]]
        others = [r for r in group if not r["commanded"]]
        rows.append(
            {
                "method": first["method"],
                "options": first["options"],
                "safety": first["safety"],
                "contact_model": first["contact_model"],
                "grasps": len(group),
                "held": len(held),
                "hold_rate": len(held) / len(feasible) if feasible else None,
                "median_drift_m": _median([r["drift_m"] for r in feasible]),
                "median_force_error": _median([r["force_error"] for r in held]),
                "predicted_feasible": len(feasible),
                "feasible_held": len(held),
                "feasible_dropped": len(feasible) - len(held),
                "infeasible_held": sum(r["baseline_held"] for r in others),
                "infeasible_dropped": sum(not r["baseline_held"] for r in others),
            }
        )
    return rows


__all__ = [
    "CONTACT_MODELS",
    "DRIFT_M",
    "DRIFT_RAD",
    "HOLD_S",
    "SUMMARY_KEYS",
    "Hold",
    "Scenes",
    "Setting",
    "SimulateError",
    "StateError",
    "actuated",
    "check_reproduced",
    "margin",
    "problem_state",
    "realized_forces",
    "run_hold",
    "scaled_friction",
    "settled_problems",
    "simulate_grasps",
    "summarize",
]
