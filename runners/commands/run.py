"""``graspbench run``: a sweep into a run store; ``graspbench export``: the store as one table.

    graspbench run [--config FILE] [--methods A,B|GLOB] [--families F,G] [--faces 4,8,16]
                   [--pyramids outer,inner] [--n 3,4,6] [--mu 0.3,0.6] [--problems-per-cell K]
                   [--seed S] [--accuracy low|mid|high] [--repeats R] [--time-limit SECONDS]
                   [--jobs N] [--dask ADDRESS] [--out DIR] [--resume] [--overwrite] [--quiet]
    graspbench export RUN --format csv|parquet [--out FILE]

The run happens in two phases over the same workers: the references of every problem (cached in
the store), then the cells. Each finished task is committed on its own; Ctrl-C (or SIGTERM) stops
the workers and leaves the store consistent for ``--resume``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib.metadata
import os
import platform
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, TextIO

from graspbench.methods import all_methods
from graspbench.problems import build_formulation, problem_to_dict
from graspbench.problems.contract import Status
from graspbench.problems.families import FamilyError
from graspbench.problems.model import one_line
from graspbench.problems.paper import paper_example

from .. import store as store_mod
from ..cells import fault_rows
from ..checking import storable_rows
from ..errors import UsageError
from ..store import RunLock, Store, StoreError, read_manifest, write_manifest
from ..sweep import (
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
from ..tasks import CellTask, RefsTask
from ..timing import CALIBRATION_DRIFT_LIMIT, CALIBRATION_SOLVE, harness_overhead
from ..worker import DaskUnavailable, LocalPool, result_rows, run_dask

EXIT_INTERRUPTED = 130
ENVIRONMENT_KEYS = ("versions", "cpu", "cores", "blas", "os", "python", "git_commit", "git_dirty")
EXIT_HARNESS_FAILED = 3  # the sweep ran, and no cell was measured: the harness failed every one
FAILURE_STATUSES = (Status.ERROR, Status.CRASHED, Status.TIME_LIMIT, Status.INACCURATE)
VERSIONED = (
    "graspbench", "numpy", "scipy", "clarabel", "osqp", "proxsuite", "piqp", "daqp", "quadprog", "highspy",
    "scs", "cvxpy", "numba", "pandas", "threadpoolctl", "dask", "distributed", "pyarrow",
)  # fmt: skip


def add_parser(sub: Any) -> None:
    p = sub.add_parser("run", help="run a benchmark sweep into a run store")
    p.add_argument("--config", help="sweep file (a path or a name in runners/configs/; default quick.toml)")
    p.add_argument("--methods", help="comma-separated method names, globs or method families")
    p.add_argument("--families", help="comma-separated problem families (see 'graspbench list families')")
    p.add_argument(
        "--set",
        action="append",
        dest="sets",
        metavar="DIR|NAME",
        help="run a problem set (a folder with manifest.json, or a committed set's name; repeatable); "
        "every case of each; without --families only the sets run (and --families without --set runs no set)",
    )
    p.add_argument("--set-cases", type=int, dest="set_cases", help="cases taken from each set (0: all)")
    p.add_argument("--faces", help="comma-separated face counts m")
    p.add_argument("--pyramids", help="outer, inner or both (comma-separated)")
    p.add_argument("--n", help="comma-separated contact counts")
    p.add_argument("--mu", help="comma-separated friction coefficients")
    p.add_argument("--problems-per-cell", type=int, dest="problems_per_cell", help="problems per grid point")
    p.add_argument("--seed", type=int, help="generation seed")
    p.add_argument("--accuracy", choices=["low", "mid", "high"], help="the accuracy preset")
    p.add_argument("--repeats", type=int, help="timed repeats per cell (after one warm-up)")
    p.add_argument("--time-limit", type=float, dest="time_limit", help="seconds per solve")
    p.add_argument("--jobs", type=int, help="local worker processes")
    p.add_argument("--dask", metavar="ADDRESS", help="run the cells on an existing Dask scheduler")
    p.add_argument("--out", help="run folder (default results/runs/run-<date>-<time>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out, skipping finished cells")
    p.add_argument("--overwrite", action="store_true", help="discard what --out holds and start again")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=run)

    e = sub.add_parser("export", help="export a run's results as one table (one row per cell)")
    e.add_argument("run_dir", metavar="RUN", help="the run folder")
    e.add_argument("--format", choices=["csv", "parquet"], default="csv", help="csv (default) or parquet")
    e.add_argument("--out", help="output file (default RUN/results.<format>)")
    e.set_defaults(handler=run_export)


def _usage(message: str) -> Exception:

    return UsageError(message)


# --- environment facts for the manifest ------------------------------------------------------------


def versions() -> dict[str, str]:
    names = set(VERSIONED)
    mapping = importlib.metadata.packages_distributions()
    for cls in all_methods().values():
        for module in cls.requires:
            names.update(mapping.get(module.split(".")[0], []))
    out = {}
    for name in sorted(names):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return out


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def cpu_state() -> dict[str, Any]:
    """What the OS exposes of the CPU's state now: the frequency governor, the current frequency of
    each core (cpufreq, else /proc/cpuinfo) and the thermal throttle counters; None where absent."""
    base = Path("/sys/devices/system/cpu")

    def read(path: Path) -> str | None:
        try:
            return path.read_text().strip()
        except OSError:
            return None

    cores = sorted(base.glob("cpu[0-9]*"), key=lambda p: int(p.name[3:])) if base.is_dir() else []
    frequencies = [read(core / "cpufreq" / "scaling_cur_freq") for core in cores]
    mhz = [int(f) / 1000 for f in frequencies if f and f.isdigit()]
    if not mhz:
        cpuinfo = read(Path("/proc/cpuinfo")) or ""
        mhz = [float(line.split(":")[1]) for line in cpuinfo.splitlines() if line.startswith("cpu MHz")]
    throttles = [read(core / "thermal_throttle" / "core_throttle_count") for core in cores]
    counts = [int(t) for t in throttles if t and t.isdigit()]
    return {
        "governor": read(base / "cpu0" / "cpufreq" / "scaling_governor"),
        "frequency_mhz": mhz or None,
        "throttle_count": sum(counts) if counts else None,
    }


def calibration_summary(calibrations: Mapping[str, Mapping[str, Any]]) -> dict[str, Any] | None:
    """Each worker's calibration solve at its start and after its last cells, the drift between
    them, and whether any moved by more than ``CALIBRATION_DRIFT_LIMIT`` (the run's timings are
    then suspect: the machine changed speed while it ran)."""
    if not calibrations:
        return None
    workers = []
    for worker, cal in sorted(calibrations.items()):
        drift = cal["last_s"] / cal["first_s"] - 1.0 if cal["first_s"] > 0 else None
        workers.append({"worker": worker, **cal, "drift": drift})
    drifts = [abs(w["drift"]) for w in workers if w["drift"] is not None]
    worst = max(drifts) if drifts else None
    return {
        "solve": CALIBRATION_SOLVE,
        "workers": workers,
        "max_abs_drift": worst,
        "limit": CALIBRATION_DRIFT_LIMIT,
        "flagged": worst is not None and worst > CALIBRATION_DRIFT_LIMIT,
    }


def git_commit() -> dict[str, Any]:
    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=root, capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    if commit.returncode != 0:
        return {"commit": None, "dirty": None}
    return {"commit": commit.stdout.strip(), "dirty": bool(dirty.stdout.strip())}


def blas_info() -> list[dict[str, Any]]:
    from threadpoolctl import threadpool_info

    return [{k: v for k, v in pool.items() if k != "filepath"} for pool in threadpool_info()]


def now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


# --- progress --------------------------------------------------------------------------------------


class Progress:
    """A one-line progress bar with ETA and failure counts on stderr (plain text lines when stderr
    is not a terminal: one every 10% or 10 seconds)."""

    def __init__(self, label: str, total: int, quiet: bool, stream: TextIO = sys.stderr) -> None:
        self.label, self.total, self.quiet, self.stream = label, total, quiet, stream
        self.done = 0
        self.failures: Counter[str] = Counter()
        self.start = time.monotonic()
        self.last_print = 0.0
        self.last_fraction = -1.0
        self.tty = hasattr(stream, "isatty") and stream.isatty()

    def update(self, statuses: list[str] | None = None) -> None:
        self.done += 1
        for status in statuses or []:
            if status in FAILURE_STATUSES:
                self.failures[status] += 1
        self.show()

    def line(self) -> str:
        elapsed = time.monotonic() - self.start
        frac = self.done / self.total if self.total else 1.0
        eta = elapsed / self.done * (self.total - self.done) if self.done else float("nan")
        width = 24
        bar = "#" * int(frac * width) + "." * (width - int(frac * width))
        fails = " ".join(f"{k} {self.failures[k]}" for k in FAILURE_STATUSES if self.failures[k]) or "none"
        eta_text = "?" if eta != eta else f"{int(eta) // 60}m{int(eta) % 60:02d}s"
        return (
            f"{self.label} [{bar}] {self.done}/{self.total} {frac:4.0%}  "
            f"elapsed {int(elapsed) // 60}m{int(elapsed) % 60:02d}s  ETA {eta_text}  failures: {fails}"
        )

    def show(self, final: bool = False) -> None:
        if self.quiet:
            return
        t = time.monotonic()
        frac = self.done / self.total if self.total else 1.0
        if self.tty:
            if final or t - self.last_print > 0.2:
                self.stream.write("\r" + self.line() + ("\n" if final else ""))
                self.stream.flush()
                self.last_print = t
        elif final or frac - self.last_fraction >= 0.1 or t - self.last_print > 10.0:
            self.stream.write(self.line() + "\n")
            self.stream.flush()
            self.last_print, self.last_fraction = t, frac


# --- the run ---------------------------------------------------------------------------------------

OVERRIDE_KEYS = (
    "methods", "families", "faces", "pyramids", "n", "mu", "problems_per_cell", "seed", "accuracy", "repeats",
    "time_limit", "jobs", "sets", "set_cases",
)  # fmt: skip


def effective_configuration(args: argparse.Namespace, config: Mapping[str, Any]) -> str:
    """One line: the base configuration, the flags that override it, and the settings that decide
    what every timing means (so no run inherits them silently)."""
    base = args.config or ("the stored run's" if args.resume else DEFAULT_CONFIG)
    flags = [f"--{key.replace('_', '-')} {getattr(args, key)}" for key in OVERRIDE_KEYS if getattr(args, key, None)]
    timing = ", ".join(f"{key} {config[key]}" for key in ("accuracy", "repeats", "max_timing_s", "time_limit"))
    return f"graspbench: configuration {base}{'; overridden by ' + ', '.join(flags) if flags else ''}; {timing}"


def _default_out() -> Path:
    return Path("results") / "runs" / dt.datetime.now().strftime("run-%Y%m%d-%H%M%S")


def _resolve_config(args: argparse.Namespace, recorded: Mapping[str, Any] | None) -> dict[str, Any]:
    """The effective configuration. A resume continues exactly the recorded sweep: flags and
    --config may repeat its settings, and any that would change rows is refused."""
    overrides = {key: getattr(args, key, None) for key in OVERRIDE_KEYS}
    # --set runs those sets (in full) and --families those families: each alone unless both are given.
    if overrides.get("sets"):
        if overrides.get("families") is None:
            overrides["families"] = []
        if overrides.get("set_cases") is None:
            overrides["set_cases"] = 0
    elif overrides.get("families") is not None:
        overrides["sets"] = []
    if not args.resume:
        return apply_overrides(load_config(args.config), overrides)
    if recorded is None:
        raise ConfigError("--resume: the store records no sweep configuration; start a new run with another --out")
    try:
        stored = validate_config(recorded)
    except ConfigError as err:
        raise ConfigError(f"--resume: the recorded configuration is unusable: {err}") from None
    config = apply_overrides(load_config(args.config) if args.config else stored, overrides)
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


def _preflight(args: argparse.Namespace) -> None:
    """A new run's configuration, method selection and options, checked before anything is
    created on disk: bad input leaves no run folder behind."""
    config = _resolve_config(args, None)
    load_plugins(config["plugins"], probe=True)
    methods, _ = select_methods(config["methods"])
    if not methods:
        raise ConfigError("no available method selected")
    for name in methods:
        method_settings(name, config)
    if args.jobs is not None:
        _checked_jobs(config["jobs"], args.dask, explicit=True)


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


def run(args: argparse.Namespace) -> int:
    out_dir = Path(args.out) if args.out else _default_out()
    created: list[Path] = []
    try:
        check_out_dir(out_dir, args.resume)
        if args.overwrite:  # before the lock file is made: a folder not a run's is left as it was
            store_mod.check_overwrite(out_dir)
        if not args.resume:
            _preflight(args)
        missing = out_dir
        while not missing.exists():
            created.append(missing)
            missing = missing.parent
        return _run(args, out_dir)
    except (ConfigError, StoreError, FamilyError, DaskUnavailable, OSError) as err:
        _remove_unfinished(out_dir, created)
        if isinstance(err, OSError):
            raise _usage(f"--out {out_dir}: {err.strerror or err}") from None
        raise _usage(str(err)) from None
    except sqlite3.Error as err:
        _remove_unfinished(out_dir, created)
        raise _usage(f"{out_dir / store_mod.DB_NAME}: {err}") from None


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


def _run(args: argparse.Namespace, out_dir: Path) -> int:
    lock = RunLock(out_dir).acquire()
    store: Store | None = None
    try:
        if args.overwrite:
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
            if not args.resume:
                raise
            stored = {}
        if args.resume and not stored:
            # The store's own copy: what a resume continues; manifest.json is rewritten from it.
            kept = store.get_meta("manifest")
            stored = kept if isinstance(kept, dict) else {}
        done = store.done_tasks()
        recorded = store.recorded_config()
        if (done or stored or recorded) and not args.resume:
            raise StoreError(f"{out_dir} already holds a run: --resume to continue it, --overwrite to start again")
        config = _resolve_config(args, recorded)
        if args.jobs is None and args.resume and recorded is not None:
            config["jobs"] = int(recorded.get("jobs", config["jobs"]))
        config["jobs"] = _checked_jobs(config["jobs"], args.dask, explicit=args.jobs is not None)
        if recorded is None:
            store.set_meta(store_mod.CONFIG_META, config)
        load_plugins(config["plugins"], probe=True)
        methods, notes = select_methods(config["methods"])
        for note in notes:
            print(f"graspbench: note: {note}", file=sys.stderr)
        if not methods:
            raise ConfigError("no available method selected")
        code = _checked_code(store, methods, args.resume)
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
        manifest = _manifest(config, methods, notes, jobs, args.dask, stored)
        manifest["cells_total"] = len(tasks)
        manifest["method_code"] = code
        write_manifest(out_dir, manifest)
        store.set_meta("manifest", manifest)
        if not args.quiet:
            print(effective_configuration(args, config), file=sys.stderr)
            print(
                f"graspbench: {len(tasks)} cells ({len(tasks) - len(todo)} done before), {len(cases)} cases, "
                f"{_count(sum(len(method_settings(name, config)) for name in methods), 'method setting')} of "
                f"{_count(len(methods), 'method')}, {jobs if not args.dask else 'dask'} workers -> {out_dir}",
                file=sys.stderr,
            )
        calibrations: dict[str, dict[str, Any]] = {}
        harness_faults: list[str] = []
        interrupted = _execute(args, config, store, todo, ref_todo, jobs, calibrations, harness_faults)
        manifest["finished"] = None if interrupted else now()
        manifest["cpu_state_end"] = cpu_state()
        manifest["calibration"] = calibration_summary(calibrations)
        manifest["interrupted"] = interrupted
        manifest["cells_done"] = len(store.done_tasks() & {t.key for t in tasks})
        if not interrupted and "paper" in config["families"]:
            from .reproduce import reproduce

            manifest["paper"] = reproduce()
        write_manifest(out_dir, manifest)
        store.set_meta("manifest", manifest)
        if interrupted:
            print(
                f"graspbench: interrupted; {manifest['cells_done']}/{len(tasks)} cells are stored. "
                f"Continue with: graspbench run --out {out_dir} --resume",
                file=sys.stderr,
            )
            return EXIT_INTERRUPTED
        if todo and len(harness_faults) >= len(todo):  # nothing measured: the harness, not the methods
            print(f"graspbench: every cell failed for the harness's own reason (first: {harness_faults[0]}); "
                  f"fix it and continue with: graspbench run --out {out_dir} --resume", file=sys.stderr)
            return EXIT_HARNESS_FAILED
        if not args.quiet:
            print(f"graspbench: done, {store.count_results()} rows in {out_dir / store_mod.DB_NAME}", file=sys.stderr)
        return 0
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
    args: argparse.Namespace,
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
    worker_jobs = 1 if args.dask else jobs
    ref_progress = Progress("references", len(ref_todo), args.quiet or not ref_todo)
    cell_progress = Progress("cells", len(todo), args.quiet)

    def on_ref(task: RefsTask, result: dict[str, Any]) -> None:
        _keep_calibration(calibrations, result)
        normalized = result_rows(task, result)
        if normalized.get("refs"):
            store.add_refs(normalized["refs"])
        ref_progress.update([Status.ERROR] if "fault" in normalized else [])

    def on_cell(task: CellTask, result: dict[str, Any]) -> None:
        _keep_calibration(calibrations, result)
        # Nothing a worker sends is trusted: rows that cannot be stored become the cell's error
        # rows, so neither this sweep nor a resume can stop at the cell.
        try:
            rows = storable_rows(result_rows(task, result)["rows"], store_mod.RESULT_COLUMNS + store_mod.EXTRA_COLUMNS)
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
        if args.dask:
            run_dask(args.dask, ref_todo, worker_config, on_ref)
            ref_progress.show(final=True)
            run_dask(args.dask, list(_with_refs(todo, store)), worker_config, on_cell)
        else:
            pool = LocalPool(jobs, worker_config)
            pool.run(ref_todo, on_ref)
            ref_progress.show(final=True)
            pool.run(_with_refs(todo, store), on_cell)
            pool.close()
            pool = None
        cell_progress.show(final=True)
        return False
    except KeyboardInterrupt:
        if not args.quiet:
            sys.stderr.write("\n")
        return True
    finally:
        if pool is not None:
            pool.terminate()
        if in_main:
            signal.signal(signal.SIGTERM, previous)


def _keep_calibration(calibrations: dict[str, dict[str, Any]], result: Mapping[str, Any]) -> None:
    calibration = result.get("calibration") if isinstance(result, Mapping) else None
    if isinstance(calibration, Mapping) and "worker" in calibration:
        calibrations[str(calibration["worker"])] = {k: v for k, v in calibration.items() if k != "worker"}


def _is_main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def run_export(args: argparse.Namespace) -> int:
    try:
        target = store_mod.export(args.run_dir, args.format, args.out)
    except (StoreError, OSError) as err:
        raise _usage(str(err)) from None
    print(target)
    return 0


__all__ = ["add_parser", "run", "run_export"]
