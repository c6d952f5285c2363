"""``graspbench check-method NAME``: a conformance battery for any method, built-in or plugin (the
battery itself, run check by check in workers, is ``runners.battery``).

Each check is titled by the rule it enforces; the rules and the statuses each accepts are listed
in ``runners.battery``'s docstring (and ``methods/README.md``).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from typing import Any

import numpy as np
from graspbench.methods import installed_method

from ..battery import run_battery_isolated
from ..errors import UsageError
from ..options import parse_key_values
from .solve import add_plugin, add_time_limit, check_time_limit, load_plugin_args


def add_parser(sub: Any) -> None:
    p = sub.add_parser("check-method", help="run the conformance battery on a method")
    p.add_argument("name", help="method name")
    p.add_argument("--option", action="append", metavar="KEY=VALUE", help="a method option (repeatable)")
    p.add_argument("--rtol", type=float, default=None, help="relative objective tolerance (default from accuracy)")
    p.add_argument("--json", action="store_true", help="a JSON list of checks")
    add_time_limit(p)
    add_plugin(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:

    load_plugin_args(args)
    method_cls = installed_method(args.name)
    options = method_cls.resolve_options(parse_key_values(args.option))
    time_limit = check_time_limit(args.time_limit)
    if args.rtol is not None and not (np.isfinite(args.rtol) and args.rtol > 0):
        raise UsageError(f"--rtol must be a finite number > 0, got {args.rtol!r}")
    results = run_battery_isolated(method_cls, options, args.rtol, time_limit)
    if args.json:
        print(json.dumps([asdict(r) for r in results], indent=2))
    else:
        for r in results:
            print(f"{'PASS' if r.passed else 'FAIL'}  {r.check}" + (f"\n      {r.detail}" if r.detail else ""))
        print(f"{sum(r.passed for r in results)} passed, {sum(not r.passed for r in results)} failed")
    return 0 if all(r.passed for r in results) else 1
