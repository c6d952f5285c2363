"""The method registry: built-in methods by name, plus plugins from the entry-point group
``graspbench.methods`` (each entry point names a :class:`Method` subclass)."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from importlib.metadata import entry_points

from .base import Method

ENTRY_POINT_GROUP = "graspbench.methods"
# The subpackages that hold the built-in methods: adapters of external solvers and our own methods
# (``compiled`` holds kernels, no methods).
METHOD_PACKAGES = ("adapters", "native")

_registry: dict[str, type[Method]] = {}
_loaded = False
plugin_errors: list[str] = []  # one line per plugin that could not be loaded


class UnknownMethodError(KeyError):
    def __str__(self) -> str:
        return str(self.args[0])


def register(method: type[Method]) -> type[Method]:
    """Register a method class (usable as a decorator); a name may be registered once."""
    _load()
    return _add(method)


def _add(method: type[Method]) -> type[Method]:
    if not (isinstance(method, type) and issubclass(method, Method)) or not getattr(method, "name", ""):
        raise TypeError(f"{method!r} is not a Method subclass with a name")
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
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            _add(ep.load())
        except Exception as err:  # a broken plugin must not take the suite down
            plugin_errors.append(f"plugin {ep.name!r} ({ep.value}): {type(err).__name__}: {err}")
    return _registry


def all_methods() -> dict[str, type[Method]]:
    """Every registered method class by name (built-ins first, then plugins)."""
    return dict(_load())


def get_method(name: str) -> type[Method]:
    methods = _load()
    if name not in methods:
        raise UnknownMethodError(f"unknown method {name!r} (known: {', '.join(methods)})")
    return methods[name]


def reload_plugins() -> None:
    """Forget the registry so the next lookup rediscovers entry points (for tests)."""
    global _loaded
    _registry.clear()
    plugin_errors.clear()
    _loaded = False
