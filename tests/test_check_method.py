"""`graspbench check-method` passes for every shipped method (issue 3, done-when)."""

import pytest
from graspbench.methods import all_methods
from graspbench.runners.battery import run_battery

# Every method at its defaults (paper-dual's tolerance follows its eps), plus paper-dual run tight.
BATTERY_OPTIONS = {"paper-dual": {}, "paper-dual-tight": {"eps": "1e-10", "alpha": "0.5"}}


@pytest.mark.parametrize("name", [*sorted(all_methods()), "paper-dual-tight"])
def test_every_shipped_method_passes_the_battery(name):
    cls = all_methods()[name.removesuffix("-tight")]
    if not cls.available():
        pytest.skip(f"{name}: solver not installed")
    options = cls.resolve_options(BATTERY_OPTIONS.get(name, {}))
    failures = [f"{r.check}: {r.detail}" for r in run_battery(cls, options) if not r.passed]
    assert not failures, failures
