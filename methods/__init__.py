"""GFO methods behind one interface (see ``methods/README.md``). Imports only ``problems``."""

from .base import ACCURACY, Cone, Method, MethodResult, Objective, OptionError, Status
from .registry import ENTRY_POINT_GROUP, UnknownMethodError, all_methods, get_method, plugin_errors, register

__all__ = [
    "ACCURACY",
    "ENTRY_POINT_GROUP",
    "Cone",
    "Method",
    "MethodResult",
    "Objective",
    "OptionError",
    "Status",
    "UnknownMethodError",
    "all_methods",
    "get_method",
    "plugin_errors",
    "register",
]
