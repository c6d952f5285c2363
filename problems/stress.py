"""The ``stress`` family: grasps where solvers and judges struggle, with labels known by construction.

Four kinds in seven variants (the boundary at four offsets), cycled by the case index (``kind =
"mixed"``: a sweep's stress family holds ``len(VARIANTS)`` cases, each variant once), or one kind
fixed by the ``kind`` parameter:

- ``boundary``: n contacts on a regular polygon in a plane, normals along +z, under a weight W and a
  horizontal push s through the polygon's centre. With the exact cones the largest feasible push is
  s* = mu W, whatever n: the moments force no more than W on the normals (sum fn = W) and the
  tangential forces add up to s, so s <= sum ||ft_i|| <= mu sum fn_i = mu W; equal shares reach it.
  The push is s*(1 + delta), delta in (-1e-3, +1e-3, -1e-6, +1e-6): feasible below s*, infeasible
  above, on the exact cone (``expected_exact``; the pyramids' labels are the references').
- ``tiny-mu``: n fingers in antipodal pairs on one axis (a pinch; an odd finger beside one of them)
  holding a load across the axis at mu in [1e-6, 1e-3] (log-uniform): a large-force grasp, feasible
  on every cone (the cones are cones: any load scales), optimum about 0.7 / mu times the load. G has
  rank 5.
- ``huge-mu``: n contacts on a sphere at mu in [30, 1e3] (log-uniform), the wrench -G f of forces f
  drawn inside every cone and pyramid (``||ft|| <= 0.4 mu fn``): feasible by construction.
- ``rank-deficient``: n contacts on one line (the x axis), normals across it, so no force makes a
  moment about x: G has rank at most 5; the wrench is -G f of forces inside every pyramid: feasible
  by construction, in range(G) by construction.

A generated mu is the problem's own, not the sweep grid's: the row's ``mu`` column is the smallest
friction coefficient of the problem.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .model import Contact, Grasp, GraspProblem, default_tangents

KINDS = ("boundary", "tiny-mu", "huge-mu", "rank-deficient")
BOUNDARY_OFFSETS = (-1e-3, 1e-3, -1e-6, 1e-6)
VARIANTS = (("boundary", 0), ("tiny-mu", 0), ("boundary", 1), ("huge-mu", 0), ("boundary", 2), ("rank-deficient", 0),
            ("boundary", 3))  # fmt: skip
FEASIBLE, INFEASIBLE, UNKNOWN = "feasible", "infeasible", "unknown"
# Forces drawn inside every pyramid of m >= 3 faces: the inner pyramid reaches mu cos(pi/m) >= mu / 2.
INSIDE_FRACTION = 0.4


def _frame(rng: np.random.Generator, normal: np.ndarray) -> list[np.ndarray]:
    t1, t2 = default_tangents(normal)
    angle = rng.uniform(0.0, 2.0 * np.pi)
    u1 = math.cos(angle) * t1 + math.sin(angle) * t2
    return [u1, np.cross(normal, u1)]


def _contact(rng: np.random.Generator, position: np.ndarray, normal: np.ndarray, mu: float) -> Contact:
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    return Contact.create(position, normal, mu, _frame(rng, normal))


def _inside(rng: np.random.Generator, n: int, mu: float, size: float) -> np.ndarray:
    """Forces (3n, contact frames) strictly inside every cone and pyramid of friction ``mu``."""
    out = np.zeros((n, 3))
    out[:, 0] = size * rng.uniform(0.5, 1.5, n)
    angle = rng.uniform(0.0, 2.0 * np.pi, n)
    reach = INSIDE_FRACTION * mu * out[:, 0] * rng.uniform(0.0, 1.0, n)
    out[:, 1], out[:, 2] = reach * np.cos(angle), reach * np.sin(angle)
    return out.reshape(-1)


def _log_uniform(rng: np.random.Generator, low: float, high: float) -> float:
    return float(math.exp(rng.uniform(math.log(low), math.log(high))))


def _boundary(rng: np.random.Generator, n: int, mu: float, offset: int) -> tuple[GraspProblem, str, dict]:
    radius = rng.uniform(0.02, 0.2)
    turn = rng.uniform(0.0, 2.0 * np.pi)
    contacts = []
    for i in range(n):
        a = turn + 2.0 * np.pi * i / n
        contacts.append(_contact(rng, [radius * math.cos(a), radius * math.sin(a), 0.0], [0.0, 0.0, 1.0], mu))
    weight = rng.uniform(0.5, 20.0)
    delta = BOUNDARY_OFFSETS[offset % len(BOUNDARY_OFFSETS)]
    direction = rng.uniform(0.0, 2.0 * np.pi)
    push = mu * weight * (1.0 + delta)
    # The object's load: the weight down and the push, both through the polygon's centre.
    w = np.array([push * math.cos(direction), push * math.sin(direction), -weight, 0.0, 0.0, 0.0])
    label = FEASIBLE if delta < 0 else INFEASIBLE
    problem = GraspProblem.create(Grasp.from_contacts(contacts), w)
    return problem, UNKNOWN, {"expected_exact": label, "boundary_offset": delta}


def _tiny_mu(rng: np.random.Generator, n: int) -> tuple[GraspProblem, str, dict]:
    mu = _log_uniform(rng, 1e-6, 1e-3)
    axis = rng.standard_normal(3)
    axis /= np.linalg.norm(axis)
    radius = rng.uniform(0.01, 0.1)
    contacts = [_contact(rng, (1 if i % 2 == 0 else -1) * radius * axis, (-1 if i % 2 == 0 else 1) * axis, mu)
                for i in range(n)]  # fmt: skip
    load = rng.standard_normal(3)
    load -= (load @ axis) * axis  # across the fingers: held by friction alone
    load *= rng.uniform(0.1, 10.0) / np.linalg.norm(load)
    problem = GraspProblem.create(Grasp.from_contacts(contacts), np.concatenate([load, np.zeros(3)]))
    return problem, FEASIBLE, {"drawn_mu": mu}


def _from_forces(rng: np.random.Generator, contacts: list[Contact], mu: float) -> GraspProblem:
    grasp = Grasp.from_contacts(contacts)
    forces = _inside(rng, len(contacts), mu, rng.uniform(0.1, 10.0))
    return GraspProblem.create(grasp, -(grasp.grasp_matrix @ forces))


def _huge_mu(rng: np.random.Generator, n: int) -> tuple[GraspProblem, str, dict]:
    mu = _log_uniform(rng, 30.0, 1e3)
    contacts = []
    for _ in range(n):
        u = rng.standard_normal(3)
        u /= np.linalg.norm(u)
        contacts.append(_contact(rng, 0.05 * u, -u, mu))
    return _from_forces(rng, contacts, mu), FEASIBLE, {"drawn_mu": mu}


def _rank_deficient(rng: np.random.Generator, n: int, mu: float) -> tuple[GraspProblem, str, dict]:
    contacts = []
    for i in range(n):
        a = rng.uniform(0.0, 2.0 * np.pi)
        normal = np.array([0.0, math.cos(a), math.sin(a)])
        contacts.append(_contact(rng, [0.1 * (i - (n - 1) / 2), 0.0, 0.0], normal, mu))
    return _from_forces(rng, contacts, mu), FEASIBLE, {}


def stress(rng: np.random.Generator, n: int, mu: float, p: Mapping[str, Any]) -> tuple[list, str, dict]:
    """One stress case (see the module's docstring); ``p["_index"]`` picks the kind for ``mixed``."""
    index = int(p["_index"])
    kind, offset = VARIANTS[index % len(VARIANTS)] if p["kind"] == "mixed" else (str(p["kind"]), index)
    if kind == "boundary":
        problem, label, extra = _boundary(rng, n, mu, offset)
    elif kind == "tiny-mu":
        problem, label, extra = _tiny_mu(rng, n)
    elif kind == "huge-mu":
        problem, label, extra = _huge_mu(rng, n)
    elif kind == "rank-deficient":
        problem, label, extra = _rank_deficient(rng, n, mu)
    else:
        from .families import FamilyError

        raise FamilyError(f"unknown stress kind {kind!r}; choose mixed or one of {', '.join(KINDS)}")
    return [problem], label, {"kind": kind, **extra}
