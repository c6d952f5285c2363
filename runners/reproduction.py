"""The paper's Examples 1-3 solved by ``paper-dual`` beside the paper's numbers and the references'
optima (the data of ``graspbench reproduce-paper`` and of a sweep manifest's ``paper`` entry)."""

from __future__ import annotations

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
