"""`graspbench check-method` passes for every shipped method (issue 3, done-when)."""

import pytest
from graspbench.methods import all_methods
from graspbench.runners import checking
from graspbench.runners.battery import run_battery

# Every method at its defaults, plus paper-dual run tight.
BATTERY_OPTIONS = {"paper-dual": {}, "paper-dual-tight": {"eps": "1e-10", "alpha": "0.5"}}
# The check's one rule judges every method at its accuracy preset (mid without one). The paper's
# methods have none: their stop ||dlam|| < eps = 1e-4 leaves errors of 1e-4 to 1e-2, which is the
# low preset's check, so they are judged there (check-method --rtol 1e-2); run tight, at mid.
BATTERY_RTOL = {"paper-dual": checking.tolerance("low"), "paper-dual-exact": checking.tolerance("low")}


@pytest.mark.parametrize("name", [*sorted(all_methods()), "paper-dual-tight"])
def test_every_shipped_method_passes_the_battery(name):
    cls = all_methods()[name.removesuffix("-tight")]
    if not cls.available():
        pytest.skip(f"{name}: solver not installed")
    options = cls.resolve_options(BATTERY_OPTIONS.get(name, {}))
    failures = [f"{r.check}: {r.detail}" for r in run_battery(cls, options, BATTERY_RTOL.get(name)) if not r.passed]
    assert not failures, failures


def test_the_paper_dual_at_its_own_stop_fails_the_mid_check() -> None:
    """A method's own eps never loosens the check: at mid, the paper's 1e-4 stop is not accurate enough."""
    cls = all_methods()["paper-dual"]
    results = run_battery(cls, cls.resolve_options({}))
    assert not all(r.passed for r in results)
