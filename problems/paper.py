"""The examples of Cornella, Suarez, Carloni, Melchiorri (2006), from the exact contacts (Fig. 3).

The printed grasp matrix is rounded to two decimals; these contacts reproduce it exactly.
Contact 3's frame is left-handed (n x t1 = -t2), as printed.
"""

from __future__ import annotations

import numpy as np

from .model import Contact, Grasp, GraspProblem

PAPER_MU = 0.3
PAPER_FACES = 12
PAPER_STEP = 0.7
PAPER_EPS = 1e-4
ROTATION_STEPS = 100

# The paper's reported numbers, for comparison tables.
PAPER_RESULTS = {
    1: {"steps": 730, "objective": 2.4867, "forces": [[1.11, 0.09, 0.33], [1.83, 0.0, 0.33], [1.11, 0.09, 0.33]]},
    2: {
        "steps": 888,
        "objective": 12.5725,
        "forces": [[4.12, -1.10, -0.56], [8.91, -0.89, -2.33], [7.01, 0.56, -2.10]],
    },
    3: {"steps": 216, "max_steps": 2545},
}


def paper_grasp(mu: float = PAPER_MU) -> Grasp:
    s = np.sqrt(3.0)
    contacts = [
        Contact.create([0.5, 1.5 * s, 0.0], [-s / 2, -0.5, 0.0], mu, [[0.5, -s / 2, 0.0], [0.0, 0.0, 1.0]], "c1"),
        Contact.create([-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], mu, [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "c2"),
        Contact.create([0.5, -1.5 * s, 0.0], [-s / 2, 0.5, 0.0], mu, [[0.5, s / 2, 0.0], [0.0, 0.0, 1.0]], "c3"),
    ]
    return Grasp.from_contacts(contacts)


def paper_example(example: int) -> GraspProblem:
    """Example 1 (weight only) or 2 (a general wrench)."""
    wrenches = {1: [0.0, 0.0, -1.0, 0.0, 0.0, 0.0], 2: [1.0, -2.0, 5.0, -4.0, 1.0, 2.0]}
    if example not in wrenches:
        raise ValueError(f"the paper has static examples 1 and 2, not {example}")
    return GraspProblem.create(paper_grasp(), wrenches[example], f"paper-example-{example}", {"family": "paper"})


def rotation_wrenches(steps: int = ROTATION_STEPS) -> np.ndarray:
    """Example 3's wrench sequence, as chosen here: the paper does not give the starting pose.

    A unit weight along object z (Fig. 3's pose) would not change under a turn about z, so we read
    Fig. 4 as the contact plane standing vertical: the weight lies in that plane, starting along -y,
    and the object turns clockwise about z by 2 pi in ``steps`` steps; in the object frame the
    weight then turns counter-clockwise: ``w_k = [sin th_k, -cos th_k, 0, 0, 0, 0]``,
    ``th_k = 2 pi k / steps``, k = 0 .. steps-1.
    """
    theta = 2.0 * np.pi * np.arange(steps) / steps
    w = np.zeros((steps, 6))
    w[:, 0] = np.sin(theta)
    w[:, 1] = -np.cos(theta)
    return w


def paper_rotation(steps: int = ROTATION_STEPS) -> list[GraspProblem]:
    grasp = paper_grasp()
    return [
        GraspProblem.create(grasp, w, f"paper-rotation-{k:03d}", {"family": "paper-rotation", "step": k})
        for k, w in enumerate(rotation_wrenches(steps))
    ]
