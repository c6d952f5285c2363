"""numba's on-disk cache never runs old machine code: a compiled function links in the code of the
compiled functions it calls, so its cache is keyed on every source it may call (methods.compiled.jit)."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("numba")

DEPENDENCY = "from graspbench.methods.compiled.jit import njit\n\n\n@njit(cache=True)\ndef value():\n    return {}\n"
DEPENDANT = (
    "from graspbench.methods.compiled.jit import njit\n\nfrom .dep import value\n\n\n"
    "@njit(cache=True)\ndef twice():\n    return 2 * value()\n"
)
PROBE = (
    "import json\nfrom kernelpkg.user import twice\n"
    "print(json.dumps({'value': twice(), 'hits': sum(twice.stats.cache_hits.values())}))\n"
)


def _run(root: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(root), "NUMBA_CACHE_DIR": str(root / "cache")}
    proc = subprocess.run([sys.executable, "-c", PROBE], cwd=root, env=env, capture_output=True, text=True,
                          timeout=300, check=True)  # fmt: skip
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_editing_a_kernel_dependency_recompiles_its_dependant(tmp_path: Path) -> None:
    package = tmp_path / "kernelpkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "dep.py").write_text(DEPENDENCY.format(1))
    (package / "user.py").write_text(DEPENDANT)
    assert _run(tmp_path) == {"value": 2, "hits": 0}  # compiled and saved
    assert _run(tmp_path) == {"value": 2, "hits": 1}  # loaded from the cache: the cache is in use
    # only the dependency changes; the dependant's own file (numba's key) is untouched
    (package / "dep.py").write_text(DEPENDENCY.format(5))
    assert _run(tmp_path) == {"value": 10, "hits": 0}


def test_every_compiled_module_caches_under_the_key_of_its_sources() -> None:
    from graspbench.methods.compiled import jit

    folder = Path(jit.__file__).resolve().parent
    sources = {path.name for path in jit.kernel_sources(folder)}
    assert {path.name for path in folder.glob("*.py")} | {"setup_kernel.py"} <= sources
    keyed = jit.cache_dir(folder)
    assert keyed.name == jit.source_key(folder)
    checked = 0
    for path in sorted(folder.glob("*.py")):
        module = importlib.import_module(f"graspbench.methods.compiled.{path.stem}")
        for value in vars(module).values():
            cache = getattr(value, "_cache", None)
            own = getattr(getattr(value, "py_func", None), "__module__", None) == module.__name__
            if own and getattr(cache, "_cache_path", None):
                assert Path(cache._cache_path).parent == keyed, (path.name, value.py_func.__name__)
                checked += 1
    assert checked > 40  # the kernels, the batch loops and the lanes
