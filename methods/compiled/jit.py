"""numba when installed (the optional extra "fast"), else an identity ``njit``: the one place the
compiled modules of ``methods`` get their decorator from, so each kernel also runs as plain Python.

numba's on-disk cache (``cache=True``) is keyed on the one source file a function is defined in, but
a compiled function links in the machine code of every compiled function it calls, from any module:
after an edit of ``kernels.py`` alone, ``batch_kernel.py``'s cached loop would go on running the old
kernels. So the cache of every function compiled through this ``njit`` lives in a folder named after
a hash of all the sources it may call (every module of the decorated function's folder, and
``problems/setup_kernel.py``, the one compiled code outside it): any edit of any of them starts a
fresh cache, and folders of other hashes are pruned once unused for a while."""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import shutil
import sys
import tempfile
import time
import types
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

# A folder of another source hash is removed once untouched this long (a process still running the
# old sources may be using it; numba recreates a folder it saves into).
STALE_CACHE_S = 3600.0
_CACHE_FOLDER = "graspbench-numba"

try:
    import numba as _numba
except ImportError:  # numba is the optional extra "fast"
    _numba = None


def _setup_kernel_source() -> Path:
    # problems/setup_kernel.py's functions are called by the batch loops (compiled_kernels());
    # found by path so that computing the key imports nothing.
    import graspbench.problems

    return Path(graspbench.problems.__file__).resolve().parent / "setup_kernel.py"


def kernel_sources(folder: Path) -> list[Path]:
    """The sources whose compiled code a function defined in ``folder`` may link in."""
    return sorted({*Path(folder).resolve().glob("*.py"), _setup_kernel_source()})


@functools.cache
def source_key(folder: Path) -> str:
    """A hash of :func:`kernel_sources` (names and contents), computed once per process."""
    digest = hashlib.sha256()
    for path in kernel_sources(folder):
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    if _numba is not None:  # a numba upgrade compiles anew as well
        digest.update(_numba.__version__.encode())
    digest.update(sys.version.encode())
    return digest.hexdigest()[:16]


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError:
        return False
    return True


@functools.cache
def cache_dir(folder: Path) -> Path:
    """The numba cache folder of the functions defined in ``folder``: under ``$NUMBA_CACHE_DIR`` when
    set, else beside the sources (``__pycache__``) where writable (a checkout), else the user's cache
    (an installed wheel); one subfolder per :func:`source_key`."""
    folder = Path(folder).resolve()
    bases = [Path(os.environ["NUMBA_CACHE_DIR"])] if os.environ.get("NUMBA_CACHE_DIR") else []
    user = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    bases += [folder / "__pycache__", user / "graspbench", Path(tempfile.gettempdir()) / "graspbench"]
    base = next((b / _CACHE_FOLDER for b in bases if _writable(b / _CACHE_FOLDER)), bases[-1] / _CACHE_FOLDER)
    here = base / source_key(folder)
    _prune(base, keep=here.name)
    return here


def _prune(base: Path, keep: str) -> None:
    with contextlib.suppress(OSError):
        for old in base.iterdir():
            if old.name != keep and old.is_dir() and time.time() - old.stat().st_mtime > STALE_CACHE_S:
                shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def _numba_cache_dir(path: Path) -> Iterator[None]:
    # numba picks a function's cache folder when caching is enabled (at decoration), from
    # config.CACHE_DIR: set it for our decorations only, so that other numba code keeps its own.
    previous = _numba.config.CACHE_DIR
    _numba.config.CACHE_DIR = str(path)
    try:
        yield
    finally:
        _numba.config.CACHE_DIR = previous


def njit(*args: Any, **kwargs: Any) -> Any:
    """numba's ``njit`` (a function's ``cache=True`` cache keyed on :func:`source_key`), or the
    identity decorator without numba, for running the kernels as Python."""
    if _numba is None:
        if args and callable(args[0]):
            return args[0]
        return lambda func: func

    def decorate(func: Callable) -> Any:
        if not kwargs.get("cache"):
            return _numba.njit(**kwargs)(func)
        with _numba_cache_dir(cache_dir(Path(func.__code__.co_filename).parent)):
            return _numba.njit(**kwargs)(func)

    if args and callable(args[0]):
        return decorate(args[0])
    return decorate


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


__all__ = ["cache_dir", "interpreter", "kernel_sources", "njit", "source_key"]
