"""The package layout: the layering (problems <- methods <- runners; report reads tables), no
module importing another package's private (underscore) module, and the homes in ``methods``
(adapters of external solvers, our own methods, compiled code)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from graspbench.methods import Method
from graspbench.methods.registry import builtin_methods

ROOT = Path(__file__).resolve().parent.parent
# The repository's folders and the packages they are installed as.
FOLDERS = {"problems": "graspbench.problems", "methods": "graspbench.methods", "runners": "graspbench.runners",
           "report": "graspbench.report", "tests": "tests"}
# Every built-in method and its home (``graspbench list methods`` before the layout moved them).
OURS = ("dual-active-set", "dual-bb", "dual-exact-fista", "dual-exact-newton", "dual-fista", "dual-safe-step",
        "kkt-enum", "paper-dual", "paper-dual-exact", "socp-ipm")
ADAPTERS = ("lp-max-normal", "lp-sum-normal", "qp-clarabel", "qp-cvxpy", "qp-daqp", "qp-highs", "qp-osqp", "qp-piqp",
            "qp-proxqp", "qp-quadprog", "socp-clarabel", "socp-cvxpy", "socp-max-normal", "socp-scs", "socp-sum-normal",
            "qp-margin", "socp-margin")
BUILT_IN = {**dict.fromkeys(OURS, "native"), **dict.fromkeys(ADAPTERS, "adapters")}
# What each layer may import of graspbench (beyond itself).
ALLOWED = {
    "graspbench.problems": set(),
    "graspbench.methods": {"graspbench.problems"},
    "graspbench.report": {"graspbench.problems"},
}


def module_name(path: Path) -> str:
    """The dotted name a file is imported as (``runners/_package`` is ``graspbench`` itself)."""
    parts = path.relative_to(ROOT).with_suffix("").parts
    if parts[:2] == ("runners", "_package"):
        parts = ("graspbench", *parts[2:]) if len(parts) > 2 else ("graspbench",)
    else:
        parts = (*FOLDERS[parts[0]].split("."), *parts[1:])
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def package_of(name: str, path: Path) -> str:
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


def imports_of(source: str, package: str) -> list[tuple[str, list[str], int]]:
    """(absolute module, names imported from it, line) for each import in ``source``, a module of
    ``package``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(alias.name, [], node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            found.append((target, [alias.name for alias in node.names], node.lineno))
    return found


def _files() -> list[Path]:
    return sorted(p for folder in FOLDERS for p in (ROOT / folder).rglob("*.py"))


def _is_module(dotted: str) -> bool:
    """Whether ``graspbench.x.y`` names a module or package of the repository."""
    parts = dotted.split(".")
    if parts[0] != "graspbench" or len(parts) < 2 or f"graspbench.{parts[1]}" not in FOLDERS.values():
        return False
    base = ROOT.joinpath(parts[1], *parts[2:])
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def private_imports(source: str, package: str) -> list[str]:
    """Each import in ``source`` (a module of ``package``) of an underscore module that lies
    outside ``package``."""
    found = []
    for target, names, line in imports_of(source, package):
        # From a package, an underscore name is its private module (or a private name of the package).
        from_package = _is_module(target) and (ROOT.joinpath(*target.split(".")[1:]) / "__init__.py").is_file()
        modules = [target] + [
            f"{target}.{n}" for n in names if _is_module(f"{target}.{n}") or (from_package and n.startswith("_"))
        ]
        for module in modules:
            parts = module.split(".")
            private = [i for i, part in enumerate(parts) if part.startswith("_") and part != "__future__"]
            if private and ".".join(parts[: private[0]]) != package:
                found.append(f"line {line}: {module}")
    return found


@pytest.mark.parametrize("path", _files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_import_of_another_packages_private_module(path: Path) -> None:
    found = private_imports(path.read_text(), package_of(module_name(path), path))
    assert not found, f"{path.relative_to(ROOT)} imports private modules of other packages: {found}"


def test_the_private_import_scan_can_fail() -> None:
    """The scan on the kinds of import this layout removed, and on imports it allows."""
    compiled, runners = "graspbench.methods.compiled", "graspbench.runners"
    assert private_imports("from graspbench.problems._probe import LANES\n", compiled)
    assert private_imports("from graspbench.methods.adapters._probe import cone_data\n", runners)
    assert private_imports("from ..adapters._probe import x\n", compiled)
    assert private_imports("from graspbench.methods import _kernels\n", runners)
    assert private_imports("from graspbench.methods import compiled\nimport graspbench.problems._probe\n", runners)
    assert not private_imports("from ._probe import x\nfrom . import kernels\n", compiled)
    assert not private_imports("from graspbench.methods.compiled import kernels\n", runners)


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_layering(package: str) -> None:
    folder = next(f for f, p in FOLDERS.items() if p == package)
    for path in sorted((ROOT / folder).rglob("*.py")):
        extra = layers_imported(path.read_text(), package_of(module_name(path), path)) - ALLOWED[package]
        assert not extra, f"{path.relative_to(ROOT)} imports {sorted(extra)}"


def layers_imported(source: str, package: str) -> set[str]:
    """The other graspbench layers (``graspbench.x``) a module of ``package`` imports."""
    layer = ".".join(package.split(".")[:2])
    return {
        ".".join(target.split(".")[:2])
        for target, _, _ in imports_of(source, package)
        if target.startswith("graspbench.") and not target.startswith(layer)
    }


def test_the_layering_scan_can_fail() -> None:
    source = "from graspbench.runners.store import Store\ndef f():\n    import graspbench.methods\n"
    assert layers_imported(source, "graspbench.report") == {"graspbench.runners", "graspbench.methods"}
    assert layers_imported("from ...runners import cli\n", "graspbench.methods.native") == {"graspbench.runners"}
    assert not layers_imported("from ..base import Method\n", "graspbench.methods.adapters")


def test_methods_live_in_adapters_or_native() -> None:
    """Every built-in method is an external solver's adapter or one of ours; the compiled layer
    defines no classes (kernels, their codes and the numba mechanism only)."""
    methods = builtin_methods()
    homes = {cls.name: cls.__module__.split(".")[2] for cls in methods}
    assert homes == BUILT_IN
    for cls in methods:
        assert issubclass(cls, Method) and not cls.__module__.split(".")[-1].startswith("_")
    for path in (ROOT / "methods" / "compiled").glob("*.py"):
        assert not any(isinstance(node, ast.ClassDef) for node in ast.walk(ast.parse(path.read_text()))), path


def test_every_code_package_is_in_the_wheel() -> None:
    """A subpackage missing from pyproject's packages installs editable but not from the wheel
    (runners/bench was: `graspbench` failed at import outside the checkout)."""
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    listed = set(config["packages"])
    folders = {"problems": "graspbench.problems", "methods": "graspbench.methods", "runners": "graspbench.runners",
               "report": "graspbench.report"}  # fmt: skip
    for folder, name in folders.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            parts = init.parent.relative_to(ROOT / folder).parts
            if parts and parts[0] == "_package":
                continue
            assert ".".join((name, *parts)) in listed, f"{init.parent} is not in pyproject's packages"
