"""Checked facts about the paper's examples, copied here so tests never read ../shared."""

import numpy as np

S3 = np.sqrt(3.0)

# Fig. 3 contacts: (position, inward normal, t1, t2). Contact 3 is left-handed.
CONTACTS = [
    ((0.5, 1.5 * S3, 0.0), (-S3 / 2, -0.5, 0.0), (0.5, -S3 / 2, 0.0), (0.0, 0.0, 1.0)),
    ((-1.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    ((0.5, -1.5 * S3, 0.0), (-S3 / 2, 0.5, 0.0), (0.5, S3 / 2, 0.0), (0.0, 0.0, 1.0)),
]
MU = 0.3
FACES = 12

# The grasp matrix as printed (two decimals, truncated).
PRINTED_G = np.array(
    [
        [-0.86, 0.50, 0, 1, 0, 0, -0.86, 0.50, 0],
        [-0.50, -0.86, 0, 0, 1, 0, 0.50, 0.86, 0],
        [0, 0, 1, 0, 0, 1, 0, 0, 1],
        [0, 0, 2.59, 0, 0, 0, 0, 0, -2.59],
        [0, 0, -0.50, 0, 0, 1, 0, 0, -0.50],
        [2, -1.73, 0, 0, -1, 0, -2, 1.73, 0],
    ]
)

WRENCH_1 = [0, 0, -1, 0, 0, 0]
WRENCH_2 = [1, -2, 5, -4, 1, 2]

# The fixed-step ascent (alpha 0.7, eps 1e-4, lambda0 = 0) from the exact contacts.
STEPS_1, OBJECTIVE_1 = 732, 2.4867
STEPS_2, OBJECTIVE_2 = 962, 12.5731
# The paper's printed numbers.
PAPER_STEPS_1, PAPER_OBJECTIVE_1 = 730, 2.4867
PAPER_STEPS_2, PAPER_OBJECTIVE_2 = 888, 12.5725
PAPER_FORCES_1 = [[1.11, 0.09, 0.33], [1.83, 0.0, 0.33], [1.11, 0.09, 0.33]]
PAPER_FORCES_2 = [[4.12, -1.10, -0.56], [8.91, -0.89, -2.33], [7.01, 0.56, -2.10]]
# Converged optima, m = 12 outer pyramid, and the exact cone.
PYRAMID_OPTIMUM_1, PYRAMID_OPTIMUM_2 = 2.48723, 12.5732
EXACT_OPTIMUM_1, EXACT_OPTIMUM_2 = 2.53817, 13.0351
# The same ascent on the rounded printed matrix (why the exact contacts matter).
ROUNDED_OBJECTIVE_1, ROUNDED_OBJECTIVE_2 = 2.4768, 12.5444
