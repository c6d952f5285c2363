"""``graspbench list methods|families [--json]``."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from graspbench.methods import plugin_errors

from ..catalog import method_rows


def add_parser(sub: Any) -> None:
    p = sub.add_parser("list", help="list methods or problem families")
    p.add_argument("what", choices=["methods", "families"], help="what to list")
    p.add_argument("--json", action="store_true", help="a JSON list")
    p.set_defaults(handler=run)


def list_families(as_json: bool) -> int:
    from graspbench.problems.families import describe_families
    from graspbench.problems.sets import describe_sets

    rows = describe_families()
    sets = describe_sets()
    if as_json:
        print(json.dumps([*rows, *sets], indent=2))
        return 0
    for r in rows:
        n = r["n"] if isinstance(r["n"], int) else f"{r['n'][0]}..{r['n'][1]}"
        kind = ", trajectory" if r["trajectory"] else ""
        print(f"{r['name']}  (n {n}, mu {r['mu']}{kind}): {r['description']}")
        for key, p in r["parameters"].items():
            print(f"    {key} = {p['default']!r}: {p['meaning']}")
    if sets:
        print("\nproblem sets (problems/sets/; run one with --set NAME):")
    for r in sets:
        lo, hi = r["n"]
        mu_lo, mu_hi = r["mu"]
        mu = f"{mu_lo:g}" if mu_lo == mu_hi else f"{mu_lo:g}..{mu_hi:g}"
        trajectories = f", {r['trajectory_cases']} trajectories" if r["trajectory_cases"] else ""
        refs = r["references"]
        print(
            f"{r['name']}  (set: {r['problems']} problems in {r['cases']} cases{trajectories}, n {lo}..{hi}, "
            f"mu {mu}): {r['description']}"
        )
        print(f"    source: {r['source']}; licence: {r['licence']}")
        print(f"    references: {refs['verified']} verified, {refs['disputed']} disputed; made by: {r['command']}")
    return 0


MODEL_LETTERS = {"soft": "s", "normal_bounds": "b", "torque_limits": "t"}


def run(args: argparse.Namespace) -> int:
    if args.what == "families":
        return list_families(args.json)
    rows = method_rows()
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        width = max(len(r["name"]) for r in rows)
        # supports: s = soft-finger contacts, b = normal-force bounds, t = joint-torque rows ("-": point only)
        print(f"{'method':<{width}}  cone     objective   family            avail  warm  models  description")
        for r in rows:
            avail = "yes" if r["available"] else "no"
            warm = "yes" if r["warm_start"] else "no"
            models = "".join(MODEL_LETTERS[f] for f in r["supports"]) or "-"
            print(
                f"{r['name']:<{width}}  {r['cone']:<8} {r['objective']:<11} {r['family']:<17} {avail:<6} {warm:<5} "
                f"{models:<7} {r['description']}"
            )
        print("models: s soft-finger contacts (torsion), b normal-force bounds, t joint-torque rows; "
              "- point contacts only (other cells: unsupported)")
    for line in plugin_errors:
        print(f"warning: {line}", file=sys.stderr)
    return 0
