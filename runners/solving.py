"""One problem file solved by one method in a worker, checked and scored: the engine of
``graspbench solve`` (``runners.commands.solve`` parses, prints and batches) and of the library's
``graspbench.solve``."""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
from graspbench.methods import Method, MethodResult, Status, get_method
from graspbench.methods.base import unsupported_features
from graspbench.problems import (
    Formulation,
    GraspProblem,
    ProblemError,
    build_formulation,
    problem_from_dict,
    problem_to_dict,
)
from graspbench.problems.contract import ACCURACY, DEFAULT_ACCURACY
from graspbench.problems.model import split_forces

from . import checking
from .judge import NO_FORCES, judge, solve_reference
from .tasks import SolveTask

TIMED_AGAIN_BELOW_S = 0.5  # a solve faster than this is run twice and the second call's time printed
KILL_GRACE_S = 2.0  # past a solve's limit, a worker stuck where no alarm reaches is killed after this


def run_method(
    method: Method, formulation: Formulation, options: dict[str, Any], time_limit: float | None = None
) -> tuple[MethodResult, float]:
    """One solve, timed; a method that raises is reported as status ``error``, not a traceback.
    With ``time_limit``, an alarm stops a solve past it where Python can be stopped (in a main thread)."""
    from .timing import SolveTimeout, _Alarm

    start = time.perf_counter_ns()
    try:
        with _Alarm(time_limit or 0.0):
            result = method.solve(formulation, options)
    except SolveTimeout:
        result = MethodResult.failure(Status.TIME_LIMIT, f"a solve ran past the time limit of {time_limit:g} s")
    except (Exception, SystemExit) as err:  # a method bug must not look like bad input, nor end the caller
        result = MethodResult.failure(Status.ERROR, f"{type(err).__name__}: {err}")
    return result, (time.perf_counter_ns() - start) * 1e-9


def reference(formulation: Formulation, copy: checking.ProblemCopy, exact: bool) -> checking.Reference:
    """The certified reference optimum of one cone (``judge.solve_reference``)."""
    del copy  # the reference is judged on its own private copy
    cone = "exact" if exact else "pyramid"
    return solve_reference(formulation.problem, formulation.faces, str(formulation.pyramid), cone, formulation)


def reference_objective(formulation: Formulation, exact: bool) -> float | None:
    """The certified reference optimum for the gaps; None where the reference is missing, fails or
    cannot be certified."""
    ref = reference(formulation, None, exact)  # type: ignore[arg-type]
    return ref.objective if ref.trusted else None


def file_formulation(path: str, problem: GraspProblem, faces: int, pyramid: str) -> Formulation:
    """Build a file's formulation; every failure is a one-line error naming the file and field."""
    try:
        formulation = build_formulation(problem, faces, pyramid)
    except ProblemError as err:
        raise ProblemError(f"{path}: {err.field}", err.message) from None
    except np.linalg.LinAlgError as err:
        raise ProblemError(f"{path}: grasp", f"the grasp matrix cannot be decomposed ({err})") from None
    arrays = (formulation.particular, formulation.reduced_matrix, formulation.reduced_offset)
    if not all(np.all(np.isfinite(a)) for a in arrays):
        raise ProblemError(f"{path}: wrench", "the formulation overflows (rescale the units)")
    return formulation


def judging_accuracy(options: Mapping[str, Any], accuracy: str | None = None) -> str:
    """The preset a single solve is judged at: ``accuracy`` where given, else an ``accuracy`` the
    caller set among the method's options (``options``: as given, not resolved: a method's default
    is not the caller's choice), else mid; never a method's ``eps`` or ``tol``."""
    if accuracy in ACCURACY:
        return str(accuracy)
    own = options.get("accuracy")
    return str(own) if own in ACCURACY else DEFAULT_ACCURACY


def result_record(
    problem: GraspProblem,
    formulation: Formulation,
    method: str,
    result: MethodResult,
    seconds: float,
    with_gaps: bool = True,
    copy: checking.ProblemCopy | None = None,
    changed: list[str] | None = None,
    tol: float | None = None,
) -> dict:
    """One printed record, judged by ``judge.judge`` (the sweep's own judge) on ``copy`` (private
    data made before the solve): ``status`` is the checked one, ``claimed_status`` the method's. The
    references (for the gaps and the objective check) are solved unless ``with_gaps`` is False;
    without them an ``||f||`` answer is ``optimal`` only where it certifies itself. ``tol``: the
    check's tolerance (the mid preset's when not given)."""
    cls = get_method(method)
    copy = copy or checking.ProblemCopy.of(problem, formulation.faces, str(formulation.pyramid))
    cone = "exact" if str(cls.cone) == "exact" else "pyramid"
    refs: dict[str, checking.Reference | None] = {"pyramid": None, "exact": None}
    forces = checking.validate_result(result, copy.n_vars)
    if with_gaps and (forces.forces is not None or forces.status in NO_FORCES):
        refs = {kind: reference(formulation, copy, kind == "exact") for kind in ("pyramid", "exact")}
    tol = checking.tolerance() if tol is None else tol
    verdict = judge(copy, result, cone, str(cls.objective), tol, refs, changed)
    return {
        "problem": problem.name,
        "method": method,
        "faces": formulation.faces,
        "pyramid": str(formulation.pyramid),
        "status": verdict.status,
        "claimed_status": verdict.claimed_status,
        "message": verdict.message,
        "objective": verdict.metrics.get("objective"),
        "forces": None if verdict.forces is None else split_forces(verdict.forces, problem.grasp.dims),
        "iterations": verdict.iterations,
        "solve_time_s": seconds,
        "metrics": dict(verdict.metrics) if verdict.metrics else None,
        "tolerance": tol,
    }


def solve_record(
    problem: GraspProblem,
    method: Method,
    faces: int,
    pyramid: str,
    options: dict[str, Any],
    formulation: Formulation | None = None,
    time_limit: float | None = None,
    accuracy: str = DEFAULT_ACCURACY,
) -> dict:
    """One solve's record, judged at the ``accuracy`` preset; ``formulation`` (of this problem, m and
    pyramid) is built when not given."""
    missing = unsupported_features(method, problem)
    if missing:  # never solved: the method cannot express this contact model
        return unsupported_record(problem, method.name, faces, pyramid, missing)
    copy = checking.ProblemCopy.of(problem, faces, pyramid)  # before the method sees anything
    if formulation is None:
        formulation = build_formulation(problem, faces, pyramid)
    inputs = checking.input_fingerprint(formulation, options)
    result, seconds = run_method(method, formulation, options, time_limit)
    if seconds < TIMED_AGAIN_BELOW_S:  # the first call in a process pays one-off loading: time a second
        result, seconds = run_method(method, formulation, options, time_limit)
    changed = checking.changed_inputs(inputs, formulation, options)
    if changed:
        checking.forget_shared_data()
    tol = checking.tolerance(accuracy)
    return result_record(problem, formulation, method.name, result, seconds, copy=copy, changed=changed, tol=tol)


def solve_task(task: SolveTask, beat: Any = None) -> dict[str, Any]:
    """What a worker process runs for ``graspbench solve``: one file's record."""
    from .instances import prepared

    method_cls = get_method(task.method)
    options = method_cls.resolve_options(json.loads(task.options))
    problem = problem_from_dict(task.problem)
    formulation = build_formulation(problem, task.faces, task.pyramid)
    method = prepared(task.method, options, task.options)
    if beat is not None:
        beat()
    return solve_record(problem, method, task.faces, task.pyramid, options, formulation, task.time_limit, task.accuracy)


def json_safe(value: Any) -> Any:
    """Non-finite numbers as null: standard output of --json is strict JSON."""
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: json_safe(item) for key, item in value.items()}
    if isinstance(value, list):
        return [json_safe(item) for item in value]
    return value


def unsupported_message(method: str, missing: frozenset[str]) -> str:
    return f"{method} cannot express {', '.join(sorted(missing))} (its supports: graspbench list methods)"


def unsupported_record(
    problem: GraspProblem, method: str, faces: int, pyramid: str, missing: frozenset[str]
) -> dict[str, Any]:
    """The record of a solve not made: the method does not support the problem's contact model."""
    return _unanswered(problem, method, faces, pyramid, str(Status.UNSUPPORTED), unsupported_message(method, missing))


def fault_record(problem: GraspProblem, task: SolveTask, status: str, message: str) -> dict[str, Any]:
    return _unanswered(problem, task.method, task.faces, task.pyramid, status, message)


def _unanswered(
    problem: GraspProblem, method: str, faces: int, pyramid: str, status: str, message: str
) -> dict[str, Any]:
    """A record with no answer to show: its status and message, every result field empty."""
    return {
        "problem": problem.name,
        "method": method,
        "faces": faces,
        "pyramid": pyramid,
        "status": status,
        "claimed_status": None,
        "message": message,
        "objective": None,
        "forces": None,
        "iterations": None,
        "solve_time_s": None,
        "metrics": None,
        "tolerance": None,
    }


def isolated_records(
    problems: list[GraspProblem],
    method: str,
    faces: int,
    pyramid: str,
    options: dict[str, Any],
    time_limit: float,
    accuracy: str = DEFAULT_ACCURACY,
) -> Any:
    """Each file solved in a worker process (the sweep's machinery, ``runners.worker``): a method
    that crashes, hangs or writes to standard output costs its record, never the command."""
    from .sweep import options_json
    from .worker import LocalPool, isolated_worker_config

    pool = LocalPool(1, isolated_worker_config(), start_method="fork")
    try:
        for index, problem in enumerate(problems):
            task = SolveTask(
                key=f"solve-{index}",
                problem=problem_to_dict(problem),
                method=method,
                options=options_json(options),
                faces=faces,
                pyramid=pyramid,
                time_limit=time_limit,
                accuracy=accuracy,
                repeats=1,  # the budget counts the record's reference solves as one more
                kill_grace_s=KILL_GRACE_S,
            )
            answer = pool.run_one(task)
            if "fault" in answer:
                status, message = answer["fault"]
                yield fault_record(problem, task, status, message)
            else:
                yield answer["record"]
    finally:
        pool.close()
