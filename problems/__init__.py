"""Grasp problems: the data model, problem files, friction pyramids and formulations.

This package imports no other graspbench package.
"""

from .formulation import Formulation, NullSpace, build_formulation
from .io import dumps_problem, load_problem, loads_problem, problem_from_dict, problem_to_dict, save_problem
from .model import Contact, Grasp, GraspProblem, ProblemError, default_tangents, skew
from .pyramid import PyramidKind, check_faces, check_pyramid, pyramid_faces, pyramid_matrix
from .setup_kernel import warm_up

__all__ = [
    "Contact",
    "Formulation",
    "Grasp",
    "GraspProblem",
    "NullSpace",
    "ProblemError",
    "PyramidKind",
    "build_formulation",
    "check_faces",
    "check_pyramid",
    "default_tangents",
    "dumps_problem",
    "load_problem",
    "loads_problem",
    "problem_from_dict",
    "problem_to_dict",
    "pyramid_faces",
    "pyramid_matrix",
    "save_problem",
    "skew",
    "warm_up",
]
