"""Formulations of one (problem, m, pyramid), built once as plain data.

- Full QP in f:        min ||f||^2   s.t.  G f = -w,  F f <= 0          (3n vars, 6 eq, n*m ineq)
- Null-space reduction: f = f_p + N h, f_p = -pinv(G) w, N orthonormal basis of null(G);
                        min ||h||^2   s.t.  R h + b <= 0,  R = F N,  b = F f_p
- Dual of the reduction: max lam^T S lam + b^T lam, lam >= 0, S = -R R^T / 4; h = -R^T lam / 2
- Exact-cone SOCP:      min ||f||^2   s.t.  G f = -w,  ||ft_i|| <= mu_i fn_i

Contact models (problems/model.py): a soft contact's force has 4 entries and 2m faces
(problems/soft_cone.py), so F is block diagonal with blocks of 3 or 4 columns; the normal bounds
and torque rows are the linear limits ``L f <= u`` (``limit_matrix``, ``limit_upper``), the same for
every face count. The compiled setup assumes m x 3 blocks: soft grasps take the numpy path.

Soft grasps are formulated in the scaled variables ``x = W f`` (``weights``, W = 1 except
``mu / mu_t`` at each tn; problems/model.py): the objective ``||W f||^2`` becomes ``||x||^2``, a soft
cone the Lorentz cone ``||x[1:4]|| <= mu x[0]``, so every least-norm method applies unchanged. Every
array here (G, F, N, f_p, R, b, L) is in x; ``forces_from_reduced``/``forces_from_dual`` and
``to_forces`` return the contacts' own forces ``f = x / W``. For point grasps W = 1 and nothing changes.

One decomposition of G gives its rank, the pseudo-inverse applied to w and the null space: a
compiled pivoted QR of G^T when numba is installed (``problems.setup_kernel``), numpy's SVD
otherwise. The wrench is
balanceable only when it lies in range(G) (``equilibrium_feasible``); otherwise every method must
answer ``infeasible``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Any

import numpy as np

from .model import GraspProblem
from .pyramid import PyramidKind, check_faces, check_pyramid, pyramid_faces, pyramid_matrix
from .setup_kernel import QR_RANK_RTOL, compiled_kernels, compiled_setup, unpack_setup
from .soft_cone import grasp_face_matrix

# Singular values (or pivoted-QR diagonal entries) below RANK_RTOL times the largest count as zero.
RANK_RTOL = QR_RANK_RTOL
# A wrench whose least-squares residual exceeds this (relative) is outside range(G).
RANGE_TOLERANCE = 1e-9


@dataclass(frozen=True, eq=False)
class NullSpace:
    """One decomposition of G shared by every formulation of one grasp.

    ``pseudo_inverse`` M gives the minimum-norm balancing force f_p = -M w of any w in range(G);
    ``equality_matrix`` E (rank x 3n, full row rank) and ``equality_map`` T give G f = -w as the
    independent rows E f = -T w (for solvers that need full-rank equalities, e.g. a pinch). The
    three live in one array, ``maps``, and their views are made on first use: most solves need
    none of them, and the setup is timed against microsecond solves.
    """

    rank: int
    grasp_norm: float  # ||G||_F, the scale of round-off in G f
    basis: np.ndarray  # N, 3n x (3n - rank), orthonormal columns
    maps: np.ndarray  # M, E and T raveled one after another (read-only)

    @classmethod
    def of(cls, grasp_matrix: np.ndarray) -> NullSpace:
        """From numpy's SVD (the path without numba)."""
        u, s, vt = np.linalg.svd(grasp_matrix, full_matrices=True)
        rank = int(np.count_nonzero(s > RANK_RTOL * (s[0] if s.size else 0.0)))
        v_r, u_r, s_r = vt[:rank].T, u[:, :rank], s[:rank]
        basis = vt[rank:].T.copy()
        maps = np.concatenate([((v_r / s_r) @ u_r.T).ravel(), (s_r[:, None] * v_r.T).ravel(), u_r.T.ravel()])
        for arr in (basis, maps):
            arr.setflags(write=False)
        return cls(rank, float(np.sqrt(s @ s)), basis, maps)

    @cached_property
    def pseudo_inverse(self) -> np.ndarray:
        """M, 3n x 6."""
        k = self.basis.shape[0]
        return self.maps[: k * 6].reshape(k, 6)

    @cached_property
    def equality_matrix(self) -> np.ndarray:
        """E, rank x 3n."""
        k = self.basis.shape[0]
        return self.maps[k * 6 : k * (6 + self.rank)].reshape(self.rank, k)

    @cached_property
    def equality_map(self) -> np.ndarray:
        """T, rank x 6."""
        k = self.basis.shape[0]
        return self.maps[k * (6 + self.rank) :].reshape(self.rank, 6)

    def particular_solution(self, wrench: np.ndarray) -> np.ndarray:
        """f_p = -pinv(G) w."""
        return -(self.pseudo_inverse @ wrench)


@dataclass(frozen=True, eq=False)
class Formulation:
    """Every view of one problem at one pyramid; arrays are read-only, derived views are cached."""

    problem: GraspProblem
    faces: int
    pyramid: PyramidKind
    grasp_matrix: np.ndarray  # G, 6 x 3n
    wrench: np.ndarray  # w
    mu: np.ndarray  # n
    face_matrix: np.ndarray  # F, n*m x 3n (block diagonal)
    null_space: NullSpace
    particular: np.ndarray  # f_p
    reduced_matrix: np.ndarray  # R = F N
    reduced_offset: np.ndarray  # b = F f_p
    range_residual: float  # ||G f_p + w|| / max(1, ||w||, ||G||_F ||f_p||)
    limit_matrix: np.ndarray  # L, the normal bounds and torque rows: L f <= u (0 rows without them)
    limit_upper: np.ndarray  # u
    weights: np.ndarray  # W: x = W f (all ones without soft contacts)
    scaled: bool  # whether W differs from 1 (a soft contact)

    @property
    def n_contacts(self) -> int:
        return len(self.mu)

    @property
    def n_vars(self) -> int:
        return self.grasp_matrix.shape[1]

    @property
    def features(self) -> frozenset[str]:
        return self.problem.grasp.features

    @property
    def cone_dims(self) -> tuple[int, ...] | None:
        """Each contact's cone dimension in x (3, or 4 for a soft contact); None for point grasps."""
        return tuple(int(d) for d in self.problem.grasp.dims) if self.scaled else None

    @property
    def null_dim(self) -> int:
        return self.null_space.basis.shape[1]

    @property
    def rank(self) -> int:
        return self.null_space.rank

    @property
    def equilibrium_feasible(self) -> bool:
        """Whether some f (ignoring friction) balances w, i.e. w lies in range(G)."""
        return self.range_residual <= RANGE_TOLERANCE

    @cached_property
    def dual_hessian(self) -> np.ndarray:
        """S = -R R^T / 4 (n*m x n*m); built only for methods that want it explicitly."""
        r = self.reduced_matrix
        s = -(r @ r.T) / 4.0
        s.setflags(write=False)
        return s

    def same_grasp(self, problem: GraspProblem) -> bool:
        """Whether ``problem`` has this formulation's grasp (G and mu), so :meth:`with_wrench` applies."""
        grasp = problem.grasp
        mine = self.problem.grasp
        return grasp is mine or (
            np.array_equal(grasp.grasp_matrix, mine.grasp_matrix)
            and np.array_equal(grasp.mu, self.mu)
            and np.array_equal(grasp.torsion, mine.torsion)
            and all(np.array_equal(a, b) for a, b in zip(grasp.limit_rows(), mine.limit_rows(), strict=True))
        )

    def with_wrench(self, problem: GraspProblem) -> Formulation:
        """The formulation of ``problem``, which must have this one's grasp, under its own wrench.

        Along a trajectory G is fixed, so only f_p and b change: two matrix-vector products,
        no decomposition.
        """
        if not self.same_grasp(problem):
            raise ValueError("with_wrench needs a problem with the same grasp")
        w = problem.wrench
        f_p = self.null_space.particular_solution(w)
        offset = self.face_matrix @ f_p
        f_p.setflags(write=False)
        offset.setflags(write=False)
        kernels = compiled_kernels()
        if kernels is None:
            residual = _range_residual(self.grasp_matrix, f_p, w, self.null_space.grasp_norm)
        else:  # the same quantity compiled: numpy's small-array calls would cost more than the step
            residual = kernels.range_residual(self.grasp_matrix, w, f_p)[0]
        fields = {name: getattr(self, name) for name in FORMULATION_FIELDS}
        fields.update(problem=problem, wrench=w, particular=f_p, reduced_offset=offset, range_residual=residual)
        return _frozen(Formulation, fields)

    def to_forces(self, x: np.ndarray) -> np.ndarray:
        """The contacts' own forces f = x / W of the formulation's variables x."""
        return x / self.weights if self.scaled else x

    def forces_from_reduced(self, h: np.ndarray) -> np.ndarray:
        """f = (x_p + N h) / W."""
        return self.to_forces(self.particular + self.null_space.basis @ h)

    def forces_from_dual(self, lam: np.ndarray) -> np.ndarray:
        """The primal forces of a dual point: h = -R^T lam / 2, f = f_p + N h."""
        return self.forces_from_reduced(-(self.reduced_matrix.T @ lam) / 2.0)


FORMULATION_FIELDS = tuple(field.name for field in dataclasses.fields(Formulation))


def _range_residual(g: np.ndarray, f_p: np.ndarray, w: np.ndarray, grasp_norm: float) -> float:
    """||G f_p + w|| relative to max(1, ||w||, ||G||_F ||f_p||): round-off in G f_p grows with the
    size of G and f_p (a large object), not only with ||w||."""
    r = g @ f_p + w
    return math.sqrt(r @ r) / max(1.0, math.sqrt(w @ w), grasp_norm * math.sqrt(f_p @ f_p))


@lru_cache(maxsize=256)
def _cached_faces(
    faces: int, mu: tuple[float, ...], kind: PyramidKind, torsion: tuple[float, ...] | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    # Sweeps build thousands of formulations with the same (m, mu, pyramid): build F once.
    if torsion is not None:  # soft contacts: blocks of unequal shapes, no compiled setup
        face_matrix = grasp_face_matrix(faces, np.array(mu), np.array(torsion), kind, scaled=True)
        face_matrix.setflags(write=False)
        return face_matrix, None
    face_matrix = pyramid_matrix(faces, np.array(mu), kind)
    blocks = np.array([pyramid_faces(faces, m, kind) for m in mu])
    face_matrix.setflags(write=False)
    blocks.setflags(write=False)
    return face_matrix, blocks


def build_formulation(problem: GraspProblem, faces: int, pyramid: str = "outer", compiled: bool = True) -> Formulation:
    """Build every view of ``problem`` with an m-face pyramid of the given kind.

    ``compiled=False`` forces the numpy (SVD) path even when the compiled setup is available.
    """
    faces = check_faces(faces)
    kind = check_pyramid(pyramid)
    grasp = problem.grasp
    w = problem.wrench
    mu = grasp.mu
    scaled = grasp.has_soft
    weights = grasp.weights
    g = grasp.grasp_matrix
    limits = grasp.limit_rows()
    if scaled:  # the variables x = W f (see the module's docstring)
        g = g / weights
        limits = (limits[0] / weights, limits[1])
        for arr in (g, *limits):
            arr.setflags(write=False)
    torsion = tuple(grasp.torsion.tolist()) if scaled else None
    face_matrix, blocks = _cached_faces(faces, tuple(mu.tolist()), kind, torsion)
    kernel = compiled_setup() if compiled and blocks is not None else None
    if kernel is not None:
        rank, packed, residual, g_norm = kernel(g, w, blocks, RANK_RTOL)
        packed.setflags(write=False)  # its views below are read-only too
        basis, maps, f_p, reduced, offset = unpack_setup(packed, g.shape[1], rank, len(face_matrix))
        null_space = _frozen(NullSpace, {"rank": rank, "grasp_norm": g_norm, "basis": basis, "maps": maps})
    else:
        null_space = NullSpace.of(g)
        f_p = null_space.particular_solution(w)
        reduced = face_matrix @ null_space.basis
        offset = face_matrix @ f_p
        residual = _range_residual(g, f_p, w, null_space.grasp_norm)
        for arr in (f_p, reduced, offset):
            arr.setflags(write=False)
    return _frozen(
        Formulation,
        {
            "problem": problem,
            "faces": faces,
            "pyramid": kind,
            "grasp_matrix": g,
            "wrench": w,
            "mu": mu,
            "face_matrix": face_matrix,
            "null_space": null_space,
            "particular": f_p,
            "reduced_matrix": reduced,
            "reduced_offset": offset,
            "range_residual": residual,
            "limit_matrix": limits[0],
            "limit_upper": limits[1],
            "weights": weights,
            "scaled": scaled,
        },
    )


def _frozen(cls: type, fields: dict[str, Any]) -> Any:
    """The frozen dataclass ``cls`` with all of its fields given: what its ``__init__`` does, minus
    one ``object.__setattr__`` per field (a microsecond per formulation, on a setup that is timed
    against solves of a few microseconds). ``tests/test_problems.py`` checks that the fields match."""
    obj = object.__new__(cls)
    obj.__dict__.update(fields)
    return obj
