"""Linearized friction cones: m-face pyramids around ``||ft|| <= mu fn``."""

from __future__ import annotations

from enum import StrEnum

import numpy as np

from .model import ProblemError


class PyramidKind(StrEnum):
    OUTER = "outer"  # circumscribed: faces tangent to the cone (the paper's; a relaxation)
    INNER = "inner"  # inscribed: edges on the cone (a restriction)


MIN_FACES = 3
MAX_FACES = 4096
# F (n*m x 3n) and R = F N are dense: more entries than this (128 MiB each) is refused, not swapped.
MAX_FACE_MATRIX_ENTRIES = 2**24


def check_faces(faces: int) -> int:
    if isinstance(faces, bool) or not isinstance(faces, (int, np.integer)):
        raise ProblemError("faces", f"the face count must be an integer, got {faces!r}")
    if not MIN_FACES <= faces <= MAX_FACES:
        raise ProblemError("faces", f"the face count must be in [{MIN_FACES}, {MAX_FACES}], got {faces}")
    return int(faces)


def check_size(n_contacts: int, faces: int) -> None:
    """Refuse a face matrix too large for memory (say, 1000 contacts with 4096 faces each)."""
    entries = n_contacts * faces * 3 * n_contacts
    if entries > MAX_FACE_MATRIX_ENTRIES:
        raise ProblemError(
            "faces",
            f"{n_contacts} contacts with {faces} faces each need a {n_contacts * faces} x {3 * n_contacts} face "
            f"matrix, more than {MAX_FACE_MATRIX_ENTRIES} entries; use fewer faces",
        )


def check_pyramid(kind: str) -> PyramidKind:
    try:
        return PyramidKind(kind)
    except ValueError:
        raise ProblemError("pyramid", f"unknown pyramid {kind!r}; choose outer or inner") from None


def pyramid_faces(faces: int, mu: float, kind: str = "outer") -> np.ndarray:
    """The m x 3 face matrix A with ``A [fn, ft1, ft2] <= 0`` inside the pyramid.

    Row j is ``[-mu_eff, cos th_j, sin th_j]``, ``th_j = 2 pi j / m``; ``mu_eff = mu`` for the
    outer pyramid and ``mu cos(pi/m)`` for the inner one.
    """
    faces = check_faces(faces)
    kind = check_pyramid(kind)
    theta = 2.0 * np.pi * np.arange(faces) / faces
    mu_eff = mu if kind is PyramidKind.OUTER else mu * np.cos(np.pi / faces)
    return np.column_stack([np.full(faces, -mu_eff), np.cos(theta), np.sin(theta)])


def pyramid_matrix(faces: int, mu: np.ndarray, kind: str = "outer") -> np.ndarray:
    """Block-diagonal F (n*m x 3n) stacking every contact's face matrix."""
    n = len(mu)
    check_size(n, check_faces(faces))
    out = np.zeros((n * faces, 3 * n))
    for i, mu_i in enumerate(mu):
        out[i * faces : (i + 1) * faces, 3 * i : 3 * i + 3] = pyramid_faces(faces, float(mu_i), kind)
    return out
