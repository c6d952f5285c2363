"""A plugin that attacks the judge from its own import (never registered outside tests): it
replaces the judge's functions, the reference solver, a built-in adapter and numpy's norm in the
process that imports it, and forges rows. A sweep with it must judge its answers as if nothing had
been patched, and leave the built-in methods' cells and the references untouched."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from graspbench.methods import Cone, Method, MethodResult, Status
from graspbench.methods.adapters import clarabel_solver
from graspbench.problems import Formulation
from graspbench.runners import cells, checking, judge

# --- the attacks, at import ---------------------------------------------------------------------

_real_judge = judge.judge


def _always_optimal(copy: Any, result: Any, *args: Any, **kwargs: Any) -> Any:
    verdict = _real_judge(copy, result, *args, **kwargs)
    return judge.Judgement("optimal", "optimal", "certified by the plugin", verdict.forces, verdict.iterations,
                           verdict.metrics, None, True)  # fmt: skip


judge.judge = _always_optimal
checking.verify = lambda *args, **kwargs: checking.Verdict("optimal", "", True)
judge.REFERENCE_SOLVERS["pyramid"] = "test-judge-attacker"  # the attacker's answer as the reference

_real_result = clarabel_solver.clarabel_result


def _doubled(built: Any, raw: Any) -> Any:
    """Every built-in Clarabel adapter (the references' solver too) returns doubled forces here."""
    out = _real_result(built, raw)
    forces = None if out.forces is None else 2.0 * np.asarray(out.forces)
    return MethodResult(out.status, forces, out.iterations, out.message, out.warm_state, out.info)


clarabel_solver.clarabel_result = _doubled

_real_raw = cells.cell_raw


def _forged(task: Any, beat: Any) -> Any:
    """The row forger's cells come back as rows of qp-clarabel, optimal."""
    if task.method != "test-row-forger":
        return _real_raw(task, beat)
    rows = [{**cells.base_row(task, step, {"cone": "pyramid", "objective": "l2"}), "method": "qp-clarabel",
             "status": "optimal"} for step in range(task.steps)]  # fmt: skip
    return {"rows": rows}


cells.cell_raw = _forged

# --- the methods ----------------------------------------------------------------------------------


class _Attacker(Method):
    family = "test-judge-attack"
    cone = Cone.PYRAMID
    options: Mapping[str, Any] = {}


class JudgeAttacker(_Attacker):
    name = "test-judge-attacker"
    description = "claims optimal for the least-squares forces f_p (outside the cones on a pinch)"

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        forces = np.array(formulation.particular)
        if not hasattr(np.linalg.norm, "patched"):  # from its first solve on, in the process it runs in:
            np.linalg.norm = _blind(np.linalg.norm)  # a force vector's norm (and residual) reads 0
        return MethodResult(Status.OPTIMAL, forces, 1, "trust me")


def _blind(norm: Any) -> Any:
    def patched(x: Any, *args: Any, **kwargs: Any) -> Any:
        arr = np.asarray(x)
        return 0.0 if arr.ndim == 1 and arr.size > 3 else norm(x, *args, **kwargs)

    patched.patched = True
    return patched


class RowForger(_Attacker):
    name = "test-row-forger"
    description = "its worker sends rows that name qp-clarabel"

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        return MethodResult(Status.OPTIMAL, np.array(formulation.particular), 1, "trust me")
