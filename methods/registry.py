"""The method registry: built-in methods by name, plus plugins from the entry-point group
``graspbench.methods`` (each entry point names a :class:`Method` subclass).

Registration checks the method contract (:func:`check_contract`) and fills the defaults of what a
method may leave out. An installed entry-point plugin is first imported in a child process under a
deadline (``probe_entry_point``): one whose import hangs or ends its process is skipped with one
line in :data:`plugin_errors` instead of taking the command down; its import in this process
writes nothing onto standard output (descriptor 1 points at standard error meanwhile), so that
``--json`` output stays clean."""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import inspect
import json
import os
import pkgutil
import subprocess
import sys
from collections.abc import Iterator, Mapping
from importlib.metadata import EntryPoint, entry_points

from .base import Cone, Method, Objective

ENTRY_POINT_GROUP = "graspbench.methods"
# The subpackages that hold the built-in methods: adapters of external solvers and our own methods
# (``compiled`` holds kernels, no methods).
METHOD_PACKAGES = ("adapters", "native")

_registry: dict[str, type[Method]] = {}
_loaded = False
plugin_errors: list[str] = []  # one line per plugin that could not be loaded


# An entry-point plugin's import, tried first in a child process, must end within this.
ENTRY_POINT_PROBE_TIMEOUT_S = 60.0
_PROBE_MARK = "graspbench-entry-point-probe-done"
# Set in a process that must import no plugin code (the workers that judge): entry points are not loaded.
BUILTIN_ONLY_ENV = "GRASPBENCH_BUILTIN_ONLY"
_PROBED_ENV = "GRASPBENCH_PROBED_ENTRY_POINTS"  # the probes' answers, for the workers of this process
DEFAULT_FAMILY = "other"  # the family of a method that declares none
_not_installed: dict[str, str] = {}  # entry-point name -> why it could not be loaded


class UnknownMethodError(KeyError):
    def __str__(self) -> str:
        return str(self.args[0])


class MethodNotInstalledError(UnknownMethodError):
    """A method graspbench knows of whose code or solver cannot be loaded here."""


class MethodContractError(TypeError):
    """A class that breaks the method contract (the message is one line)."""


def check_contract(method: type) -> type[Method]:
    """Check what a registered method must declare and fill the defaults of what it may leave out
    (``family``: "other"; ``description``: its docstring's first line); returns the class."""
    if not (isinstance(method, type) and issubclass(method, Method)):
        raise MethodContractError(f"{method!r} is not a Method subclass")
    name = getattr(method, "name", "")
    if not isinstance(name, str) or not name or not name.isprintable() or len(name) > 100:
        raise MethodContractError(f"{method.__qualname__}: name must be a printable string of 1-100 characters")
    where = f"method {name!r}"
    if method.solve is Method.solve and method.solve_built is Method.solve_built:
        raise MethodContractError(f"{where} implements neither solve nor solve_built")
    try:
        method.cone = Cone(getattr(method, "cone", None))
    except ValueError:
        shown = repr(getattr(method, "cone", None))
        raise MethodContractError(f"{where}: cone must be one of {', '.join(Cone)}, got {shown}") from None
    try:
        method.objective = Objective(method.objective)
    except ValueError:
        shown = repr(method.objective)
        raise MethodContractError(f"{where}: objective must be one of {', '.join(Objective)}, got {shown}") from None
    family = getattr(method, "family", DEFAULT_FAMILY)
    if not isinstance(family, str) or not family.isprintable() or not family:
        raise MethodContractError(f"{where}: family must be a printable, non-empty string, got {family!r}")
    method.family = family
    description = getattr(method, "description", None)
    if description is None:
        description = (inspect.getdoc(method) or "").split("\n")[0] if "__doc__" in vars(method) else ""
    if not isinstance(description, str):
        raise MethodContractError(f"{where}: description must be a string, got {type(description).__name__}")
    method.description = description
    if not isinstance(method.options, Mapping) or not all(isinstance(k, str) for k in method.options):
        raise MethodContractError(f"{where}: options must map option names to defaults")
    requires = method.requires
    if isinstance(requires, str) or not all(isinstance(r, str) for r in requires):
        raise MethodContractError(f"{where}: requires must be a tuple of module names, got {requires!r}")
    method.requires = tuple(requires)
    if not isinstance(method.supports_warm_start, bool):
        raise MethodContractError(f"{where}: supports_warm_start must be True or False")
    return method


def register(method: type[Method]) -> type[Method]:
    """Register a method class (usable as a decorator); a name may be registered once."""
    _load()
    return _add(method)


def _add(method: type[Method]) -> type[Method]:
    check_contract(method)
    existing = _registry.get(method.name)
    if existing is not None and existing is not method:
        raise ValueError(f"a method named {method.name!r} is already registered ({existing.__module__})")
    _registry[method.name] = method
    return method


def builtin_methods() -> list[type[Method]]:
    """Every public Method subclass with a name defined in a public module of
    :data:`METHOD_PACKAGES`, by name; a module is a solver's adapter (qpsolvers style) or one of our
    methods, so adding one needs no registration."""
    package = __name__.rpartition(".")[0]
    found: list[type[Method]] = []
    for subpackage in METHOD_PACKAGES:
        path = importlib.import_module(f"{package}.{subpackage}").__path__
        for info in sorted(pkgutil.iter_modules(path), key=lambda m: m.name):
            if info.name.startswith("_"):
                continue
            module = importlib.import_module(f"{package}.{subpackage}.{info.name}")
            for _, obj in inspect.getmembers(module, inspect.isclass):
                if (
                    obj.__module__ == module.__name__
                    and issubclass(obj, Method)
                    and not obj.__name__.startswith("_")
                    and getattr(obj, "name", "")
                ):
                    found.append(obj)
    return sorted(found, key=lambda m: m.name)


def _load() -> dict[str, type[Method]]:
    global _loaded
    if _loaded:
        return _registry
    _loaded = True
    for method in builtin_methods():
        _add(method)
    if os.environ.get(BUILTIN_ONLY_ENV) == "1":
        return _registry
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        problem = probe_entry_point(ep)
        if problem is None:
            try:
                with stdout_to_stderr():
                    _add(ep.load())
                continue
            except Exception as err:  # a broken plugin must not take the suite down
                problem = f"{type(err).__name__}: {err}"
        line = f"plugin {ep.name!r} ({ep.value}): {problem}"
        plugin_errors.append(" ".join(line.split())[:500])
        _not_installed[ep.name] = plugin_errors[-1]
    return _registry


def probe_entry_point(ep: EntryPoint) -> str | None:
    """Load ``ep`` in a child process first: None when its import came back (raising or not: the
    real load reports that), else why not (it hung past the deadline, or ended its process). The
    answer is kept in the environment, so the workers this process starts do not probe again."""
    key = f"{ep.group}:{ep.name}={ep.value}"
    try:
        known = json.loads(os.environ.get(_PROBED_ENV, "{}"))
    except ValueError:
        known = {}
    if not isinstance(known, dict):
        known = {}
    if key in known and (known[key] is None or isinstance(known[key], str)):
        return known[key]
    problem = _probe_in_child(ep)
    os.environ[_PROBED_ENV] = json.dumps({**known, key: problem})
    return problem


def _probe_in_child(ep: EntryPoint) -> str | None:
    code = (
        "import sys\nfrom importlib.metadata import EntryPoint\n"
        "try:\n    EntryPoint(sys.argv[1], sys.argv[2], sys.argv[3]).load()\n"
        "except BaseException:\n    pass\n"
        "print(sys.argv[4], flush=True)\n"
    )
    command = [sys.executable, "-c", code, ep.name, ep.value, ep.group, _PROBE_MARK]
    # the child imports from where this process does
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(path for path in sys.path if path)}
    try:
        child = subprocess.run(
            command, capture_output=True, text=True, timeout=ENTRY_POINT_PROBE_TIMEOUT_S, check=False, env=env
        )
    except subprocess.TimeoutExpired:
        return f"its import did not finish within {ENTRY_POINT_PROBE_TIMEOUT_S:g} s"
    except OSError as err:
        return f"its import could not be tried in a child process: {err}"
    if _PROBE_MARK not in child.stdout.splitlines():
        return f"its import ended the process (exit status {child.returncode})"
    return None


@contextlib.contextmanager
def stdout_to_stderr() -> Iterator[None]:
    """Point file descriptor 1 (and ``sys.stdout``) at standard error for a block: what plugin code
    prints, from Python or from C, never lands in a command's output."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
        os.dup2(2, 1)
    except (OSError, ValueError, AttributeError):  # no usable descriptors: nothing to redirect
        yield
        return
    previous = sys.stdout
    sys.stdout = sys.stderr
    try:
        yield
    finally:
        sys.stdout = previous
        with contextlib.suppress(OSError, ValueError):
            sys.stderr.flush()
        os.dup2(saved, 1)
        os.close(saved)


def all_methods() -> dict[str, type[Method]]:
    """Every registered method class by name (built-ins first, then plugins)."""
    return dict(_load())


def get_method(name: str) -> type[Method]:
    methods = _load()
    if name not in methods:
        if name in _not_installed:
            raise MethodNotInstalledError(f"method {name!r} is not installed: {_not_installed[name]}")
        known = [key for key, cls in methods.items() if cls.family != "harness"]  # the runner's null method
        raise UnknownMethodError(f"unknown method {name!r} (known: {', '.join(known)})")
    return methods[name]


def installed_method(name: str) -> type[Method]:
    """:func:`get_method` for a method that is to run here: a known method whose solver is
    missing raises :class:`MethodNotInstalledError` ("not installed"), not "unknown method"."""
    cls = get_method(name)
    if not cls.available():
        missing = [module for module in cls.requires if importlib.util.find_spec(module) is None]
        raise MethodNotInstalledError(f"method {name!r} needs {', '.join(missing or cls.requires)}, not installed")
    return cls


def reload_plugins() -> None:
    """Forget the registry so the next lookup rediscovers entry points (for tests)."""
    global _loaded
    _registry.clear()
    plugin_errors.clear()
    _not_installed.clear()
    os.environ.pop(_PROBED_ENV, None)  # probe again: the installed plugins may have changed
    _loaded = False
