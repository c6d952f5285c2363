"""``graspbench bench``: the performance targets, each measured side by side in one run (the
targets are the library's ``runners.bench``; this is its command line).

``--only GROUP[,GROUP]`` measures some groups (adapters, pyramid, batch, exact, realtime);
``--readme FILE`` writes the table between FILE's bench markers.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ..bench.measure import Target
from ..bench.readme import format_targets, replace_generated, targets_json, targets_markdown
from ..bench.suite import GROUPS, check_groups, run_targets
from ..errors import UsageError


def machine_line() -> str:
    import os
    import platform

    from .run import cpu_model, git_commit

    git = git_commit()
    commit = (git.get("commit") or "unknown")[:10] + (" (dirty)" if git.get("dirty") else "")
    return f"{cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, commit {commit}"


def add_parser(sub: Any) -> None:
    p = sub.add_parser("bench", help="measure the performance targets side by side")
    p.add_argument("--json", action="store_true", help="a JSON list of {target, measured, goal, met}")
    p.add_argument("--quick", action="store_true", help="fewer repeats and cells (a smoke run, not the figures)")
    p.add_argument("--only", metavar="GROUP[,GROUP]", help=f"only these groups of targets ({', '.join(GROUPS)})")
    p.add_argument("--readme", metavar="FILE", help="write the targets as a table between FILE's bench markers")
    p.add_argument("--from-json", metavar="FILE", help="with --readme: take the targets from a saved --json output")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    only = None
    if args.only:
        try:
            only = check_groups(part.strip() for part in args.only.split(","))
        except ValueError as err:
            raise UsageError(str(err)) from None

    if args.from_json:
        if not args.readme:
            raise UsageError("--from-json needs --readme FILE")
        try:
            rows, machine = json.loads(Path(args.from_json).read_text()), "the machine of the saved run"
        except (OSError, ValueError) as err:
            raise UsageError(f"{args.from_json}: cannot read bench targets ({err})") from None
    else:
        rows, machine = targets_json(run_targets(args.quick, only)), machine_line()
    if args.readme:
        path = Path(args.readme)
        try:
            path.write_text(replace_generated(path.read_text(), targets_markdown(rows, machine)))
        except (OSError, ValueError) as err:
            raise UsageError(f"{path}: {err}") from None
        print(f"wrote the bench table into {path}")
    elif args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(format_targets([Target(**{**r, "goal": float("nan") if r["goal"] is None else r["goal"]}) for r in rows]))
    return 0
