"""Worker processes: each task runs in a separate process so a method's crash, hang or memory
blow-up costs one task, never the sweep.

- ``execute_task(task, beat)`` runs one task (references of a problem, or one cell: a method on a
  case at one (faces, pyramid)) and returns plain data; it is what local workers and Dask run.
- ``LocalPool`` keeps ``jobs`` spawned worker processes. A worker that dies is recorded ``crashed``
  (with its signal), one past its deadline is killed and recorded ``time_limit``; either is replaced.
  Workers ignore SIGINT (the parent handles Ctrl-C) and exit when the parent goes away.
- ``run_dask`` sends tasks to an existing Dask cluster; the client alone writes the store.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from graspbench.problems.contract import Status

from .instances import STATE
from .processes import RETRIED, SubprocessContext, death_fault, is_stopped, kill_group, own_group
from .tasks import PREPARE_TIMEOUT_S, CellTask, CheckTask, JudgeTask, RefsTask, SolveTask, Task

EXIT_AFTER_MEMORY_ERROR = 3
CALIBRATION_EVERY_S = 2.0  # a worker re-times its calibration solve after a task at most this often
BLAS_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")

CRASHED = Status.CRASHED  # kept for callers that import it from here

_state = STATE  # the process's state (runners.instances): tests reset it through this name


# --- inside a worker -------------------------------------------------------------------------------


def initialize(worker_config: Mapping[str, Any], own_process: bool = True) -> None:
    """Once per process: thread pools pinned, memory limited, plugins registered."""
    if _state["initialized"]:
        return
    if own_process:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        _die_with_parent(worker_config.get("parent_pid"))
        limit_mb = int(worker_config.get("memory_limit_mb", 0))
        if limit_mb > 0:
            import resource

            limit = limit_mb * 1024 * 1024
            _, hard = resource.getrlimit(resource.RLIMIT_AS)
            resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    if own_process:
        from threadpoolctl import threadpool_limits

        _state["limits"] = threadpool_limits(limits=int(worker_config.get("blas_threads", 1)))
    from graspbench.problems import build_formulation, warm_up
    from graspbench.problems.paper import paper_example

    from .sweep import load_plugins

    load_plugins(list(worker_config.get("plugins", [])))
    # Lazy first-use work of the shared setup (compiled kernels loading, for full setups and for
    # trajectory steps alike) is never timed.
    warm_up()
    for pyramid in ("outer", "inner"):
        build_formulation(paper_example(1), 4, pyramid)
    if worker_config.get("calibrate"):  # sweeps: their timings are compared across workers and time
        _start_calibration()
    _state["initialized"] = True


def _start_calibration() -> None:
    import socket

    from .timing import calibration_time

    seconds, at = calibration_time(), time.time()
    _state["calibration"] = {
        "worker": f"{socket.gethostname()}:{os.getpid()}",
        "first_s": seconds,
        "first_at": at,
        "last_s": seconds,
        "last_at": at,
    }


def _calibration() -> dict[str, Any] | None:
    """The worker's calibration record, re-timed when the last timing is older than
    ``CALIBRATION_EVERY_S`` (so the record's last time comes after the worker's last cells)."""
    from .timing import calibration_time

    record = _state.get("calibration")
    if record is None:
        return None
    if time.time() - record["last_at"] >= CALIBRATION_EVERY_S:
        record["last_s"], record["last_at"] = calibration_time(), time.time()
    return dict(record)


def _die_with_parent(parent_pid: int | None) -> None:
    """Linux: the kernel kills this worker when the parent dies (even by SIGKILL), so a worker stuck
    in a hang never outlives its run. Elsewhere the closed pipe ends idle workers."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)
    except (OSError, AttributeError):
        pass
    if parent_pid is not None and os.getppid() != parent_pid:  # it died before the request took effect
        os._exit(1)


def execute_task(task: Task, beat: Callable[[], None] | None = None) -> dict[str, Any]:
    from .cells import cell_raw, cell_rows, judge_raw, reference_rows

    if isinstance(task, RefsTask):
        out: dict[str, Any] = {"refs": reference_rows(task)}
    elif isinstance(task, SolveTask):  # graspbench solve, one file
        from .solving import solve_task

        return {"record": solve_task(task, beat)}
    elif isinstance(task, CheckTask):  # graspbench check-method, one check of the battery
        from .battery import check_task

        return {"check": check_task(task, beat)}
    elif isinstance(task, JudgeTask):  # a plugin cell's raw answers; this worker imported no plugin
        return {"rows": judge_raw(task, beat or (lambda: None))}
    elif isinstance(task, CellTask) and task.raw:  # a plugin's cell: judged elsewhere
        out = cell_raw(task, beat or (lambda: None))
    elif isinstance(task, CellTask):
        out = {"rows": cell_rows(task, beat or (lambda: None))}
    else:
        raise TypeError(f"not a task: {type(task).__name__}")
    calibration = _calibration()
    if calibration is not None:
        out["calibration"] = calibration
    return out


ISOLATED_MEMORY_LIMIT_MB = 4096  # a sweep's default memory_limit_mb: a runaway solve is an error, not an OOM


def isolated_worker_config() -> dict[str, Any]:
    """The worker settings of ``solve`` and ``check-method``: a forked worker (it knows every method
    the command does, plugins registered in-process included) whose standard output goes to
    standard error at the file-descriptor level, so a solver's own chatter never mixes with the
    command's output."""
    return {
        "plugins": [], "memory_limit_mb": ISOLATED_MEMORY_LIMIT_MB, "blas_threads": 1, "forked": True,
        "stdout_to_stderr": True,
    }  # fmt: skip


def worker_main(conn: Any, worker_config: Mapping[str, Any]) -> None:
    """A worker's loop: receive a task, send heartbeats and the result, until told to stop."""
    own_group()  # a group of its own: the pool's kill ends what its methods fork, too
    if worker_config.get("stdout_to_stderr"):
        sys.stdout.flush()
        os.dup2(2, 1)
    elif worker_config.get("stdout_to_devnull"):  # a sweep: a solver's chatter has no reader
        sys.stdout.flush()
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.close(devnull)
    if worker_config.get("forked"):
        _state["initialized"] = False  # a forked child sets up its own process (signals, limits)
        import faulthandler

        faulthandler.disable()  # a plugin's segfault is reported by the parent, not dumped here
    initialize(worker_config)
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):  # the parent is gone
            return
        if task is None:
            return
        key = task.key
        try:
            result = execute_task(task, lambda key=key: conn.send(("beat", key)))
        except MemoryError as err:
            fault = {"fault": (Status.ERROR, f"MemoryError: {err} (worker memory limit)"), "worker_exits": True}
            conn.send(("done", task.key, fault))
            os._exit(EXIT_AFTER_MEMORY_ERROR)
        except SystemExit as err:  # a method that calls sys.exit: its cell's error, not the worker's end
            result = {"fault": (Status.ERROR, f"the method raised SystemExit({err.code!r})")}
        except Exception as err:  # a harness bug in one task must not lose the others
            result = {"fault": (Status.ERROR, f"harness: {type(err).__name__}: {err}")}
        conn.send(("done", task.key, result))


# --- in the parent ---------------------------------------------------------------------------------


class _Worker:
    def __init__(self, context: Any, worker_config: Mapping[str, Any]) -> None:
        self.conn, child = context.Pipe()
        self.process = context.Process(target=worker_main, args=(child, dict(worker_config)), daemon=True)
        self.process.start()
        child.close()
        self.task: Task | None = None
        self.deadline = math.inf

    def assign(self, task: Task) -> None:
        self.task = task
        self.deadline = time.monotonic() + task.prepare_timeout_s
        self.conn.send(task)

    def kill(self) -> None:
        if self.process.is_alive():
            self.process.kill()
        kill_group(self.process.pid)  # and whatever its method forked
        self.process.join(5)
        self.conn.close()


def step_budget(task: Task) -> float:
    """Seconds one step of a task may take before its worker is killed: every solve at its limit,
    plus a grace for what is not a solve (a first import, scoring). The per-solve alarm is the
    usual stop; this kill is the backstop for hangs no signal handler can reach."""
    return task.time_limit * (task.repeats + 1) + max(task.kill_grace_s, task.time_limit)


ResultHandler = Callable[[Task, dict[str, Any]], None]


class LocalPool:
    """``jobs`` spawned worker processes; results are handed to ``on_result`` in the parent."""

    def __init__(self, jobs: int, worker_config: Mapping[str, Any], start_method: str = "spawn") -> None:
        # spawn for sweeps (a clean interpreter per worker); fork for solve and check-method, whose
        # worker must know the methods registered in the command's own process.
        # "subprocess" where multiprocessing children are not allowed (a daemonic Dask worker).
        subprocesses = start_method == "subprocess"
        self.context = SubprocessContext() if subprocesses else multiprocessing.get_context(start_method)
        self.worker_config = {**worker_config, "parent_pid": os.getpid()}
        self.jobs = jobs
        self.workers = [self._start() for _ in range(jobs)]

    def _start(self) -> _Worker:
        """A new worker, started with the BLAS/OpenMP thread variables set: children read them at
        import, before threadpoolctl could act (e.g. OpenBLAS buffers). The parent's stay as they were."""
        from graspbench.methods.registry import BUILTIN_ONLY_ENV

        saved = {key: os.environ.get(key) for key in (*BLAS_ENV, BUILTIN_ONLY_ENV)}
        for key in BLAS_ENV:
            os.environ[key] = str(self.worker_config.get("blas_threads", 1))
        if self.worker_config.get("builtin_only"):  # a judge's worker: no entry point is imported
            os.environ[BUILTIN_ONLY_ENV] = "1"
        try:
            return _Worker(self.context, self.worker_config)
        finally:
            for key, value in saved.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value

    def _replace(self, index: int) -> None:
        self.workers[index].kill()
        self.workers[index] = self._start()

    def run(self, tasks: Iterable[Task], on_result: ResultHandler) -> None:
        from multiprocessing.connection import wait

        pending = iter(tasks)
        exhausted = False
        while True:
            for index, worker in enumerate(self.workers):
                if worker.task is None and not exhausted:
                    if not worker.process.is_alive():
                        self._replace(index)
                        worker = self.workers[index]
                    task = next(pending, None)
                    if task is None:
                        exhausted = True
                    else:
                        worker.assign(task)
            busy = [w for w in self.workers if w.task is not None]
            if not busy and exhausted:
                return
            timeout = max(0.0, min(w.deadline for w in busy) - time.monotonic()) if busy else 0.1
            ready = wait([w.conn for w in busy] + [w.process.sentinel for w in busy], timeout=min(timeout, 1.0))
            for index, worker in enumerate(list(self.workers)):
                if worker.task is None:
                    continue
                if worker.conn in ready:
                    self._receive(index, worker, on_result)
                if worker.task is not None and (worker.process.sentinel in ready or not worker.process.is_alive()):
                    # Messages may still be buffered behind the death; drain them first.
                    while worker.task is not None and worker.conn.poll():
                        if not self._receive(index, worker, on_result):
                            break
                    if worker.task is not None:
                        task = worker.task
                        worker.process.join(1.0)
                        on_result(task, death_fault(worker.process.exitcode))
                    self._replace(index)
                elif worker.task is not None and time.monotonic() > worker.deadline:
                    task = worker.task
                    message = f"killed after exceeding the time limit ({task.time_limit:g} s per solve)"
                    fault: dict[str, Any] = {"fault": (Status.TIME_LIMIT, message)}
                    if is_stopped(worker.process.pid):  # SIGSTOP from outside: the machinery's fault
                        fault = {"fault": (Status.TIME_LIMIT, f"the worker was stopped; {message}{RETRIED}"),
                                 "retry": True}  # fmt: skip
                    on_result(task, fault)
                    self._replace(index)

    def run_one(self, task: Task) -> dict[str, Any]:
        """One task's answer (its result, or a ``fault`` when its worker died or was killed)."""
        answers: list[dict[str, Any]] = []
        self.run([task], lambda _task, result: answers.append(dict(result)))
        return answers[0] if answers else {"fault": (Status.CRASHED, "no answer from the worker")}

    def _receive(self, index: int, worker: _Worker, on_result: ResultHandler) -> bool:
        """Handle one message; False when the pipe is closed (the worker is gone)."""
        try:
            message = worker.conn.recv()
        except (EOFError, OSError):
            return False
        if message[0] == "beat":
            worker.deadline = time.monotonic() + step_budget(worker.task)
        elif message[0] == "done":
            task, worker.task, worker.deadline = worker.task, None, math.inf
            if isinstance(message[2], dict):  # only this parent says a fault was the machinery's
                message[2].pop("retry", None)
            on_result(task, message[2])
            if message[2].get("worker_exits"):  # it leaves after a MemoryError: never hand it more
                self._replace(index)
        return True

    def close(self) -> None:
        for worker in self.workers:
            try:
                if worker.task is None and worker.process.is_alive():
                    worker.conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        deadline = time.monotonic() + 2.0
        for worker in self.workers:
            worker.process.join(max(0.0, deadline - time.monotonic()))
            worker.kill()

    def terminate(self) -> None:
        for worker in self.workers:
            worker.kill()


def result_rows(task: Task, result: Mapping[str, Any]) -> dict[str, Any]:
    """A worker's answer normalized: a fault becomes fault rows (cells) or a fault marker (refs)."""
    if "fault" in result:
        status, message = result["fault"]
        if isinstance(task, CellTask):
            from .cells import fault_rows

            return {"rows": fault_rows(task, status, message)}
        return {"refs": [], "fault": (status, message)}
    return dict(result)


# --- Dask ------------------------------------------------------------------------------------------


_local = threading.local()  # per Dask worker thread: the local worker process its cells run in


def dask_execute(task: Task, worker_config: Mapping[str, Any]) -> dict[str, Any]:
    """What a Dask worker runs: the task in a local worker process of its own (``LocalPool``), so
    each cell's deadline, memory limit and crash isolation hold where the cell runs, as in a local
    sweep. A hanging method costs its own cell; the Dask worker thread is free at its deadline."""
    # References and built-in methods' cells run (and are judged) in a process that never imports
    # plugin code; a plugin's cell in one that does, returning its raw answers to the parent's judge.
    plugin = isinstance(task, CellTask) and task.raw
    name = "plugin_pool" if plugin else "pool"
    pool = getattr(_local, name, None)
    if pool is None:
        # A subprocess, not a multiprocessing child: Dask's process workers are daemonic.
        config = worker_config if plugin else plugin_free(worker_config)
        pool = LocalPool(1, config, start_method="subprocess")
        setattr(_local, name, pool)
        with _pools_lock:
            _pools.append(pool)
    return pool.run_one(task)


def plugin_free(worker_config: Mapping[str, Any]) -> dict[str, Any]:
    """``worker_config`` for a worker that imports no plugin (no ``plugins``, no entry points):
    it solves references, runs built-in methods and judges plugins' answers."""
    return {**worker_config, "plugins": [], "builtin_only": True}


_pools: list[LocalPool] = []
_pools_lock = threading.Lock()


def close_local_pools() -> None:
    """End the local worker processes of this Dask worker process (at the end of a run)."""
    with _pools_lock:
        pools, _pools[:] = list(_pools), []
    for pool in pools:
        pool.close()
    _local.__dict__.clear()


class DaskUnavailable(RuntimeError):
    """No Dask cluster to run on; one line."""


def _restart_worker_of(client: Any, future: Any) -> None:
    """A hung task holds its worker thread forever: restart that worker where a nanny can (process
    workers); an in-process worker cannot be restarted, so its slot stays lost."""
    try:
        holders = [addr for addr, keys in client.processing().items() if future.key in keys]
        if holders:
            client.restart_workers(holders, timeout=30)
    except Exception:
        pass


def run_dask(
    address: Any, tasks: list[Task], worker_config: Mapping[str, Any], on_result: ResultHandler
) -> None:
    """Run tasks on a Dask cluster (an address or a Client), streaming results back to ``on_result``.

    At most one task per worker thread is in flight, so a task's deadline can be counted from its
    submission; one past it is recorded ``time_limit`` and cancelled. A task whose worker died
    (segfault) comes back as ``KilledWorker`` and is recorded ``crashed``.
    """
    try:
        from distributed import Client, wait
    except ImportError:
        raise DaskUnavailable("--dask needs the distributed package (pip install 'graspbench[dask]')") from None
    try:
        client = address if isinstance(address, Client) else Client(address, timeout=30)
    except Exception as err:  # OSError, TimeoutError, or ValueError for an address that is none
        reason = " ".join(str(err).split()) or type(err).__name__
        raise DaskUnavailable(f"cannot reach the Dask scheduler at {address!r}: {reason}") from None
    try:
        slots = max(1, sum(client.nthreads().values()))
        queue = list(tasks)
        in_flight: dict[Any, tuple[Task, float, float]] = {}
        retried: set[str] = set()
        last_restart = -math.inf
        while queue or in_flight:
            while queue and len(in_flight) < slots:
                task = queue.pop(0)
                future = client.submit(dask_execute, task, dict(worker_config), pure=False)
                # The cell's own deadline is kept where it runs (dask_execute); this one is the
                # backstop for a Dask worker that is itself stuck.
                budget = 2 * (PREPARE_TIMEOUT_S + step_budget(task) * task.steps)
                in_flight[future] = (task, time.monotonic() + budget, time.monotonic())
            try:
                done, _ = wait(list(in_flight), timeout=0.5, return_when="FIRST_COMPLETED")
            except TimeoutError:  # distributed raises when nothing finished in time
                done = set()
            for future in done:
                task, _, submitted = in_flight.pop(future)
                try:
                    result = future.result()
                except Exception as err:
                    if submitted < last_restart and task.key not in retried:
                        retried.add(task.key)  # lost to a restart made for another cell: run it again
                        queue.append(task)
                        continue
                    name = type(err).__name__
                    status = Status.CRASHED if name == "KilledWorker" else Status.ERROR
                    # The cell's own faults come back as results: an exception here is Dask's (a lost worker).
                    result = {"fault": (status, f"dask: {name}: {str(err).split('. ')[0]}{RETRIED}"), "retry": True}
                on_result(task, result)
            now = time.monotonic()
            for future, (task, deadline, _) in list(in_flight.items()):
                if now > deadline:
                    in_flight.pop(future)
                    _restart_worker_of(client, future)
                    last_restart = time.monotonic()
                    future.cancel()
                    message = f"dask task ran past its deadline and was cancelled{RETRIED}"
                    on_result(task, {"fault": (Status.TIME_LIMIT, message), "retry": True})
        with contextlib.suppress(Exception):  # the local processes also end with their Dask worker
            client.run(close_local_pools)
    finally:
        if not isinstance(address, Client):
            client.close()
