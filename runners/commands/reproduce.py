"""``graspbench reproduce-paper``: the paper's Examples 1-3, ours beside the paper's."""

from __future__ import annotations

import argparse
import json
from typing import Any

from ..reproduction import reproduce


def format_report(data: dict[str, Any]) -> str:
    lines = [
        f"Cornella et al. (2006), m = {data['faces']} outer pyramid, mu = {data['mu']}, "
        f"alpha = {data['alpha']}, eps = {data['eps']:g}, lambda0 = 0",
        "",
        "example  steps (paper)   ||f_c||  (paper)     pyramid optimum  exact-cone optimum",
    ]
    for ex in data["examples"][:2]:
        lines.append(
            f"{ex['example']:>7}  {ex['steps']:>5} ({ex['paper']['steps']:>4})   "
            f"{ex['objective']:>7.4f} ({ex['paper']['objective']:>7.4f})   {ex['pyramid_optimum']:>15.5f}  "
            f"{ex['exact_optimum']:>18.5f}"
        )
    for ex in data["examples"][:2]:
        ours = "  ".join("[" + " ".join(f"{round(v, 2) + 0.0:5.2f}" for v in f) + "]" for f in ex["forces"])
        paper = "  ".join("[" + " ".join(f"{v:5.2f}" for v in f) + "]" for f in ex["paper"]["forces"])
        lines += ["", f"Example {ex['example']} forces [fn ft1 ft2]", f"  ours : {ours}", f"  paper: {paper}"]
    ex3 = data["examples"][2]
    lines += [
        "",
        f"Example 3: 100-step rotation, warm-started: mean {ex3['steps']:.1f} steps, max {ex3['max_steps']} "
        f"(paper: mean {ex3['paper']['steps']}, max {ex3['paper']['max_steps']}; a different starting pose, "
        "so no match is claimed); every step "
        + ("converged" if ex3["status"] == "optimal" else "did NOT converge"),
        f"  {ex3['starting_pose']}",
    ]
    return "\n".join(lines)


def add_parser(sub: Any) -> None:
    p = sub.add_parser("reproduce-paper", help="the paper's Examples 1-3, ours beside the paper's")
    p.add_argument("--json", action="store_true", help="one JSON object")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    data = reproduce()
    print(json.dumps(data, indent=2) if args.json else format_report(data))
    return 0 if all(ex["status"] == "optimal" for ex in data["examples"]) else 1
