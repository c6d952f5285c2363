"""The one judge: what a method returned, turned into the status, message and metrics of its row.

Sweeps (``cells.cell_rows``), ``graspbench solve`` and the library (``solving.result_record``) call
``judge`` and nothing else, so an answer is judged the same way everywhere: the return value's
contract (``checking.validate_result``), the metrics (``scoring.score``), the multipliers'
certificate, the independent check against certified references (``checking.verify``), then a
method that wrote into its inputs overrides it all.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from graspbench.problems.contract import NO_FORCES, Status

from . import certify, checking
from .scoring import relative_gap, score

METRIC_NAMES = (
    "objective",
    "equilibrium_residual",
    "cone_violation",
    "pyramid_violation",
    "limit_violation",
    "pyramid_gap",
    "cone_gap",
    "duality_gap",
    "kkt_residual",
)


@dataclass(frozen=True)
class Judgement:
    status: str  # after the check
    claimed_status: str  # the method's (``error`` where its result broke the contract)
    message: str  # the method's message and the check's notes
    forces: np.ndarray | None  # the validated private copy (3n), or None
    iterations: int | None
    metrics: dict[str, Any] = field(default_factory=dict)  # METRIC_NAMES; empty without forces
    warm_state: Any = None
    proves_feasible: bool = False  # accepted forces: the problem is feasible whatever a reference said


def _radius(result: Any) -> float | None:
    """The radius of a ``forces_unbounded`` claim, where the result's ``info`` gives a finite one."""
    info = getattr(result, "info", None)
    value = info.get("radius") if isinstance(info, dict) else None
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0:
        return float(value)
    return None


def judge(
    copy: checking.ProblemCopy,
    result: Any,
    cone: str,
    objective_kind: str,
    tol: float,
    references: Mapping[str, checking.Reference | None],
    changed: list[str] | None = None,
) -> Judgement:
    """Judge ``result`` (any object: a plugin's result is not trusted) on ``copy``, the private data
    made before the solve; ``references`` maps ``"pyramid"`` and ``"exact"`` to the runner's
    references of the two cones (None where not solved)."""
    if objective_kind == MARGIN_L2:
        return _judge_margin(copy, result, cone, tol, changed)
    checked = checking.validate_result(result, copy.n_vars)
    metrics: dict[str, Any] = {}
    own = references.get(cone)
    if checked.forces is not None:
        trusted = {kind: ref.objective if ref is not None and ref.trusted else None for kind, ref in references.items()}
        metrics = score(copy, checked.forces, trusted.get(cone) if objective_kind == "l2" else None).as_dict()
        metrics["pyramid_gap"] = relative_gap(metrics["objective"], trusted.get("pyramid"))
        metrics["cone_gap"] = relative_gap(metrics["objective"], trusted.get("exact"))
        certificate = checking.certificate_of(copy, checked.forces, result, cone, objective_kind)
        metrics["duality_gap"] = None if certificate is None else certificate.duality_gap
        metrics["kkt_residual"] = None if certificate is None else certificate.kkt_residual
    else:
        certificate = None
    face_matrix = None if cone == "exact" else copy.face_matrix

    def linear() -> certify.LinearBracket:  # solved only where an LP objective's answer needs it
        return certify.linear_bracket(copy.grasp_matrix, copy.wrench, copy.mu, face_matrix, objective_kind, 1e-9,
                                      copy.normal_index, copy.limits)  # fmt: skip
    verdict = checking.verify(
        copy, checked.status, checked.forces, cone, objective_kind, tol, own, certificate, _radius(result), linear
    )
    status, note, message = verdict.status, verdict.note, checked.message
    if checked.broken:
        status, note, message = str(Status.ERROR), checking.broken_message(checked), ""
    if changed:
        status, note = str(Status.ERROR), f"the method changed its inputs ({', '.join(changed)}): not trusted"
    if note:
        message = (message + "; " if message else "") + note
    accepted = verdict.proves_feasible and status in (Status.OPTIMAL, Status.UNVERIFIED)
    return Judgement(
        str(status), checked.status, message, checked.forces, checked.iterations, metrics, checked.warm_state, accepted
    )


MARGIN_L2 = "margin_l2"


def _judge_margin(
    copy: checking.ProblemCopy, result: Any, cone: str, tol: float, changed: list[str] | None
) -> Judgement:
    """The margin objective (:mod:`problems.margin`): ``g = f - c`` judged as a least-norm answer of
    the shifted wrench ``w + G c`` (the runner computes ``c`` from its own copy), certified by the
    answer's multipliers or the runner's own dual bound (no reference is solved for the shifted
    problem); the forces and objective reported are ``f``'s."""
    from dataclasses import replace

    from graspbench.problems.margin import margin_preload, shifted_wrench

    preload = margin_preload(copy.grasp_matrix, copy.wrench, copy.normal_index)
    wrench = shifted_wrench(copy.grasp_matrix, copy.wrench, preload)
    wrench.setflags(write=False)
    shifted = replace(copy, wrench=wrench)
    checked = checking.validate_result(result, copy.n_vars)
    beyond = result
    if checked.forces is not None and not checked.broken:
        beyond = replace(result, forces=checked.forces - preload)  # a MethodResult: validate_result checked it
    verdict = judge(shifted, beyond, cone, "l2", tol, {}, changed)
    if verdict.forces is None:
        return verdict
    forces = verdict.forces + preload
    metrics = {**verdict.metrics, "objective": float(np.linalg.norm(forces)), "pyramid_gap": None, "cone_gap": None}
    return replace(verdict, forces=forces, metrics=metrics)


def expected_label(
    metadata_expected: str, reference_status: str | None, judgement: Judgement | None = None, proven: bool = False
) -> str:
    """The row's expected status. A label ``proven`` by construction (the stress family's exact-cone
    labels: a push 1e-6 beyond the largest feasible one is infeasible, though an answer within the
    check's tolerance exists) is the truth. Otherwise a certified reference optimum, or an answer the
    check accepted, proves the grasp feasible (whatever a set's label says); else the label, else the
    reference's claim (an uncertified reference leaves it ``unknown``)."""
    if proven and metadata_expected in ("feasible", "infeasible"):
        return metadata_expected
    if reference_status == Status.OPTIMAL or (judgement is not None and judgement.proves_feasible):
        return "feasible"
    if metadata_expected in ("feasible", "infeasible"):
        return metadata_expected
    return {Status.INFEASIBLE: "infeasible"}.get(reference_status or "", "unknown")


def status_correct(status: str, expected: str) -> bool | None:
    if expected not in ("feasible", "infeasible"):
        return None
    return (status == Status.OPTIMAL) if expected == "feasible" else (status in NO_FORCES)


# --- the references -------------------------------------------------------------------------------

REFERENCE_SOLVERS = {"pyramid": "qp-clarabel", "exact": "socp-clarabel"}


def solve_reference(problem: Any, faces: int, pyramid: str, cone: str, formulation: Any = None) -> checking.Reference:
    """The one way a reference is solved: the cone's reference solver (``REFERENCE_SOLVERS``) at the
    high preset on a fresh formulation, its answer certified by the runner (``checking.reference_answer``)."""
    from graspbench.methods import all_methods
    from graspbench.problems import build_formulation

    name = REFERENCE_SOLVERS[cone]
    cls = all_methods().get(name)
    if cls is None or not cls.available():
        return checking.Reference(Status.UNAVAILABLE.value, None, f"{name} is not available")
    copy = checking.ProblemCopy.of(problem, faces, pyramid)
    try:
        built = formulation if formulation is not None else build_formulation(problem, faces, pyramid)
        result = cls().solve(built, cls.resolve_options({"accuracy": "high"}))
    except Exception as err:  # a reference that fails leaves the answer unverified, never a crash
        return checking.Reference(Status.ERROR.value, None, f"{name}: {type(err).__name__}: {err}")
    ref = checking.reference_answer(result, copy, cone)
    said = checking.clean_text(result.message) if isinstance(getattr(result, "message", None), str) else ""
    note = "; ".join(part for part in (said, ref.note) if part)
    return checking.Reference(ref.status, ref.objective, note)
