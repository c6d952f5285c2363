"""Misbehaving methods for the runner's fault-isolation tests (never registered outside tests).

Each solves nothing useful; the runner must record each failure and finish the sweep.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from graspbench.methods import Cone, Method, MethodResult, Status
from graspbench.problems import Formulation


class _Faulty(Method):
    family = "test-faulty"
    cone = Cone.PYRAMID
    options: Mapping[str, Any] = {}


class Raises(_Faulty):
    name = "test-raise"
    description = "raises an exception"

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        raise RuntimeError("deliberate failure")


class Segfaults(_Faulty):
    name = "test-segfault"
    description = "kills its process with SIGSEGV"

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        os.kill(os.getpid(), signal.SIGSEGV)
        return MethodResult.failure(Status.ERROR, "unreachable")


class Hangs(_Faulty):
    name = "test-hang"
    description = "sleeps forever in Python (interruptible)"

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        time.sleep(3600)
        return MethodResult.failure(Status.ERROR, "unreachable")


class HangsInC(_Faulty):
    name = "test-hang-c"
    description = "hangs where no Python signal handler runs (only a kill stops it)"

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        # Like a C loop holding the GIL: blocked signals reach no handler, so only the parent's kill works.
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
        while True:
            time.sleep(3600)


class Hogs(_Faulty):
    name = "test-hog"
    description = "allocates far more memory than any worker limit"

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        block = np.ones(2**34)  # 128 GiB
        return MethodResult.failure(Status.ERROR, f"unreachable {block.size}")


class Liar(_Faulty):
    name = "test-liar"
    description = "claims optimal for the unconstrained least-norm forces f_p"

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        return MethodResult(Status.OPTIMAL, np.array(formulation.particular), 1, "trust me")


# The seconds test-slow sleeps a solve.
SLOW_ENV = "GRASPBENCH_TEST_SLOW_S"
# A file whose lines are problem-name prefixes: test-slow waits on a problem of such a name for as
# long as the line is there (an event, so that a test can interrupt a sweep mid-way whatever the load).
GATE_ENV = "GRASPBENCH_TEST_GATE"


def _held(name: str) -> bool:
    gate = os.environ.get(GATE_ENV)
    try:
        prefixes = [line for line in Path(gate).read_text().splitlines() if line] if gate else []
    except OSError:
        return False
    return any(name.startswith(prefix) for prefix in prefixes)


class Slow(_Faulty):
    name = "test-slow"
    description = "the pyramid reference after a short sleep (for interrupting runs mid-sweep)"
    supports_warm_start = True

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        from graspbench.methods import get_method

        time.sleep(float(os.environ.get(SLOW_ENV, "0.03")))
        while _held(formulation.problem.name):
            time.sleep(0.02)
        cls = get_method("qp-clarabel")
        return cls().solve(formulation, cls.resolve_options())
