"""The robust objective (issue 26): least norm with a friction margin, ``min ||f - c||`` subject to
``G f = -w`` and ``f - c`` in the cones (``c`` the normal preload of :mod:`problems.margin`).

With ``f = c + g`` it is the least-norm problem of the shifted wrench ``w + G c`` in ``g``, solved by
the references' own solver (Clarabel's own API, at their settings): ``socp-margin`` on the exact
cones, ``qp-margin`` on the pyramid. The runner judges ``g = f - c`` on the shifted problem with the
check of every least-norm answer (``runners.judge``, objective ``margin_l2``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any, ClassVar

from graspbench.problems import Formulation, build_formulation
from graspbench.problems.margin import margin_preload, shifted_wrench
from graspbench.problems.model import SOFT

from ..base import Method, MethodResult, Objective
from .clarabel_solver import QpClarabel, SocpClarabel


class _Margin(Method):
    objective = Objective.MARGIN_L2
    requires = ("clarabel",)
    # Soft contacts shift like point ones (the preload is on fn); a bound or torque row would not
    # (|T (c + g)| <= t is no longer symmetric in g), so those models are unsupported.
    supports = frozenset({SOFT})
    options = dict(SocpClarabel.option_specs)  # the same declarations and defaults as the solver it shifts
    base: ClassVar[type[Method]]

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        del warm_start
        preload = margin_preload(
            formulation.grasp_matrix, formulation.wrench, formulation.problem.grasp.normal_indices()
        )
        problem = formulation.problem.with_wrench(shifted_wrench(formulation.grasp_matrix, formulation.wrench, preload))
        shifted = build_formulation(problem, formulation.faces, str(formulation.pyramid))
        result = self.base().solve(shifted, options)
        if result.forces is None:
            return result
        return replace(result, forces=result.forces + preload)


class SocpMargin(_Margin):
    name = "socp-margin"
    description = "Exact cones, least norm with a friction margin: min ||f - c||, f - c in the cones (Clarabel)"
    family = "margin"
    cone = SocpClarabel.cone
    base = SocpClarabel


class QpMargin(_Margin):
    name = "qp-margin"
    description = "Pyramid, least norm with a friction margin: min ||f - c||, f - c in the pyramid (Clarabel)"
    family = "margin"
    cone = QpClarabel.cone
    base = QpClarabel
