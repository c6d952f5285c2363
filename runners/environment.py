"""The facts about the machine and the software a run's manifest records: package versions, the CPU
model and state, the BLAS pools, the git commit, each worker's calibration drift."""

from __future__ import annotations

import datetime as dt
import importlib.metadata
import platform
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from graspbench.methods import all_methods

from .timing import CALIBRATION_DRIFT_LIMIT, CALIBRATION_SOLVE

VERSIONED = (
    "graspbench", "numpy", "scipy", "clarabel", "osqp", "proxsuite", "piqp", "daqp", "quadprog", "highspy",
    "scs", "cvxpy", "numba", "pandas", "threadpoolctl", "dask", "distributed", "pyarrow",
)  # fmt: skip



def versions() -> dict[str, str]:
    names = set(VERSIONED)
    mapping = importlib.metadata.packages_distributions()
    for cls in all_methods().values():
        for module in cls.requires:
            names.update(mapping.get(module.split(".")[0], []))
    out = {}
    for name in sorted(names):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return out


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def cpu_state() -> dict[str, Any]:
    """What the OS exposes of the CPU's state now: the frequency governor, the current frequency of
    each core (cpufreq, else /proc/cpuinfo) and the thermal throttle counters; None where absent."""
    base = Path("/sys/devices/system/cpu")

    def read(path: Path) -> str | None:
        try:
            return path.read_text().strip()
        except OSError:
            return None

    cores = sorted(base.glob("cpu[0-9]*"), key=lambda p: int(p.name[3:])) if base.is_dir() else []
    frequencies = [read(core / "cpufreq" / "scaling_cur_freq") for core in cores]
    mhz = [int(f) / 1000 for f in frequencies if f and f.isdigit()]
    if not mhz:
        cpuinfo = read(Path("/proc/cpuinfo")) or ""
        mhz = [float(line.split(":")[1]) for line in cpuinfo.splitlines() if line.startswith("cpu MHz")]
    throttles = [read(core / "thermal_throttle" / "core_throttle_count") for core in cores]
    counts = [int(t) for t in throttles if t and t.isdigit()]
    return {
        "governor": read(base / "cpu0" / "cpufreq" / "scaling_governor"),
        "frequency_mhz": mhz or None,
        "throttle_count": sum(counts) if counts else None,
    }


def calibration_summary(calibrations: Mapping[str, Mapping[str, Any]]) -> dict[str, Any] | None:
    """Each worker's calibration solve at its start and after its last cells, the drift between
    them, and whether any moved by more than ``CALIBRATION_DRIFT_LIMIT`` (the run's timings are
    then suspect: the machine changed speed while it ran)."""
    if not calibrations:
        return None
    workers = []
    for worker, cal in sorted(calibrations.items()):
        drift = cal["last_s"] / cal["first_s"] - 1.0 if cal["first_s"] > 0 else None
        workers.append({"worker": worker, **cal, "drift": drift})
    drifts = [abs(w["drift"]) for w in workers if w["drift"] is not None]
    worst = max(drifts) if drifts else None
    return {
        "solve": CALIBRATION_SOLVE,
        "workers": workers,
        "max_abs_drift": worst,
        "limit": CALIBRATION_DRIFT_LIMIT,
        "flagged": worst is not None and worst > CALIBRATION_DRIFT_LIMIT,
    }


def git_commit() -> dict[str, Any]:
    root = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=root, capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    if commit.returncode != 0:
        return {"commit": None, "dirty": None}
    return {"commit": commit.stdout.strip(), "dirty": bool(dirty.stdout.strip())}


def blas_info() -> list[dict[str, Any]]:
    from threadpoolctl import threadpool_info

    return [{k: v for k, v in pool.items() if k != "filepath"} for pool in threadpool_info()]


def now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
