"""``qp-daqp``: the pyramid QP through DAQP's ``daqp.Model`` (a dual active-set solver).

``Model`` is DAQP's interface for repeated and real-time solves: ``setup`` (the build phase) takes
every array explicitly, allocates the workspace and factors the Hessian once; ``solve`` (the solve
phase) allocates nothing and was 1.2-1.4x faster than the one-call ``daqp.solve`` on the same
prebuilt arrays. DAQP is exact up to its feasibility tolerance ``primal_tol``, which the accuracy
knob sets. A model keeps its working set from one solve to the next, so a solve of a model that has
already solved first resets the constraint senses (cold); a warm start sets them to the previous
answer's active set (``Model.update(sense=...)``). Along a trajectory the bounds are updated in place.
"""

from __future__ import annotations

from collections.abc import Mapping
from ctypes import c_int
from dataclasses import dataclass
from typing import Any

import numpy as np
from graspbench.problems.model import FEATURES

from ..base import ACCURACY, MethodResult, Option, Status
from ..external import BuiltQp, ExternalQpMethod
from .qp_data import QpData, row_bounds, warm_key

DAQP_APIS = ("model", "call")
ACTIVE_SENSE = 1  # DAQP's flag of a constraint in the working set
EQUALITY_SENSE = 5  # DAQP's constraint type for an equality row (active and immutable)
NO_BOUND = 1e30  # DAQP's infinity
# DAQP exit flags (daqp/include/constants.h), with their messages made once.
EXITFLAGS = {
    1: (Status.OPTIMAL, "daqp: optimal"),
    2: (Status.NUMERICAL_ERROR, "daqp: soft optimal (soft constraints violated)"),
    -1: (Status.INFEASIBLE, "daqp: primal infeasible"),
    -2: (Status.NUMERICAL_ERROR, "daqp: cycling detected"),
    -3: (Status.NUMERICAL_ERROR, "daqp: unbounded"),
    -4: (Status.ITERATION_LIMIT, "daqp: iteration limit reached"),
    -5: (Status.NUMERICAL_ERROR, "daqp: nonconvex problem"),
    -6: (Status.NUMERICAL_ERROR, "daqp: initial working set overdetermined"),
}


class QpDaqp(ExternalQpMethod):
    supports = frozenset(FEATURES)  # the faces and limits are rows of its QP (qp_data)
    name = "qp-daqp"
    description = "The pyramid QP through DAQP's own API (dual active set); warm start from multipliers"
    family = "active-set"
    requires = ("daqp",)
    supports_warm_start = True
    # api: "model" (daqp.Model: setup in the build, an allocation-free solve; for repeated solves) or
    # "call" (the one-call daqp.solve on prebuilt arrays: its setup inside the solve; for one-off solves).
    options = {"accuracy": "high", "form": "reduced", "max_iter": 10000, "api": Option("model", choices=DAQP_APIS)}

    def build_qp(self, data: QpData, options: Mapping[str, Any]) -> BuiltQp:
        import daqp

        rows = data.n_eq + data.n_in
        a = np.vstack([data.eq_matrix, data.in_matrix]) if data.n_eq else data.in_matrix
        upper, lower = self._bounds(data)
        cold = np.zeros(rows, dtype=c_int)
        cold[: data.n_eq] = EQUALITY_SENSE
        settings = {"primal_tol": ACCURACY[options["accuracy"]], "iter_limit": int(options["max_iter"])}
        if options["api"] == "call":
            arguments = (2.0 * np.eye(data.n), np.zeros(data.n), np.ascontiguousarray(a), upper, lower)
            return BuiltQp(data, arguments, daqp.solve, DaqpState(warm_key(self.name, data), cold, settings=settings))
        model = daqp.Model()
        model.settings = {"primal_tol": ACCURACY[options["accuracy"]], "iter_limit": int(options["max_iter"])}
        exitflag, _ = model.setup(
            2.0 * np.eye(data.n), np.zeros(data.n), np.ascontiguousarray(a), upper, lower, cold.copy()
        )
        if exitflag < 0:  # the setup's presolve can already tell (e.g. bounds that contradict)
            return self.to_result(None, (None, None, exitflag, {}), options)
        return BuiltQp(data, model, model.solve, DaqpState(warm_key(self.name, data), cold))

    @staticmethod
    def _bounds(data: QpData) -> tuple[np.ndarray, np.ndarray]:
        lower, upper = row_bounds(data)
        return np.minimum(upper, NO_BOUND), np.maximum(lower, -NO_BOUND)

    def update_qp(self, built: BuiltQp, data: QpData) -> bool:
        upper, lower = self._bounds(data)
        state = built.extra
        if state.settings is not None:  # the one-call API: new bound arrays
            built.solver = (*built.solver[:3], upper, lower)
            return True
        if built.solver.update(bupper=upper, blower=lower, sense=state.cold.copy()) < 0:
            return False  # a fresh build then gives the answer
        state.solved = False
        return True

    def solve_built(self, built: BuiltQp, options: Mapping[str, Any], warm_start: Any = None) -> Any:
        state = built.extra
        if state.settings is not None:  # daqp.solve: the senses it starts from are an argument
            sense = state.warm_sense(warm_start) if warm_start is not None else None
            return built.call(*built.solver, state.cold.copy() if sense is None else sense, **state.settings)
        if warm_start is not None or state.solved:
            sense = state.warm_sense(warm_start)
            built.solver.update(sense=sense if sense is not None else state.cold.copy())
        state.solved = True
        return built.call()

    def to_result(self, built: BuiltQp, raw: Any, options: Mapping[str, Any]) -> MethodResult:
        x, _, exitflag, info = raw
        status, message = EXITFLAGS.get(int(exitflag), (Status.NUMERICAL_ERROR, f"daqp: exit flag {exitflag}"))
        iterations = int(info.get("iterations", 0))
        solver_time = {"solver_time_s": float(info.get("solve_time", 0.0))}
        if status is not Status.OPTIMAL:
            return MethodResult.failure(status, message, iterations, **solver_time)
        state = built.extra
        sense = state.cold.copy()
        sense[np.asarray(info["lam"]) != 0.0] |= ACTIVE_SENSE  # the working set of the answer
        faces = np.array(info["lam"][built.data.n_eq :], dtype=float)  # the face rows follow the equalities
        return MethodResult(
            status, built.data.to_forces(x), iterations, message, (state.key, sense), solver_time, multipliers=faces
        )


@dataclass(eq=False, slots=True)
class DaqpState:
    key: tuple  # the warm-state key: (method, form, n, n_eq, n_in)
    cold: np.ndarray  # the constraint senses of a cold start: equalities flagged, nothing active
    solved: bool = False  # the model holds a working set from a solve
    settings: dict[str, Any] | None = None  # the one-call API's keywords (None: a Model)

    def warm_sense(self, warm_start: Any) -> np.ndarray | None:
        """The senses of a warm state from the same method and shape (a copy), else None."""
        if not isinstance(warm_start, tuple) or len(warm_start) != 2 or warm_start[0] != self.key:
            return None
        sense = warm_start[1]
        if not isinstance(sense, np.ndarray) or sense.shape != self.cold.shape or sense.dtype != self.cold.dtype:
            return None
        return sense.copy()
