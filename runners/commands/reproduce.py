"""``graspbench reproduce-paper``: the paper's Examples 1-3, ours beside the paper's."""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np
from graspbench.methods import Status, get_method
from graspbench.problems import build_formulation
from graspbench.problems.paper import PAPER_EPS, PAPER_FACES, PAPER_RESULTS, PAPER_STEP, paper_example, paper_rotation

STARTING_POSE = (
    "Example 3 (not given in the paper): contact plane vertical, unit weight in that plane starting "
    "along -y, object turned clockwise about z in 100 steps; lambda warm-started from the previous step"
)


def _solve(name: str, formulation: Any, warm: Any = None, **options: Any) -> Any:
    cls = get_method(name)
    return cls().solve(formulation, cls.resolve_options(options), warm)


def _norm(result: Any) -> float | None:
    return float(np.linalg.norm(result.forces)) if result.status is Status.OPTIMAL else None


def reproduce(backend: str = "numpy") -> dict[str, Any]:
    options = {"alpha": PAPER_STEP, "eps": PAPER_EPS, "backend": backend}
    examples = []
    for number in (1, 2):
        formulation = build_formulation(paper_example(number), PAPER_FACES, "outer")
        ours = _solve("paper-dual", formulation, **options)
        examples.append(
            {
                "example": number,
                "status": str(ours.status),
                "steps": ours.iterations,
                "objective": _norm(ours),
                "forces": None if ours.forces is None else ours.forces.reshape(-1, 3).tolist(),
                "pyramid_optimum": _norm(_solve("qp-clarabel", formulation)),
                "exact_optimum": _norm(_solve("socp-clarabel", build_formulation(paper_example(number), PAPER_FACES))),
                "paper": PAPER_RESULTS[number],
            }
        )
    steps, statuses, objectives, warm = [], [], [], None
    for problem in paper_rotation():
        result = _solve("paper-dual", build_formulation(problem, PAPER_FACES, "outer"), warm, **options)
        steps.append(result.iterations)
        statuses.append(str(result.status))
        objectives.append(_norm(result))
        warm = result.warm_state
    examples.append(
        {
            "example": 3,
            "status": "optimal" if all(s == "optimal" for s in statuses) else "failed",
            "steps": float(np.mean(steps)),
            "max_steps": int(np.max(steps)),
            "objective": max((o for o in objectives if o is not None), default=None),
            "forces": None,
            "step_counts": steps,
            "starting_pose": STARTING_POSE,
            "paper": PAPER_RESULTS[3],
        }
    )
    return {
        "faces": PAPER_FACES,
        "pyramid": "outer",
        "mu": 0.3,
        "alpha": PAPER_STEP,
        "eps": PAPER_EPS,
        "examples": examples,
    }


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
