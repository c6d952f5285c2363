"""The public base classes for wrapping an external solver in a method (a plugin's, or one of
``adapters/``): :class:`SolverAdapter` (the options ``accuracy``, ``form`` and ``max_iter``, declared,
and the solver's import in ``prepare``) and :class:`ExternalQpMethod` with :class:`BuiltQp` for a QP
solver, which is handed the pyramid QP as plain arrays (:class:`QpData`, from ``adapters/qp_data.py``,
the data conversion these classes build on). Example: ``methods/README.md``."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from graspbench.problems import Formulation

from .adapters.qp_data import FORMS, QpData, early_answer, import_required, qp_data, qp_vectors
from .base import Cone, Method, MethodResult, Objective, Option, accuracy_option


class SolverAdapter(Method):
    """Base of the direct solver adapters: the options accuracy, form and max_iter, checked alike,
    and the solver's import in ``prepare`` (never inside a timed solve)."""

    options = {
        "accuracy": accuracy_option("high"),
        "form": Option("reduced", choices=FORMS),
        "max_iter": Option(10000, above=0),
    }

    def prepare(self, options: Mapping[str, Any]) -> None:
        import_required(self.requires)


@dataclass(eq=False, slots=True)
class BuiltQp:
    """A QP set up for one solver by an adapter's build: ``data`` (its arrays, and the map from the
    solver's x to forces), ``solver`` (the solver object, or the prebuilt arguments of a one-call
    API), ``call`` (the bound solver function the solve phase calls) and ``extra`` (anything else
    the adapter keeps, e.g. a rescaling)."""

    data: QpData
    solver: Any
    call: Any = None
    extra: Any = None


class ExternalQpMethod(SolverAdapter):
    """The base class for wrapping an external QP solver (``graspbench.methods.ExternalQpMethod``;
    every built-in QP adapter is one). It gives the options ``accuracy``, ``form`` and
    ``max_iter``, the answers that need no solver (:func:`early_answer`: a wrench outside
    range(G), an empty null space) and the pyramid QP as plain arrays in either form
    (:class:`QpData`). A subclass implements ``build_qp(data, options)`` (the solver's setup on
    ``data``, returned as a :class:`BuiltQp`, never timed as the solve), ``solve_built(built,
    options, warm_start)`` (the solver's call and nothing else) and ``to_result(built, raw,
    options)`` (its status and ``built.data.to_forces(x)``); one that can change its solver's
    vectors in place for the next wrench of a trajectory implements ``update_qp(built, data)``.
    Example: ``methods/README.md``."""

    family = "qp"
    cone = Cone.PYRAMID
    objective = Objective.L2

    def build(self, formulation: Formulation, options: Mapping[str, Any]) -> Any:
        early = early_answer(formulation, options["form"])
        if early is not None:
            return early
        return self.build_qp(qp_data(formulation, options["form"]), options)

    def build_qp(self, data: QpData, options: Mapping[str, Any]) -> Any:
        raise NotImplementedError

    def update(self, built: Any, formulation: Formulation, options: Mapping[str, Any]) -> bool:
        if type(built) is MethodResult or early_answer(formulation, options["form"]) is not None:
            return False
        eq_rhs, in_upper, offset = qp_vectors(formulation, options["form"])
        data = dataclasses.replace(built.data, eq_rhs=eq_rhs, in_upper=in_upper, offset=offset)
        if not self.update_qp(built, data):
            return False
        built.data = data
        return True

    def update_qp(self, built: Any, data: QpData) -> bool:
        """Set the solver's vectors to those of ``data`` (same matrices); False if it cannot."""
        return False
