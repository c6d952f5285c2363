"""``graspbench run``: a sweep into a run store; ``graspbench export``: the store as one table.

    graspbench run [--config FILE] [--methods A,B|GLOB] [--families F,G] [--faces 4,8,16]
                   [--pyramids outer,inner] [--n 3,4,6] [--mu 0.3,0.6] [--problems-per-cell K]
                   [--seed S] [--accuracy low|mid|high] [--repeats R] [--time-limit SECONDS]
                   [--jobs N] [--dask ADDRESS] [--out DIR] [--resume] [--overwrite] [--quiet]
    graspbench export RUN --format csv|parquet [--out FILE]

The run happens in two phases over the same workers: the references of every problem (cached in
the store), then the cells. Each finished task is committed on its own; Ctrl-C (or SIGTERM) stops
the workers and leaves the store consistent for ``--resume``.
"""

from __future__ import annotations

import argparse
from typing import Any

from .. import store as store_mod
from ..engine import OVERRIDE_KEYS, SweepError, SweepRequest, resolve_config, run_sweep
from ..environment import cpu_model, git_commit  # noqa: F401  (the bench command takes them from here)
from ..errors import UsageError
from ..store import StoreError


def add_parser(sub: Any) -> None:
    p = sub.add_parser("run", help="run a benchmark sweep into a run store")
    p.add_argument("--config", help="sweep file (a path or a name in runners/configs/; default quick.toml)")
    p.add_argument("--methods", help="comma-separated method names, globs or method families")
    p.add_argument("--families", help="comma-separated problem families (see 'graspbench list families')")
    p.add_argument(
        "--set",
        action="append",
        dest="sets",
        metavar="DIR|NAME",
        help="run a problem set (a folder with manifest.json, or a committed set's name; repeatable); "
        "every case of each; without --families only the sets run (and --families without --set runs no set)",
    )
    p.add_argument("--set-cases", type=int, dest="set_cases", help="cases taken from each set (0: all)")
    p.add_argument("--faces", help="comma-separated face counts m")
    p.add_argument("--pyramids", help="outer, inner or both (comma-separated)")
    p.add_argument("--n", help="comma-separated contact counts")
    p.add_argument("--mu", help="comma-separated friction coefficients")
    p.add_argument("--problems-per-cell", type=int, dest="problems_per_cell", help="problems per grid point")
    p.add_argument("--seed", type=int, help="generation seed")
    p.add_argument("--accuracy", choices=["low", "mid", "high"], help="the accuracy preset")
    p.add_argument("--repeats", type=int, help="timed repeats per cell (after one warm-up)")
    p.add_argument("--time-limit", type=float, dest="time_limit", help="seconds per solve")
    p.add_argument("--jobs", type=int, help="local worker processes")
    p.add_argument("--dask", metavar="ADDRESS", help="run the cells on an existing Dask scheduler")
    p.add_argument("--out", help="run folder (default results/runs/run-<date>-<time>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out, skipping finished cells")
    p.add_argument("--overwrite", action="store_true", help="discard what --out holds and start again")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=run)

    e = sub.add_parser("export", help="export a run's results as one table (one row per cell)")
    e.add_argument("run_dir", metavar="RUN", help="the run folder")
    e.add_argument("--format", choices=["csv", "parquet"], default="csv", help="csv (default) or parquet")
    e.add_argument("--out", help="output file (default RUN/results.<format>)")
    e.set_defaults(handler=run_export)



def request_of(args: argparse.Namespace) -> SweepRequest:
    """The flags as the engine's request."""
    return SweepRequest(
        config=getattr(args, "config", None),
        overrides={key: getattr(args, key, None) for key in OVERRIDE_KEYS},
        out=getattr(args, "out", None),
        resume=bool(getattr(args, "resume", False)),
        overwrite=bool(getattr(args, "overwrite", False)),
        quiet=bool(getattr(args, "quiet", False)),
        dask=getattr(args, "dask", None),
    )


def _resolve_config(args: argparse.Namespace, recorded: Any) -> dict[str, Any]:
    """The effective configuration of these flags (``engine.resolve_config``)."""
    return resolve_config(request_of(args), recorded)


def run(args: argparse.Namespace) -> int:
    try:
        return run_sweep(request_of(args)).exit_status
    except SweepError as err:
        raise UsageError(str(err)) from None


def run_export(args: argparse.Namespace) -> int:
    try:
        target = store_mod.export(args.run_dir, args.format, args.out)
    except (StoreError, OSError) as err:
        raise UsageError(str(err)) from None
    print(target)
    return 0


__all__ = ["add_parser", "run", "run_export"]
