"""``graspbench check-method NAME``: a conformance battery for any method, built-in or plugin (the
battery itself, run check by check in workers, is ``runners.battery``).

Checks: agreement with the references on fixed grasps at several m and both pyramids; never
``optimal`` on a grasp that cannot hold its wrench; a rank-deficient G; warm start gives the same
answer; inputs are not mutated; two cold solves agree exactly. The references are ``qp-clarabel``
(pyramid) and ``socp-clarabel`` (exact cone) at high accuracy; scoring is ``runners.scoring``.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from typing import Any

import numpy as np
from graspbench.methods import get_method

from ..battery import run_battery_isolated
from ..errors import UsageError
from ..options import parse_key_values
from .solve import add_time_limit, check_time_limit


def add_parser(sub: Any) -> None:
    p = sub.add_parser("check-method", help="run the conformance battery on a method")
    p.add_argument("name", help="method name")
    p.add_argument("--option", action="append", metavar="KEY=VALUE", help="a method option (repeatable)")
    p.add_argument("--rtol", type=float, default=None, help="relative objective tolerance (default from accuracy)")
    p.add_argument("--json", action="store_true", help="a JSON list of checks")
    add_time_limit(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:

    method_cls = get_method(args.name)
    options = method_cls.resolve_options(parse_key_values(args.option))
    time_limit = check_time_limit(args.time_limit)
    if args.rtol is not None and not (np.isfinite(args.rtol) and args.rtol > 0):
        raise UsageError(f"--rtol must be a finite number > 0, got {args.rtol!r}")
    if not method_cls.available():
        raise UsageError(f"method {method_cls.name!r} needs {', '.join(method_cls.requires)}, not installed")
    results = run_battery_isolated(method_cls, options, args.rtol, time_limit)
    if args.json:
        print(json.dumps([asdict(r) for r in results], indent=2))
    else:
        for r in results:
            print(f"{'PASS' if r.passed else 'FAIL'}  {r.check}" + (f"\n      {r.detail}" if r.detail else ""))
        print(f"{sum(r.passed for r in results)} passed, {sum(not r.passed for r in results)} failed")
    return 0 if all(r.passed for r in results) else 1
