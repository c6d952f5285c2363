"""numba when installed (the optional extra "fast"), else an identity ``njit``: the one place the
compiled modules of ``methods`` get their decorator from, so each kernel also runs as plain Python."""

from __future__ import annotations

import functools
import types
from collections.abc import Callable, Mapping
from typing import Any

try:
    from numba import njit
except ImportError:  # numba is the optional extra "fast"

    def njit(*args: Any, **kwargs: Any) -> Any:
        """The identity decorator, for running the kernels as Python without numba."""
        if args and callable(args[0]):
            return args[0]
        return lambda func: func


def interpreter(namespace: dict[str, Any], extra: Callable[[], Mapping[str, Any]] | None = None) -> Callable:
    """``interpreted(kernel)`` for the module whose globals are ``namespace``: the plain-Python
    version of a kernel (the numpy fallback), whether or not numba is here. With numba it is a copy
    of the kernel in a namespace where every compiled helper is plain Python too (plus ``extra()``,
    numpy stand-ins for helpers numba provides), so the fallback runs exactly the code that runs
    without numba and never compiles anything."""

    @functools.cache
    def plain() -> dict[str, Any]:
        copy = dict(namespace)
        for name, value in list(copy.items()):
            if hasattr(value, "py_func"):
                func = value.py_func
                copy[name] = types.FunctionType(func.__code__, copy, name, func.__defaults__)
        if extra is not None:
            copy.update(extra())
        return copy

    def interpreted(kernel: Callable) -> Callable:
        return kernel if not hasattr(kernel, "py_func") else plain()[kernel.__name__]

    return interpreted


__all__ = ["interpreter", "njit"]
