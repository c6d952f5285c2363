"""Importing one part of graspbench loads that part alone: the root package loads its API lazily."""

from __future__ import annotations

import json
import subprocess
import sys

PROBE = (
    "import json, sys\nimport graspbench.problems\n"
    "print(json.dumps(sorted(m for m in sys.modules if m.startswith('graspbench'))))\n"
    "import graspbench\nprint(json.dumps([graspbench.solve.__module__, graspbench.Result.__name__]))\n"
)


def test_import_graspbench_problems_loads_problems_alone() -> None:
    proc = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=600, check=True)
    loaded, api = (json.loads(line) for line in proc.stdout.splitlines())
    assert [m for m in loaded if m != "graspbench" and not m.startswith("graspbench.problems")] == []
    assert api == ["graspbench.runners.api", "Result"]  # the API is still there on first use


def test_an_unknown_attribute_of_the_root_package_is_an_attribute_error() -> None:
    import graspbench
    import pytest

    with pytest.raises(AttributeError, match="no attribute 'nonexistent'"):
        graspbench.nonexistent  # noqa: B018
    assert {"solve", "run_sweep", "list_methods"} <= set(dir(graspbench))
