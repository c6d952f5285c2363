"""What every layer agrees on: the statuses, the accuracy tolerances and the result row.

Declared once, here, because ``problems`` is the one package every other may import (methods,
the runner and the report alike; the report never imports ``methods`` or ``runners``). The rest
is derived from these declarations: the store's SQLite columns (``runners.store``), the report's
values for a column a table lacks (``report.tables``), the worker's row of a cell that measured
nothing (``runners.worker``) and the README's table of the columns (checked by a test).
Plain Python: no numpy, no pandas.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Literal


class Status(StrEnum):
    """Every status a row can hold. A method answers with one of the first eight
    (``METHOD_STATUSES``); the runner's check rejects a method that returns any of the others."""

    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    ITERATION_LIMIT = "iteration_limit"
    TIME_LIMIT = "time_limit"  # also the runner's, for a worker killed past its deadline
    BUDGET_EXHAUSTED = "budget_exhausted"
    NUMERICAL_ERROR = "numerical_error"
    # No balancing forces of norm below a radius (given in the message): what a dual ray shows up to
    # rounding. Not a proof of infeasibility: a feasible grasp at a tiny mu needs huge forces.
    FORCES_UNBOUNDED = "forces_unbounded"
    ERROR = "error"  # also the runner's, for a broken result or a harness fault
    # The runner's own.
    INACCURATE = "inaccurate"  # claimed optimal; the forces or the objective fail the independent check
    UNVERIFIED = "unverified"  # claimed optimal; feasible, but nothing certifies the objective
    REFUTED = "refuted"  # claimed infeasible (or no forces below a radius); a certified optimum exists
    CRASHED = "crashed"  # the worker process died (a signal, or no answer)
    UNAVAILABLE = "unavailable"  # a reference solver that is not installed
    # The method cannot express the problem's contact model (soft cones, bounds, torque rows; its
    # ``supports``): never solved, counted apart from failures.
    UNSUPPORTED = "unsupported"

    @property
    def runner_only(self) -> bool:
        """True for the statuses only the runner writes (never a method's answer)."""
        return self not in METHOD_STATUSES


METHOD_STATUSES = frozenset(
    {
        Status.OPTIMAL,
        Status.INFEASIBLE,
        Status.ITERATION_LIMIT,
        Status.TIME_LIMIT,
        Status.BUDGET_EXHAUSTED,
        Status.NUMERICAL_ERROR,
        Status.FORCES_UNBOUNDED,
        Status.ERROR,
    }
)
RUNNER_STATUSES = frozenset(s for s in Status if s not in METHOD_STATUSES)
# The claims of no forces: the right answer to an infeasible grasp (the runner refutes either where a
# certified optimum exists).
NO_FORCES = (Status.INFEASIBLE, Status.FORCES_UNBOUNDED)

# --- tolerances ------------------------------------------------------------------------------------

# The accuracy knob shared by every method: one tolerance per preset, mapped to each solver's own
# parameters by its adapter; the runner's check and the report's "equal error" use the same values.
ACCURACY: dict[str, float] = {"low": 1e-3, "mid": 1e-6, "high": 1e-9}
DEFAULT_ACCURACY = "mid"
# The runner's check accepts an answer within this multiple of the preset's tolerance.
CHECK_FACTOR = 10.0
# The references (clarabel at the "high" preset) are accurate to about 1e-8: the check never asks
# an objective to match them closer than this, and the report's bracket of reference optima is
# checked to ``BRACKET_TOLERANCE`` (relative).
REFERENCE_GAP_FLOOR = 1e-7
BRACKET_TOLERANCE = 1e-6

# --- the result row --------------------------------------------------------------------------------

ColumnKind = Literal["text", "integer", "real", "bool"]
# Who fills a column: the cell's identity and references (``worker.base_row``), what the solve
# measured (the worker; ``outcome_defaults`` where it measured nothing), or the sweep's parent.
ColumnSource = Literal["cell", "outcome", "sweep"]


@dataclass(frozen=True)
class Column:
    name: str
    kind: ColumnKind
    source: ColumnSource
    meaning: str
    # The value where nothing says otherwise: the worker's row of a cell that measured nothing, and
    # the report's reading of a table without the column (None: NULL; NaN or "" in the report).
    default: Any = None
    # Part of the tidy table the report reads (``export`` writes these first); False for the
    # store's bookkeeping columns.
    contract: bool = True
    # Never NULL in a stored row (identifying columns).
    required: bool = False


RESULT_ROW: tuple[Column, ...] = (
    Column("problem_id", "text", "cell",
           "stable id of the problem: a hash of its G, mu and w to 10 digits (equal across machines)", required=True),
    Column("problem", "text", "cell", "the problem's name"),
    Column("family", "text", "cell", "the problem family (or problem set) it came from"),
    Column("contact_model", "text", "cell",
           "point, or the problem's contact-model features joined by + (soft, normal_bounds, torque_limits)",
           default="point"),
    Column("point_optimum", "real", "cell",
           "a soft family's point-contact twin's exact optimum ||f|| (Clarabel at generation; null: none, infeasible)"),
    Column("point_feasible", "bool", "cell", "whether a soft family's point-contact twin holds its wrench"),
    Column("n", "integer", "cell", "number of contacts", required=True),
    Column("mu", "real", "cell",
           "the problem's smallest friction coefficient (the grid point's, for a generated family)"),
    Column("faces", "integer", "cell", "pyramid faces m (0 for a method m does not apply to: the exact cone)",
           required=True),
    Column("pyramid", "text", "cell", "outer or inner pyramid (exact for a method m does not apply to)",
           required=True),
    Column("method", "text", "cell", "the method's registered name", required=True),
    Column("method_family", "text", "cell", "the method's family (dual-first-order, active-set, qp, ...)"),
    Column("cone", "text", "cell", "the cone the method solves on: pyramid or exact", default="pyramid"),
    Column("objective_kind", "text", "cell", "what the method minimizes: l2, sum_normal or max_normal",
           default="l2"),
    Column("options", "text", "cell", "the method's resolved options (JSON)", default="{}", required=True),
    Column("accuracy", "text", "cell", "the sweep's accuracy preset (low, mid or high)", default=DEFAULT_ACCURACY),
    Column("status", "text", "outcome", "the status after the runner's independent check (the one judge)",
           default=Status.ERROR.value),
    Column("claimed_status", "text", "outcome", "the status the method returned"),
    Column("expected_status", "text", "cell", "feasible, infeasible (by label or by the references) or unknown",
           default="feasible"),
    Column("objective", "real", "outcome", "||f|| of the returned forces"),
    Column("equilibrium_residual", "real", "outcome",
           "||G f + w|| (moment rows over the lever arm) / S, S the answer's force scale"),
    Column("cone_violation", "real", "outcome", "largest distance of a contact force to its friction cone / S"),
    Column("pyramid_violation", "real", "outcome", "largest distance of a contact force to its pyramid / S"),
    Column("limit_violation", "real", "outcome",
           "largest excess of a normal-force bound or joint-torque row (over its row's norm) / S"),
    Column("pyramid_gap", "real", "outcome", "relative objective gap to the pyramid reference optimum"),
    Column("cone_gap", "real", "outcome", "relative objective gap to the exact-cone reference optimum"),
    Column("duality_gap", "real", "outcome", "relative duality gap of the method's face multipliers (l2, pyramid)"),
    Column("kkt_residual", "real", "outcome", "relative stationarity residual of those multipliers"),
    Column("reference_pyramid_objective", "real", "cell", "the pyramid QP's reference optimum ||f||"),
    Column("reference_exact_objective", "real", "cell", "the exact cone's reference optimum ||f||"),
    Column("iterations", "integer", "outcome", "the method's iteration count"),
    Column("setup_time_s", "real", "outcome",
           "graspbench's formulation setup (SVD of G, f_p, N, R, b), median of repeats like the phases'"),
    Column("build_time_min_s", "real", "outcome", "build phase, fastest repeat"),
    Column("build_time_median_s", "real", "outcome", "build phase, median repeat"),
    Column("build_time_p90_s", "real", "outcome", "build phase, 90th percentile"),
    Column("solve_time_min_s", "real", "outcome", "solve phase (the solver's own call), fastest repeat"),
    Column("solve_time_median_s", "real", "outcome", "solve phase, median repeat"),
    Column("solve_time_p90_s", "real", "outcome", "solve phase, 90th percentile"),
    Column("solve_time_half_a_s", "real", "outcome",
           "solve phase, median of the first half of the repeats (the verdict's stability)"),
    Column("solve_time_half_b_s", "real", "outcome", "solve phase, median of the second half of the repeats"),
    Column("output_time_median_s", "real", "outcome", "to_result phase (output to forces), median repeat"),
    Column("solver_time_s", "real", "outcome", "the solver's own reported time, median (where it reports one)"),
    Column("solve_mode", "text", "outcome", "cold, warm, update or update+warm"),
    Column("repeats", "integer", "outcome", "timed repeats the medians rest on", default=0),
    Column("repeats_limited_by", "text", "outcome", "timing_budget where max_timing_s cut the repeats short"),
    Column("warm", "bool", "cell", "warm-started from the previous trajectory step", default=False),
    Column("trajectory_step", "integer", "cell", "step along a trajectory (empty for a static problem)"),
    Column("message", "text", "outcome", "the method's message and the check's notes", default=""),
    Column("worker_jobs", "integer", "sweep", "local workers sharing the cores while it was timed"),
    Column("status_correct", "bool", "outcome", "the status matches the expected one (empty when unknown)",
           contract=False),
    Column("case", "text", "cell", "the case (a problem, or a trajectory) the row belongs to", contract=False),
    Column("task_key", "text", "cell", "the sweep task that wrote the row", contract=False, required=True),
)
COLUMNS: dict[str, Column] = {column.name: column for column in RESULT_ROW}
CONTRACT_NAMES: tuple[str, ...] = tuple(c.name for c in RESULT_ROW if c.contract)
ROW_NAMES: tuple[str, ...] = CONTRACT_NAMES + tuple(c.name for c in RESULT_ROW if not c.contract)


def columns_from(source: ColumnSource) -> tuple[str, ...]:
    return tuple(c.name for c in RESULT_ROW if c.source == source)


def outcome_defaults(status: str, message: str) -> dict[str, Any]:
    """The outcome columns of a cell that measured nothing (a fault, or before the solve is scored)."""
    out = {c.name: c.default for c in RESULT_ROW if c.source == "outcome"}
    out.update(status=str(status), claimed_status=str(status), message=message)
    return out


def columns_markdown() -> str:
    """The README's table of the result row's columns (a test keeps the two equal)."""
    lines = ["| column | type | meaning |", "|---|---|---|"]
    for column in RESULT_ROW:
        if column.contract:
            lines.append(f"| `{column.name}` | {column.kind} | {column.meaning} |")
    return "\n".join(lines)
