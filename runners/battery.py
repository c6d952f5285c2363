"""The conformance battery that ``graspbench check-method`` runs (``runners.commands.check_method``
parses and prints), each check in a worker.

Each check is titled by the rule it enforces:

- optimal answers match the references: on 3 fixed grasps at m = 4, 8, 12 and both pyramids (the
  exact cone for an exact-cone method) every ``optimal`` answer passes the runner's own check and
  its objective is the reference's within rtol; honest give-ups (iteration_limit, budget_exhausted,
  time_limit) are accepted on at most half of the cases, any other status fails;
- no optimal claim where no force holds the wrench: the accepted statuses are
  :data:`NO_ANSWER_STATUSES` (infeasible, forces_unbounded, numerical_error, iteration_limit,
  budget_exhausted, time_limit); optimal, inaccurate, error and crashed fail;
- the same on a rank-deficient G (a two-finger pinch);
- a warm start reaches the cold optimum (the same problem, and a 5% larger wrench);
- the inputs (formulation arrays, options) are left unchanged;
- two cold solves return the same status, iterations and forces;
- the contact models it declares (``supports``): on a soft pinch, a bounded grasp and a four-corner
  stance (generated, deterministic), optimal answers match the references as above.

The references are ``qp-clarabel`` (pyramid) and ``socp-clarabel`` (exact cone) at high accuracy;
scoring is ``runners.scoring``.
"""


from __future__ import annotations

import copy
import json
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from graspbench.methods import ACCURACY, Cone, Method, MethodResult, Objective, Status, get_method
from graspbench.problems import Contact, Formulation, Grasp, GraspProblem, build_formulation
from graspbench.problems.contract import DEFAULT_ACCURACY
from graspbench.problems.paper import paper_example

from . import checking
from .judge import judge
from .solving import KILL_GRACE_S, run_method
from .tasks import CheckTask

# What a method may answer on a grasp that cannot hold its wrench: infeasible, or an honest "no
# answer" (a numerical failure it reports is honest too); never optimal, inaccurate or an error.
NO_ANSWER_STATUSES = (
    Status.INFEASIBLE,
    Status.FORCES_UNBOUNDED,
    Status.NUMERICAL_ERROR,
    Status.ITERATION_LIMIT,
    Status.BUDGET_EXHAUSTED,
    Status.TIME_LIMIT,
)
FEASIBILITY_TOLERANCE = ACCURACY[DEFAULT_ACCURACY]  # the floor of every rtol below


@dataclass(frozen=True)
class CheckResult:
    check: str
    passed: bool
    detail: str


def battery_grasps() -> list[GraspProblem]:
    """Fixed grasps: the paper's two examples and a four-finger grasp of a unit sphere."""
    s = np.sqrt(0.5)
    contacts = [
        Contact.create([s, 0.0, s], [-s, 0.0, -s], 0.6, None, "a"),
        Contact.create([-s, 0.0, s], [s, 0.0, -s], 0.6, None, "b"),
        Contact.create([0.0, s, -s], [0.0, -s, s], 0.6, None, "c"),
        Contact.create([0.0, -s, -s], [0.0, s, s], 0.6, None, "d"),
    ]
    sphere = GraspProblem.create(Grasp.from_contacts(contacts), [0.1, -0.2, -1.0, 0.05, 0.0, 0.02], "sphere-4")
    return [paper_example(1), paper_example(2), sphere]


def pinch_grasp() -> GraspProblem:
    contacts = [
        Contact.create([1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], 0.5, None, "left"),
        Contact.create([-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], 0.5, None, "right"),
    ]
    return GraspProblem.create(Grasp.from_contacts(contacts), [0.0, 0.1, -0.5, 0.0, 0.05, 0.0], "pinch")


def cannot_hold_grasp() -> GraspProblem:
    """Three fingers pushing up on a plate that is pushed up further: no force balances it."""
    contacts = [
        Contact.create([np.cos(a), np.sin(a), 0.0], [0.0, 0.0, 1.0], 0.5, None, f"c{i}")
        for i, a in enumerate((0.0, 2.1, 4.2))
    ]
    return GraspProblem.create(Grasp.from_contacts(contacts), [0.0, 0.0, 1.0, 0.0, 0.0, 0.0], "cannot-hold")


def default_rtol(options: dict[str, Any]) -> float:
    """The check's one rule (``checking.tolerance``): 10 times the method's accuracy preset, mid
    for a method without one; never a method's own ``eps`` (``--rtol`` sets another)."""
    return checking.tolerance(options.get("accuracy"))


def objective_value(kind: Objective, forces: np.ndarray, problem: GraspProblem | None = None) -> float:
    """The answer's objective: ||W f|| (``problem``'s weights; ||f|| for point contacts), the sum or
    the largest of the normal forces."""
    f = np.asarray(forces)
    fn = f[problem.grasp.normal_indices()] if problem is not None else f.reshape(-1, 3)[:, 0]
    if kind is Objective.SUM_NORMAL:
        return float(fn.sum())
    if kind is Objective.MAX_NORMAL:
        return float(fn.max())
    return problem.grasp.objective(f) if problem is not None else float(np.linalg.norm(forces))


def contact_model_grasps() -> list[GraspProblem]:
    """One grasp of each contact model beyond point contacts (generated: deterministic)."""
    from graspbench.problems.families import generate_cases

    return [generate_cases(family, n, mu, 1, seed=22)[0][0]
            for family, n, mu in (("soft-pinch", 2, 0.5), ("bounded-fingertips", 4, 0.5), ("stance-patch", 8, 0.6))]


def reference(formulation: Formulation, cone: Cone, objective: Objective = Objective.L2) -> MethodResult:
    name = "socp-clarabel" if cone is Cone.EXACT else "qp-clarabel"
    cls = get_method(name)
    if objective is Objective.MARGIN_L2:  # least norm with a margin: the shifted problem's optimum, plus c
        from dataclasses import replace

        from graspbench.problems import build_formulation
        from graspbench.problems.margin import margin_preload, shifted_wrench

        c = margin_preload(formulation.grasp_matrix, formulation.wrench, formulation.problem.grasp.normal_indices())
        shifted = formulation.problem.with_wrench(shifted_wrench(formulation.grasp_matrix, formulation.wrench, c))
        built = build_formulation(shifted, formulation.faces, str(formulation.pyramid))
        answer = cls().solve(built, cls.resolve_options())
        return answer if answer.forces is None else replace(answer, forces=answer.forces + c)
    return cls().solve(formulation, cls.resolve_options())


GAVE_UP = "gave up: "


# Set by check_task in a worker: the per-solve time limit and the heartbeat before each solve.
_RUN: dict[str, Any] = {"time_limit": None, "beat": None}


def solve_checked(
    method: Method, f: Formulation, options: dict[str, Any], warm_start: Any = None
) -> checking.CheckedResult:
    """One solve of the battery: under the time limit, its return value checked (runners.checking)."""
    if _RUN["beat"] is not None:
        _RUN["beat"]()
    if warm_start is None:
        result, _ = run_method(method, f, options, _RUN["time_limit"])
    else:
        try:
            result = method.solve(f, options, warm_start)
        except Exception as err:
            result = MethodResult.failure(Status.ERROR, f"{type(err).__name__}: {err}")
    checked = checking.validate_result(result, f.n_vars)
    if checked.broken:
        raise BrokenResult(checking.broken_message(checked))
    return checked


class BrokenResult(Exception):
    """A return value that breaks the method contract: the check fails with the reason."""


def agreement(method_cls: type[Method], method: Method, options: dict[str, Any], f: Formulation, rtol: float) -> str:
    """'' when the method's answer agrees with the reference on ``f``, else why not (a message
    starting with GAVE_UP when it honestly gave up: an iteration cap or an enumeration budget).
    The answer must pass the runner's own check (``runners.checking.verify``) on private data."""
    copy = checking.ProblemCopy.of(f.problem, f.faces, str(f.pyramid))
    result = solve_checked(method, f, options)
    ref = reference(f, method_cls.cone, method_cls.objective)
    label = f"{f.problem.name} m={f.faces} {f.pyramid}"
    if result.status in (Status.ITERATION_LIMIT, Status.BUDGET_EXHAUSTED, Status.TIME_LIMIT):
        return f"{GAVE_UP}{label}: {result.status}"
    if result.status != Status.OPTIMAL or result.forces is None:
        return f"{label}: status {result.status} ({result.message})"
    cone = "exact" if method_cls.cone is Cone.EXACT else "pyramid"
    trusted = checking.reference_answer(ref, copy, cone)
    answer = MethodResult(result.status, result.forces, result.iterations or 0, result.message)
    verdict = judge(copy, answer, cone, str(method_cls.objective), max(FEASIBILITY_TOLERANCE, rtol), {cone: trusted})
    if verdict.status != Status.OPTIMAL:
        return f"{label}: {verdict.status}: {verdict.message}"
    ours = objective_value(method_cls.objective, result.forces, f.problem)
    best = objective_value(method_cls.objective, ref.forces, f.problem)
    if method_cls.objective in (Objective.L2, Objective.MARGIN_L2):
        if abs(ours - best) > rtol * max(best, 1e-12):
            return f"{label}: ||f|| = {ours:.10g}, reference {best:.10g} (rtol {rtol:g})"
    elif ours > best * (1 + rtol) + rtol:  # an LP objective: no worse than the L2 optimum's
        return f"{label}: {method_cls.objective} = {ours:.10g} above the L2 optimum's {best:.10g}"
    return ""


def _checks(method_cls: type[Method], options: dict[str, Any], rtol: float) -> Iterator[tuple[str, Callable[[], str]]]:
    instances: list[Method] = []

    def method() -> Method:  # made on first use: listing the checks runs nothing of the method's
        if not instances:
            instances.append(method_cls())
        return instances[0]

    faces_grid = (4, 8, 12)
    pyramids = ("outer",) if method_cls.cone is Cone.EXACT else ("outer", "inner")

    def agrees() -> str:
        """Every answer must agree; honest give-ups (an exponential method's budget at large m)
        are allowed on at most half of the cases."""
        problems = [build_formulation(p, m, pyr) for p in battery_grasps() for m in faces_grid for pyr in pyramids]
        messages = [msg for f in problems if (msg := agreement(method_cls, method(), options, f, rtol))]
        failures = [msg for msg in messages if not msg.startswith(GAVE_UP)]
        gave_up = len(messages) - len(failures)
        if gave_up * 2 > len(problems):
            failures.append(f"gave up on {gave_up} of {len(problems)} cases")
        return "; ".join(failures[:3]) + (f" (+{len(failures) - 3} more)" if len(failures) > 3 else "")

    def infeasible() -> str:
        for m in faces_grid:
            result = solve_checked(method(), build_formulation(cannot_hold_grasp(), m), options)
            if result.status not in NO_ANSWER_STATUSES:
                return f"m={m}: status {result.status} on a grasp that cannot hold its wrench ({result.message})"
        return ""

    def rank_deficient() -> str:
        f = build_formulation(pinch_grasp(), 8)
        return agreement(method_cls, method(), options, f, rtol) if f.rank == 5 else "pinch grasp is not rank 5"

    def warm() -> str:
        if not method_cls.supports_warm_start:
            return ""
        f = build_formulation(paper_example(2), 8)
        cold = solve_checked(method(), f, options)
        if cold.status != Status.OPTIMAL or cold.forces is None:
            return f"cold solve: {cold.status}"
        again = solve_checked(method(), f, options, cold.warm_state)
        larger = build_formulation(paper_example(2).with_wrench(f.wrench * 1.05), 8)
        nearby = solve_checked(method(), larger, options, cold.warm_state)
        for label, result, scale in (("same problem", again, 1.0), ("5% larger wrench", nearby, 1.05)):
            if result.status != Status.OPTIMAL or result.forces is None:
                return f"warm start on the {label}: {result.status} ({result.message})"
            expected = objective_value(method_cls.objective, cold.forces) * scale
            got = objective_value(method_cls.objective, result.forces)
            if abs(got - expected) > rtol * expected:
                return f"warm start on the {label}: {got:.10g}, expected {expected:.10g}"
        return ""

    def no_mutation() -> str:
        f = build_formulation(battery_grasps()[2], 8)
        inputs = checking.input_fingerprint(f, options)
        kept = copy.deepcopy(options)
        solve_checked(method(), f, options)
        changed = checking.changed_inputs(inputs, f, options)
        if options != kept and "options" not in changed:
            changed.append("options")
        if changed:
            checking.forget_shared_data()
        return f"changed: {', '.join(changed)}" if changed else ""

    def deterministic() -> str:
        f = build_formulation(battery_grasps()[1], 8)
        first = solve_checked(method(), f, options)
        second = solve_checked(method(), f, options)
        if first.status != second.status or first.iterations != second.iterations:
            return f"statuses {first.status}/{second.status}, iterations {first.iterations}/{second.iterations}"
        if first.forces is not None and not np.allclose(first.forces, second.forces, rtol=0.0, atol=1e-12):
            return "two cold solves returned different forces"
        return ""

    def contact_models() -> str:
        supported = [p for p in contact_model_grasps() if p.features <= method_cls.supports]
        cases = [build_formulation(p, m, pyr) for p in supported for m in (4, 8) for pyr in pyramids]
        failures = [msg for f in cases if (msg := agreement(method_cls, method(), options, f, rtol))]
        return "; ".join(failures[:3]) + (f" (+{len(failures) - 3} more)" if len(failures) > 3 else "")

    where = "exact cone" if method_cls.cone is Cone.EXACT else "m = 4, 8, 12, " + "/".join(pyramids) + " pyramid"
    accepted = ", ".join(NO_ANSWER_STATUSES)
    yield f"optimal answers match the references (3 grasps, {where}; give-ups on at most half)", agrees
    yield f"no optimal claim where no force holds the wrench (accepted: {accepted})", infeasible
    yield "optimal answer matches the references on a rank-deficient G (two-finger pinch)", rank_deficient
    warm_title = "a warm start reaches the cold optimum (same problem, 5% larger wrench)"
    yield warm_title + ("" if method_cls.supports_warm_start else " (n/a)"), warm
    yield "leaves its inputs (arrays, options) unchanged", no_mutation
    yield "two cold solves return the same status, iterations and forces", deterministic
    models = ", ".join(sorted(method_cls.supports)) or "none declared"
    yield f"optimal answers match the references on the contact models it supports ({models})" + (
        "" if method_cls.supports else " (n/a)"), contact_models  # fmt: skip


def _run_check(fn: Callable[[], str]) -> str:
    try:
        return fn()
    except BrokenResult as err:
        return str(err)
    except Exception as err:  # a failing method is a failed check, not a crash of the battery
        return f"raised {type(err).__name__}: {checking.clean_text(str(err), 300)}"


def run_battery(method_cls: type[Method], options: dict[str, Any], rtol: float | None = None) -> list[CheckResult]:
    """The battery in this process (for tests and trusted methods; the command isolates it)."""
    rtol = default_rtol(options) if rtol is None else rtol
    method_cls().prepare(options)
    checks = _checks(method_cls, options, rtol)
    return [CheckResult(check, not (detail := _run_check(fn)), detail) for check, fn in checks]


_prepared_here: set[str] = set()


def check_task(task: CheckTask, beat: Callable[[], None] | None = None) -> dict[str, Any]:
    """What a worker process runs for ``graspbench check-method``: one check of the battery."""
    method_cls = get_method(task.method)
    options = method_cls.resolve_options(json.loads(task.options))
    if task.options not in _prepared_here:
        method_cls().prepare(options)
        _prepared_here.add(task.options)
    _RUN.update(time_limit=task.time_limit, beat=beat)
    try:
        name, fn = list(_checks(method_cls, options, task.rtol))[task.index]
        detail = _run_check(fn)
    finally:
        _RUN.update(time_limit=None, beat=None)
    return asdict(CheckResult(name, detail == "", detail))


def run_battery_isolated(
    method_cls: type[Method], options: dict[str, Any], rtol: float | None, time_limit: float
) -> list[CheckResult]:
    """The battery with each check in a worker process (the sweep's machinery): a method that
    dies or hangs fails that check, with the reason, and the others still run."""
    from .sweep import options_json
    from .worker import LocalPool, isolated_worker_config

    rtol = default_rtol(options) if rtol is None else rtol
    names = [name for name, _ in _checks(method_cls, options, rtol)]
    pool = LocalPool(1, isolated_worker_config(), start_method="fork")
    results = []
    try:
        for index, name in enumerate(names):
            task = CheckTask(
                key=f"check-{index}",
                method=method_cls.name,
                options=options_json(options),
                rtol=rtol,
                index=index,
                time_limit=time_limit,
                repeats=1,
                kill_grace_s=KILL_GRACE_S,
            )
            answer = pool.run_one(task)
            if "fault" in answer:
                status, message = answer["fault"]
                what = "the method's process died" if status == Status.CRASHED else status
                results.append(CheckResult(name, False, f"{what}: {message}"))
            else:
                results.append(CheckResult(**answer["check"]))
    finally:
        pool.close()
    return results
