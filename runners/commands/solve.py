"""``graspbench solve FILE... --method NAME``: solve problem files with one method, print forces."""

from __future__ import annotations

import argparse
import functools
import importlib.util
import json
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from graspbench.methods import MethodResult, Status, get_method, installed_method
from graspbench.problems import (
    Formulation,
    GraspProblem,
    check_faces,
    check_pyramid,
    load_problem,
)
from graspbench.problems.contract import ACCURACY
from graspbench.problems.model import one_line

from .. import checking
from ..errors import UsageError
from ..options import parse_key_values
from ..solving import file_formulation, isolated_records, json_safe, judging_accuracy, result_record

DEFAULT_TIME_LIMIT_S = 60.0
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
        "--accuracy",
        choices=tuple(ACCURACY),
        default=None,
        help="the preset the answer is judged at (default mid, or the method's own accuracy option); "
        "also the method's accuracy where it has the option and --option does not set it",
    )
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
    add_plugin(p)
    p.add_argument(
        "--cone",
        choices=("pyramid", "exact"),
        default=None,
        help="with --batch: pyramid (the batched dual active set, default) or exact (the batched dual-exact-newton)",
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


def add_plugin(parser: Any) -> None:
    parser.add_argument(
        "--plugin",
        action="append",
        default=[],
        metavar="MODULE_OR_FILE",
        help="import a plugin (a module name or a .py file) and register its methods first, as a sweep "
        "config's plugins (repeatable)",
    )


def load_plugin_args(args: argparse.Namespace) -> None:
    """``--plugin``: the sweep's loader (a child process tries each import first, under a deadline)."""
    if args.plugin:
        from ..sweep import ConfigError, load_plugins

        try:
            load_plugins(list(args.plugin), probe=True)
        except ConfigError as err:
            raise UsageError(str(err)) from None


def check_time_limit(value: Any) -> float:
    """A finite number of seconds > 0 (inf would turn a hang back into a wait forever)."""

    try:
        seconds = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"--time-limit expects seconds, got {value!r}") from None
    if not (np.isfinite(seconds) and 0 < seconds <= 1e6):
        raise UsageError(f"--time-limit must be a finite number of seconds in (0, 1e6], got {value!r}")
    return seconds


# A method's own stopping options: printed beside the check's tolerance, never the judge's.
STOP_OPTIONS = ("accuracy", "eps", "tol", "max_iter", "fallback")


def own_stop(method: str, options: dict[str, Any]) -> str:
    """The method's own stop criterion, as its options set it (``eps=0.0001, max_iter=100000``)."""
    del method
    return ", ".join(f"{key}={options[key]}" for key in STOP_OPTIONS if key in options)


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
    # A name or message is text from a file or a method: escaped (control bytes, lone surrogates) so
    # it can neither drive the terminal nor fail to print.
    name, method = one_line(str(record["problem"])), one_line(str(record["method"]))
    if record["status"] == "unsupported":  # never solved: the method cannot express the contact model
        return f"{name}: {method}: unsupported\n  {one_line(str(record['message']))}"
    lines = [f"{name}: {method}, {where}: {one_line(status)} in {iterations} iterations, {seconds} us"]
    if record["message"]:
        lines.append(f"  {one_line(str(record['message']))}")
    if record.get("tolerance") is not None:
        stop = f"; the method's own stop: {record['method_stop']}" if record.get("method_stop") else ""
        preset = record.get("accuracy", "mid")
        lines.append(f"  judged at accuracy {preset} (check tolerance {record['tolerance']:.0e}){stop}")
    if record["forces"] is not None:
        m = record["metrics"]
        lines.append(f"  ||f|| = {record['objective']:.6g}")
        soft = any(len(f) == 4 for f in record["forces"])
        lines.append("  contact        fn         ft1         ft2" + ("          tn" if soft else ""))
        for i, force in enumerate(record["forces"], 1):  # [fn, ft1, ft2] or [fn, ft1, ft2, tn]
            lines.append(f"  {i:>7}" + "".join(f" {v:>11.5f}" for v in force))

        def gap(v: float | None) -> str:
            return "n/a" if v is None else f"{v:+.3e}"

        lines.append(
            f"  equilibrium residual {m['equilibrium_residual']:.2e}, cone violation {m['cone_violation']:.2e}, "
            f"pyramid violation {m['pyramid_violation']:.2e}"
            + (f", limit violation {m['limit_violation']:.2e}" if m.get("limit_violation") else "")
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
    accuracy: str = "mid",
) -> list[dict]:
    """Records of one batched solve (``methods.batched``) on at most ``threads`` threads (default:
    every core), scored like any other solve; solve_time_s is the batch's wall time per grasp."""
    from graspbench.methods.native.batched import prepare_batch, solve_stacked, stack_problems

    prepare_batch()  # compile or load the kernel before the clock starts
    data = stack_problems(problems, faces, pyramid)
    solve = functools.partial(solve_stacked, *data, accuracy=options["accuracy"], max_iter=options["max_iter"])
    label = ("dual-active-set", "batched dual active set")
    return timed_batch_records(problems, formulations, options, solve, threads, *label, accuracy=accuracy)


def exact_batch_records(
    problems: list[GraspProblem],
    formulations: list[Formulation],
    options: dict[str, Any],
    threads: int | None = None,
    accuracy: str = "mid",
) -> list[dict]:
    """Records of one batched exact-cone solve (``methods.batched_exact``, the compiled dual-exact-newton),
    scored like any other solve; solve_time_s is the batch's wall time per grasp."""
    from graspbench.methods.native.batched_exact import prepare_exact_batch, solve_exact_stacked, stack_exact

    prepare_exact_batch()  # compile or load the kernel before the clock starts
    data = stack_exact(problems)
    fallback = options["fallback"] == "ipm"
    limits = {"accuracy": options["accuracy"], "max_iter": options["max_iter"], "fallback": fallback}
    solve = functools.partial(solve_exact_stacked, *data, **limits)
    label = ("dual-exact-newton", "batched dual-exact-newton (exact cones)")
    return timed_batch_records(problems, formulations, options, solve, threads, *label, accuracy=accuracy)


def timed_batch_records(
    problems: list[GraspProblem],
    formulations: list[Formulation],
    options: dict[str, Any],
    solve: Callable[..., Any],
    threads: int | None,
    method: str,
    message: str,
    accuracy: str = "mid",
) -> list[dict]:
    """``solve(threads=threads)`` timed (the stacking done before), each grasp's answer scored as
    ``method``'s; solve_time_s is the batch's wall time per grasp."""
    tol = checking.tolerance(accuracy)
    start = time.perf_counter_ns()
    result = solve(threads=threads)
    per_grasp = (time.perf_counter_ns() - start) * 1e-9 / len(problems)
    records = []
    for k, (problem, formulation, status) in enumerate(zip(problems, formulations, result.statuses, strict=True)):
        forces = result.forces[k] if status is Status.OPTIMAL else None
        outcome = MethodResult(status, forces, int(result.iterations[k]), message)
        record = result_record(problem, formulation, method, outcome, per_grasp, tol=tol)
        records.append({**record, "batched": True, "threads": result.threads})
    return records


def run(args: argparse.Namespace) -> int:

    if args.cone is not None and not args.batch:
        raise UsageError("--cone goes with --batch (a single solve's cone is its method's)")
    if args.batch:
        batch_method = "dual-exact-newton" if args.cone == "exact" else "dual-active-set"
        if args.method not in (None, batch_method):
            cone = args.cone or "pyramid"
            raise UsageError(f"--batch with --cone {cone} solves with {batch_method}: leave out --method")
        args.method = batch_method
    elif args.method is None:
        raise UsageError("the following arguments are required: --method")
    load_plugin_args(args)
    method_cls = installed_method(args.method)
    time_limit = check_time_limit(args.time_limit)
    faces = check_faces(args.faces)
    pyramid = str(check_pyramid(args.pyramid))
    given = parse_key_values(args.option)
    if args.accuracy is not None and "accuracy" in method_cls.options and "accuracy" not in given:
        given["accuracy"] = args.accuracy
    options = method_cls.resolve_options(given)
    accuracy = judging_accuracy(given, args.accuracy)
    if args.batch and importlib.util.find_spec("numba") is None:
        raise UsageError("--batch needs numba (the extra graspbench[fast]), not installed")
    if args.batch and options.get("backend", "auto") not in ("auto", "numba"):
        raise UsageError(f"--batch runs compiled kernels: backend={options['backend']} does not apply to a batch")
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
        batch_cls = get_method(args.method)
        for path, problem in zip(args.files, problems, strict=True):
            missing = problem.features - batch_cls.supports
            if missing:  # the batch kernels stack point contacts: refused, never solved wrong
                raise UsageError(f"{path}: --batch ({args.method}) cannot express {', '.join(sorted(missing))}")
        if args.cone == "exact":
            records = exact_batch_records(problems, formulations, options, args.threads, accuracy)
        else:
            records = batch_records(problems, formulations, faces, pyramid, options, args.threads, accuracy)
    else:
        records = isolated_records(problems, method_cls.name, faces, pyramid, options, time_limit, accuracy)
    failed = False
    stop = own_stop(method_cls.name, options)
    for record in records:
        failed |= record["status"] in FAILED_STATUSES
        record = {**record, "accuracy": accuracy, "method_stop": stop}
        print(json.dumps(json_safe(record), allow_nan=False) if args.json else format_record(record), flush=True)
    return 1 if failed else 0
