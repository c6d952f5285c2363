"""GFO methods behind one interface (see ``methods/README.md``). Imports only ``problems``.

``adapters/`` wraps external solvers, ``native/`` holds graspbench's own methods and
``compiled/`` their numba kernels; :class:`ExternalQpMethod` (with :class:`QpData` and
:class:`BuiltQp`) is the base class for a plugin that wraps a QP solver.
"""

from .adapters.qp_data import BuiltQp, ExternalQpMethod, QpData
from .base import ACCURACY, Cone, Method, MethodResult, Objective, OptionError, Status
from .registry import ENTRY_POINT_GROUP, UnknownMethodError, all_methods, get_method, plugin_errors, register

__all__ = [
    "ACCURACY",
    "ENTRY_POINT_GROUP",
    "BuiltQp",
    "Cone",
    "ExternalQpMethod",
    "Method",
    "MethodResult",
    "Objective",
    "OptionError",
    "QpData",
    "Status",
    "UnknownMethodError",
    "all_methods",
    "get_method",
    "plugin_errors",
    "register",
]
