"""The method interface: a method is one small class with a name, capability flags, options with
defaults and up to three phases, each timed apart by the runner:

- ``build(formulation, options) -> built``: everything that depends only on the problem data
  (converting to the solver's matrices, creating and setting up the solver object);
- ``solve_built(built, options, warm_start) -> raw``: the solver's own call, nothing else;
- ``to_result(built, raw, options) -> MethodResult``: the solver's output mapped to forces and a status.

``update(built, formulation, options)`` may change a built problem in place for the next step of a
trajectory (same grasp, new wrench: only vectors change). ``solve(formulation, options,
warm_start)`` runs all three phases in one call. A one-phase method (a plugin written before the
phases existed) overrides ``solve`` only and keeps working: its build hands the formulation through.

A method returns forces and a status; it never scores itself (the runner does, from the forces).
"""

from __future__ import annotations

import dataclasses
import importlib.util
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, ClassVar

import numpy as np
from graspbench.problems import Formulation

# Declared once in problems.contract (the report reads them too); plugins import them from here.
from graspbench.problems.contract import ACCURACY as ACCURACY
from graspbench.problems.contract import DEFAULT_ACCURACY
from graspbench.problems.contract import Status as Status


class Cone(StrEnum):
    PYRAMID = "pyramid"  # the m-face linearization of the formulation
    EXACT = "exact"  # the true second-order friction cone


class Objective(StrEnum):
    L2 = "l2"  # min ||f||^2
    SUM_NORMAL = "sum_normal"  # min sum_i fn_i
    MAX_NORMAL = "max_normal"  # min max_i fn_i
    MARGIN_L2 = "margin_l2"  # min ||f - c|| with f - c in the cones: least norm with a margin (problems.margin)


class OptionError(ValueError):
    """An unknown option or a value of the wrong type; the message is one line."""


@dataclass(frozen=True, eq=False)
class MethodResult:
    """What a solve returns. ``forces`` are stacked contact-frame forces (3n) or None."""

    status: Status
    forces: np.ndarray | None = None
    iterations: int = 0
    message: str = ""
    warm_state: Any = None  # opaque; passed back as ``warm_start`` on the next, related solve
    info: dict[str, Any] = field(default_factory=dict)  # method-specific extras (never scores)
    # The multipliers of the pyramid's face rows F f <= 0 (lam >= 0, one per row) in the scaling
    # of min ||f||^2 (2 f + F^T lam + G^T nu = 0), where the method has them: the runner turns
    # them into a duality gap that certifies the answer without a reference solver.
    multipliers: np.ndarray | None = None

    @classmethod
    def failure(cls, status: Status, message: str, iterations: int = 0, **info: Any) -> MethodResult:
        return cls(status, None, iterations, message, None, info)


@dataclass(frozen=True)
class Option:
    """A declared option: its default (whose type a given value is parsed to), and what values it
    accepts: one of ``choices``, a number above ``above`` (exclusive), at least ``minimum`` and at
    most ``maximum``, and
    whatever ``check`` accepts (it returns why not, or None). A method declares
    ``options = {"max_iter": Option(100, above=0), "accuracy": accuracy_option("high")}``; a plain
    value (``{"alpha": 0.7}``) keeps the declaration a base class made of that name (a new default),
    else accepts any value of its type."""

    default: Any
    choices: tuple[Any, ...] | None = None
    above: float | None = None
    minimum: float | None = None
    maximum: float | None = None
    check: Callable[[Any], str | None] | None = None
    doc: str = ""

    def validate(self, key: str, value: Any) -> None:
        if self.choices is not None and value not in self.choices:
            shown = ", ".join(str(c) for c in self.choices)
            raise OptionError(f"option {key!r} must be one of {shown}, got {value!r}")
        if self.above is not None and not value > self.above:
            raise OptionError(f"option {key!r} must be > {self.above:g}, got {value!r}")
        if self.minimum is not None and not value >= self.minimum:
            raise OptionError(f"option {key!r} must be >= {self.minimum:g}, got {value!r}")
        if self.maximum is not None and value > self.maximum:
            raise OptionError(f"option {key!r} must be at most {self.maximum:g}, got {value!r}")
        problem = self.check(value) if self.check is not None else None
        if problem:
            raise OptionError(f"option {key!r}: {problem}")


def accuracy_option(default: str = DEFAULT_ACCURACY) -> Option:
    """The ``accuracy`` option every method may declare: one of :data:`ACCURACY`'s presets."""
    return Option(default, choices=tuple(ACCURACY), doc="the stopping tolerance preset (low, mid, high)")


def accuracy_tolerance(options: Mapping[str, Any], tol_key: str = "tol") -> float:
    """The tolerance a method stops at: its ``tol`` option when declared and > 0, else the
    ``accuracy`` preset's (:data:`ACCURACY`): the one mapping a plugin needs."""
    tol = options.get(tol_key, 0.0)
    if isinstance(tol, int | float) and not isinstance(tol, bool) and tol > 0.0:
        return float(tol)
    return ACCURACY[options.get("accuracy", DEFAULT_ACCURACY)]


# The ``tol`` option beside ``accuracy``: 0 means the accuracy preset's (accuracy_tolerance).
TOL_OPTION = Option(0.0, minimum=0.0, doc="stopping tolerance; 0: the accuracy preset's")


class Method:
    """Base class of every method. Subclasses set the class attributes and implement ``solve``.
    ``options`` may declare each option (:class:`Option`); a class's ``options`` then reads as the
    defaults and ``option_specs`` holds the declarations (normalized when the class is made)."""

    name: ClassVar[str]
    description: ClassVar[str]
    family: ClassVar[str]  # e.g. "dual-first-order", "active-set", "lp", "socp", "qp"
    cone: ClassVar[Cone]
    objective: ClassVar[Objective] = Objective.L2
    options: ClassVar[Mapping[str, Any]] = {}
    option_specs: ClassVar[Mapping[str, Option]] = {}
    requires: ClassVar[tuple[str, ...]] = ()  # importable modules the method needs
    supports_warm_start: ClassVar[bool] = False
    # The contact-model features it can express (problems.model.FEATURES: "soft", "normal_bounds",
    # "torque_limits"); a problem using any other is an ``unsupported`` cell, never solved.
    supports: ClassVar[frozenset[str]] = frozenset()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "options" in vars(cls):  # declared here: the specs, and the defaults every caller reads
            declared = cls.options
            if isinstance(declared, Mapping):
                inherited = cls.option_specs  # the nearest base's
                specs = {
                    k: v if isinstance(v, Option) else dataclasses.replace(inherited[k], default=v)
                    if k in inherited else Option(v)
                    for k, v in declared.items()
                }
                cls.option_specs = specs
                cls.options = {k: spec.default for k, spec in specs.items()}

    @classmethod
    def available(cls) -> bool:
        return all(importlib.util.find_spec(mod) is not None for mod in cls.requires)

    @classmethod
    def resolve_options(cls, given: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Defaults overridden by ``given``; strings (from the CLI) are parsed to the default's
        type; every value checked against its declaration, then by :meth:`check_options`."""
        resolved = dict(cls.options)
        for key, value in (given or {}).items():
            if key not in cls.options:
                known = ", ".join(sorted(cls.options)) or "none"
                raise OptionError(f"method {cls.name!r} has no option {key!r} (options: {known})")
            resolved[key] = _coerce(cls.name, key, value, cls.options[key])
        for key, spec in cls.option_specs.items():
            if key in resolved:
                spec.validate(key, resolved[key])
        cls.check_options(resolved)
        return resolved

    @classmethod
    def check_options(cls, options: Mapping[str, Any]) -> None:
        """Checks across options the declarations cannot say (override as needed): raise an
        :class:`OptionError`."""

    def prepare(self, options: Mapping[str, Any]) -> None:
        """One-time work before any timed solve (e.g. a JIT compile); never inside a timing."""

    def build(self, formulation: Formulation, options: Mapping[str, Any]) -> Any:
        """The problem in the solver's own form (timed apart as ``build_time_s``). Returning a
        :class:`MethodResult` answers without a solve (e.g. a wrench no force can balance)."""
        return formulation

    def update(self, built: Any, formulation: Formulation, options: Mapping[str, Any]) -> bool:
        """Change ``built`` in place to ``formulation``, a trajectory step of the same grasp (only
        the wrench, so only vectors, differ); True when done, False to have the runner rebuild."""
        return False

    def solve_built(self, built: Any, options: Mapping[str, Any], warm_start: Any = None) -> Any:
        """The solver's call on a built problem; what it returns goes to :meth:`to_result`. The
        default runs a one-phase method's ``solve`` on the formulation its build handed through."""
        if type(self).solve is Method.solve:
            raise NotImplementedError(f"method {self.name!r} implements neither solve nor solve_built")
        return self.solve(built, options, warm_start)

    def to_result(self, built: Any, raw: Any, options: Mapping[str, Any]) -> MethodResult:
        """The solver's raw output as a :class:`MethodResult` (timed apart as ``output_time_s``)."""
        return raw

    def solve(self, formulation: Formulation, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
        """All phases in one call: build, solve, result (for callers that do not time phases)."""
        return run_phases(self, self.build(formulation, options), options, warm_start)


def unsupported_features(method: type[Method] | Method, formulation_or_problem: Any) -> frozenset[str]:
    """The features of a problem (or formulation) that ``method`` cannot express (empty: it can)."""
    return frozenset(formulation_or_problem.features) - frozenset(method.supports)


def run_phases(method: Method, built: Any, options: Mapping[str, Any], warm_start: Any = None) -> MethodResult:
    """Solve a built problem and map the output: a build that already answered is the result."""
    if type(built) is MethodResult:
        return built
    return method.to_result(built, method.solve_built(built, options, warm_start), options)


def _coerce(method: str, key: str, value: Any, default: Any) -> Any:
    where = f"option {key!r} of method {method!r}"
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        text = str(value).strip().lower()
        if text in {"1", "true", "yes", "on"}:
            return True
        if text in {"0", "false", "no", "off"}:
            return False
        raise OptionError(f"{where} must be true or false, got {value!r}")
    if isinstance(default, int):
        try:
            out = int(value) if not isinstance(value, float) or value.is_integer() else None
        except (TypeError, ValueError):
            out = None
        if out is None or isinstance(value, bool):
            raise OptionError(f"{where} must be an integer, got {value!r}")
        if not -(2**63) <= out < 2**63:  # what a solver's C integer holds
            raise OptionError(f"{where} must fit in 64 bits, got {str(out)[:30]}")
        return out
    if isinstance(default, float):
        try:
            out = float(value)
        except (TypeError, ValueError):
            raise OptionError(f"{where} must be a number, got {value!r}") from None
        if not np.isfinite(out) or isinstance(value, bool):
            raise OptionError(f"{where} must be a finite number, got {value!r}")
        return out
    if isinstance(default, str):
        return str(value)
    return value


def check_positive(options: Mapping[str, Any], *keys: str) -> None:
    """Reject non-positive numeric options with a one-line OptionError."""
    for key in keys:
        if options[key] <= 0:
            raise OptionError(f"option {key!r} must be > 0, got {options[key]!r}")


def unbalanceable(formulation: Formulation) -> MethodResult | None:
    """The shared early answer when no force at all balances the wrench (w outside range(G))."""
    if formulation.equilibrium_feasible:
        return None
    return MethodResult.failure(
        Status.INFEASIBLE,
        f"the wrench lies outside range(G) (rank {formulation.rank}): no forces balance it "
        f"(least-squares residual {formulation.range_residual:.3g})",
    )


def check_choice(options: Mapping[str, Any], key: str, choices: tuple[str, ...]) -> None:
    if options[key] not in choices:
        raise OptionError(f"option {key!r} must be one of {', '.join(choices)}, got {options[key]!r}")
