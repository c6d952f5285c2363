"""Dask as people deploy it: a LocalCluster of process workers under nannies (daemonic
processes, as ``dask worker ADDR`` starts them). Each cell's isolation is a subprocess there."""

from __future__ import annotations

import pytest
from graspbench.methods.registry import reload_plugins
from graspbench.runners import worker
from graspbench.runners.cli import main
from graspbench.runners.store import load_results

pytestmark = pytest.mark.slow  # a sweep on a Dask cluster

SMALL = ["--methods", "qp-clarabel,socp-clarabel", "--families", "paper", "--faces", "4", "--pyramids", "outer"]
SMALL += ["--repeats", "1", "--time-limit", "10", "--quiet"]


@pytest.fixture(autouse=True)
def _clean_registry():
    yield
    reload_plugins()
    worker._state.update(initialized=False, prepared={})


def test_a_sweep_on_process_workers_under_a_nanny(tmp_path) -> None:
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, processes=True, threads_per_worker=1, dashboard_address=None) as cluster:
        out = tmp_path / "dask"
        code = main(["run", *SMALL, "--dask", cluster.scheduler_address, "--out", str(out)])
    assert code == 0
    frame, _ = load_results(out)
    assert len(frame) == 4
    assert set(frame["status"]) == {"optimal"}, frame["message"].tolist()
