"""One problem file solved by one method in a worker, checked and scored: the engine of
``graspbench solve`` (``runners.commands.solve`` parses, prints and batches) and of the library's
``graspbench.solve``."""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np
from graspbench.methods import Method, MethodResult, Status, get_method
from graspbench.problems import (
    Formulation,
    GraspProblem,
    ProblemError,
    build_formulation,
    problem_from_dict,
    problem_to_dict,
)

from . import checking
from .scoring import relative_gap, score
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
    except Exception as err:  # a method bug must not look like bad input
        result = MethodResult.failure(Status.ERROR, f"{type(err).__name__}: {err}")
    return result, (time.perf_counter_ns() - start) * 1e-9


def reference(formulation: Formulation, copy: checking.ProblemCopy, exact: bool) -> checking.Reference:
    """The reference optimum (high accuracy) of one cone, trusted only where its own forces pass
    the feasibility check."""
    name = "socp-clarabel" if exact else "qp-clarabel"
    try:
        cls = get_method(name)
        result = cls().solve(formulation, cls.resolve_options({"accuracy": "high"}))
    except Exception as err:  # a gap is extra information: never let it take the result down
        return checking.Reference(f"error: {type(err).__name__}", None)
    return checking.reference_answer(result, copy, "exact" if exact else "pyramid")


def reference_objective(formulation: Formulation, exact: bool) -> float | None:
    """The trusted reference optimum for the gaps; None where the reference is missing or fails."""
    copy = checking.ProblemCopy.of(formulation.problem, formulation.faces, str(formulation.pyramid))
    ref = reference(formulation, copy, exact)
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
    """One printed record, scored here from the returned forces against ``copy`` (private data made
    before the solve) and judged by the runner's check (``runners.checking.verify``), the sweep's
    own: ``status`` is the checked one, ``claimed_status`` the method's. The references (for the
    gaps and the objective check) are computed unless ``with_gaps`` is False; without them an
    ``||f||`` method's optimal is ``unverified``."""
    cls = get_method(method)
    copy = copy or checking.ProblemCopy.of(problem, formulation.faces, str(formulation.pyramid))
    checked = checking.validate_result(result, copy.n_vars)
    record: dict[str, Any] = {
        "problem": problem.name,
        "method": method,
        "faces": formulation.faces,
        "pyramid": str(formulation.pyramid),
        "status": checked.status,
        "claimed_status": checked.status,
        "message": checked.message,
        "objective": None,
        "forces": None,
        "iterations": checked.iterations,
        "solve_time_s": seconds,
        "metrics": None,
    }
    exact = str(cls.cone) == "exact"
    refs = {False: None, True: None}
    if with_gaps and checked.forces is not None:
        refs = {kind: reference(formulation, copy, kind) for kind in (False, True)}
    if checked.forces is not None:
        metrics = score(copy, checked.forces).as_dict()
        metrics["pyramid_gap"] = metrics["cone_gap"] = None
        for key, kind in (("pyramid_gap", False), ("cone_gap", True)):
            if refs[kind] is not None and refs[kind].trusted:
                metrics[key] = relative_gap(metrics["objective"], refs[kind].objective)
        record["objective"] = metrics["objective"]
        record["forces"] = checked.forces.reshape(-1, 3).tolist()
        record["metrics"] = metrics
    cone = "exact" if exact else "pyramid"
    certificate = checking.certificate_of(copy, checked.forces, result, cone, str(cls.objective))
    if record["metrics"] is not None:
        record["metrics"]["duality_gap"] = None if certificate is None else certificate.duality_gap
        record["metrics"]["kkt_residual"] = None if certificate is None else certificate.kkt_residual
    tol = checking.tolerance("mid") if tol is None else tol
    verdict = checking.verify(
        copy,
        checked.status,
        checked.forces,
        cone,
        str(cls.objective),
        tol,
        refs[exact],
        certificate,
    )
    status, note = verdict.status, verdict.note
    if checked.broken:
        status, note = str(Status.ERROR), checking.broken_message(checked)
        record["message"] = ""
    if changed:
        status, note = str(Status.ERROR), f"the method changed its inputs ({', '.join(changed)}): not trusted"
    record["status"] = status
    if note:
        record["message"] = (record["message"] + "; " if record["message"] else "") + note
    return record


def solve_record(
    problem: GraspProblem,
    method: Method,
    faces: int,
    pyramid: str,
    options: dict[str, Any],
    formulation: Formulation | None = None,
    time_limit: float | None = None,
) -> dict:
    """One solve's record; ``formulation`` (of this problem, m and pyramid) is built when not given."""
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
    tol = checking.tolerance_for(options)
    return result_record(problem, formulation, method.name, result, seconds, copy=copy, changed=changed, tol=tol)


def solve_task(task: SolveTask, beat: Any = None) -> dict[str, Any]:
    """What a worker process runs for ``graspbench solve``: one file's record."""
    from .worker import _prepared

    method_cls = get_method(task.method)
    options = method_cls.resolve_options(json.loads(task.options))
    problem = problem_from_dict(task.problem)
    formulation = build_formulation(problem, task.faces, task.pyramid)
    method = _prepared(task.method, options, task.options)
    if beat is not None:
        beat()
    return solve_record(problem, method, task.faces, task.pyramid, options, formulation, task.time_limit)


def json_safe(value: Any) -> Any:
    """Non-finite numbers as null: standard output of --json is strict JSON."""
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: json_safe(item) for key, item in value.items()}
    if isinstance(value, list):
        return [json_safe(item) for item in value]
    return value


def fault_record(problem: GraspProblem, task: SolveTask, status: str, message: str) -> dict[str, Any]:
    return {
        "problem": problem.name,
        "method": task.method,
        "faces": task.faces,
        "pyramid": task.pyramid,
        "status": status,
        "claimed_status": None,
        "message": message,
        "objective": None,
        "forces": None,
        "iterations": None,
        "solve_time_s": None,
        "metrics": None,
    }


def isolated_records(
    problems: list[GraspProblem], method: str, faces: int, pyramid: str, options: dict[str, Any], time_limit: float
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
