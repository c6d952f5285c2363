"""The runner's independent check: what a method returned, judged on data it cannot reach.

One set of functions, used by sweeps (``cells.cell_rows``), ``graspbench solve`` and
``graspbench check-method`` alike:

- ``ProblemCopy.of(problem, faces, pyramid)``: private copies of G, w, mu and the face matrix F,
  made before the method sees the formulation (F is built afresh, never taken from the shared
  cache a method could write to). Scores and checks use only these.
- ``input_fingerprint`` before and after a solve: a method that wrote into its inputs (the
  formulation's arrays, the problem's, the options) is an ``error``, whatever it claimed.
- ``validate_result``: the return value's contract (a ``MethodResult``; a method's status, never
  one of the runner's own such as ``crashed`` or ``inaccurate``; finite real forces of shape 3n; an
  iteration count that is an int in [0, 2^63); a message that is a string). A broken promise is an
  ``error`` with the reason, never a crash.
- ``verify``: a claimed ``optimal`` stands only when the forces balance the wrench and lie in the
  method's cone within the tolerance, relative to the problem's own force scale (``force_scale``),
  and (``||f||`` methods) the objective is not above a trustworthy reference. Without one the cell
  is ``unverified``; at a zero wrench the exact optimum f = 0 is known and needs no reference.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from graspbench.methods import MethodResult
from graspbench.problems import Formulation, GraspProblem
from graspbench.problems.contract import (
    ACCURACY,
    CHECK_FACTOR,
    DEFAULT_ACCURACY,
    METHOD_STATUSES,
    REFERENCE_GAP_FLOOR,
    Status,
)
from graspbench.problems.pyramid import pyramid_matrix
from graspbench.problems.soft_cone import grasp_face_matrix

from . import certify
from .scoring import force_scale, lever_arm, score

# The check's own statuses and tolerances are declared in problems.contract (the report reads them).
INACCURATE = Status.INACCURATE
UNVERIFIED = Status.UNVERIFIED
GAP_FLOOR = REFERENCE_GAP_FLOOR
MAX_ITERATIONS = 2**63 - 1  # what the store's INTEGER column holds
MAX_MESSAGE_CHARS = 2000


@dataclass(frozen=True, eq=False)
class ProblemCopy:
    """The data a solve is judged on, copied before any method could touch it (all read-only).

    A soft grasp's arrays are in the scaled variables x = W f, as the formulation's (see
    ``runners.scoring``); the judge scales an answer's forces before any measure."""

    grasp_matrix: np.ndarray  # G (G / W for a soft grasp), 6 x len(f)
    wrench: np.ndarray  # w
    mu: np.ndarray
    face_matrix: np.ndarray  # F, built afresh (in x)
    lever_arm: float  # the largest moment-row column norm of G: a contact's distance from the origin
    weights: np.ndarray | None = None  # W (a soft grasp), else None
    cone_dims: tuple[int, ...] | None = None  # each contact's cone dimension in x; None: all 3
    limit_matrix: np.ndarray | None = None  # L / W: the normal bounds and torque rows, L x <= u
    limit_upper: np.ndarray | None = None
    normal_index: np.ndarray | None = None  # each contact's fn in f

    @classmethod
    def of(cls, problem: GraspProblem, faces: int, pyramid: str) -> ProblemCopy:
        grasp = problem.grasp
        g = np.array(grasp.grasp_matrix, dtype=float, copy=True)
        w = np.array(problem.wrench, dtype=float, copy=True)
        mu = np.array(grasp.mu, dtype=float, copy=True)
        rows, upper = (np.array(a, dtype=float, copy=True) for a in grasp.limit_rows())
        weights = dims = None
        if grasp.has_soft:
            torsion = np.array(grasp.torsion, dtype=float, copy=True)
            weights = np.ones(g.shape[1])
            index = np.flatnonzero(torsion > 0.0)
            offsets = np.concatenate([[0], np.cumsum(np.where(torsion > 0.0, 4, 3))])
            weights[offsets[index] + 3] = mu[index] / torsion[index]
            g, rows = g / weights, rows / weights
            dims = tuple(int(d) for d in np.where(torsion > 0.0, 4, 3))
            face_matrix = grasp_face_matrix(faces, mu, torsion, pyramid, scaled=True)
            normal_index = offsets[:-1].copy()
        else:
            face_matrix = pyramid_matrix(faces, mu, pyramid)
            normal_index = np.arange(0, g.shape[1], 3)
        arrays = [g, w, mu, face_matrix, rows, upper, normal_index] + ([] if weights is None else [weights])
        for arr in arrays:
            arr.setflags(write=False)
        limited = rows.shape[0] > 0
        return cls(g, w, mu, face_matrix, lever_arm(g), weights, dims, rows if limited else None,
                   upper if limited else None, normal_index)  # fmt: skip

    @property
    def n_vars(self) -> int:
        return self.grasp_matrix.shape[1]

    @property
    def scaled(self) -> bool:
        return self.weights is not None

    @property
    def limits(self) -> certify.Limits | None:
        return certify.Limits.of(self.limit_matrix, self.limit_upper)

    def to_x(self, forces: np.ndarray) -> np.ndarray:
        """x = W f (f itself for a point grasp)."""
        return forces * self.weights if self.weights is not None else forces

    @property
    def zero_wrench(self) -> bool:
        return not np.any(self.wrench)

    def differences(self, formulation: Formulation) -> list[str]:
        """Names of the formulation's arrays that differ from this copy (a poisoned cache)."""
        pairs = (
            ("grasp_matrix", formulation.grasp_matrix, self.grasp_matrix),
            ("wrench", formulation.wrench, self.wrench),
            ("mu", formulation.mu, self.mu),
            ("face_matrix", formulation.face_matrix, self.face_matrix),
        )
        names = [name for name, theirs, ours in pairs if not np.array_equal(theirs, ours)]
        if self.limit_matrix is not None and not (
            np.array_equal(formulation.limit_matrix, self.limit_matrix)
            and np.array_equal(formulation.limit_upper, self.limit_upper)
        ):
            names.append("limit_matrix")
        cached = _cached_blocks(formulation)
        if cached is not None and not np.array_equal(cached, certify.face_blocks(self.face_matrix, self.mu.size)):
            names.append("face_blocks")  # the compiled setup's copy of F, cached beside it
        return names


def _cached_blocks(formulation: Formulation) -> np.ndarray | None:
    """The per-contact face blocks the shared cache holds for this formulation's (m, mu, pyramid)
    (None for a soft grasp: its blocks differ in shape, and no compiled setup reads them)."""
    from graspbench.problems import formulation as formulation_module

    if formulation.scaled:
        return None
    key = (formulation.faces, tuple(np.asarray(formulation.mu).tolist()), formulation.pyramid)
    return formulation_module._cached_faces(*key)[1]


# --- inputs a method must not change ----------------------------------------------------------------


def _arrays(formulation: Formulation) -> dict[str, np.ndarray]:
    out = {}
    for owner, names in (
        (formulation, ("grasp_matrix", "wrench", "mu", "face_matrix", "particular", "reduced_matrix",
                       "reduced_offset", "limit_matrix", "limit_upper", "weights")),
        (formulation.null_space, ("basis", "maps")),
        (formulation.problem, ("wrench",)),
        (formulation.problem.grasp, ("grasp_matrix", "mu")),
    ):  # fmt: skip
        for name in names:
            value = getattr(owner, name, None)
            if isinstance(value, np.ndarray):
                out[f"{name}" if owner is formulation else f"{type(owner).__name__.lower()}.{name}"] = value
    return out


def input_fingerprint(formulation: Formulation, options: Mapping[str, Any]) -> dict[str, str]:
    """A digest of every array a method is handed (and of its options), to compare after a solve."""
    out = {}
    arrays = _arrays(formulation)
    blocks = _cached_blocks(formulation)
    if blocks is not None:
        arrays["face_blocks"] = blocks
    for name, arr in arrays.items():
        digest = hashlib.blake2b(digest_size=16)
        digest.update(f"{arr.dtype}{arr.shape}".encode())
        digest.update(np.ascontiguousarray(arr).tobytes())
        out[name] = digest.hexdigest()
    out["options"] = json.dumps(dict(options), sort_keys=True, default=repr)
    return out


def changed_inputs(before: Mapping[str, str], formulation: Formulation, options: Mapping[str, Any]) -> list[str]:
    """Names of the inputs whose digest differs from ``before`` (written into, or replaced)."""
    after = input_fingerprint(formulation, options)
    return [name for name, value in before.items() if after.get(name) != value]


def forget_shared_data() -> None:
    """After a detected mutation: drop the shared caches a method could have written into."""
    from graspbench.problems import formulation as formulation_module

    formulation_module._cached_faces.cache_clear()


# --- the return value's contract -------------------------------------------------------------------


@dataclass(frozen=True)
class CheckedResult:
    """A method's answer as plain, trusted data (or the reason it broke its contract)."""

    status: str  # the claimed status
    forces: np.ndarray | None  # float64, shape (3n,), finite; a private copy
    iterations: int | None
    message: str
    warm_state: Any = None
    broken: str = ""  # why the return value breaks the contract ('' when it keeps it)


def clean_text(text: str, limit: int = MAX_MESSAGE_CHARS) -> str:
    """One printable line: control characters escaped, long text cut (plugin text reaches reports)."""
    if len(text) > limit:
        text = text[:limit] + f"... ({len(text) - limit} more characters)"
    if text.isprintable():
        return text
    return "".join(ch if ch.isprintable() else ascii(ch)[1:-1] for ch in text)


def _forces(value: Any, n_vars: int) -> tuple[np.ndarray | None, str]:
    if value is None:
        return None, ""
    if type(value) not in (np.ndarray, list, tuple):
        return None, f"forces must be a numpy array, got {type(value).__name__}"
    try:
        arr = np.asarray(value)
    except Exception as err:
        return None, f"forces cannot be read as an array ({type(err).__name__})"
    if arr.dtype.kind not in "fiu":
        return None, f"forces must be real numbers, got dtype {arr.dtype}"
    if arr.shape != (n_vars,):
        return None, f"forces must have shape ({n_vars},), got {arr.shape}"
    forces = np.array(arr, dtype=np.float64, copy=True)
    forces.setflags(write=False)
    return forces, ""


def validate_result(result: Any, n_vars: int) -> CheckedResult:
    """The method's return value checked field by field; nothing of it is trusted unchecked."""
    try:
        if not isinstance(result, MethodResult):
            return CheckedResult(str(Status.ERROR), None, None, "", None, f"returned {type(result).__name__}, "
                                 "not a MethodResult")  # fmt: skip
        status, raw_forces, iterations, message = result.status, result.forces, result.iterations, result.message
        warm_state = result.warm_state
    except Exception as err:
        why = f"its result cannot be read ({type(err).__name__})"
        return CheckedResult(str(Status.ERROR), None, None, "", None, why)
    problems = []
    if type(status) is Status or (type(status) is str and status in Status._value2member_map_):
        claimed = str(Status(status))
        if Status(status) not in METHOD_STATUSES:  # crashed, inaccurate, ...: only the runner says so
            problems.append(f"status {claimed!r} is the runner's own, not a method's")
            claimed = str(Status.ERROR)
    else:
        claimed = str(Status.ERROR)
        problems.append(f"status {clean_text(repr(status), 80)} is not a Status")
    if type(message) is str or isinstance(message, str):
        text = clean_text(str.__str__(message))
    else:
        text = ""
        problems.append(f"message is {type(message).__name__}, not a string")
    count: int | None = None
    if isinstance(iterations, (int, np.integer)) and not isinstance(iterations, (bool, np.bool_)):
        count = int(iterations)
        if not 0 <= count <= MAX_ITERATIONS:
            problems.append(f"iteration count {clean_text(str(count), 40)} is outside [0, 2^63)")
            count = None
    else:
        problems.append(f"iteration count is {type(iterations).__name__}, not an int")
    forces, why = _forces(raw_forces, n_vars)
    if why:
        problems.append(why)
    elif forces is not None and not np.all(np.isfinite(forces)):
        if claimed == Status.OPTIMAL:
            problems.append("optimal claimed with forces that are not finite")
        else:
            text = (text + "; " if text else "") + "forces not finite: ignored"
        forces = None
    return CheckedResult(claimed, forces, count, text, warm_state, "; ".join(problems))


def broken_message(checked: CheckedResult) -> str:
    return f"broken result: {checked.broken}" + (f" ({checked.message})" if checked.message else "")


# --- the check --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Reference:
    """A reference solver's answer on one cone, as the runner judged it: ``optimal`` only when the
    runner's own dual bound certified its objective (``reference_answer``); any other status, and
    an uncertified optimum (``unverified``), carries no objective, so nothing is judged against it."""

    status: str | None
    objective: float | None
    note: str = ""

    @property
    def trusted(self) -> bool:
        return (
            self.status == Status.OPTIMAL
            and self.objective is not None
            and math.isfinite(self.objective)
            and self.objective > 0.0
        )


@dataclass(frozen=True)
class Verdict:
    status: str
    note: str = ""
    # The answer proves the problem feasible (its forces passed the check and were accepted).
    proves_feasible: bool = False


def tolerance(accuracy: str | None = None) -> float:
    """The check's tolerance: ``CHECK_FACTOR`` times the accuracy preset's (mid when not given).
    The one rule, for sweeps, ``solve``, the library and ``check-method`` alike; a method's own
    options (an ``eps``, a ``tol``) never set it."""
    return CHECK_FACTOR * ACCURACY[accuracy if accuracy in ACCURACY else DEFAULT_ACCURACY]


def violations(copy: ProblemCopy, forces: np.ndarray, cone: str, reference: float | None = None) -> dict[str, float]:
    """Equilibrium residual and the cone's violation (a distance), relative to the answer's force
    scale (``scoring.force_scale``): the quantities the check bounds."""
    metrics = score(copy, forces, reference)
    name = "cone violation" if cone == "exact" else "pyramid violation"
    value = metrics.cone_violation if cone == "exact" else metrics.pyramid_violation
    out = {"equilibrium residual": metrics.equilibrium_residual, name: value}
    if copy.limit_matrix is not None:  # normal bounds and torque rows, judged as the cone is
        out["limit violation"] = metrics.limit_violation
    return out


@dataclass(frozen=True)
class Certificate:
    """What a method's face multipliers prove about its answer (the runner computes it)."""

    duality_gap: float  # (||f||^2 - d(lam)) / max(||f||^2, ||f_p||^2): >= 0 for feasible f (weak duality)
    kkt_residual: float  # ||2 h + R^T lam|| / max(||2 h||, ||R^T lam||, 2 ||f||): stationarity in h = N^T (f - f_p)


def dual_certificate(copy: ProblemCopy, forces: np.ndarray, multipliers: Any) -> Certificate | None:
    """The duality gap and the stationarity residual of an answer to the pyramid QP from the
    method's face multipliers, on the private copy (G, w, F: no method can reach them).

    For any lam >= 0 the paper's dual d(lam) = ||f_p||^2 + b.lam - ||R^T lam||^2 / 4 (R = F N,
    b = F f_p, N a basis of null(G), f_p = -pinv(G) w) is a lower bound on min ||f||^2, so a small
    gap certifies a feasible answer optimal with no reference solver; the multipliers' negative
    parts are dropped first (what is left is still a valid bound). None for multipliers that are
    not a finite real vector of one entry per face row."""
    try:
        lam = np.asarray(multipliers)
    except (TypeError, ValueError):
        return None
    # The rows the multipliers price: the faces, then the limits L x <= u (their offsets b carry
    # -u: the reduced row is L N h + (L f_p - u) <= 0). Multipliers of the faces alone bound the
    # problem without limits only, which is no certificate of one with them.
    face_matrix, shift = copy.face_matrix, None
    if copy.limit_matrix is not None:
        face_matrix = np.vstack([copy.face_matrix, copy.limit_matrix])
        shift = np.concatenate([np.zeros(copy.face_matrix.shape[0]), copy.limit_upper])
    rows = face_matrix.shape[0]
    if lam.dtype.kind not in "fiu" or lam.shape != (rows,) or not np.all(np.isfinite(lam)):
        return None
    lam = np.maximum(lam.astype(float), 0.0)
    g = copy.grasp_matrix
    u, sing, vt = np.linalg.svd(g)
    rank = int(np.sum(sing > sing[0] * 1e-10)) if sing.size and sing[0] > 0 else 0
    basis = vt[rank:].T
    particular = -(vt[:rank].T @ ((u[:, :rank].T @ copy.wrench) / sing[:rank]))
    with np.errstate(over="ignore", invalid="ignore"):
        rt_lam = basis.T @ (face_matrix.T @ lam)
        b = face_matrix @ particular if shift is None else face_matrix @ particular - shift
        bound = float(particular @ particular + b @ lam - rt_lam @ rt_lam / 4.0)
        f = copy.to_x(np.asarray(forces, dtype=float))
        primal = float(f @ f)
        h2 = 2.0 * (basis.T @ (f - particular))
        gap = (primal - bound) / max(primal, float(particular @ particular), 1e-300)
        # Relative to the forces' own size too: where h is rounding noise (f = f_p) and lam = 0, a
        # residual relative to ||2 h|| alone would read 1.
        stationarity = float(np.linalg.norm(h2 + rt_lam)) / max(
            float(np.linalg.norm(h2)), float(np.linalg.norm(rt_lam)), 2.0 * math.sqrt(primal), 1e-300
        )
    if not (np.isfinite(gap) and np.isfinite(stationarity)):
        return None
    return Certificate(gap, stationarity)


def certificate_of(
    copy: ProblemCopy, forces: np.ndarray | None, result: Any, cone: str, objective_kind: str
) -> Certificate | None:
    """The answer's :class:`Certificate` where there is one to compute: least-norm forces on the
    pyramid and multipliers in the result (any object: a plugin's result is not trusted)."""
    if forces is None or cone != "pyramid" or objective_kind != "l2":
        return None
    return dual_certificate(copy, forces, getattr(result, "multipliers", None))


def runner_bound(copy: ProblemCopy, forces: np.ndarray, cone: str, tol: float) -> float:
    """The runner's own certified lower bound on the least-norm optimum, found from ``forces``."""
    face_matrix = None if cone == "exact" else copy.face_matrix
    x = copy.to_x(np.asarray(forces, dtype=float))
    return certify.lower_bound(
        x, copy.grasp_matrix, copy.wrench, copy.mu, face_matrix, tol, copy.cone_dims, copy.limits
    ).lower


def objective_value(forces: np.ndarray, objective_kind: str, copy: ProblemCopy | None = None) -> float:
    """The answer's value of its own objective: ||W f|| (||f|| for point contacts), the sum or the
    largest of the normal forces."""
    if copy is not None and copy.normal_index is not None:
        normal = np.asarray(forces)[copy.normal_index]
    else:
        normal = forces.reshape(-1, 3)[:, 0]
    if objective_kind == "sum_normal":
        return float(normal.sum())
    if objective_kind == "max_normal":
        return float(normal.max())
    with np.errstate(over="ignore"):
        return float(np.linalg.norm(forces if copy is None else copy.to_x(forces)))


def _refuted(claimed: str, reference: Reference | None, radius: float | None) -> Verdict | None:
    """An infeasibility claim against a certified optimum of the same cone: ``refuted``."""
    if reference is None or not reference.trusted:
        return None
    optimum = float(reference.objective)  # type: ignore[arg-type]
    if claimed == Status.INFEASIBLE:
        return Verdict(
            Status.REFUTED, f"independent check: claimed infeasible; the certified optimum is ||f|| = {optimum:.6g}"
        )
    if radius is None or optimum < radius * (1.0 - 1e-6):
        shown = "" if radius is None else f" below {radius:.3g}"
        return Verdict(Status.REFUTED, f"independent check: claimed no forces{shown}; the certified optimum is "
                       f"||f|| = {optimum:.6g}")  # fmt: skip
    return None


def verify(
    copy: ProblemCopy,
    claimed: str,
    forces: np.ndarray | None,
    cone: str,
    objective_kind: str,
    tol: float,
    reference: Reference | None,
    certificate: Certificate | None = None,
    radius: float | None = None,
    linear: Callable[[], certify.LinearBracket] | None = None,
) -> Verdict:
    """The runner's status for a claim.

    - ``optimal`` stands only when the forces balance the wrench and lie in the method's cone within
      ``tol`` of the answer's force scale, and its objective matches a certified reference (both
      ways), or, without one, the answer certifies itself: its own face multipliers' duality gap, or
      the runner's own dual bound found from the forces, within ``tol``. Else ``unverified``.
    - At a zero wrench the optimum f = 0 is known exactly: the objective must be within ``tol`` of 0.
    - LP objectives (``sum_normal``, ``max_normal``) are judged against ``linear``, the LP optimum of
      their own objective (``linear()``: the pyramid's; for the exact cone, the bracket of its outer
      and inner 1024-face pyramids), certified by duals the runner recomputes; on the exact cone the
      runner's own LP dual bound, found from the answer, certifies it first where it can.
    - ``infeasible`` (and ``forces_unbounded`` with its ``radius``) is ``refuted`` where a certified
      reference found the optimum (below the radius); any other claim is copied."""
    if claimed in (Status.INFEASIBLE, Status.FORCES_UNBOUNDED):
        return _refuted(claimed, reference, radius) or Verdict(claimed)
    if claimed != Status.OPTIMAL:
        return Verdict(claimed)
    if forces is None:
        return Verdict(INACCURATE, "independent check: optimal claimed without forces")
    trusted = reference.objective if reference is not None and reference.trusted and objective_kind == "l2" else None
    scale = force_scale(copy, forces, trusted)
    measured = violations(copy, forces, cone, trusted)
    found = [f"{name} {value:.3g}" for name, value in measured.items() if not value <= tol]
    if found:
        return Verdict(INACCURATE, f"independent check: {', '.join(found)} beyond {tol:.0e} (relative to {scale:.3g})")
    achieved = objective_value(forces, objective_kind, copy)
    if copy.zero_wrench:  # every objective's optimum is f = 0, of value 0, known exactly
        if abs(achieved) <= tol:
            return Verdict(Status.OPTIMAL, "", True)
        return Verdict(
            INACCURATE, f"independent check: objective {achieved:.3g} at a zero wrench (the optimum is f = 0)"
        )
    if objective_kind != "l2":
        if cone == "exact":  # the runner's own LP dual bound on the cones, found from the answer
            lower = certify.linear_lower_bound(forces, copy.grasp_matrix, copy.wrench, copy.mu, objective_kind)
            if achieved - lower <= tol * max(abs(achieved), scale):
                return Verdict(Status.OPTIMAL, f"certified by the runner's dual bound ({lower:.9g})", True)
        return _verify_linear(achieved, scale, tol, None if linear is None else linear())
    if trusted is not None:
        gap = (achieved - float(trusted)) / float(trusted)
        # Both ways: an answer below a certified optimum by more than the tolerance is off the cone
        # enough to beat it.
        if not abs(gap) <= max(tol, GAP_FLOOR):
            return Verdict(INACCURATE, f"independent check: objective gap {gap:+.3g} to the reference beyond {tol:.0e}")
        return Verdict(Status.OPTIMAL, "", True)
    if cone == "pyramid" and certificate is not None and abs(certificate.duality_gap) <= tol:
        note = f"certified by its multipliers (duality gap {certificate.duality_gap:.2g})"
        return Verdict(Status.OPTIMAL, note, True)
    lower = runner_bound(copy, forces, cone, tol)
    bound_gap = (achieved - lower) / achieved if achieved > 0 else 0.0
    if bound_gap <= tol:
        return Verdict(Status.OPTIMAL, f"certified by the runner's dual bound (gap {bound_gap:.2g})", True)
    why = "no reference optimum" if reference is None or reference.status is None else (
        f"the reference answered {reference.status}")  # fmt: skip
    return Verdict(
        UNVERIFIED, f"independent check: feasible, objective unverified ({why}; the runner's dual bound is "
        f"{lower:.6g}, {bound_gap:.2g} below)", True)  # fmt: skip


def _verify_linear(achieved: float, scale: float, tol: float, linear: certify.LinearBracket | None) -> Verdict:
    if linear is None or linear.lower is None or linear.upper is None:
        why = "no LP reference" if linear is None else linear.note
        return Verdict(UNVERIFIED, f"independent check: feasible, objective unverified ({why})", True)
    size = max(abs(linear.upper), scale)
    if achieved < linear.lower - tol * size or achieved > linear.upper + tol * size:
        shown = f"{linear.lower:.8g}" if linear.lower == linear.upper else f"[{linear.lower:.8g}, {linear.upper:.8g}]"
        return Verdict(INACCURATE, f"independent check: objective {achieved:.8g} against the LP optimum {shown} beyond "
                       f"{tol:.0e}")  # fmt: skip
    if linear.upper - linear.lower > tol * size:
        return Verdict(UNVERIFIED, f"independent check: feasible, objective {achieved:.8g} inside the LP bracket "
                       f"[{linear.lower:.8g}, {linear.upper:.8g}], wider than the tolerance", True)  # fmt: skip
    return Verdict(Status.OPTIMAL, "", True)


# The relative gap between a reference's objective and the runner's dual bound below which the
# reference is certified (the references run at the high preset; the check never asks an objective
# to match them closer than ``GAP_FLOOR``).
CERTIFY_GAP = GAP_FLOOR


def reference_answer(result: Any, copy: ProblemCopy, cone: str) -> Reference:
    """A reference solver's result as a Reference: an ``optimal`` stands only when its own forces
    pass the feasibility check (at the mid tolerance) and the runner's dual bound found from them
    comes within ``CERTIFY_GAP`` of its objective; otherwise ``inaccurate`` or ``unverified``."""
    checked = validate_result(result, copy.n_vars)
    if checked.broken or checked.status != Status.OPTIMAL or checked.forces is None:
        return Reference(checked.status if not checked.broken else str(Status.ERROR), None)
    found = violations(copy, checked.forces, cone)
    if not all(value <= tolerance(DEFAULT_ACCURACY) for value in found.values()):
        return Reference(INACCURATE, None, "its forces fail the feasibility check")
    objective = float(np.linalg.norm(copy.to_x(checked.forces)))
    if copy.zero_wrench:
        return Reference(checked.status, objective) if objective == 0.0 else Reference(INACCURATE, None)
    lower = runner_bound(copy, checked.forces, cone, CERTIFY_GAP)
    gap = (objective - lower) / objective if objective > 0 else math.inf
    if not gap <= CERTIFY_GAP:
        return Reference(UNVERIFIED, None, f"uncertified: its objective {objective:.9g}, the runner's dual bound "
                         f"{lower:.9g} ({gap:.2g} below)")  # fmt: skip
    return Reference(checked.status, objective)


# --- what reaches the store -------------------------------------------------------------------------


def storable_rows(rows: Any, columns: list[tuple[str, str]]) -> list[dict[str, Any]]:
    """Rows as the store's column types hold them: text cleaned, integers within 64 bits, reals
    as floats; anything else is dropped with a note (the parent never trusts a worker's data)."""
    if not isinstance(rows, list) or not all(isinstance(row, dict) for row in rows):
        raise TypeError(f"a worker returned {type(rows).__name__} for rows")
    out = []
    for row in rows:
        clean: dict[str, Any] = {}
        dropped = []
        for name, kind in columns:
            value = row.get(name)
            if isinstance(value, np.generic):
                value = value.item()
            if value is None:
                clean[name] = None
            elif kind == "TEXT":
                if isinstance(value, str):
                    clean[name] = clean_text(str.__str__(value), 10 * MAX_MESSAGE_CHARS)
                else:
                    clean[name], _ = None, dropped.append(name)
            elif kind == "INTEGER":
                if isinstance(value, (bool, int)) and -MAX_ITERATIONS - 1 <= int(value) <= MAX_ITERATIONS:
                    clean[name] = int(value)
                else:
                    clean[name], _ = None, dropped.append(name)
            elif isinstance(value, (int, float)) and not isinstance(value, bool):
                try:
                    clean[name] = float(value)
                except OverflowError:
                    clean[name], _ = None, dropped.append(name)
            else:
                clean[name], _ = None, dropped.append(name)
        if dropped:
            note = f"unstorable {', '.join(dropped)} dropped"
            clean["message"] = f"{clean['message']}; {note}" if clean.get("message") else note
            if "status" in dropped or clean.get("status") is None:
                clean["status"] = str(Status.ERROR)
        for name in row:
            if name not in clean and isinstance(row[name], (str, int, float, bool, type(None))):
                clean[name] = row[name]
        out.append(clean)
    return out
