"""Generated families of the other contact models (issue 22): soft fingers, force limits, stances.

Labelled as the point-contact families are (``problems.families``): every grasp is drawn again until
it holds its wrench on every cone, linearization and limit a sweep solves with
(``problems.feasibility.robustly_feasible``), so each is ``feasible`` by construction.

- ``soft-<family>``: the generated family's grasp with a torsional coefficient per contact, drawn
  uniformly in ``[torsion_min, torsion_max]`` (default 1-20 mm: fingertip pads; MuJoCo's default
  ``friction[1]`` is 5 mm) on a hand-sized object (the base family's lengths times ``HAND_SCALE``:
  a 5 cm sphere), kept where the soft grasp holds; each records its point-contact twin's
  exact optimum (``params.point_optimum``, None where the twin cannot hold the wrench).
- ``soft-pinch``: two antipodal soft fingers under a weight and a moment about the line through
  them, which no point-contact force can make (the point grasp's G has rank 5 and the moment is
  outside its range): infeasible with point contacts by construction, feasible with torsion.
- ``bounded-fingertips``: the fingertips layout with a minimum squeeze ``min_normal`` on every
  finger at ``raise`` times the free least-norm answer's smallest normal force (on the
  exact cones, by Clarabel: the free answer violates it, so it binds), and a cap ``max_normal`` at ``factor`` times
  the least largest normal force a robust answer needs (an LP; it binds where the squeezed answer
  reaches it). A cap tighter than that would bind more often but leave the small inner pyramids
  (friction mu cos(pi / m), half at m = 3) infeasible.
- ``stance``: a legged robot's balance problem, 3-4 point feet (n) under gravity plus a commanded
  acceleration of the body (the wrench ``m (g - a)`` about the centre of mass), on terrain tilted up
  to ``terrain_deg``; per foot ``min_normal`` (contact kept) and ``max_normal`` (the leg's limit).
- ``stance-patch``: 2-4 feet as 4-corner patches (n = 8, 12 or 16 contacts); each foot's total
  normal force bounded by one joint-torque row with ones on its corners' fn.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy import optimize

from .feasibility import _model_rows, robustly_feasible
from .model import Contact, Grasp, GraspProblem

GRAVITY = 9.81
MAX_DRAWS = 500
SOFT_BASES = ("sphere", "cylinder", "box", "ellipsoid", "fingertips")
# The soft variants' objects at a hand's scale (torsion is in metres): the base family's lengths times this.
HAND_SCALE = 0.05
LENGTHS = frozenset({"radius", "height", "a", "b", "c"})
TORSION_PARAMS: dict[str, tuple[Any, str]] = {
    "torsion_min": (0.001, "smallest torsional coefficient mu_t (m)"),
    "torsion_max": (0.02, "largest torsional coefficient mu_t (m)"),
}


def _fail(message: str) -> Exception:
    """A ``FamilyError`` (families.py imports this module: imported here, when raised)."""
    from .families import FamilyError

    return FamilyError(message)


def _torsions(rng: np.random.Generator, n: int, p: Mapping[str, Any]) -> np.ndarray:
    lo, hi = float(p["torsion_min"]), float(p["torsion_max"])
    if not 0 < lo <= hi:
        raise _fail(f"torsion_min must be > 0 and <= torsion_max, got {lo:g} and {hi:g}")
    return rng.uniform(lo, hi, n)


def _remade(contact: Contact, **fields: Any) -> Contact:
    """``contact`` with other model fields (torsion, bounds), through the validating constructor."""
    keep = {"torsion": contact.torsion, "min_normal": contact.min_normal, "max_normal": contact.max_normal}
    keep.update(fields)
    return Contact.create(contact.position, contact.normal, contact.mu, [contact.t1, contact.t2], **keep)


# The surface families' samplers (families.py): their soft variants draw the geometry themselves,
# kept where the soft grasp holds, whether or not its point-contact twin would.
SURFACES = {"sphere": ("_on_sphere", "radius"), "cylinder": ("_on_cylinder", "height"),
            "box": ("_on_box", "a"), "ellipsoid": ("_on_ellipsoid", "a")}  # fmt: skip


def soft_variant(base: str) -> Any:
    """The generator of ``soft-<base>``: the base family's draw with torsion on every contact. A
    surface family's draw is kept when the soft grasp holds its wrench (its point-contact twin may
    not: the share of those is what torsion buys); ``fingertips`` keeps its own draw (which holds
    with point contacts). Every problem records its point-contact twin's exact optimum
    (``point_optimum``, None where the twin is infeasible; Clarabel, uncertified)."""

    def generate(rng: np.random.Generator, n: int, mu: float, p: Mapping[str, Any]) -> tuple[list, str, dict]:
        from . import families

        for attempt in range(1, MAX_DRAWS + 1):
            if base in SURFACES:
                sampler, lever = getattr(families, SURFACES[base][0]), SURFACES[base][1]
                points = [sampler(rng, p) for _ in range(n)]
                point_contacts = [families._contact(rng, x, normal, mu) for x, normal in points]
                wrench = families._wrench(rng, p["wrench"], p["scale"], float(p[lever]))
                extra: dict[str, Any] = {}
            else:
                problems, _, extra = families.FAMILIES[base].generator(rng, n, mu, p)
                point_contacts, wrench = list(problems[0].grasp.contacts), problems[0].wrench
            torsion = _torsions(rng, n, p)
            contacts = [_remade(c, torsion=float(t)) for c, t in zip(point_contacts, torsion, strict=True)]
            grasp = Grasp.from_contacts(contacts)
            if robustly_feasible(grasp, wrench):
                twin = _point_optimum(Grasp.from_contacts(point_contacts), wrench)
                info = {"soft_draws": attempt, "point_optimum": twin, "point_feasible": twin is not None}
                return [GraspProblem.create(grasp, wrench)], "feasible", {**extra, **info}
        raise _fail(f"family soft-{base}: no soft grasp held its wrench in {MAX_DRAWS} draws")

    return generate


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    while True:
        v = rng.standard_normal(3)
        if np.linalg.norm(v) > 1e-6:
            return _unit(v)


def _frame_contact(
    rng: np.random.Generator, position: np.ndarray, normal: np.ndarray, mu: float, **model: Any
) -> Contact:
    from .model import default_tangents

    t1, t2 = default_tangents(normal)
    angle = rng.uniform(0.0, 2.0 * np.pi)
    u1 = np.cos(angle) * t1 + np.sin(angle) * t2
    return Contact.create(position, normal, mu, [u1, np.cross(normal, u1)], **model)


def soft_pinch(rng: np.random.Generator, n: int, mu: float, p: Mapping[str, Any]) -> tuple[list, str, dict]:
    """Two antipodal soft fingers; the wrench's moment about their axis is a share of what their
    torsion can hold at the weight's normal force."""
    r = float(p["radius"])
    for attempt in range(1, MAX_DRAWS + 1):
        axis = _random_unit(rng)
        torsion = _torsions(rng, 2, p)
        contacts = [
            _frame_contact(rng, r * axis, -axis, mu, torsion=float(torsion[0])),
            _frame_contact(rng, -r * axis, axis, mu, torsion=float(torsion[1])),
        ]
        force = float(p["scale"]) * _random_unit(rng)
        # Holding the weight takes fn ~ |force| / (2 mu) per finger; their torsion holds up to
        # ~ mu_t fn each: the moment asked is ``moment_share`` of that, about the axis.
        capacity = float(np.sum(torsion)) * np.linalg.norm(force) / (2.0 * mu)
        moment = float(p["moment_share"]) * capacity * rng.choice([-1.0, 1.0]) * axis
        wrench = np.concatenate([force, moment])
        grasp = Grasp.from_contacts(contacts)
        if robustly_feasible(grasp, wrench):
            info = {"draws": attempt, "point_feasible": False, "point_optimum": None}
            return [GraspProblem.create(grasp, wrench)], "feasible", info
    raise _fail(f"family soft-pinch: no pinch held its moment in {MAX_DRAWS} draws")


def _smallest_largest_normal(grasp: Grasp, wrench: np.ndarray) -> float | None:
    """min over robust forces of max_i fn_i (an LP with an epigraph variable); None if none balance."""
    rows, upper = _model_rows(grasp)
    nv, idx = grasp.n_vars, grasp.normal_indices()
    normal = np.zeros((len(idx), nv + 1))
    normal[np.arange(len(idx)), idx] = 1.0
    normal[:, -1] = -1.0
    a_ub = np.vstack([np.hstack([rows, np.zeros((rows.shape[0], 1))]), normal])
    b_ub = np.concatenate([upper, np.zeros(len(idx))])
    cost = np.zeros(nv + 1)
    cost[-1] = 1.0
    a_eq = np.hstack([grasp.grasp_matrix, np.zeros((6, 1))])
    found = optimize.linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=-wrench, bounds=(None, None), method="highs")
    return float(found.x[-1]) if found.status == 0 else None


def _point_optimum(grasp: Grasp, wrench: np.ndarray) -> float | None:
    """||f|| of the least-norm point-contact answer on the exact cones (None: infeasible or failed)."""
    found = _least_norm(grasp, wrench)
    return None if found is None else round(float(np.linalg.norm(found)), 12)


def _least_norm_normals(grasp: Grasp, wrench: np.ndarray) -> np.ndarray | None:
    found = _least_norm(grasp, wrench)
    return None if found is None else found[grasp.normal_indices()]


def _least_norm(grasp: Grasp, wrench: np.ndarray) -> np.ndarray | None:
    """The least-norm point-contact answer on the exact cones, by Clarabel (a generator's estimate,
    never a reference: the runner certifies its own)."""
    import clarabel
    from scipy import sparse

    n, nv = grasp.n_contacts, grasp.n_vars
    scale = np.ones(nv)
    scale[grasp.normal_indices()] = grasp.mu
    a = sparse.csc_matrix(np.vstack([grasp.grasp_matrix, -np.diag(scale)]))
    b = np.concatenate([-np.asarray(wrench, dtype=float), np.zeros(nv)])
    cones = [clarabel.ZeroConeT(6)] + [clarabel.SecondOrderConeT(3) for _ in range(n)]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solution = clarabel.DefaultSolver(sparse.identity(nv, format="csc") * 2.0, np.zeros(nv), a, b, cones,
                                      settings).solve()  # fmt: skip
    if solution.status != clarabel.SolverStatus.Solved:
        return None
    return np.asarray(solution.x)


def bounded_fingertips(rng: np.random.Generator, n: int, mu: float, p: Mapping[str, Any]) -> tuple[list, str, dict]:
    from .families import FAMILIES

    if not p["factor"] > 1.0:
        raise _fail(f"factor must be > 1 (the cap must leave room), got {p['factor']!r}")
    base = FAMILIES["fingertips"].generator
    for attempt in range(1, MAX_DRAWS + 1):
        problems, _, extra = base(rng, n, mu, p)
        point = problems[0]
        free = _least_norm_normals(point.grasp, point.wrench)
        if free is None:
            continue
        # The squeeze is above the free least-norm answer's smallest normal force: that bound binds.
        load = float(np.linalg.norm(point.wrench[:3]))
        squeeze = max(float(p["squeeze"]) * load, float(p["raise"]) * float(free.min()))
        raised = Grasp.from_contacts([_remade(c, min_normal=squeeze) for c in point.grasp.contacts])
        least = _smallest_largest_normal(raised, point.wrench)
        if least is None:
            continue
        cap = float(p["factor"]) * least  # what some robust answer needs, with room: feasible everywhere
        contacts = [_remade(c, min_normal=squeeze, max_normal=cap) for c in point.grasp.contacts]
        grasp = Grasp.from_contacts(contacts)
        if robustly_feasible(grasp, point.wrench):
            return [GraspProblem.create(grasp, point.wrench)], "feasible", {**extra, "bound_draws": attempt}
    raise _fail(f"family bounded-fingertips: no bounded grasp held its wrench in {MAX_DRAWS} draws")


# Foot layouts about the centre of mass (x forward, y left), in metres: 2, 3 and 4 feet.
FEET = {
    2: np.array([[0.0, 0.1], [0.0, -0.1]]),
    3: np.array([[0.2, 0.0], [-0.1, 0.17], [-0.1, -0.17]]),
    4: np.array([[0.2, 0.15], [0.2, -0.15], [-0.2, 0.15], [-0.2, -0.15]]),
}
STANCE_PARAMS: dict[str, tuple[Any, str]] = {
    "mass": (20.0, "body mass (kg)"),
    "height": (0.4, "centre of mass above the feet (m)"),
    "accel": (2.0, "largest horizontal commanded acceleration (m/s^2); vertical up to half of it"),
    "terrain_deg": (10.0, "largest tilt of a foot's ground normal (degrees)"),
    "jitter": (0.03, "foot placement jitter (m)"),
    "min_share": (0.02, "per-foot minimum normal force, a share of the weight (contact kept)"),
    "max_share": (0.8, "per-foot maximum normal force, a share of the weight (the leg's limit)"),
    "foot_half": (0.05, "half the side of a square foot patch (m; stance-patch)"),
}


def _stance_wrench(rng: np.random.Generator, p: Mapping[str, Any]) -> np.ndarray:
    """The wrench on the body at its centre of mass: ``m g - m a`` (the feet supply ``m (a - g)``)."""
    heading = rng.uniform(0.0, 2.0 * np.pi)
    horizontal = float(p["accel"]) * np.sqrt(rng.uniform())
    a = np.array([horizontal * np.cos(heading), horizontal * np.sin(heading), rng.uniform(-0.5, 0.5) * p["accel"]])
    m = float(p["mass"])
    return np.concatenate([m * (np.array([0.0, 0.0, -GRAVITY]) - a), np.zeros(3)])


def _ground_normal(rng: np.random.Generator, tilt_deg: float) -> np.ndarray:
    tilt = np.radians(tilt_deg) * np.sqrt(rng.uniform())
    az = rng.uniform(0.0, 2.0 * np.pi)
    return np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])


def stance(patch: bool) -> Any:
    def generate(rng: np.random.Generator, n: int, mu: float, p: Mapping[str, Any]) -> tuple[list, str, dict]:
        feet = n // 4 if patch else n
        if feet not in FEET or (patch and n % 4):
            raise _fail(f"{'4 corners per foot, 2-4 feet' if patch else '3-4 feet'}: n = {n}")
        weight = float(p["mass"]) * GRAVITY
        low, high = float(p["min_share"]) * weight, float(p["max_share"]) * weight
        for attempt in range(1, MAX_DRAWS + 1):
            contacts, rows, limits = [], [], []
            for foot in FEET[feet]:
                centre = np.array([*(foot + rng.uniform(-p["jitter"], p["jitter"], 2)), -float(p["height"])])
                normal = _ground_normal(rng, float(p["terrain_deg"]))
                if not patch:
                    contacts.append(_frame_contact(rng, centre, normal, mu, min_normal=low, max_normal=high))
                    continue
                t1 = _unit(np.cross(normal, [0.0, 1.0, 0.0]))
                t2 = np.cross(normal, t1)
                half = float(p["foot_half"])
                first = len(contacts)
                for sx in (1.0, -1.0):
                    for sy in (1.0, -1.0):
                        corner = centre + half * (sx * t2 + sy * t1)
                        contacts.append(Contact.create(corner, normal, mu, [t1, t2], min_normal=low / 4))
                rows.append(list(range(first, first + 4)))
                limits.append(high)
            torque_rows = max_torque = None
            if patch:  # a foot's total normal force: ones on its corners' fn (3 entries per corner)
                torque_rows = np.zeros((len(rows), 3 * len(contacts)))
                for k, corners in enumerate(rows):
                    torque_rows[k, [3 * c for c in corners]] = 1.0
                max_torque = limits
            grasp = Grasp.from_contacts(contacts, torque_rows, max_torque)
            wrench = _stance_wrench(rng, p)
            if robustly_feasible(grasp, wrench):
                return [GraspProblem.create(grasp, wrench)], "feasible", {"draws": attempt, "feet": feet}
        raise _fail(f"family stance{'-patch' if patch else ''}: no stance held in {MAX_DRAWS} draws")

    return generate
