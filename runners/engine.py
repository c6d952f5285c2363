"""The sweep engine: a :class:`SweepRequest` in, a :class:`SweepOutcome` out. ``graspbench run``
(``runners.commands.run``) and the library's ``run_sweep`` (``runners.api``) both call
:func:`run_sweep`; this module imports no command.

The run happens in two phases over the same workers: the references of every problem (cached in
the store), then the cells. Each finished task is committed on its own; Ctrl-C (or SIGTERM) stops
the workers and leaves the store consistent for a resume.
"""

from __future__ import annotations

import datetime as dt
import os
import platform
import shutil
import signal
import sqlite3
import sys
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from graspbench.problems import build_formulation, problem_to_dict
from graspbench.problems.contract import Status
from graspbench.problems.families import FamilyError
from graspbench.problems.model import one_line
from graspbench.problems.paper import paper_example

from . import store as store_mod
from .cells import fault_rows
from .checking import storable_rows
from .environment import blas_info, calibration_summary, cpu_model, cpu_state, git_commit, now, versions
from .progress import Progress
from .store import RunLock, Store, StoreError, read_manifest, write_manifest
from .sweep import (
    DEFAULT_CONFIG,
    ConfigError,
    apply_overrides,
    cell_tasks,
    expand_cases,
    load_config,
    load_plugins,
    method_code,
    method_settings,
    reference_tasks,
    row_keys,
    select_methods,
    validate_config,
)
from .tasks import CellTask, RefsTask
from .timing import harness_overhead
from .worker import DaskUnavailable, LocalPool, plugin_free, result_rows, run_dask

EXIT_INTERRUPTED = 130
ENVIRONMENT_KEYS = ("versions", "cpu", "cores", "blas", "os", "python", "git_commit", "git_dirty")
EXIT_HARNESS_FAILED = 3  # the sweep ran, and no cell was measured: the harness failed every one


class SweepError(ValueError):
    """A sweep that cannot run as asked (configuration, store, folder): one line."""


@dataclass(frozen=True)
class SweepRequest:
    """What to run: a configuration (a path or a built-in name; None: the default, or on a resume
    the recorded one), ``overrides`` of its settings (the keys of :data:`OVERRIDE_KEYS`, values as
    the command line's flags give them: ``"4,8"``, ``3``, ``["set-a"]``), the run folder and how
    to treat what it holds."""

    config: str | None = None
    overrides: Mapping[str, Any] = field(default_factory=dict)
    out: str | os.PathLike[str] | None = None
    resume: bool = False
    overwrite: bool = False
    quiet: bool = False
    dask: str | None = None

    @property
    def jobs(self) -> int | None:
        """The worker count asked for explicitly (None: the configuration's)."""
        return self.overrides.get("jobs")


@dataclass(frozen=True)
class SweepOutcome:
    """What a sweep did: its folder, whether it was interrupted, its cells and stored rows."""

    out_dir: Path
    interrupted: bool
    cells_total: int
    cells_done: int
    rows: int
    harness_failed: bool = False  # every cell to run failed for the harness's own reason

    @property
    def exit_status(self) -> int:
        if self.interrupted:
            return EXIT_INTERRUPTED
        return EXIT_HARNESS_FAILED if self.harness_failed else 0


OVERRIDE_KEYS = (
    "methods", "families", "faces", "pyramids", "n", "mu", "problems_per_cell", "seed", "accuracy", "repeats",
    "time_limit", "jobs", "sets", "set_cases",
)  # fmt: skip


def effective_configuration(request: SweepRequest, config: Mapping[str, Any]) -> str:
    """One line: the base configuration, the flags that override it, and the settings that decide
    what every timing means (so no run inherits them silently)."""
    base = request.config or ("the stored run's" if request.resume else DEFAULT_CONFIG)
    given = {key: request.overrides.get(key) for key in OVERRIDE_KEYS}
    flags = [f"--{key.replace('_', '-')} {value}" for key, value in given.items() if value]
    timing = ", ".join(f"{key} {config[key]}" for key in ("accuracy", "repeats", "max_timing_s", "time_limit"))
    return f"graspbench: configuration {base}{'; overridden by ' + ', '.join(flags) if flags else ''}; {timing}"


def default_out() -> Path:
    return Path("results") / "runs" / dt.datetime.now().strftime("run-%Y%m%d-%H%M%S")


def resolve_config(request: SweepRequest, recorded: Mapping[str, Any] | None) -> dict[str, Any]:
    """The effective configuration. A resume continues exactly the recorded sweep: flags and
    --config may repeat its settings, and any that would change rows is refused."""
    overrides = {key: request.overrides.get(key) for key in OVERRIDE_KEYS}
    # --set runs those sets (in full) and --families those families: each alone unless both are given.
    if overrides.get("sets"):
        if overrides.get("families") is None:
            overrides["families"] = []
        if overrides.get("set_cases") is None:
            overrides["set_cases"] = 0
    elif overrides.get("families") is not None:
        overrides["sets"] = []
    if not request.resume:
        return apply_overrides(load_config(request.config), overrides)
    if recorded is None:
        raise ConfigError("--resume: the store records no sweep configuration; start a new run with another --out")
    try:
        stored = validate_config(recorded)
    except ConfigError as err:
        raise ConfigError(f"--resume: the recorded configuration is unusable: {err}") from None
    config = apply_overrides(load_config(request.config) if request.config else stored, overrides)
    changed = [key for key in row_keys(config) if config[key] != stored[key]]
    if changed:
        key = changed[0]
        raise ConfigError(
            f"--resume: {key} = {config[key]!r} differs from the recorded {stored[key]!r}"
            + (f" (and {len(changed) - 1} more)" if len(changed) > 1 else "")
            + "; resume with the recorded settings or use a new --out"
        )
    return config


def _count(number: int, noun: str) -> str:
    return f"{number} {noun}{'' if number == 1 else 's'}"


def _with_refs(tasks: list[CellTask], store: Store) -> Iterator[CellTask]:
    refs = store.refs()
    for task in tasks:
        yield task.with_refs(refs)


def _preflight(request: SweepRequest) -> None:
    """A new run's configuration, method selection and options, checked before anything is
    created on disk: bad input leaves no run folder behind."""
    config = resolve_config(request, None)
    load_plugins(config["plugins"], probe=True)
    methods, _ = select_methods(config["methods"])
    if not methods:
        raise ConfigError("no available method selected")
    for name in methods:
        method_settings(name, config)
    if request.jobs is not None:
        _checked_jobs(config["jobs"], request.dask, explicit=True)


def run_sweep(request: SweepRequest) -> SweepOutcome:
    """Run the sweep ``request`` asks for into its run folder; bad input (a configuration, a
    store, a folder) raises :class:`SweepError` with one line, and leaves no folder it created."""
    out_dir = Path(request.out) if request.out else default_out()
    created: list[Path] = []
    try:
        check_out_dir(out_dir, request.resume)
        if request.overwrite:  # before the lock file is made: a folder not a run's is left as it was
            store_mod.check_overwrite(out_dir)
        if not request.resume:
            _preflight(request)
        missing = out_dir
        while not missing.exists():
            created.append(missing)
            missing = missing.parent
        return _run(request, out_dir)
    except (ConfigError, StoreError, FamilyError, DaskUnavailable, OSError) as err:
        _remove_unfinished(out_dir, created)
        if isinstance(err, OSError):
            raise SweepError(f"--out {out_dir}: {err.strerror or err}") from None
        raise SweepError(str(err)) from None
    except sqlite3.Error as err:
        _remove_unfinished(out_dir, created)
        raise SweepError(f"{out_dir / store_mod.DB_NAME}: {err}") from None


def check_out_dir(out_dir: Path, resume: bool) -> None:
    """A run folder must be a folder (or not exist yet) under a writable folder: a file, a path
    under a file, a device or a read-only place is refused before anything is created."""
    if out_dir.exists() and not out_dir.is_dir():
        raise StoreError(f"--out {out_dir}: exists and is not a folder")
    if resume and not (out_dir / store_mod.DB_NAME).is_file():
        raise StoreError(f"--resume: {out_dir} holds no run to resume ({store_mod.DB_NAME} missing)")
    existing = out_dir
    while not existing.exists():
        if existing.parent == existing:
            break
        existing = existing.parent
    if not existing.is_dir():
        raise StoreError(f"--out {out_dir}: {existing} is not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise StoreError(f"--out {out_dir}: {existing} is not writable")


def _remove_unfinished(out_dir: Path, created: list[Path]) -> None:
    """A run that failed before storing any cell leaves no folder behind that it created."""
    if not created:
        return
    try:
        with sqlite3.connect(f"{(out_dir / store_mod.DB_NAME).resolve().as_uri()}?mode=ro", uri=True) as db:
            if db.execute("SELECT COUNT(*) FROM tasks_done").fetchone()[0]:
                return
    except sqlite3.Error:
        pass
    shutil.rmtree(created[-1], ignore_errors=True)


def _run(request: SweepRequest, out_dir: Path) -> SweepOutcome:
    lock = RunLock(out_dir).acquire()
    store: Store | None = None
    try:
        if request.overwrite:
            for name in (
                store_mod.DB_NAME,
                f"{store_mod.DB_NAME}-wal",
                f"{store_mod.DB_NAME}-shm",
                store_mod.MANIFEST_NAME,
            ):
                (out_dir / name).unlink(missing_ok=True)
        store = Store(out_dir)
        try:
            stored = read_manifest(out_dir)
        except StoreError:
            if not request.resume:
                raise
            stored = {}
        if request.resume and not stored:
            # The store's own copy: what a resume continues; manifest.json is rewritten from it.
            kept = store.get_meta("manifest")
            stored = kept if isinstance(kept, dict) else {}
        done = store.done_tasks()
        recorded = store.recorded_config()
        if (done or stored or recorded) and not request.resume:
            raise StoreError(f"{out_dir} already holds a run: --resume to continue it, --overwrite to start again")
        config = resolve_config(request, recorded)
        if request.jobs is None and request.resume and recorded is not None:
            config["jobs"] = int(recorded.get("jobs", config["jobs"]))
        config["jobs"] = _checked_jobs(config["jobs"], request.dask, explicit=request.jobs is not None)
        if recorded is None:
            store.set_meta(store_mod.CONFIG_META, config)
        load_plugins(config["plugins"], probe=True)
        methods, notes = select_methods(config["methods"])
        for note in notes:
            print(f"graspbench: note: {note}", file=sys.stderr)
        if not methods:
            raise ConfigError("no available method selected")
        code = _checked_code(store, methods, request.resume)
        cases = expand_cases(config)
        store.add_problems(
            (pid, p.name, case.family, _dumps(problem_to_dict(p)))
            for case in cases
            for pid, p in zip(case.ids, case.problems, strict=True)
        )
        tasks = cell_tasks(config, cases, methods)
        todo = [t for t in tasks if t.key not in done]
        ref_todo = reference_tasks(config, cases, set(store.refs()))
        jobs = int(config["jobs"])
        manifest = _manifest(config, methods, notes, jobs, request.dask, stored)
        manifest["cells_total"] = len(tasks)
        manifest["method_code"] = code
        write_manifest(out_dir, manifest)
        store.set_meta("manifest", manifest)
        if not request.quiet:
            print(effective_configuration(request, config), file=sys.stderr)
            print(
                f"graspbench: {len(tasks)} cells ({len(tasks) - len(todo)} done before), {len(cases)} cases, "
                f"{_count(sum(len(method_settings(name, config)) for name in methods), 'method setting')} of "
                f"{_count(len(methods), 'method')}, {jobs if not request.dask else 'dask'} workers -> {out_dir}",
                file=sys.stderr,
            )
        calibrations: dict[str, dict[str, Any]] = {}
        harness_faults: list[str] = []
        interrupted = _execute(request, config, store, todo, ref_todo, jobs, calibrations, harness_faults)
        manifest["finished"] = None if interrupted else now()
        manifest["cpu_state_end"] = cpu_state()
        manifest["calibration"] = calibration_summary(calibrations)
        manifest["interrupted"] = interrupted
        manifest["cells_done"] = len(store.done_tasks() & {t.key for t in tasks})
        if not interrupted and "paper" in config["families"]:
            from .reproduction import reproduce

            manifest["paper"] = reproduce()
        write_manifest(out_dir, manifest)
        store.set_meta("manifest", manifest)
        if interrupted:
            print(
                f"graspbench: interrupted; {manifest['cells_done']}/{len(tasks)} cells are stored. "
                f"Continue with: graspbench run --out {out_dir} --resume",
                file=sys.stderr,
            )
        harness_failed = not interrupted and bool(todo) and len(harness_faults) >= len(todo)
        if harness_failed:  # nothing measured: the harness, not the methods
            print(f"graspbench: every cell failed for the harness's own reason (first: {harness_faults[0]}); "
                  f"fix it and continue with: graspbench run --out {out_dir} --resume", file=sys.stderr)
        outcome = SweepOutcome(
            out_dir, interrupted, len(tasks), manifest["cells_done"], store.count_results(), harness_failed
        )
        if not interrupted and not harness_failed and not request.quiet:
            print(f"graspbench: done, {outcome.rows} rows in {out_dir / store_mod.DB_NAME}", file=sys.stderr)
        return outcome
    finally:
        if store is not None:
            store.close()
        lock.release()


def _harness_fault(result: Any) -> bool:
    """A fault of the machinery or of the harness itself, not of the method."""
    if not isinstance(result, Mapping) or "fault" not in result:
        return False
    message = str(result["fault"][1]) if isinstance(result["fault"], tuple | list) else ""
    return bool(result.get("retry")) or message.startswith(("harness:", "dask:"))


def _checked_code(store: Store, methods: list[str], resume: bool) -> dict[str, str]:
    """Each method's code identity, recorded in the store; a resume whose methods' code changed
    since the run started would store two versions under one name, and is refused."""
    code = method_code(methods)
    recorded = store.get_meta("method_code")
    recorded = recorded if isinstance(recorded, dict) else {}
    changed = [name for name in methods if resume and name in recorded and recorded[name] != code[name]]
    if changed:
        raise ConfigError(
            f"--resume: the code of method {changed[0]!r} changed since the run started; a resume would mix "
            "two versions of it under one name: start a new run with another --out"
        )
    store.set_meta("method_code", {**recorded, **code})
    return code


def available_cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _checked_jobs(jobs: int, dask: str | None, explicit: bool) -> int:
    """Local workers beyond the cores only compete for them (and each holds a solver's memory):
    refused when asked for, capped when a recorded run or a config file asks."""
    cores = available_cores()
    if dask or jobs <= cores:
        return jobs
    if explicit:
        raise ConfigError(f"--jobs {jobs}: more than the {cores} cores available (use --dask for more workers)")
    print(f"graspbench: note: jobs = {jobs} capped at the {cores} cores available", file=sys.stderr)
    return cores


def _dumps(document: Mapping[str, Any]) -> str:
    import json

    return json.dumps(document, sort_keys=True)


def _manifest(
    config: Mapping[str, Any],
    methods: list[str],
    notes: list[str],
    jobs: int,
    dask: str | None,
    stored: Mapping[str, Any],
) -> dict[str, Any]:
    git = git_commit()
    overhead = harness_overhead(build_formulation(paper_example(1), 8, "outer"))
    manifest = {
        "config": dict(config),
        "methods": methods,
        "notes": notes,
        "versions": versions(),
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "cores_available": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "blas": blas_info(),
        "blas_threads": config["blas_threads"],
        "os": platform.platform(),
        "python": sys.version.split()[0],
        "git_commit": git["commit"],
        "git_dirty": git["dirty"],
        "started": stored.get("started") or now(),
        "finished": None,
        "jobs": 1 if dask else jobs,
        "dask": dask,
        "parallel_timing": bool(dask) or jobs > 1,
        "harness_overhead_s": overhead,
        "cpu_state_start": cpu_state(),
        "timing_protocol": (
            "setup apart; 1 warm-up; R repeats, each timing build (or update), solve and output apart, "
            "perf_counter_ns, gc off, 1 BLAS thread; min/median/p90"
        ),
        "paper": None,
    }
    if stored.get("started"):
        manifest["resumed"] = [*stored.get("resumed", []), now()]
        # The run's environment stays the one it started in; each resume's is kept beside it.
        kept = {key: stored[key] for key in ENVIRONMENT_KEYS if key in stored}
        here = {key: manifest[key] for key in ENVIRONMENT_KEYS}
        manifest["resumed_environments"] = [*stored.get("resumed_environments", []), {"at": now(), **here}]
        manifest.update(kept)
    return manifest


def _execute(
    request: SweepRequest,
    config: Mapping[str, Any],
    store: Store,
    todo: list[CellTask],
    ref_todo: list[RefsTask],
    jobs: int,
    calibrations: dict[str, dict[str, Any]],
    harness_faults: list[str],
) -> bool:
    """Run references then cells; returns True when interrupted (Ctrl-C or SIGTERM). Each
    worker's latest calibration lands in ``calibrations``, each cell's fault of the harness (not
    of its method) in ``harness_faults``."""
    worker_config = {
        "plugins": config["plugins"],
        "memory_limit_mb": config["memory_limit_mb"],
        "blas_threads": config["blas_threads"],
        "calibrate": True,
        "stdout_to_devnull": True,  # solvers must print nothing; some C code does (OSQP's polishing note)
    }
    worker_jobs = 1 if request.dask else jobs
    ref_progress = Progress("references", len(ref_todo), request.quiet or not ref_todo)
    cell_progress = Progress("cells", len(todo), request.quiet)
    judges: list[LocalPool] = []  # the parent's plugin-free worker that judges plugins' raw answers

    def judge_pool() -> LocalPool:
        if not judges:
            judges.append(LocalPool(1, plugin_free(worker_config)))
        return judges[0]

    def on_ref(task: RefsTask, result: dict[str, Any]) -> None:
        _keep_calibration(calibrations, result)
        normalized = result_rows(task, result)
        if normalized.get("refs"):
            store.add_refs(normalized["refs"])
        ref_progress.update([Status.ERROR] if "fault" in normalized else [])

    def on_cell(task: CellTask, result: dict[str, Any]) -> None:
        _keep_calibration(calibrations, result)
        if task.raw and isinstance(result, Mapping) and "fault" not in result:
            # A plugin's worker sends answers, never rows: rows are made by the plugin-free judge.
            result = _judged(task, result, judge_pool())
        # Nothing a worker sends is trusted: rows that cannot be stored, or that are not this
        # task's, become the cell's error rows, so neither this sweep nor a resume can stop at the cell.
        try:
            rows = storable_rows(result_rows(task, result)["rows"], store_mod.RESULT_COLUMNS + store_mod.EXTRA_COLUMNS)
            foreign = _foreign(task, rows)
            if foreign:
                rows = fault_rows(task, Status.ERROR, f"the worker sent rows that are not this cell's ({foreign})")
            for row in rows:
                row["worker_jobs"] = worker_jobs
            # A fault of the machinery (and a cell judged without its lost references) heals on --resume.
            retry = isinstance(result, Mapping) and bool(result.get("retry"))
            if _harness_fault(result):
                harness_faults.append(one_line(str(result["fault"][1]))[:200])
            store.commit_task(task.key, rows, done=not retry and task.refs_complete)
        except (TypeError, ValueError, KeyError, OverflowError, sqlite3.InterfaceError) as err:
            rows = fault_rows(task, Status.ERROR, f"the cell's result could not be stored ({type(err).__name__})")
            for row in rows:
                row["worker_jobs"] = worker_jobs
            store.commit_task(task.key, rows)
        cell_progress.update([row["status"] for row in rows])

    previous = signal.getsignal(signal.SIGTERM)

    def on_term(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    in_main = _is_main_thread()
    if in_main:
        signal.signal(signal.SIGTERM, on_term)
    pool: LocalPool | None = None
    try:
        if request.dask:
            run_dask(request.dask, ref_todo, worker_config, on_ref)
            ref_progress.show(final=True)
            run_dask(request.dask, list(_with_refs(todo, store)), worker_config, on_cell)
        else:
            # References and built-in methods in workers that never import plugin code; plugins'
            # cells in workers of their own, their answers judged by the plugin-free judge.
            pool = LocalPool(jobs, plugin_free(worker_config))
            pool.run(ref_todo, on_ref)
            ref_progress.show(final=True)
            pool.run(_with_refs([t for t in todo if not t.raw], store), on_cell)
            pool.close()
            plugin_cells = [t for t in todo if t.raw]
            if plugin_cells:
                pool = LocalPool(jobs, worker_config)
                pool.run(_with_refs(plugin_cells, store), on_cell)
                pool.close()
            pool = None
        cell_progress.show(final=True)
        return False
    except KeyboardInterrupt:
        if not request.quiet:
            sys.stderr.write("\n")
        return True
    finally:
        if pool is not None:
            pool.terminate()
        for judging in judges:
            judging.close()
        if in_main:
            signal.signal(signal.SIGTERM, previous)


def _judged(task: CellTask, result: Mapping[str, Any], judging: LocalPool) -> dict[str, Any]:
    """A plugin cell's raw answers judged by the plugin-free worker ``judging``: its rows, or a fault."""
    from graspbench.methods import all_methods

    from .cells import method_meta
    from .tasks import JudgeTask

    if "raw" not in result and "rows" in result:
        return {"fault": (Status.ERROR, "the plugin's worker sent rows, not answers: refused (rows are the judge's)")}
    sent = result.get("raw")
    if not isinstance(sent, list) or not all(isinstance(step, Mapping) for step in sent):
        return {"fault": (Status.ERROR, "the plugin's worker sent no readable answers")}
    meta = method_meta(all_methods().get(task.method))
    judge_task = JudgeTask(key=task.key, time_limit=task.time_limit, cell=task, meta=meta, steps_raw=tuple(sent))
    answer = judging.run_one(judge_task)
    if "fault" in answer:
        status, message = answer["fault"]
        return {"fault": (status, f"judge: {message}"), "retry": True}  # the judge's fault: run it again
    return {"rows": answer.get("rows", [])}


def _foreign(task: CellTask, rows: list[dict[str, Any]]) -> str:
    """What makes ``rows`` not the task's own (another method, options, setting or problem), or ''."""
    ids = set(task.ids)
    for row in rows:
        if row.get("task_key") != task.key or row.get("method") != task.method or row.get("options") != task.options:
            return f"method {str(row.get('method'))[:60]!r}"
        if row.get("problem_id") not in ids or row.get("faces") != task.faces or row.get("pyramid") != task.pyramid:
            return f"problem {str(row.get('problem_id'))[:60]!r}"
    return ""


def _keep_calibration(calibrations: dict[str, dict[str, Any]], result: Mapping[str, Any]) -> None:
    calibration = result.get("calibration") if isinstance(result, Mapping) else None
    if isinstance(calibration, Mapping) and "worker" in calibration:
        calibrations[str(calibration["worker"])] = {k: v for k, v in calibration.items() if k != "worker"}


def _is_main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


__all__ = ["OVERRIDE_KEYS", "SweepError", "SweepOutcome", "SweepRequest", "resolve_config", "run_sweep"]
