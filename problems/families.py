"""Generated grasp families: seeded, deterministic problem generators for sweeps.

Every problem is generated from a numpy ``Generator`` seeded by a hash of (family, n, mu, seed,
index, family parameters), so the same sweep configuration always gives the same problems and the
same problem ids (:func:`problem_id`, a hash of the problem's data alone).

Each problem's metadata holds ``{"family", "params", "expected", "case"}`` (and ``"step"`` on
trajectories). ``expected`` is ``"feasible"`` or ``"infeasible"`` only where known by construction
and ``"unknown"`` elsewhere (the runner labels those from its certified references). Known by
construction: the paper's examples; the ``infeasible`` family; the surface families, fingertips and
pinch, whose grasps are drawn again until one holds its wrench on every cone and pyramid (a sufficient
LP test, ``problems.feasibility``; the draw count is in the params), so that a cell of K problems
holds K feasible ones; the stress family's labels (``problems.stress``).

A *case* is what one benchmark cell solves: one problem, or a trajectory's steps in order.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .feasibility import robustly_feasible
from .io import problem_to_dict
from .model import Contact, Grasp, GraspProblem, default_tangents
from .paper import PAPER_MU, paper_example, paper_rotation
from .stress import VARIANTS as STRESS_VARIANTS
from .stress import stress

FEASIBLE, INFEASIBLE, UNKNOWN = "feasible", "infeasible", "unknown"

Case = tuple[GraspProblem, ...]
# generator(rng, n, mu, params) -> (problems of one case, expected label, extra params to record)
Generator = Callable[[np.random.Generator, int, float, Mapping[str, Any]], tuple[list[GraspProblem], str, dict]]


class FamilyError(ValueError):
    """Unknown family or parameter; the message is one line."""


@dataclass(frozen=True)
class Family:
    name: str
    description: str
    generator: Generator | None  # None for the paper's fixed families
    parameters: Mapping[str, tuple[Any, str]] = field(default_factory=dict)  # name -> (default, meaning)
    trajectory: bool = False
    n_range: tuple[int, int] = (2, 64)  # accepted contact counts; others in a sweep grid are skipped
    fixed_n: int | None = None  # the family ignores the n grid
    fixed_mu: float | None = None  # the family ignores the mu grid
    fixed_count: int | None = None  # the family ignores problems_per_cell (a set of variants)

    def contact_counts(self, grid: list[int]) -> list[int]:
        if self.fixed_n is not None:
            return [self.fixed_n]
        lo, hi = self.n_range
        return [n for n in grid if lo <= n <= hi]

    def frictions(self, grid: list[float]) -> list[float]:
        return [self.fixed_mu] if self.fixed_mu is not None else list(grid)

    def resolve_params(self, given: Mapping[str, Any] | None) -> dict[str, Any]:
        out = {key: default for key, (default, _) in self.parameters.items()}
        for key, value in (given or {}).items():
            if key not in self.parameters:
                known = ", ".join(sorted(self.parameters)) or "none"
                raise FamilyError(f"family {self.name!r} has no parameter {key!r} (parameters: {known})")
            default = self.parameters[key][0]
            if isinstance(default, (int, float)) and not isinstance(default, bool):
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise FamilyError(f"parameter {key!r} of family {self.name!r} must be a number, got {value!r}")
                value = _checked_number(self.name, key, value, default)
            elif isinstance(default, str) and not isinstance(value, str):
                raise FamilyError(f"parameter {key!r} of family {self.name!r} must be a string, got {value!r}")
            out[key] = value
        return out


# Parameters that are sizes, counts or magnitudes (> 0) and those that may be 0 (offsets, spreads).
POSITIVE_PARAMETERS = frozenset({"radius", "height", "a", "b", "c", "scale", "lever", "mu_scale", "steps"})
MAX_PARAMETER = 1e6
MAX_STEPS = 100_000


def _checked_number(family: str, key: str, value: float, default: float) -> float:
    """A finite number in range, of the default's type (an integer parameter takes no fraction)."""
    where = f"parameter {key!r} of family {family!r}"
    if not math.isfinite(value) or abs(value) > MAX_PARAMETER:
        raise FamilyError(f"{where} must be a finite number of magnitude at most {MAX_PARAMETER:g}, got {value!r}")
    if isinstance(default, int):
        if value != int(value):
            raise FamilyError(f"{where} must be an integer, got {value!r}")
        value = int(value)
        if key == "steps" and not 1 <= value <= MAX_STEPS:
            raise FamilyError(f"{where} must be in [1, {MAX_STEPS}], got {value}")
    else:
        value = float(value)
    if key in POSITIVE_PARAMETERS and not value > 0:
        raise FamilyError(f"{where} must be > 0, got {value!r}")
    if key in ("offset", "flatness") and value < 0:
        raise FamilyError(f"{where} must be >= 0, got {value!r}")
    return value


# --- seeding and ids -------------------------------------------------------------------------------


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def case_rng(family: str, n: int, mu: float, seed: int, index: int, params: Mapping[str, Any]) -> np.random.Generator:
    """The generator of one case: seeded by a hash, so cases are independent of each other and of order."""
    key = _canonical([family, int(n), repr(float(mu)), int(seed), int(index), dict(params)])
    digest = hashlib.sha256(key.encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:16], "little"))


# Significant digits of every number an id is computed from: the generators' arrays differ in their
# last bits between CPUs (37 of 125 ids differed between an AMD and an Intel machine with one numpy),
# far below this.
ID_DIGITS = 10
ID_ZERO = 1e-12


def _rounded(value: Any) -> Any:
    """``value`` with every float rounded to ``ID_DIGITS`` significant digits (and -0.0 as 0.0)."""
    if isinstance(value, float):  # rounding noise about zero (1e-17 here, -3e-18 there) is zero
        return 0.0 if abs(value) < ID_ZERO else float(f"{value:.{ID_DIGITS}g}") + 0.0
    if isinstance(value, dict):
        return {key: _rounded(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_rounded(item) for item in value]
    return value


def problem_id(problem: GraspProblem) -> str:
    """A stable id, equal across machines: the first 16 hex digits of the sha256 of the problem's
    data (contacts or G, mu, wrench), rounded to ``ID_DIGITS`` significant digits, as canonical
    JSON; the name and metadata are not part of it."""
    data = problem_to_dict(problem)
    data.pop("name", None)
    data.pop("metadata", None)
    return hashlib.sha256(_canonical(_rounded(data)).encode()).hexdigest()[:16]


# --- geometry helpers ------------------------------------------------------------------------------


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    while True:
        v = rng.standard_normal(3)
        norm = np.linalg.norm(v)
        if norm > 1e-6:
            return v / norm


def _contact(rng: np.random.Generator, position: np.ndarray, normal: np.ndarray, mu: float) -> Contact:
    """A contact with a random tangent frame: the default tangents turned about the normal."""
    normal = _unit(np.asarray(normal, float))
    t1, t2 = default_tangents(normal)
    angle = rng.uniform(0.0, 2.0 * np.pi)
    c, s = np.cos(angle), np.sin(angle)
    u1 = c * t1 + s * t2
    u2 = np.cross(normal, u1)
    return Contact.create(position, normal, mu, [u1, u2])


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation matrix about a unit axis."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def _wrench(rng: np.random.Generator, kind: str, scale: float, lever: float) -> np.ndarray:
    """``gravity``: a weight along a random direction acting at a random centre of mass (offset up to
    ``0.1 * lever``); ``random``: a Gaussian 6-d wrench of norm ``scale``."""
    if kind == "gravity":
        force = scale * _random_unit(rng)
        com = 0.1 * lever * rng.uniform(-1.0, 1.0, 3)
        return np.concatenate([force, np.cross(com, force)])
    if kind == "random":
        w = rng.standard_normal(6)
        return scale * w / np.linalg.norm(w)
    raise FamilyError(f"unknown wrench kind {kind!r}; choose gravity or random")


WRENCH_PARAMS: dict[str, tuple[Any, str]] = {
    "wrench": ("gravity", "gravity (a weight along a random direction at an offset centre of mass) or random (6-d)"),
    "scale": (1.0, "the wrench's force magnitude (norm for random wrenches)"),
}


# --- surface samplers (point on the surface, inward unit normal) ----------------------------------


def _on_sphere(rng: np.random.Generator, p: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    u = _random_unit(rng)
    return p["radius"] * u, -u


def _on_cylinder(rng: np.random.Generator, p: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    r, h = p["radius"], p["height"]
    side, cap = 2.0 * np.pi * r * h, np.pi * r * r
    pick = rng.uniform(0.0, side + 2.0 * cap)
    if pick < side:  # lateral surface, uniform by area
        theta, z = rng.uniform(0.0, 2.0 * np.pi), rng.uniform(-h / 2, h / 2)
        radial = np.array([np.cos(theta), np.sin(theta), 0.0])
        return r * radial + np.array([0.0, 0.0, z]), -radial
    rho, theta = r * np.sqrt(rng.uniform()), rng.uniform(0.0, 2.0 * np.pi)
    sign = 1.0 if pick < side + cap else -1.0
    return np.array([rho * np.cos(theta), rho * np.sin(theta), sign * h / 2]), np.array([0.0, 0.0, -sign])


def _on_box(rng: np.random.Generator, p: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    half = np.array([p["a"], p["b"], p["c"]])
    areas = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]])
    axis = int(rng.choice(3, p=areas / areas.sum()))
    sign = rng.choice([-1.0, 1.0])
    point = rng.uniform(-half, half)
    point[axis] = sign * half[axis]
    normal = np.zeros(3)
    normal[axis] = -sign
    return point, normal


def _on_ellipsoid(rng: np.random.Generator, p: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    axes = np.array([p["a"], p["b"], p["c"]])
    point = axes * _random_unit(rng)  # not uniform by area; fine for a benchmark
    return point, -_unit(point / axes**2)


# A generated grasp is drawn again until it holds its wrench (``problems.feasibility``), at most this
# many times: a cell of K problems holds K feasible ones (the infeasible family holds the others).
MAX_DRAWS = 2000  # an ellipsoid at n = 3, mu 0.2-1.0 took up to 297 draws in 10 cases


def _feasible_draw(draw: Callable[[], tuple[list[Contact], np.ndarray]], family: str, n: int) -> tuple[list, str, dict]:
    """The first draw whose grasp holds its wrench on every cone, labelled feasible by construction."""
    for attempt in range(1, MAX_DRAWS + 1):
        contacts, w = draw()
        grasp = Grasp.from_contacts(contacts)
        if robustly_feasible(grasp, w):
            return [GraspProblem.create(grasp, w)], FEASIBLE, {"draws": attempt}
    raise FamilyError(f"family {family!r}: no grasp of {n} contacts held its wrench in {MAX_DRAWS} draws")


def _surface_family(name: str, sampler: Callable, lever_key: str) -> Generator:
    def generate(rng: np.random.Generator, n: int, mu: float, p: Mapping[str, Any]) -> tuple[list, str, dict]:
        def draw() -> tuple[list[Contact], np.ndarray]:
            contacts = []
            for _ in range(n):
                point, normal = sampler(rng, p)
                contacts.append(_contact(rng, point, normal, mu))
            return contacts, _wrench(rng, p["wrench"], p["scale"], float(p[lever_key]))

        return _feasible_draw(draw, name, n)

    return generate


# --- special families ------------------------------------------------------------------------------


def _fingertips(rng: np.random.Generator, n: int, mu: float, p: Mapping[str, Any]) -> tuple[list, str, dict]:
    """A thumb at azimuth pi opposing n-1 fingers spread around azimuth 0, near the equator of a
    sphere (the paper's Fig. 3 layout with jitter). At n = 2 (a thumb and one finger, a pinch that
    need not be antipodal) no force has a moment about the line through the two contacts: the
    wrench's moment about that line is taken out (the object's weight acts through that line), so
    that the grasp can hold it."""
    spread = np.radians(p["spread_deg"])
    jitter = np.radians(p["jitter_deg"])
    fingers = n - 1
    azimuths = [np.pi] + [(0.0 if fingers == 1 else -spread / 2 + spread * k / (fingers - 1)) for k in range(fingers)]

    def draw() -> tuple[list[Contact], np.ndarray]:
        contacts = []
        for az in azimuths:
            az = az + rng.uniform(-jitter, jitter)
            el = rng.uniform(-jitter, jitter)
            u = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
            contacts.append(_contact(rng, p["radius"] * u, -u, mu))
        w = _wrench(rng, p["wrench"], p["scale"], p["radius"])
        return contacts, (_without_axis_moment(contacts, w) if n == 2 else w)

    return _feasible_draw(draw, "fingertips", n)


def _without_axis_moment(contacts: list[Contact], w: np.ndarray) -> np.ndarray:
    """``w`` less its moment about the line through two contacts (what two point contacts cannot
    resist): the torque's component along the line, taken about a point of it."""
    a, b = (np.asarray(c.position, float) for c in contacts)
    axis = _unit(b - a)
    force, torque = w[:3], w[3:]
    about_line = float(axis @ (torque - np.cross(a, force)))
    return np.concatenate([force, torque - about_line * axis])


def _pinch(rng: np.random.Generator, n: int, mu: float, p: Mapping[str, Any]) -> tuple[list, str, dict]:
    """Two antipodal contacts: G has rank 5 (no torque about the line through the contacts)."""
    r = p["radius"]

    def draw() -> tuple[list[Contact], np.ndarray]:
        u = _random_unit(rng)
        contacts = [_contact(rng, r * u, -u, mu), _contact(rng, -r * u, u, mu)]
        force = p["scale"] * _random_unit(rng)
        # A weight through the centre lies in range(G); an offset adds torque that may not.
        com = p["offset"] * r * rng.uniform(-1.0, 1.0, 3)
        return contacts, np.concatenate([force, np.cross(com, force)])

    return _feasible_draw(draw, "pinch", n)


def _infeasible(rng: np.random.Generator, n: int, mu: float, p: Mapping[str, Any]) -> tuple[list, str, dict]:
    """Grasps that cannot hold their wrench, by construction (for every m, both pyramids and the cone):

    - ``one-sided`` (even index): every normal within pi/2 - atan(2 mu) of a direction d, so every
      contact force (inside an outer pyramid with m >= 3, whose edges reach mu / cos(pi/m) <= 2 mu)
      has f.d >= 0; the wrench's force +s d would need sum f.d = -s < 0.
    - ``out-of-range`` (odd index): contacts on one line; no force produces torque about that line,
      and the wrench has such a torque: it lies outside range(G).
    """
    kind = p["kind"]
    if kind == "alternate":
        kind = "one-sided" if p["_index"] % 2 == 0 else "out-of-range"
    d = _random_unit(rng)
    contacts = []
    if kind == "one-sided":
        max_angle = max(0.02, np.pi / 2 - np.arctan(2.0 * mu) - 0.05)
        for _ in range(n):
            # a normal at a random angle <= max_angle from d
            angle = rng.uniform(0.0, max_angle)
            side = _unit(np.cross(d, _random_unit(rng)))
            normal = np.cos(angle) * d + np.sin(angle) * side
            contacts.append(_contact(rng, -p["radius"] * normal, normal, mu))
        torque = 0.1 * p["scale"] * rng.standard_normal(3)
        w = np.concatenate([p["scale"] * d, torque])
    elif kind == "out-of-range":
        for t in np.linspace(-p["radius"], p["radius"], n):
            contacts.append(_contact(rng, t * d, _random_unit(rng), mu))
        force = p["scale"] * _random_unit(rng)
        w = np.concatenate([force, p["scale"] * d])  # a torque about the contact line
    else:
        raise FamilyError(f"unknown infeasible kind {kind!r}; choose alternate, one-sided or out-of-range")
    return [GraspProblem.create(Grasp.from_contacts(contacts), w)], INFEASIBLE, {"kind": kind}


def _ill_conditioned(rng: np.random.Generator, n: int, mu: float, p: Mapping[str, Any]) -> tuple[list, str, dict]:
    """Nearly coplanar normals (contacts on a thin band around an equator), a small friction
    coefficient (mu * mu_scale) and long lever arms (positions scaled by ``lever``)."""
    flat = p["flatness"]
    mu_small = mu * p["mu_scale"]
    contacts = []
    for k in range(n):
        az = 2.0 * np.pi * k / n + rng.uniform(-0.3, 0.3)
        el = rng.uniform(-flat, flat)
        u = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        contacts.append(_contact(rng, p["lever"] * u, -u, mu_small))
    force = p["scale"] * _unit(np.array([0.0, 0.0, -1.0]) + 0.05 * rng.standard_normal(3))
    com = 0.01 * p["lever"] * rng.uniform(-1.0, 1.0, 3)
    w = np.concatenate([force, np.cross(com, force)])
    return [GraspProblem.create(Grasp.from_contacts(contacts), w)], UNKNOWN, {"effective_mu": mu_small}


def _trajectory(rng: np.random.Generator, n: int, mu: float, p: Mapping[str, Any]) -> tuple[list, str, dict]:
    """Quasi-static manipulation: contacts spread around a sphere's equator, a weight at an offset
    centre of mass whose direction turns by ``turn_deg`` in ``steps`` equal steps about a random axis."""
    contacts = []
    for k in range(n):
        az = 2.0 * np.pi * k / n + rng.uniform(-0.3, 0.3)
        el = rng.uniform(-0.4, 0.4)
        u = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        contacts.append(_contact(rng, p["radius"] * u, -u, mu))
    grasp = Grasp.from_contacts(contacts)
    force0 = p["scale"] * _unit(np.array([0.0, 0.0, -1.0]) + 0.2 * rng.standard_normal(3))
    com = 0.1 * p["radius"] * rng.uniform(-1.0, 1.0, 3)
    axis = _random_unit(rng)
    steps = int(p["steps"])
    problems = []
    for k in range(steps):
        force = _rotation(axis, np.radians(p["turn_deg"]) * k / max(1, steps - 1)) @ force0
        problems.append(GraspProblem.create(grasp, np.concatenate([force, np.cross(com, force)])))
    return problems, UNKNOWN, {}


# --- the registry ----------------------------------------------------------------------------------

_RADIUS = {"radius": (1.0, "object radius")}

FAMILIES: dict[str, Family] = {
    f.name: f
    for f in [
        Family(
            "paper",
            "The paper's Examples 1 and 2 (3 contacts, mu 0.3); ignores n, mu and the count",
            None,
            fixed_n=3,
            fixed_mu=PAPER_MU,
        ),
        Family(
            "paper-rotation",
            "The paper's Example 3: the Fig. 3 grasp under a weight turning 2 pi (a trajectory)",
            None,
            {"steps": (100, "trajectory steps")},
            trajectory=True,
            fixed_n=3,
            fixed_mu=PAPER_MU,
        ),
        Family(
            "sphere",
            "n contacts uniform on a sphere, inward normals, random tangent frames",
            _surface_family("sphere", _on_sphere, "radius"),
            {**_RADIUS, **WRENCH_PARAMS},
            n_range=(3, 64),  # two contacts cannot resist a moment about their axis
        ),
        Family(
            "cylinder",
            "n contacts on a cylinder (side and caps, uniform by area), inward normals",
            _surface_family("cylinder", _on_cylinder, "height"),
            {"radius": (0.5, "cylinder radius"), "height": (2.0, "cylinder height"), **WRENCH_PARAMS},
            n_range=(3, 64),  # two contacts cannot resist a moment about their axis
        ),
        Family(
            "box",
            "n contacts on a box's faces (uniform by area), inward face normals",
            _surface_family("box", _on_box, "a"),
            {"a": (1.0, "half extent x"), "b": (0.7, "half extent y"), "c": (0.5, "half extent z"), **WRENCH_PARAMS},
            n_range=(3, 64),  # two contacts cannot resist a moment about their axis
        ),
        Family(
            "ellipsoid",
            "n contacts on an ellipsoid (scaled sphere points), inward normals",
            _surface_family("ellipsoid", _on_ellipsoid, "a"),
            {"a": (1.5, "semi-axis x"), "b": (1.0, "semi-axis y"), "c": (0.6, "semi-axis z"), **WRENCH_PARAMS},
            n_range=(3, 64),  # two contacts cannot resist a moment about their axis
        ),
        Family(
            "fingertips",
            "Precision grasps like the paper's Fig. 3: a thumb opposing n-1 fingertips (n = 2..32; at n = 2 "
            "a pinch whose wrench has no moment about the contact line)",
            _fingertips,
            {
                **_RADIUS,
                "spread_deg": (90.0, "angular spread of the fingers"),
                "jitter_deg": (12.0, "random jitter of each fingertip"),
                **WRENCH_PARAMS,
            },
            n_range=(2, 32),
        ),
        Family(
            "pinch",
            "Two antipodal contacts: a rank-deficient G (rank 5); ignores the n grid",
            _pinch,
            {
                **_RADIUS,
                "offset": (0.0, "centre-of-mass offset (times radius); > 0 adds torque"),
                "scale": (1.0, "weight magnitude"),
            },
            fixed_n=2,
        ),
        Family(
            "infeasible",
            "Grasps that cannot hold their wrench by construction (one-sided contacts; contacts on a line "
            "under torque about it), labeled infeasible",
            _infeasible,
            {
                **_RADIUS,
                "kind": ("alternate", "alternate, one-sided or out-of-range"),
                "scale": (1.0, "wrench magnitude"),
            },
        ),
        Family(
            "ill-conditioned",
            "Near-degenerate grasps: nearly coplanar normals, small mu (mu * mu_scale), long lever arms",
            _ill_conditioned,
            {
                "lever": (25.0, "contact distance from the centre"),
                "flatness": (1e-3, "normal elevation spread (rad)"),
                "mu_scale": (0.25, "friction scale"),
                "scale": (1.0, "weight magnitude"),
            },
            n_range=(3, 64),
        ),
        Family(
            "trajectory",
            "A fixed grasp under a slowly turning weight, solved in order with warm starts",
            _trajectory,
            {
                **_RADIUS,
                "steps": (20, "trajectory steps"),
                "turn_deg": (45.0, "total turn of the weight"),
                "scale": (1.0, "weight magnitude"),
            },
            trajectory=True,
            n_range=(3, 64),
        ),
        Family(
            "stress",
            "Where solvers and judges struggle (problems/stress.py): a push at 1 +- 1e-3 and 1 +- 1e-6 of the "
            "largest feasible one, pinches at mu 1e-6..1e-3, mu 30..1e3, contacts on one line (rank-deficient G); "
            "the family's own mu, labels by construction",
            stress,
            {"kind": ("mixed", "mixed (its seven variants, a case each), boundary, tiny-mu, huge-mu, rank-deficient")},
            fixed_n=4,
            fixed_count=len(STRESS_VARIANTS),
        ),
    ]
}


def _contact_model_families() -> list[Family]:
    """The families of the other contact models (``problems.contact_families``)."""
    from . import contact_families as cf

    def hand_scale(params: Mapping[str, tuple[Any, str]]) -> dict[str, tuple[Any, str]]:
        # torsion is in metres: the object's lengths at a hand's scale (a unit sphere becomes 5 cm)
        return {key: ((default * cf.HAND_SCALE, f"{meaning} (m)") if key in cf.LENGTHS else (default, meaning))
                for key, (default, meaning) in params.items()}  # fmt: skip

    soft = [
        Family(
            f"soft-{base}",
            f"{FAMILIES[base].description}; soft fingers (torsion mu_t in [torsion_min, torsion_max]), hand-sized",
            cf.soft_variant(base),
            {**hand_scale(FAMILIES[base].parameters), **cf.TORSION_PARAMS},
            n_range=FAMILIES[base].n_range,
        )
        for base in cf.SOFT_BASES
    ]
    return [
        *soft,
        Family(
            "soft-pinch",
            "Two antipodal soft fingers under a weight and a moment about their axis (infeasible with point contacts)",
            cf.soft_pinch,
            {
                "radius": (0.03, "the fingers' distance from the object's centre (m)"),
                "scale": (1.0, "the weight's magnitude"),
                "moment_share": (0.5, "the moment about the axis, a share of what the torsion holds"),
                **cf.TORSION_PARAMS,
            },
            fixed_n=2,
        ),
        Family(
            "bounded-fingertips",
            "The fingertips layout with a binding cap on every normal force and a minimum squeeze",
            cf.bounded_fingertips,
            {
                **FAMILIES["fingertips"].parameters,
                "factor": (1.05, "the cap at least this times the least largest normal force an answer needs (> 1)"),
                "raise": (1.5, "the squeeze over the free least-norm answer's smallest normal force"),
                "squeeze": (0.05, "the minimum normal force, a share of the wrench's force"),
            },
            n_range=FAMILIES["fingertips"].n_range,
        ),
        Family(
            "stance",
            "A legged robot's balance: 3-4 point feet, gravity plus a commanded acceleration, normal bounds per foot",
            cf.stance(patch=False),
            dict(cf.STANCE_PARAMS),
            n_range=(3, 4),
        ),
        Family(
            "stance-patch",
            "2-4 feet as 4-corner patches (n = 8, 12, 16); each foot's total normal force bounded (a torque row)",
            cf.stance(patch=True),
            dict(cf.STANCE_PARAMS),
            n_range=(8, 16),
        ),
    ]


FAMILIES.update((f.name, f) for f in _contact_model_families())


def get_family(name: str) -> Family:
    if name not in FAMILIES:
        raise FamilyError(f"unknown family {name!r} (known: {', '.join(FAMILIES)})")
    return FAMILIES[name]


def _label(problem: GraspProblem, name: str, metadata: dict[str, Any]) -> GraspProblem:
    return GraspProblem.create(problem.grasp, problem.wrench, name, metadata)


def takes_mu_range(family: str) -> bool:
    """Whether a family draws each case's mu from a sweep's ``mu_range`` (a generated family that
    takes the grid's mu: not the paper's, nor the stress family, which draws its own)."""
    spec = get_family(family)
    return spec.generator is not None and spec.fixed_mu is None and spec.fixed_count is None


def generate_cases(
    family: str, n: int, mu: float, count: int, seed: int = 0, params: Mapping[str, Any] | None = None,
    mu_range: tuple[float, float] | None = None,
) -> list[Case]:
    """``count`` cases of a family at (n, mu) (the paper's families ignore n, mu and count). With
    ``mu_range`` (lo, hi), a family that ``takes_mu_range`` draws each case's mu uniformly in it
    (``mu`` is then unused); the drawn value is in the case's params.

    Deterministic: case ``i`` depends only on (family, n, mu or mu_range, seed, i, params).
    """
    spec = get_family(family)
    resolved = spec.resolve_params(params)
    if family == "paper":
        return [
            (
                _label(
                    paper_example(k),
                    f"paper-example-{k}",
                    {"family": family, "params": {"example": k}, "expected": FEASIBLE, "case": f"paper-example-{k}"},
                ),
            )
            for k in (1, 2)
        ]
    if family == "paper-rotation":
        steps = int(resolved["steps"])
        case = "paper-rotation"
        meta = {"family": family, "params": dict(resolved), "expected": UNKNOWN, "case": case}
        return [tuple(_label(p, p.name, {**meta, "step": k}) for k, p in enumerate(paper_rotation(steps)))]
    if spec.fixed_n is not None:  # the family ignores the n grid
        n = spec.fixed_n
    if n not in spec.contact_counts([n]):
        raise FamilyError(f"family {family!r} takes n in {spec.n_range}, got {n}")
    cases: list[Case] = []
    if spec.fixed_count is not None and resolved.get("kind", "mixed") == "mixed":
        count = spec.fixed_count
    ranged = mu_range is not None and takes_mu_range(family)
    for index in range(int(count)):
        if ranged:
            lo, hi = (float(v) for v in mu_range)  # type: ignore[union-attr]
            rng = case_rng(family, n, lo, seed, index, {**resolved, "_mu_range": [lo, hi]})
            mu = float(rng.uniform(lo, hi))
            case = f"{family}-n{n}-mu{lo:g}to{hi:g}-s{seed}-{index:03d}"
        else:
            rng = case_rng(family, n, mu, seed, index, resolved)
            case = f"{family}-n{n}-mu{float(mu):g}-s{seed}-{index:03d}"
        problems, expected, extra = spec.generator(rng, n, float(mu), {**resolved, "_index": index})
        params = {**resolved, **extra, "n": n, "mu": float(mu), "seed": seed, "index": index}
        if ranged:
            params["mu_range"] = [lo, hi]
        meta = {"family": family, "params": params, "expected": expected, "case": case}
        if spec.trajectory:
            cases.append(tuple(_label(p, f"{case}-step{k:03d}", {**meta, "step": k}) for k, p in enumerate(problems)))
        else:
            cases.append((_label(problems[0], case, meta),))
    return cases


def describe_families() -> list[dict[str, Any]]:
    """Each family's name, description and parameters (for ``graspbench list families``)."""
    rows = []
    for spec in FAMILIES.values():
        rows.append(
            {
                "name": spec.name,
                "description": spec.description,
                "trajectory": spec.trajectory,
                "n": spec.fixed_n if spec.fixed_n is not None else list(spec.n_range),
                "mu": spec.fixed_mu if spec.fixed_mu is not None else "grid",
                "parameters": {k: {"default": d, "meaning": m} for k, (d, m) in spec.parameters.items()},
            }
        )
    return rows


__all__ = [
    "FAMILIES",
    "FEASIBLE",
    "INFEASIBLE",
    "UNKNOWN",
    "Case",
    "Family",
    "FamilyError",
    "case_rng",
    "describe_families",
    "generate_cases",
    "get_family",
    "problem_id",
    "takes_mu_range",
]
