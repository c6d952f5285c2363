"""The sweep's task kinds, as a worker runs them (``worker.execute_task``): a problem's references
and a cell (a method on a case at one (faces, pyramid)): the setup and the timing protocol, then the
one judge (``runners.judge``) on private copies, into the declared result row. A plugin's cell is
run by a worker that imported the plugin and returns its raw answers (``cell_raw``); a worker that
never imported plugin code judges them (``judge_raw``), so a plugin cannot reach the judge.
"""

from __future__ import annotations

import functools
import json
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from graspbench.methods.base import MethodResult
from graspbench.problems.contract import Status, outcome_defaults
from graspbench.problems.model import NORMAL_BOUNDS, SOFT, TORQUE_LIMITS, contact_model

from .instances import forget, prepared
from .tasks import CellTask, JudgeTask, RefsTask


def reference_rows(task: RefsTask) -> list[dict[str, Any]]:
    """The exact-cone optimum (socp-clarabel) and the pyramid optimum (qp-clarabel) at each (faces,
    pyramid), at high accuracy; and, for the report's bracket, the exact-cone optimum at the scaled
    friction coefficient of each (faces, pyramid): mu / cos(pi/m) for the outer pyramid (which lies
    inside that cone), mu cos(pi/m) for the inner one (which contains it), stored as pyramid
    ``exact-scaled-outer`` / ``exact-scaled-inner`` at faces m (a soft contact's own factors:
    ``bracket_factors``)."""

    from graspbench.problems import problem_from_dict

    from .judge import solve_reference

    problem = problem_from_dict(task.problem)
    out = []

    def solve(name: str, faces: int, pyramid: str, grasp: Any = problem) -> dict[str, Any]:
        ref = solve_reference(grasp, faces, pyramid, "exact" if name == "socp-clarabel" else "pyramid")
        return {"status": ref.status, "objective": ref.objective, "message": ref.note}

    if task.exact:
        out.append({"problem_id": task.id, "faces": 0, "pyramid": "exact", **solve("socp-clarabel", 3, "outer")})
    for faces, pyramid in task.grid:
        out.append(
            {"problem_id": task.id, "faces": faces, "pyramid": pyramid, **solve("qp-clarabel", faces, pyramid)}
        )
        scaled = _scaled_friction(task.problem, faces, pyramid)
        out.append({"problem_id": task.id, "faces": faces, "pyramid": f"exact-scaled-{pyramid}",
                    **solve("socp-clarabel", 3, "outer", problem_from_dict(scaled))})
    if problem.grasp.has_soft:  # what MuJoCo users simulate with: its pyramidal soft cone, once per problem
        from .mujoco_cone import mujoco_reference

        out.append({"problem_id": task.id, "faces": 0, "pyramid": "mujoco", **mujoco_reference(problem)})
    return out


def bracket_factors(faces: int, pyramid: str) -> tuple[float, float]:
    """The friction factor of the bracket's scaled cones at m faces: (point contact, soft contact).
    A point contact's outer pyramid lies inside the cone of mu / cos(pi/m) and its inner one contains
    the cone of mu cos(pi/m); a soft contact's outer polyhedron lies inside the soft cone of
    (mu R, mu_t R) and its inner one contains that of (mu / R, mu_t / R), R the directions'
    circumradius (problems/soft_cone.py)."""
    from graspbench.problems.soft_cone import soft_face_count, sphere_directions

    radius = sphere_directions(soft_face_count(faces))[1]
    if pyramid == "outer":
        return 1.0 / math.cos(math.pi / faces), radius
    return math.cos(math.pi / faces), 1.0 / radius


def _scaled_friction(document: Mapping[str, Any], faces: int, pyramid: str) -> dict[str, Any]:
    """A problem document with every contact's friction scaled by its bracket factor (a soft
    contact's torsion with its mu: the cone's shape in (ft1, ft2, mu tn / mu_t) and W stay)."""
    point, soft = bracket_factors(faces, pyramid)
    scaled = dict(document)
    if "contacts" in scaled:
        scaled["contacts"] = [
            {**c, "mu": c["mu"] * soft, "torsion": c["torsion"] * soft}
            if "torsion" in c
            else {**c, "mu": c["mu"] * point}
            for c in scaled["contacts"]
        ]
        return scaled
    mu, torsion = scaled["mu"], scaled.get("torsion")
    if torsion is None:
        scaled["mu"] = [v * point for v in mu] if isinstance(mu, list) else mu * point
        return scaled
    n = len(torsion) if isinstance(torsion, list) else len(mu) if isinstance(mu, list) else None
    if n is None:  # one torsion for every contact: all soft
        scaled["mu"], scaled["torsion"] = mu * soft, torsion * soft
        return scaled
    mus = mu if isinstance(mu, list) else [mu] * n
    ts = torsion if isinstance(torsion, list) else [torsion] * n
    scaled["mu"] = [m * (point if t is None else soft) for m, t in zip(mus, ts, strict=True)]
    scaled["torsion"] = [None if t is None else t * soft for t in ts]
    return scaled


# A cell of a method that ignores m (``sweep.NO_FACES``: faces 0, pyramid "exact") builds its
# formulation at this grid point: the exact cone reads none of the pyramid's data; the setup time
# includes the cached face rows of a 4-face pyramid (the smallest m of every built-in config).
NO_FACES_BUILD = (4, "outer")


def _build_point(task: CellTask) -> tuple[int, str]:
    return NO_FACES_BUILD if task.pyramid == "exact" else (task.faces, task.pyramid)


def _reference(task: CellTask, pid: str, exact: bool) -> dict[str, Any]:
    refs = task.refs
    if not exact and task.pyramid == "exact":  # a cell without m has no pyramid reference
        return {"status": None, "objective": None}
    key = f"{pid}|0|exact" if exact else f"{pid}|{task.faces}|{task.pyramid}"
    return refs.get(key) or {"status": None, "objective": None}


def _proven(document: Mapping[str, Any], cone: str) -> bool:
    """A label known by construction for this cone (the stress family's exact-cone labels)."""
    metadata = document.get("metadata")
    params = metadata.get("params") if isinstance(metadata, dict) else None
    return cone == "exact" and isinstance(params, dict) and params.get("expected_exact") in ("feasible", "infeasible")


def _smallest_mu(document: Mapping[str, Any], grid_mu: float) -> float:
    """The problem's smallest friction coefficient (a family may draw its own: ``stress``)."""
    try:
        if "contacts" in document:
            return float(min(float(c["mu"]) for c in document["contacts"]))
        mu = document["mu"]
        return float(min(mu)) if isinstance(mu, list) else float(mu)
    except (KeyError, TypeError, ValueError):
        return grid_mu


def _trusted(task: CellTask, pid: str, exact: bool) -> Any:
    from .checking import Reference

    ref = _reference(task, pid, exact)
    return Reference(ref["status"], ref["objective"])


def document_features(document: Mapping[str, Any]) -> frozenset[str]:
    """The contact-model features of a problem document (problems.model.Grasp.features), read from
    its fields alone (the row is made without building the grasp)."""
    contacts = document.get("contacts") if isinstance(document.get("contacts"), list) else []
    contacts = [c for c in contacts if isinstance(c, dict)]
    out = set()
    if "torsion" in document or any("torsion" in c for c in contacts):
        out.add(SOFT)
    if any(key in document for key in ("min_normal", "max_normal")) or any(
        "min_normal" in c or "max_normal" in c for c in contacts
    ):
        out.add(NORMAL_BOUNDS)
    if "torque_rows" in document:
        out.add(TORQUE_LIMITS)
    return frozenset(out)


def base_row(task: CellTask, step: int, meta: Mapping[str, Any] | None) -> dict[str, Any]:
    """The identifying and reference columns of one row (shared by results and fault rows);
    ``meta`` is the method's declared family, cone and objective (``method_meta``)."""
    pid = task.ids[step]
    document = task.problems[step]
    meta = meta or {}
    exact = meta.get("cone") == "exact"
    ref_pyr, ref_exact = _reference(task, pid, exact=False), _reference(task, pid, exact=True)
    from .judge import expected_label

    metadata = document.get("metadata", {})
    metadata = metadata if isinstance(metadata, dict) else {}
    label = str(metadata.get("expected", "unknown"))
    proven = _proven(document, "exact" if exact else "pyramid")
    if proven:
        label = str(metadata["params"]["expected_exact"])  # known by construction for the exact cone only
    expected = expected_label(label, (ref_exact if exact else ref_pyr)["status"], proven=proven)
    params = metadata.get("params") if isinstance(metadata.get("params"), dict) else {}
    twin = params.get("point_optimum")
    return {
        "task_key": task.key,
        "case": task.case,
        "problem_id": pid,
        "problem": document.get("name", ""),
        "family": task.family,
        "contact_model": contact_model(document_features(document)),
        "point_optimum": float(twin) if isinstance(twin, (int, float)) and not isinstance(twin, bool) else None,
        "point_feasible": params["point_feasible"] if isinstance(params.get("point_feasible"), bool) else None,
        "n": task.n,
        "mu": _smallest_mu(document, task.mu),
        "faces": task.faces,
        "pyramid": task.pyramid,
        "method": task.method,
        "method_family": meta.get("family"),
        "cone": meta.get("cone"),
        "objective_kind": meta.get("objective"),
        "options": task.options,
        "accuracy": task.accuracy,
        "expected_status": expected,
        "reference_pyramid_objective": ref_pyr["objective"],
        "reference_exact_objective": ref_exact["objective"],
        "warm": bool(task.warm),
        "trajectory_step": step if task.trajectory else None,
    }


def fault_rows(
    task: CellTask, status: str, message: str, meta: Mapping[str, Any] | None = None
) -> list[dict[str, Any]]:
    """Rows for a task whose worker died or was killed: every step gets the fault. Without
    ``meta`` the method's declarations are read from this process's registry."""
    if meta is None:
        from graspbench.methods import all_methods

        meta = method_meta(all_methods().get(task.method))
    rows = []
    for step in range(len(task.ids)):
        row = base_row(task, step, meta)
        row.update(outcome_defaults(status, message))
        rows.append(row)
    return rows


@dataclass(frozen=True)
class Measured:
    """One step as its worker measured it: the method's result (a MethodResult, or any object a
    plugin returned), the timing summary, the setup's median time, the repeats and the changed inputs."""

    result: Any
    summary: Mapping[str, Any]
    setup_s: float
    repeats: int
    changed: list[str]


def method_meta(method_cls: Any) -> dict[str, Any]:
    """A method's declared family, cone and objective as plain strings (None where undeclared), and
    the contact-model features it supports (a sorted list)."""
    return {
        "family": None if method_cls is None else (str(getattr(method_cls, "family", "")) or None),
        "cone": None if method_cls is None else (str(getattr(method_cls, "cone", "")) or None),
        "objective": None if method_cls is None else (str(getattr(method_cls, "objective", "")) or None),
        "supports": [] if method_cls is None else sorted(str(f) for f in getattr(method_cls, "supports", ())),
    }


def _missing(meta: Mapping[str, Any], problem: Any) -> frozenset[str]:
    """The problem's contact-model features the method does not declare (empty: it can express it)."""
    return frozenset(problem.features) - frozenset(meta.get("supports") or ())


def unsupported_row(task: CellTask, step: int, meta: Mapping[str, Any], missing: frozenset[str]) -> dict[str, Any]:
    """The row of a step never solved: the method cannot express the problem (counted apart)."""
    from .solving import unsupported_message

    row = base_row(task, step, meta)
    row.update(outcome_defaults(str(Status.UNSUPPORTED), unsupported_message(task.method, missing)))
    row["status_correct"] = None
    return _plain(row)


def cell_rows(task: CellTask, beat: Callable[[], None]) -> list[dict[str, Any]]:
    """Run one cell and judge it here: each step built (setup timed), the timing protocol, the judge."""
    rows: list[dict[str, Any]] = []

    def on_step(step: int, private: Any, meta: Mapping[str, Any], measured: Measured) -> Any:
        row, verdict = judged_row(task, step, meta, private, measured)
        rows.append(row)
        # The next step starts from what the method claimed optimal (as a controller would), whatever
        # the check made of it; never from a broken result or a method that wrote into its inputs.
        ok = verdict.claimed_status == Status.OPTIMAL and row["status"] != Status.ERROR
        return verdict.warm_state if ok else None

    def on_unsupported(step: int, meta: Mapping[str, Any], missing: frozenset[str]) -> None:
        rows.append(unsupported_row(task, step, meta, missing))

    faults = _run_steps(task, beat, on_step, on_unsupported)
    return faults if faults is not None else rows


def cell_raw(task: CellTask, beat: Callable[[], None]) -> dict[str, Any]:
    """Run one plugin cell, judged elsewhere: each step's answer as plain data (``runners.wire``)."""
    from .wire import wire_result

    steps: list[dict[str, Any]] = []

    def on_step(step: int, private: Any, meta: Mapping[str, Any], measured: Measured) -> Any:
        steps.append({"result": wire_result(measured.result), "summary": dict(measured.summary),
                      "setup_s": measured.setup_s, "repeats": measured.repeats, "changed": list(measured.changed)})
        result = measured.result
        claimed = isinstance(result, MethodResult) and result.status == Status.OPTIMAL
        return result.warm_state if claimed and not measured.changed else None

    def on_unsupported(step: int, meta: Mapping[str, Any], missing: frozenset[str]) -> None:
        steps.append({"unsupported": True})  # the judge decides from the declaration, not from this

    faults = _run_steps(task, beat, on_step, on_unsupported)
    if faults is not None:  # the method could not run: a fault, whose rows the parent makes
        return {"fault": (faults[0]["status"], faults[0]["message"])}
    return {"raw": steps}


def judge_raw(task: JudgeTask, beat: Callable[[], None]) -> list[dict[str, Any]]:
    """A plugin cell's raw answers judged in this process (which never imported plugin code): the
    rows are made here from the task the parent sent, so they cannot name another method or problem."""
    from graspbench.problems import problem_from_dict

    from . import checking
    from .wire import result_from_wire

    cell = task.cell
    rows = []
    for step, sent in enumerate(task.steps_raw[: cell.steps]):
        beat()
        problem = problem_from_dict(cell.problems[step])
        missing = _missing(task.meta, problem)
        if missing:  # never solved, whatever the worker sent
            rows.append(unsupported_row(cell, step, task.meta, missing))
            continue
        private = checking.ProblemCopy.of(problem, *_build_point(cell))
        try:
            measured = Measured(result_from_wire(sent.get("result")), _summary(sent.get("summary")),
                                float(sent.get("setup_s")), int(sent.get("repeats")),
                                [str(name)[:100] for name in sent.get("changed", [])][:20])
        except (AttributeError, TypeError, ValueError):
            measured = Measured(None, {}, math.nan, 0, [])
        rows.append(judged_row(cell, step, task.meta, private, measured)[0])
    if not rows:
        rows = fault_rows(cell, Status.ERROR, "the plugin's worker sent no answer", task.meta)
    return rows


def _summary(sent: Any) -> dict[str, Any]:
    """A timing summary sent by a plugin's worker: the timing columns only (``timing.SUMMARY_KEYS``),
    numbers, or short text for the two text columns."""
    from .timing import SUMMARY_KEYS

    if not isinstance(sent, Mapping):
        return {}
    out: dict[str, Any] = {}
    for key in SUMMARY_KEYS:
        value = sent.get(key)
        if key in ("solve_mode", "repeats_limited_by"):
            out[key] = value[:40] if type(value) is str else None
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            out[key] = float(value)
    return out


def judged_row(task: CellTask, step: int, meta: Mapping[str, Any], private: Any,
               measured: Measured) -> tuple[dict[str, Any], Any]:
    """One step's row: the cell's identity, the one judge's status and metrics, the timing."""
    from . import checking
    from .judge import expected_label, judge, status_correct

    row = base_row(task, step, meta)
    cone = "exact" if row["cone"] == "exact" else "pyramid"
    refs = {kind: _trusted(task, task.ids[step], kind == "exact") for kind in ("pyramid", "exact")}
    verdict = judge(private, measured.result, cone, str(row["objective_kind"]), checking.tolerance(task.accuracy),
                    refs, measured.changed)  # fmt: skip
    row.update(outcome_defaults(verdict.claimed_status, ""))
    row.update(measured.summary)
    row["setup_time_s"] = measured.setup_s
    row["repeats"] = measured.repeats
    row["iterations"] = verdict.iterations
    row.update(verdict.metrics)
    if task.pyramid == "exact":  # no pyramid applies: none of the build point's pyramid metrics
        row.update(pyramid_violation=None, pyramid_gap=None)
    row["status"] = str(verdict.status)
    row["message"] = verdict.message
    row["expected_status"] = expected_label(row["expected_status"], refs[cone].status, verdict,
                                            proven=_proven(task.problems[step], cone))
    row["status_correct"] = status_correct(verdict.status, row["expected_status"])
    return _plain(row), verdict


def _run_steps(
    task: CellTask,
    beat: Callable[[], None],
    on_step: Callable[[int, Any, Mapping[str, Any], Measured], Any],
    on_unsupported: Callable[[int, Mapping[str, Any], frozenset[str]], None],
) -> list[dict[str, Any]] | None:
    """Each step built once (setup timed), then the timing protocol; ``on_step`` gets what was
    measured and returns the next step's warm start; a step the method cannot express goes to
    ``on_unsupported`` unsolved. Fault rows where the method cannot run."""
    from graspbench.methods import all_methods
    from graspbench.problems import build_formulation, problem_from_dict

    from . import checking
    from .timing import timed_solves

    method_cls = all_methods().get(task.method)
    if method_cls is None:
        return fault_rows(task, Status.ERROR, f"method {task.method!r} is not registered in the worker")
    meta = method_meta(method_cls)
    options = method_cls.resolve_options(json.loads(task.options))
    try:
        method = prepared(task.method, options, task.options)
    except MemoryError:
        raise
    except Exception as err:
        return fault_rows(task, Status.ERROR, f"prepare failed: {type(err).__name__}: {err}", meta)
    warm_state = None
    formulation = None
    previous_build = None
    for step, document in enumerate(task.problems):
        beat()
        problem = problem_from_dict(document)
        missing = _missing(meta, problem)
        if missing:  # never solved: counted apart from failures (report)
            on_unsupported(step, meta, missing)
            continue
        # What the answer is judged on: copied before the method sees anything of this step.
        faces, pyramid = _build_point(task)
        private = checking.ProblemCopy.of(problem, faces, pyramid)
        same_grasp = formulation is not None and formulation.same_grasp(problem)
        if same_grasp:
            # A trajectory step with a fixed grasp: only f_p and b change (matrix-vector products).
            formulation, setup_s = _timed_setup(functools.partial(formulation.with_wrench, problem), task)
        else:
            setup = functools.partial(build_formulation, problem, faces, pyramid)
            formulation, setup_s = _timed_setup(setup, task)
        if private.differences(formulation):  # shared data written by an earlier method: rebuilt
            checking.forget_shared_data()
            formulation = build_formulation(problem, faces, pyramid)
        inputs = checking.input_fingerprint(formulation, options)
        timed = timed_solves(
            method,
            formulation,
            options,
            task.repeats,
            task.time_limit,
            warm_state if task.warm else None,
            task.max_timing_s,
            # A trajectory of one grasp updates the previous step's solver in place.
            previous_build if task.update and same_grasp else None,
        )
        previous_build = timed.built
        if isinstance(timed.raised, MemoryError):
            raise timed.raised
        changed = checking.changed_inputs(inputs, formulation, options)
        measured = Measured(timed.result, timed.summary(), setup_s, len(timed.times_ns), changed)
        warm_state = on_step(step, private, meta, measured)
        if changed:
            checking.forget_shared_data()
            forget(task.method, task.options)
            break  # a method that wrote into its inputs is not run on further steps
    return None


# The setup is timed with repeats like the phases, within this share of the cell's timing budget: a
# single timing of a 10 us setup is the machine's noise (a p99 of 8.5 ms from one-shot setups).
SETUP_BUDGET_SHARE = 0.25


def _timed_setup(build: Callable[[], Any], task: CellTask) -> tuple[Any, float]:
    """``build()`` repeated up to the cell's repeats (within a quarter of its timing budget): the last
    build and the median time."""
    times = []
    budget_ns = SETUP_BUDGET_SHARE * task.max_timing_s * 1e9
    spent = 0
    built = None
    for _ in range(max(1, int(task.repeats))):
        start = time.perf_counter_ns()
        built = build()
        elapsed = time.perf_counter_ns() - start
        times.append(elapsed)
        spent += elapsed
        if spent >= budget_ns:
            break
    times.sort()
    return built, times[len(times) // 2] * 1e-9


def _plain(row: dict[str, Any]) -> dict[str, Any]:
    """Python scalars only (numpy floats would not compare equal across pickling boundaries)."""
    out = {}
    for key, value in row.items():
        if hasattr(value, "item") and not isinstance(value, (str, bytes)):
            value = value.item()
        if isinstance(value, float) and not math.isfinite(value):
            value = None if math.isnan(value) else value
        out[key] = value
    return out


