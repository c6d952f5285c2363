"""The ``backend`` option of our own methods: the compiled kernels (numba, the optional extra
"fast") or the same kernels interpreted as numpy code, and the array types the kernels are
compiled for."""

from __future__ import annotations

import functools
import importlib.util
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from graspbench.problems import Formulation

from ..base import Option, OptionError, check_choice

# Most of our methods: ``auto`` is numba when it is installed, else numpy.
BACKENDS = ("auto", "numba", "numpy")
# The paper's two methods (paper-dual, paper-dual-exact): numpy unless numba is asked for.
PAPER_BACKENDS = ("numpy", "numba")


def _numba_installed(backend: str) -> str | None:
    if backend == "numba" and importlib.util.find_spec("numba") is None:
        return "backend=numba needs the optional package numba (pip install 'graspbench[fast]'); use backend=numpy"
    return None


def backend_option(default: str = "auto", backends: tuple[str, ...] = BACKENDS) -> Option:
    """The declared ``backend`` option: one of ``backends``, and ``numba`` only where installed."""
    return Option(default, choices=backends, check=_numba_installed, doc="compiled kernels (numba) or numpy")


def check_backend(options: Mapping[str, Any], backends: tuple[str, ...]) -> None:
    """Reject an unknown backend, and ``numba`` when numba is not installed (an optional extra)."""
    check_choice(options, "backend", backends)
    if options["backend"] == "numba" and importlib.util.find_spec("numba") is None:
        raise OptionError(
            "option backend=numba needs the optional package numba (pip install 'graspbench[fast]'); use backend=numpy"
        )


def resolve_backend(backend: str) -> str:
    """``auto`` -> numba when installed, else numpy."""
    if backend == "auto":
        return "numba" if importlib.util.find_spec("numba") is not None else "numpy"
    return backend


@functools.cache
def backend_kernel(name: str, backend: str) -> Callable[..., tuple]:
    """``methods.compiled.kernels.<name>`` (the pyramid's kernels) compiled (backend numba, or auto
    with numba installed), or the same code interpreted (numpy); the kernels module is imported
    only here, on first use."""
    from ..compiled import kernels

    compiled = getattr(kernels, name)
    return compiled if resolve_backend(backend) == "numba" else kernels.interpreted(compiled)


@functools.cache
def cone_kernel(name: str, backend: str) -> Callable[..., tuple]:
    """The same for ``methods.compiled.cone_kernels.<name>`` (the exact cone's kernels)."""
    from ..compiled import cone_kernels

    compiled = getattr(cone_kernels, name)
    return compiled if resolve_backend(backend) == "numba" else cone_kernels.interpreted(compiled)


def readonly(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


def canonical(arr: np.ndarray) -> np.ndarray:
    """An array as the kernels are compiled for it: read-only C-contiguous float64, as a built
    formulation holds its arrays (copied only if not, so no solve ever triggers a new compile)."""
    if arr.flags.c_contiguous and arr.dtype == np.float64 and not arr.flags.writeable:
        return arr
    return readonly(np.array(arr, dtype=np.float64, order="C"))


def kernel_arrays(formulation: Formulation) -> tuple[np.ndarray, np.ndarray]:
    """R and b as the kernels are compiled for them (:func:`canonical`)."""
    return canonical(formulation.reduced_matrix), canonical(formulation.reduced_offset)
