"""Random grasps for tests, built here (tests never depend on the runner's families)."""

from __future__ import annotations

from typing import Any

import numpy as np
from graspbench.problems import Contact, Grasp, GraspProblem


def random_frame(rng: np.random.Generator, normal: np.ndarray) -> list[list[float]]:
    """Random tangents orthonormal to ``normal``, of random handedness."""
    a = rng.normal(size=3)
    t1 = a - a.dot(normal) * normal
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(normal, t1) * rng.choice([-1.0, 1.0])
    return [t1.tolist(), t2.tolist()]


def sphere_grasp(rng: np.random.Generator, n: int, mu: float, radius: float = 1.0) -> Grasp:
    """n contacts on a sphere, inward normals, random tangent frames."""
    contacts = []
    for i in range(n):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        contacts.append(Contact.create(radius * d, -d, mu, random_frame(rng, -d), f"c{i}"))
    return Grasp.from_contacts(contacts)


def sphere_problem(seed: int, n: int = 4, mu: float = 0.7, wrench_scale: float = 0.3) -> GraspProblem:
    rng = np.random.default_rng(seed)
    grasp = sphere_grasp(rng, n, mu)
    wrench = rng.normal(size=6) * wrench_scale
    return GraspProblem.create(grasp, wrench, f"sphere-{seed}")


def pinch_problem(mu: float = 0.5) -> GraspProblem:
    """Two opposed fingertips: G has rank 5 (no torque about the finger axis)."""
    contacts = [
        Contact.create([1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], mu, None, "left"),
        Contact.create([-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], mu, None, "right"),
    ]
    return GraspProblem.create(Grasp.from_contacts(contacts), [0.0, 0.0, -0.2, 0.0, 0.0, 0.0], "pinch")


def cannot_hold_problem() -> GraspProblem:
    """Three contacts pushing the same way (+z) against a wrench that pushes further down on them."""
    contacts = [
        Contact.create([np.cos(a), np.sin(a), 0.0], [0.0, 0.0, 1.0], 0.3, None, f"c{i}")
        for i, a in enumerate((0.0, 2.1, 4.2))
    ]
    return GraspProblem.create(Grasp.from_contacts(contacts), [0.0, 0.0, 1.0, 0.0, 0.0, 0.0], "cannot-hold")


def feasible_sphere_problems(count: int, n: int = 4, mu: float = 0.7, wrench_scale: float = 0.3) -> list[GraspProblem]:
    """Sphere problems that every pyramid (any m >= 3, inner or outer) can hold.

    The inner m-pyramid contains the cone of friction mu cos(pi/m) >= mu/2, so a grasp that holds
    its wrench with friction mu/2 (checked with the exact-cone reference) is feasible for all.
    """
    from graspbench.methods import Status, get_method
    from graspbench.problems import build_formulation

    socp = get_method("socp-clarabel")
    found, seed = [], 0
    while len(found) < count:
        problem = sphere_problem(seed, n, mu, wrench_scale)
        half = sphere_problem(seed, n, mu / 2, wrench_scale)
        result = socp().solve(build_formulation(half, 4), socp.resolve_options())
        if result.status is Status.OPTIMAL:
            found.append(problem)
        seed += 1
    return found


def cell_rows_of(task: Any) -> list[dict[str, Any]]:
    """A sweep cell run in this process as a worker runs it; a plugin's cell (``task.raw``) returns
    its raw answers, judged here as the sweep's plugin-free judge does (``cells.judge_raw``)."""
    from graspbench.methods import all_methods
    from graspbench.runners import worker
    from graspbench.runners.cells import judge_raw, method_meta
    from graspbench.runners.tasks import JudgeTask

    out = worker.execute_task(task)
    if "raw" not in out:
        return out["rows"]
    judge = JudgeTask(key=task.key, time_limit=task.time_limit, cell=task,
                      meta=method_meta(all_methods().get(task.method)), steps_raw=tuple(out["raw"]))  # fmt: skip
    return judge_raw(judge, lambda: None)
