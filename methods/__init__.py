"""GFO methods behind one interface (see ``methods/README.md``). Imports only ``problems``.

``adapters/`` wraps external solvers, ``native/`` holds graspbench's own methods and
``compiled/`` their numba kernels; ``external.py`` holds the public base classes for wrapping an
external solver (:class:`ExternalQpMethod` with :class:`QpData` and :class:`BuiltQp` for a QP
solver, :class:`SolverAdapter` for any other). A method declares its options (:class:`Option`,
:func:`accuracy_option`) and maps ``accuracy`` to a tolerance with :func:`accuracy_tolerance`.
"""

from .adapters.qp_data import QpData
from .base import (
    ACCURACY,
    TOL_OPTION,
    Cone,
    Method,
    MethodResult,
    Objective,
    Option,
    OptionError,
    Status,
    accuracy_option,
    accuracy_tolerance,
)
from .external import BuiltQp, ExternalQpMethod, SolverAdapter
from .registry import (
    ENTRY_POINT_GROUP,
    MethodContractError,
    MethodNotInstalledError,
    UnknownMethodError,
    all_methods,
    get_method,
    installed_method,
    plugin_errors,
    register,
)

__all__ = [
    "ACCURACY",
    "ENTRY_POINT_GROUP",
    "TOL_OPTION",
    "BuiltQp",
    "Cone",
    "ExternalQpMethod",
    "Method",
    "MethodContractError",
    "MethodNotInstalledError",
    "MethodResult",
    "Objective",
    "Option",
    "OptionError",
    "QpData",
    "SolverAdapter",
    "Status",
    "UnknownMethodError",
    "accuracy_option",
    "accuracy_tolerance",
    "all_methods",
    "get_method",
    "installed_method",
    "plugin_errors",
    "register",
]
