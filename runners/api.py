"""The library entry point: what a controller or a notebook calls instead of the command line.

- ``solve(problem, method=..., faces=..., pyramid=..., **options) -> Result``: one solve, scored and
  judged by the runner's own check (the same code as ``graspbench solve`` and the sweeps);
- ``load_problem(path)``: a problem file;
- ``list_methods()``: every registered method with its capabilities and options;
- ``run_sweep(config=..., out=..., **settings) -> pandas.DataFrame``: a sweep, its rows as a table.

Unlike ``graspbench solve``, ``solve`` runs the method in the calling process (no worker, no time
limit): it is meant for code that calls it in a loop. Bad input raises ``ValueError`` (a
``ProblemError`` or ``OptionError``) or ``KeyError`` (an unknown method) with a one-line message.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from graspbench.methods import UnknownMethodError, get_method
from graspbench.problems import GraspProblem, build_formulation, check_faces, check_pyramid, problem_from_dict
from graspbench.problems import load_problem as _load_problem_file
from graspbench.problems.contract import ACCURACY, Status

DEFAULT_METHOD = "dual-active-set"


@dataclass(frozen=True)
class Result:
    """One solve, as the runner judged it (scipy.optimize style: a status, a message, the answer)."""

    status: str  # after the runner's independent check (``optimal``, ``inaccurate``, ``unverified``, ...)
    claimed_status: str  # what the method said
    message: str
    # n x 3, [fn, ft1, ft2] per contact in its contact frame; n x 4 ([fn, ft1, ft2, tn]) when every
    # contact is a soft finger; a list of per-contact arrays (3 or 4 entries) for a mixed grasp
    forces: np.ndarray | list[np.ndarray] | None
    objective: float | None  # ||f||
    iterations: int | None
    metrics: dict[str, Any]  # equilibrium_residual, cone_violation, pyramid_violation, pyramid_gap, cone_gap
    solve_time_s: float  # the method's whole call (build, solve and output), in this process
    method: str
    faces: int
    pyramid: str

    @property
    def success(self) -> bool:
        return self.status == Status.OPTIMAL


def load_problem(path: str | os.PathLike[str]) -> GraspProblem:
    """A problem file (JSON, see the README's "Problem files"); bad files raise a one-line ``ProblemError``."""
    return _load_problem_file(str(path))


def _as_problem(problem: GraspProblem | Mapping[str, Any] | str | os.PathLike[str]) -> GraspProblem:
    if isinstance(problem, GraspProblem):
        return problem
    if isinstance(problem, Mapping):
        return problem_from_dict(dict(problem))
    if isinstance(problem, str | os.PathLike):
        return load_problem(problem)
    raise TypeError(f"a problem is a GraspProblem, a problem document (dict) or a file path, not {type(problem)}")


def solve(
    problem: GraspProblem | Mapping[str, Any] | str | os.PathLike[str],
    method: str = DEFAULT_METHOD,
    faces: int = 12,
    pyramid: str = "outer",
    verify: bool = True,
    accuracy: str | None = None,
    **options: Any,
) -> Result:
    """Solve one grasp problem with one method; ``options`` are the method's.

    The forces are scored by the runner and judged by its independent check at the ``accuracy``
    preset (low, mid or high; default mid), which is also the method's own accuracy where it has
    that option; a method's other options (an ``eps``) never loosen the check. With ``verify`` the
    references (``qp-clarabel``, ``socp-clarabel``) are solved and certified too, so an ``||f||``
    answer is checked against them and the gaps are filled in; without them an answer is
    ``optimal`` only where it certifies itself (its multipliers, or the runner's dual bound).

    Costs: this is the judged, convenient call, not a control loop's. Each call checks the problem,
    builds the shared setup (the null space and the formulation), prepares the method and scores
    and judges the answer: milliseconds of wall time a call with ``verify=False`` (a 4-contact
    grasp, m = 8, the median of 300 calls, two runs on a shared 2-core machine: dual-active-set
    1.9-2.6 ms, dual-exact-newton 3.8-7.2 ms, qp-daqp 1.7-1.9 ms) and 10-20 ms with ``verify=True``
    (the references' solves and their certification); the first call in a process takes about a
    second (imports and numba's cache; several seconds when that cache is cold).
    ``Result.solve_time_s`` is the method's whole call on the built formulation only (its build,
    solve and result: 50-280 us there), not the wall
    time of this function and not the solve phase the report and the bench quote. A controller
    that solves every cycle uses ``graspbench.RealtimeSolver`` instead: made once per grasp size,
    one compiled call from (G, w, mu) to the forces in microseconds."""
    from graspbench.methods.base import unsupported_features

    from . import checking
    from .solving import judging_accuracy, result_record, run_method, unsupported_message

    grasp = _as_problem(problem)
    cls = get_method(method)
    if not cls.available():
        raise UnknownMethodError(f"method {method!r} needs {', '.join(cls.requires)}, not installed")
    if accuracy is not None:
        if accuracy not in ACCURACY:
            raise ValueError(f"accuracy must be one of {', '.join(ACCURACY)}, got {accuracy!r}")
        if "accuracy" in cls.options:
            options = {"accuracy": accuracy, **options}
    resolved = cls.resolve_options(options)
    faces, pyramid = check_faces(faces), str(check_pyramid(pyramid))
    missing = unsupported_features(cls, grasp)
    if missing:  # never solved: the method cannot express the problem's contact model
        message = unsupported_message(cls.name, missing)
        return Result(str(Status.UNSUPPORTED), str(Status.UNSUPPORTED), message, None, None, None, {}, 0.0,
                      cls.name, faces, pyramid)  # fmt: skip
    copy = checking.ProblemCopy.of(grasp, faces, pyramid)  # before the method sees anything
    formulation = build_formulation(grasp, faces, pyramid)
    if copy.differences(formulation):  # shared data an earlier method wrote into: rebuilt
        checking.forget_shared_data()
        formulation = build_formulation(grasp, faces, pyramid)
    inputs = checking.input_fingerprint(formulation, resolved)
    instance = cls()
    instance.prepare(resolved)
    result, seconds = run_method(instance, formulation, resolved)
    changed = checking.changed_inputs(inputs, formulation, resolved)
    if changed:  # never left for the next solve in this process to find
        checking.forget_shared_data()
    record = result_record(
        grasp, formulation, cls.name, result, seconds, with_gaps=verify, copy=copy, changed=changed,
        tol=checking.tolerance(judging_accuracy(options, accuracy)),
    )
    forces: Any = None
    if record["forces"] is not None:
        sizes = {len(f) for f in record["forces"]}
        forces = np.asarray(record["forces"], dtype=float) if len(sizes) == 1 else [
            np.asarray(f, dtype=float) for f in record["forces"]]  # fmt: skip
    return Result(
        status=str(record["status"]),
        claimed_status=str(record["claimed_status"]),
        message=str(record["message"]),
        forces=forces,
        objective=record["objective"],
        iterations=record["iterations"],
        metrics=dict(record["metrics"] or {}),
        solve_time_s=float(seconds),
        method=cls.name,
        faces=faces,
        pyramid=pyramid,
    )


def list_methods() -> list[dict[str, Any]]:
    """Every registered method: name, cone, objective, family, availability, options, description."""
    from .catalog import method_rows

    return method_rows()


class MainGuardError(RuntimeError):
    """``run_sweep`` called where its spawned workers would run the calling script again."""


def _check_main_guard() -> None:
    """A sweep's workers are spawned: each imports the calling script again. Called at the top
    level of a script with no ``if __name__ == "__main__":`` guard, every worker would start a
    sweep of its own while bootstrapping and die, and the sweep would return rows of ``crashed``
    cells. Refuse that (in the script's process, and in a worker that re-ran it) with what to add."""
    import ast
    import inspect
    import multiprocessing

    advice = 'put the call under \'if __name__ == "__main__":\' (sweep workers are spawned and import the script)'
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        raise MainGuardError(f"run_sweep was called while a sweep worker was starting: {advice}")
    # The main script's top-level frame that led to this call (directly, or through its functions).
    frame = inspect.currentframe()
    while frame is not None and not (
        frame.f_code.co_name == "<module>" and frame.f_globals.get("__name__") == "__main__"
    ):
        frame = frame.f_back
    path = frame.f_globals.get("__file__") if frame is not None else None
    if frame is None or not path:
        return
    try:
        tree = ast.parse(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, SyntaxError, ValueError):
        return
    line = frame.f_lineno
    for node in ast.walk(tree):
        guarded = isinstance(node, ast.If) and _is_main_test(node.test)
        if guarded and node.body[0].lineno <= line <= (node.body[-1].end_lineno or node.body[-1].lineno):
            return
    raise MainGuardError(f"run_sweep is called at the top level of {path} (line {line}): {advice}")


def _is_main_test(test: Any) -> bool:
    """``__name__ == "__main__"`` (either way round, or as one term of an ``and``)."""
    import ast

    if isinstance(test, ast.BoolOp) and isinstance(test.op, ast.And):
        return any(_is_main_test(value) for value in test.values)

    if not (isinstance(test, ast.Compare) and len(test.ops) == 1 and isinstance(test.ops[0], ast.Eq)):
        return False
    sides = [test.left, test.comparators[0]]
    names = [s for s in sides if isinstance(s, ast.Name) and s.id == "__name__"]
    texts = [s for s in sides if isinstance(s, ast.Constant) and s.value == "__main__"]
    return len(names) == 1 and len(texts) == 1


# run_sweep's own keywords beside the configuration's settings (engine.OVERRIDE_KEYS)
_REQUEST_FLAGS = ("resume", "overwrite", "quiet", "dask")


def run_sweep(config: str | os.PathLike[str] = "quick", out: str | os.PathLike[str] | None = None, **settings: Any):
    """Run a sweep (a built-in configuration name or a TOML file) and return its rows as a pandas
    DataFrame; ``settings`` override the configuration like the command line's flags
    (``methods="qp-daqp,dual-active-set"`` or a list, ``families="sphere"``, ``faces=[4, 8]``,
    ``jobs=1``...), and ``overwrite=True``, ``resume=True``, ``quiet=False``, ``dask=ADDRESS`` say
    what the command's flags say. Without ``out`` the run goes to a temporary folder that is
    removed afterwards. A sweep that cannot run raises ``ValueError`` (``SweepError``) with its
    one-line reason; an interrupted one raises ``KeyboardInterrupt``."""
    from .engine import OVERRIDE_KEYS, SweepError, SweepRequest
    from .engine import run_sweep as run_engine
    from .store import load_results

    _check_main_guard()
    flags = {"quiet": True, **{key: settings.pop(key) for key in _REQUEST_FLAGS if key in settings}}
    unknown = sorted(set(settings) - set(OVERRIDE_KEYS))
    if unknown:
        known = ", ".join([*OVERRIDE_KEYS, *_REQUEST_FLAGS])
        raise SweepError(f"run_sweep got unknown settings {', '.join(unknown)} (known: {known})")
    # a list setting is a list or the flag's comma-separated text; any other is the flag's value
    listed = ("methods", "families", "pyramids", "sets", "faces", "n", "mu")
    overrides = {
        key: list(value) if isinstance(value, list | tuple) else str(value) if key in listed else value
        for key, value in settings.items()
    }
    with tempfile.TemporaryDirectory(prefix="graspbench-sweep-") as scratch:
        target = Path(out) if out is not None else Path(scratch) / "run"
        request = SweepRequest(config=str(config), overrides=overrides, out=target, **flags)
        outcome = run_engine(request)
        if outcome.interrupted:
            hint = f"run_sweep(out={str(target)!r}, resume=True)"
            raise KeyboardInterrupt(f"the sweep was interrupted; resume with {hint}")
        frame, _ = load_results(target)
    return frame
