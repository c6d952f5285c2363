"""``graspbench.run_sweep`` calls the sweep engine directly (a request in, an outcome out), not the
command line: its keywords are the engine's, and a sweep that cannot run says why."""

from __future__ import annotations

from pathlib import Path

import pytest
from graspbench.methods.registry import reload_plugins
from graspbench.runners import api, cli, worker

SMALL = {"methods": ["qp-clarabel"], "families": "pinch", "faces": [4], "pyramids": "outer", "problems_per_cell": 1,
         "repeats": 1}  # fmt: skip


@pytest.fixture(autouse=True)
def _clean():
    yield
    reload_plugins()
    worker._state.update(initialized=False, prepared={})


def test_run_sweep_overwrites_and_never_goes_through_the_cli(tmp_path: Path, monkeypatch) -> None:
    def no_cli(*args, **kwargs):
        raise AssertionError("run_sweep went through the command line")

    monkeypatch.setattr(cli, "main", no_cli)
    out = tmp_path / "run"
    first = api.run_sweep("quick", out=out, jobs=1, **SMALL)
    again = api.run_sweep("quick", out=out, jobs=1, overwrite=True, **SMALL)  # once "unrecognized arguments: True"
    assert len(first) == len(again) == 1 and set(again.status) == {"optimal"}
    assert list(again.faces) == [4]


def test_run_sweep_errors_carry_their_one_line_reason(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="--faces expects integers"):
        api.run_sweep("quick", out=tmp_path / "a", **{**SMALL, "faces": "four"})
    assert not (tmp_path / "a").exists()
    with pytest.raises(ValueError, match="already holds a run"):
        api.run_sweep("quick", out=tmp_path / "b", jobs=1, **SMALL)
        api.run_sweep("quick", out=tmp_path / "b", jobs=1, **SMALL)
    with pytest.raises(ValueError, match="unknown settings colour"):
        api.run_sweep("quick", colour="red")
