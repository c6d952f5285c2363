"""How a worker process is started, told apart from its method's faults, and ended (for
``worker.LocalPool``).

- ``SubprocessContext``: multiprocessing's ``Pipe``/``Process`` API over ``subprocess``. A daemonic
  process (a Dask worker under a nanny, as ``dask worker ADDR`` and ``LocalCluster`` start them) may
  not have multiprocessing children; it may start a subprocess.
- Every worker leads a process group of its own (``own_group``); ``kill_group`` ends the group, so
  a child a method forked cannot outlive its worker (and hold ``graspbench ... | cat`` open).
- ``death_fault``: a worker killed from outside (SIGKILL, SIGTERM, SIGHUP) is a fault of the
  machinery, marked ``retry``: ``--resume`` runs its cell again. A stopped worker (``is_stopped``)
  past its deadline likewise.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import signal
import socket
import subprocess
import sys
from multiprocessing.connection import Connection
from typing import Any

from graspbench.problems.contract import Status

MACHINERY_SIGNALS = (signal.SIGKILL, signal.SIGTERM, signal.SIGHUP)
RETRIED = "; a fault of the machinery: --resume runs the cell again"


def signal_name(code: int | None) -> str:
    if code is None:
        return "unknown"
    if code < 0:
        try:
            return signal.Signals(-code).name
        except ValueError:
            return f"signal {-code}"
    return f"exit status {code}"


def death_fault(code: int | None) -> dict[str, Any]:
    """The fault of a worker that ended with ``code`` (multiprocessing's exit code) mid-task."""
    how = signal_name(code)
    if code is not None and code < 0 and -code in MACHINERY_SIGNALS:
        return {"fault": (Status.CRASHED, f"the worker was killed ({how}){RETRIED}"), "retry": True}
    return {"fault": (Status.CRASHED, f"the worker died ({how})")}


def is_stopped(pid: int | None) -> bool:
    """The process is stopped (SIGSTOP, or traced) rather than running (Linux's /proc)."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as handle:
            return handle.read().rsplit(")", 1)[1].split()[0] in ("T", "t")
    except (OSError, IndexError):
        return False


def own_group() -> None:
    """Make the calling worker the leader of a new session and process group (already one where
    it was started so)."""
    with contextlib.suppress(OSError):
        os.setsid()


def kill_group(pid: int | None) -> None:
    """SIGKILL the process group a worker leads: what its method forked dies with it. Never the
    caller's own group (a worker that has not made its group yet has none to kill)."""
    if pid is None or pid <= 0 or pid == os.getpgrp():
        return
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pid, signal.SIGKILL)


# --- worker processes as subprocesses --------------------------------------------------------------


class SubprocessContext:
    """The part of a multiprocessing context ``LocalPool`` uses, with workers started as
    ``python -c`` subprocesses talking over a socket pair (multiprocessing's own Connection)."""

    def Pipe(self) -> tuple[Connection, Connection]:
        ours, theirs = socket.socketpair()
        return Connection(ours.detach()), Connection(theirs.detach())

    def Process(self, target: Any, args: tuple[Any, ...], daemon: bool = True) -> SubprocessWorker:
        return SubprocessWorker(target, args)


_CHILD = "from graspbench.runners.processes import child_main; child_main()"


class SubprocessWorker:
    """A worker subprocess with the ``multiprocessing.Process`` surface ``LocalPool`` reads."""

    def __init__(self, target: Any, args: tuple[Any, ...]) -> None:
        self.target = f"{target.__module__}:{target.__qualname__}"
        self.conn, self.config = args
        self.popen: subprocess.Popen[bytes] | None = None
        self.sentinel = -1

    def start(self) -> None:
        fd = self.conn.fileno()
        config = json.dumps(dict(self.config), default=str)
        # The sentinel is readable once the process has ended: a pidfd (Linux), else the read end
        # of a pipe whose only write end the child holds (EOF when it and what it forked are gone;
        # LocalPool also polls is_alive, so a grandchild holding it open delays nothing for long).
        pidfd = getattr(os, "pidfd_open", None)
        read_end, write_end = (-1, -1) if pidfd else os.pipe()
        passed = (fd,) if pidfd else (fd, write_end)
        try:
            self.popen = subprocess.Popen(
                [sys.executable, "-c", _CHILD, self.target, str(fd), config],
                pass_fds=passed, stdin=subprocess.DEVNULL, start_new_session=True,
            )  # fmt: skip
        finally:
            if write_end >= 0:
                os.close(write_end)
        self.sentinel = pidfd(self.popen.pid) if pidfd else read_end

    @property
    def pid(self) -> int | None:
        return self.popen.pid if self.popen else None

    @property
    def exitcode(self) -> int | None:
        return self.popen.poll() if self.popen else None

    def is_alive(self) -> bool:
        return self.popen is not None and self.popen.poll() is None

    def kill(self) -> None:
        if self.popen is not None:
            with contextlib.suppress(ProcessLookupError):
                self.popen.kill()

    def join(self, timeout: float | None = None) -> None:
        if self.popen is None:
            return
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.popen.wait(timeout)
        if self.popen.returncode is not None and self.sentinel >= 0:
            os.close(self.sentinel)
            self.sentinel = -1


def child_main() -> None:
    """The subprocess's side: the target (``module:function``) run on the inherited connection."""
    target, fd, config = sys.argv[1], int(sys.argv[2]), json.loads(sys.argv[3])
    module, name = target.split(":")
    function = getattr(importlib.import_module(module), name)
    function(Connection(fd), config)
