"""``graspbench solve FILE... --method NAME``: solve problem files with one method, print forces."""

from __future__ import annotations

import argparse
import importlib.util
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
    check_faces,
    check_pyramid,
    load_problem,
    problem_from_dict,
    problem_to_dict,
)

from .. import checking
from ..errors import UsageError
from ..options import parse_key_values
from ..scoring import relative_gap, score
from ..tasks import SolveTask

DEFAULT_TIME_LIMIT_S = 60.0
TIMED_AGAIN_BELOW_S = 0.5  # a solve faster than this is run twice and the second call's time printed
KILL_GRACE_S = 2.0  # past a solve's limit, a worker stuck where no alarm reaches is killed after this
FAILED_STATUSES = (Status.ERROR, Status.CRASHED)


def add_parser(sub: Any) -> None:
    p = sub.add_parser("solve", help="solve grasp problem files with one method and print the forces")
    p.add_argument("files", nargs="+", metavar="FILE", help="problem files (JSON)")
    p.add_argument("--method", help="method name (see 'graspbench list methods'); required without --batch")
    p.add_argument("--faces", type=int, default=12, help="pyramid face count m (default 12)")
    p.add_argument("--pyramid", default="outer", help="outer (circumscribed, default) or inner (inscribed)")
    p.add_argument("--option", action="append", metavar="KEY=VALUE", help="a method option (repeatable)")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.add_argument(
        "--batch",
        action="store_true",
        help="solve all files at once with the compiled batched dual active set (one n for all); "
        "solve_time_s is the batch time per grasp; every answer is checked like any other solve",
    )
    p.add_argument(
        "--threads", type=int, help="with --batch: threads that share the grasps (default: every core numba may use)"
    )
    add_time_limit(p)
    p.add_argument(
        "--cone",
        choices=("pyramid", "exact"),
        default=None,
        help="with --batch: pyramid (the batched dual active set, default) or exact (the batched socp-ipm)",
    )
    p.set_defaults(handler=run)


def add_time_limit(parser: Any) -> None:
    parser.add_argument(
        "--time-limit",
        dest="time_limit",
        default=DEFAULT_TIME_LIMIT_S,
        help=f"seconds per solve (default {DEFAULT_TIME_LIMIT_S:g}); the method runs in a worker process "
        "that is killed past it",
    )


def check_time_limit(value: Any) -> float:
    """A finite number of seconds > 0 (inf would turn a hang back into a wait forever)."""

    try:
        seconds = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"--time-limit expects seconds, got {value!r}") from None
    if not (np.isfinite(seconds) and 0 < seconds <= 1e6):
        raise UsageError(f"--time-limit must be a finite number of seconds in (0, 1e6], got {value!r}")
    return seconds


def run_method(
    method: Method, formulation: Formulation, options: dict[str, Any], time_limit: float | None = None
) -> tuple[MethodResult, float]:
    """One solve, timed; a method that raises is reported as status ``error``, not a traceback.
    With ``time_limit``, an alarm stops a solve past it where Python can be stopped (in a main thread)."""
    from ..timing import SolveTimeout, _Alarm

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
    from ..worker import _prepared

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
    from ..sweep import options_json
    from ..worker import LocalPool, isolated_worker_config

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


def format_record(record: dict) -> str:
    claimed = record.get("claimed_status")
    status = record["status"] + (f" (claimed {claimed})" if claimed and claimed != record["status"] else "")
    iterations = "?" if record["iterations"] is None else record["iterations"]
    seconds = "?" if record["solve_time_s"] is None else f"{record['solve_time_s'] * 1e6:.0f}"
    try:
        exact = str(get_method(record["method"]).cone) == "exact"
    except KeyError:
        exact = False
    # An exact-cone method solves no pyramid: its m is only the one the pyramid violation is measured on.
    where = "exact cone" if exact else f"m={record['faces']} {record['pyramid']} pyramid"
    lines = [f"{record['problem']}: {record['method']}, {where}: {status} in {iterations} iterations, {seconds} us"]
    if record["message"]:
        lines.append(f"  {record['message']}")
    if record["forces"] is not None:
        m = record["metrics"]
        lines.append(f"  ||f|| = {record['objective']:.6g}")
        lines.append("  contact        fn         ft1         ft2")
        for i, (fn, t1, t2) in enumerate(record["forces"], 1):
            lines.append(f"  {i:>7} {fn:>11.5f} {t1:>11.5f} {t2:>11.5f}")

        def gap(v: float | None) -> str:
            return "n/a" if v is None else f"{v:+.3e}"

        lines.append(
            f"  equilibrium residual {m['equilibrium_residual']:.2e}, cone violation {m['cone_violation']:.2e}, "
            f"pyramid violation {m['pyramid_violation']:.2e}"
        )
        lines.append(f"  gap to pyramid optimum {gap(m['pyramid_gap'])}, to exact-cone optimum {gap(m['cone_gap'])}")
    return "\n".join(lines)


def batch_records(
    problems: list[GraspProblem],
    formulations: list[Formulation],
    faces: int,
    pyramid: str,
    options: dict[str, Any],
    threads: int | None = None,
) -> list[dict]:
    """Records of one batched solve (``methods.batched``) on at most ``threads`` threads (default:
    every core), scored like any other solve; solve_time_s is the batch's wall time per grasp."""
    from graspbench.methods.native.batched import prepare_batch, solve_stacked, stack_problems

    tol = checking.tolerance_for(options)
    prepare_batch()  # compile or load the kernel before the clock starts
    data = stack_problems(problems, faces, pyramid)
    start = time.perf_counter_ns()
    result = solve_stacked(*data, accuracy=options["accuracy"], max_iter=options["max_iter"], threads=threads)
    per_grasp = (time.perf_counter_ns() - start) * 1e-9 / len(problems)
    records = []
    for k, (problem, formulation, status) in enumerate(zip(problems, formulations, result.statuses, strict=True)):
        forces = result.forces[k] if status is Status.OPTIMAL else None
        outcome = MethodResult(status, forces, int(result.iterations[k]), "batched dual active set")
        record = result_record(problem, formulation, "dual-active-set", outcome, per_grasp, tol=tol)
        records.append({**record, "batched": True, "threads": result.threads})
    return records


def exact_batch_records(
    problems: list[GraspProblem], formulations: list[Formulation], options: dict[str, Any], threads: int | None = None
) -> list[dict]:
    """Records of one batched exact-cone solve (``methods.batched_exact``, the compiled socp-ipm),
    scored like any other solve; solve_time_s is the batch's wall time per grasp."""
    from graspbench.methods.native.batched_exact import prepare_exact_batch, solve_exact_stacked, stack_exact

    tol = checking.tolerance_for(options)
    prepare_exact_batch()  # compile or load the kernel before the clock starts
    data = stack_exact(problems)
    start = time.perf_counter_ns()
    result = solve_exact_stacked(*data, accuracy=options["accuracy"], max_iter=options["max_iter"], threads=threads)
    per_grasp = (time.perf_counter_ns() - start) * 1e-9 / len(problems)
    records = []
    for k, (problem, formulation, status) in enumerate(zip(problems, formulations, result.statuses, strict=True)):
        forces = result.forces[k] if status is Status.OPTIMAL else None
        outcome = MethodResult(status, forces, int(result.iterations[k]), "batched socp-ipm (exact cones)")
        record = result_record(problem, formulation, "socp-ipm", outcome, per_grasp, tol=tol)
        records.append({**record, "batched": True, "threads": result.threads})
    return records


def run(args: argparse.Namespace) -> int:

    if args.cone is not None and not args.batch:
        raise UsageError("--cone goes with --batch (a single solve's cone is its method's)")
    if args.batch:
        batch_method = "socp-ipm" if args.cone == "exact" else "dual-active-set"
        if args.method not in (None, batch_method):
            cone = args.cone or "pyramid"
            raise UsageError(f"--batch with --cone {cone} solves with {batch_method}: leave out --method")
        args.method = batch_method
    elif args.method is None:
        raise UsageError("the following arguments are required: --method")
    method_cls = get_method(args.method)
    time_limit = check_time_limit(args.time_limit)
    faces = check_faces(args.faces)
    pyramid = str(check_pyramid(args.pyramid))
    options = method_cls.resolve_options(parse_key_values(args.option))
    if not method_cls.available():
        raise UsageError(f"method {method_cls.name!r} needs {', '.join(method_cls.requires)}, not installed")
    if args.batch and importlib.util.find_spec("numba") is None:
        raise UsageError("--batch needs numba (the extra graspbench[fast]), not installed")
    if args.threads is not None:
        if not args.batch:
            raise UsageError("--threads goes with --batch")
        from graspbench.methods.native.batched import check_threads

        try:
            check_threads(args.threads)
        except ValueError as err:
            raise UsageError(f"--threads: {err}") from None
    # Validate every file and build every formulation before solving any: on bad input nothing is printed.
    problems = [load_problem(path) for path in args.files]
    formulations = [
        file_formulation(path, problem, faces, pyramid) for path, problem in zip(args.files, problems, strict=True)
    ]
    if args.batch:
        if len({p.n_contacts for p in problems}) > 1:
            raise UsageError("--batch needs problems with one number of contacts")
        if args.cone == "exact":
            records = exact_batch_records(problems, formulations, options, args.threads)
        else:
            records = batch_records(problems, formulations, faces, pyramid, options, args.threads)
    else:
        records = isolated_records(problems, method_cls.name, faces, pyramid, options, time_limit)
    failed = False
    for record in records:
        failed |= record["status"] in FAILED_STATUSES
        print(json.dumps(json_safe(record), allow_nan=False) if args.json else format_record(record), flush=True)
    return 1 if failed else 0
