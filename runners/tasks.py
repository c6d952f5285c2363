"""What a worker process runs: one typed, immutable record per task, pickled to local workers
and to Dask alike.

- ``CellTask``: a method on one case (a problem, or a trajectory's steps) at one (faces, pyramid)
  of a sweep (``sweep.cell_tasks``), with the references it is judged against (``with_refs``);
- ``RefsTask``: a problem's reference optima (``sweep.reference_tasks``);
- ``JudgeTask``: a plugin cell's raw answers, judged where no plugin code was imported;
- ``SolveTask``: one file of ``graspbench solve``; ``CheckTask``: one check of ``check-method``.

Every task has a ``key`` and the fields its worker's deadline is counted from (``time_limit``,
``repeats``, ``kill_grace_s``, ``prepare_timeout_s``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

GRACE_S = 10.0  # a worker past every solve's limit plus this is killed (hangs in C code)
PREPARE_TIMEOUT_S = 120.0  # before a task's first heartbeat: imports, prepare (e.g. a JIT compile)


@dataclass(frozen=True, kw_only=True, eq=False)
class Task:
    """The fields every task has (``kind`` names its type for messages and dispatch)."""

    kind: ClassVar[str] = ""
    key: str
    time_limit: float  # seconds per solve
    repeats: int = 0  # solves per step beyond the first (the worker's deadline counts them)
    kill_grace_s: float = GRACE_S
    prepare_timeout_s: float = PREPARE_TIMEOUT_S

    @property
    def steps(self) -> int:
        """Steps whose heartbeats renew the deadline (a trajectory has one per problem)."""
        return 1


@dataclass(frozen=True, kw_only=True, eq=False)
class CellTask(Task):
    """One cell of a sweep: a method setting on a case at one (faces, pyramid)."""

    kind: ClassVar[str] = "cell"
    case: str
    family: str
    n: int
    mu: float
    trajectory: bool
    problems: tuple[Mapping[str, Any], ...]  # each step's problem document
    ids: tuple[str, ...]  # each step's problem id
    method: str
    options: str  # the resolved options, canonical JSON
    faces: int
    pyramid: str
    warm: bool  # each step warm-started from the previous one
    update: bool  # along a trajectory of one grasp the method may update its last build in place
    accuracy: str
    max_timing_s: float
    # The stored references of its problems ("pid|faces|pyramid" and "pid|0|exact"), added just
    # before it is sent (``with_refs``): reference tasks run first.
    refs: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    # A plugin's cell: its worker (which imported the plugin) returns the raw answers only, and a
    # worker that never imported plugin code judges them (``JudgeTask``).
    raw: bool = False

    @property
    def steps(self) -> int:
        return len(self.ids)

    @property
    def refs_complete(self) -> bool:
        """Every reference the cell is judged against is there (a references task lost to a fault
        leaves its problems' cells unverified: they are run again on --resume)."""
        return all(
            key in self.refs for pid in self.ids for key in (f"{pid}|{self.faces}|{self.pyramid}", f"{pid}|0|exact")
        )

    def with_refs(self, refs: Mapping[str, Mapping[str, Any]]) -> CellTask:
        """This task with the references of its problems taken from ``refs`` (the store's)."""
        wanted = {}
        for pid in self.ids:
            for key in (f"{pid}|{self.faces}|{self.pyramid}", f"{pid}|0|exact"):
                if key in refs:
                    wanted[key] = refs[key]
        return dataclasses.replace(self, refs=wanted)


@dataclass(frozen=True, kw_only=True, eq=False)
class JudgeTask(Task):
    """A plugin cell's raw answers (``cells.wire_result`` per step, from the plugin's worker), judged
    in a worker that never imported plugin code; ``meta`` is the method's declared family, cone
    and objective, read in the parent (the judging worker does not know the plugin's class)."""

    kind: ClassVar[str] = "judge"
    cell: CellTask
    meta: Mapping[str, Any]
    steps_raw: tuple[Mapping[str, Any], ...]


@dataclass(frozen=True, kw_only=True, eq=False)
class RefsTask(Task):
    """A problem's references: the exact cone (when ``exact``) and the pyramid QP at each ``grid`` point."""

    kind: ClassVar[str] = "refs"
    problem: Mapping[str, Any]  # the problem document
    id: str
    grid: tuple[tuple[int, str], ...]  # (faces, pyramid) points still missing
    exact: bool


@dataclass(frozen=True, kw_only=True, eq=False)
class SolveTask(Task):
    """One problem file of ``graspbench solve``."""

    kind: ClassVar[str] = "solve"
    problem: Mapping[str, Any]
    method: str
    options: str
    faces: int
    pyramid: str
    accuracy: str = "mid"  # the preset the record is judged at


@dataclass(frozen=True, kw_only=True, eq=False)
class CheckTask(Task):
    """One check (by its index in the battery) of ``graspbench check-method``."""

    kind: ClassVar[str] = "check"
    method: str
    options: str
    rtol: float
    index: int
