"""The compiled calls of the real-time solver (``methods.native.realtime``): one grasp from (G, w, mu)
to its forces through the batches' own per-grasp code, in buffers made once by its constructor.

- the pyramid (``dual-active-set``'s batch path, ``methods.compiled.batch_kernel``): the face blocks
  from the unit pyramid scaled by mu (each face is [-mu_eff, cos, sin]: linear in mu), the setup's
  pivoted QR of G^T, f_p and N (``problems.setup_kernel``), then the batch's ``finish_grasp`` (the
  range check, the active set on the faces or on R, the Farkas check of a certificate);
- the exact cone (``dual-exact-newton``'s batch path, ``methods.compiled.cone_batch_kernel``): the
  batch's ``newton_grasp`` and, where it gives up, its ``fallback_grasp`` (setup and interior point).

A trajectory step (``step``: the same G and mu as the last call, a new wrench) keeps what depends on
the grasp alone: the QR of G^T, E's basis and the last optimal active set's factorization (the
pyramid, which then recomputes f_p, b and the exact solution of that set: a step or two), or G's
blocks and the last lam (the Newton method, warm; a warm start that finds no answer is redone from
lam = 0, whose first step gives the certificate's force scale).

Every array is a view of the three buffers (floats, ints, flags) that :func:`pyramid_sizes` and
:func:`exact_sizes` size for the largest null space (rank 0), so that no call allocates, a pinch
grasp included; the two calls are compiled without numba's reference counting (as the Newton
kernel: the views would otherwise cost atomic counts, and the entry point wraps no argument:
0.5-0.7 us a call less at n = 4). Bad data (a NaN, mu <= 0) is answered with a code before anything is solved.
"""

from __future__ import annotations

import numpy as np
from graspbench.problems.setup_kernel import compiled_kernels

from . import batch_kernel as _batch
from . import cone_batch_kernel as _cone_batch
from .codes import BATCH_CAPPED, BATCH_NUMERICAL, BATCH_OPTIMAL, REALTIME_BAD_DATA, REALTIME_BAD_MU
from .jit import njit

_setup = compiled_kernels()
_factor = _setup.factor
_rank = _setup.numerical_rank
_particular_and_basis = _setup.particular_and_basis
_particular = _setup.particular
_finish_grasp = _batch.finish_grasp
_newton_grasp = _cone_batch.newton_grasp
_fallback_grasp = _cone_batch.fallback_grasp
_ipm_work_size = _cone_batch.ipm_work_size_max

# The int buffer's header (both kinds), then their int arrays.
I_CONTACTS, I_FACES, I_MAX_ITER, I_STEPS, I_RANK, I_KEPT, I_N_EQ, I_CODE, I_ITERATIONS, I_WARM = range(10)
I_NEWTON_STEPS, I_FALLBACK = 10, 11
INT_HEADER = 12
# The float buffer's settings (both kinds), then their arrays.
F_ACCURACY, F_DEP_TOL, F_RANGE_TOL, F_CERTIFICATE, F_RANK_TOL = range(5)
FLOAT_HEADER = 5


@njit(cache=True, nogil=True)
def pyramid_sizes(contacts, faces):
    """(floats, ints, flags) of the pyramid's buffers for n contacts and m faces a pyramid."""
    k, rows = 3 * contacts, contacts * faces
    floats = FLOAT_HEADER + 3 * faces + 3 * rows + 6 * k  # settings, unit faces, face blocks, G
    floats += 12 * k + 18 + k + k * k + rows  # the QR, f_p, N^T, b
    floats += k * k + max(k, 6) * k + 6 * k + 2 * rows  # the faces' workspace
    floats += 2 * k * k + 5 * max(k, 1) + 2 * rows + k * rows  # R's (for every dim h up to 3n), R^T
    ints = INT_HEADER + 6 + k + max(k, 1)
    return floats, ints, 2 * rows


@njit(cache=True, nogil=True, _nrt=False)
def _take(buffer, at, size):
    return buffer[at : at + size], at + size


@njit(cache=True, nogil=True, _nrt=False)
def _finite(g, w):
    for r in range(6):
        if not np.isfinite(w[r]):
            return False
        for j in range(g.shape[1]):
            if not np.isfinite(g[r, j]):
                return False
    return True


@njit(cache=True, nogil=True, _nrt=False)
def _read_mu(mu, contacts, into):
    """mu (one value or n) into ``into``; False unless every value is finite and positive."""
    for i in range(contacts):
        value = mu[0] if mu.shape[0] == 1 else mu[i]
        if not (value > 0.0 and np.isfinite(value)):
            return False
        into[i] = value
    return True


@njit(cache=True, nogil=True, _nrt=False)
def pyramid_call(g_in, w, mu, fwork, iwork, flags, forces, step):
    """One grasp on the pyramid (module text): the batch code (or REALTIME_BAD_*), the forces in
    ``forces`` (n x 3, NaN without an answer), the iterations at ``iwork[I_ITERATIONS]``."""
    contacts, faces = iwork[I_CONTACTS], iwork[I_FACES]
    k, rows = 3 * contacts, contacts * faces
    if not _finite(g_in, w):
        return REALTIME_BAD_DATA
    at = FLOAT_HEADER
    unit, at = _take(fwork, at, 3 * faces)
    blocks_flat, at = _take(fwork, at, 3 * rows)
    g_flat, at = _take(fwork, at, 6 * k)
    qr_a, at = _take(fwork, at, 6 * k)
    qr_v, at = _take(fwork, at, 6 * k)
    small, at = _take(fwork, at, 18)
    f_p, at = _take(fwork, at, k)
    basis_flat, at = _take(fwork, at, k * k)
    offset, at = _take(fwork, at, rows)
    s_qt, at = _take(fwork, at, k * k)
    s_t, at = _take(fwork, at, max(k, 6) * k)
    s_vectors, at = _take(fwork, at, 6 * k)
    s_c, at = _take(fwork, at, rows)
    s_dual, at = _take(fwork, at, rows)
    d_q, at = _take(fwork, at, k * k)
    d_t, at = _take(fwork, at, k * k)
    d_vectors, at = _take(fwork, at, 5 * max(k, 1))
    d_c, at = _take(fwork, at, rows)
    d_dual, at = _take(fwork, at, rows)
    d_reduced, at = _take(fwork, at, k * rows)
    perm, at_i = _take(iwork, INT_HEADER, 6)
    s_active, at_i = _take(iwork, at_i, k)
    d_active, at_i = _take(iwork, at_i, max(k, 1))
    g = g_flat.reshape((6, k))
    blocks = blocks_flat.reshape((contacts, faces, 3))
    at2, vecs = qr_a.reshape((6, k)), qr_v.reshape((6, k))
    betas, norms, rhs = small[:6], small[6:12], small[12:]
    if not step:
        mu_now = s_c[:contacts]  # scratch until the active set runs
        if not _read_mu(mu, contacts, mu_now):
            return REALTIME_BAD_MU
        for i in range(contacts):
            for j in range(faces):
                blocks[i, j, 0] = mu_now[i] * unit[3 * j]
                blocks[i, j, 1] = unit[3 * j + 1]
                blocks[i, j, 2] = unit[3 * j + 2]
        for r in range(6):
            for j in range(k):
                g[r, j] = g_in[r, j]
        iwork[I_STEPS] = _factor(g, at2, vecs, betas, perm, norms)
        iwork[I_RANK] = _rank(at2, iwork[I_STEPS], fwork[F_RANK_TOL])
        iwork[I_KEPT] = 0
    rank = iwork[I_RANK]
    d = k - rank
    basis_t = basis_flat[: d * k].reshape((d, k))
    kept = iwork[I_KEPT] if step else 0
    if kept == 0:
        _particular_and_basis(w, at2, vecs, betas, perm, iwork[I_STEPS], rank, rhs, f_p, basis_t)
    else:  # N, and R = F N, are the last call's: only f_p is new
        _particular(w, at2, vecs, betas, perm, iwork[I_STEPS], rank, rhs, f_p)
    width = max(d, 1)
    dense = (
        (
            d_q[: d * d].reshape((d, d)),
            d_t[: d * d].reshape((d, d)),
            d_vectors[: 5 * width].reshape((5, width)),
            d_c,
            d_dual,
            d_active[:width],
            flags[rows:],
        ),
        d_reduced[: d * rows].reshape((d, rows)),
    )
    cold = perm[:0]
    workspace = (
        s_qt.reshape((k, k)),
        s_t.reshape((max(k, 6), k)),
        s_vectors.reshape((6, k)),
        s_c,
        s_dual,
        s_active,
        flags[:rows],
        cold,
    )
    settings = (fwork[F_ACCURACY], iwork[I_MAX_ITER], fwork[F_DEP_TOL], fwork[F_RANGE_TOL], fwork[F_CERTIFICATE])
    out = forces.reshape((1, k))
    for j in range(k):
        out[0, j] = np.nan
    active_rows, n_eq = _finish_grasp(
        0,
        g,
        w,
        blocks,
        f_p,
        basis_t,
        offset,
        settings,
        workspace,
        dense,
        cold,
        kept,
        iwork[I_N_EQ],
        out,
        iwork[I_CODE : I_CODE + 1],
        iwork[I_ITERATIONS : I_ITERATIONS + 1],
    )
    code = iwork[I_CODE]
    iwork[I_KEPT] = active_rows if code == BATCH_OPTIMAL else 0  # a step keeps only an optimal set
    iwork[I_N_EQ] = n_eq
    return code


@njit(cache=True, nogil=True)
def exact_sizes(contacts):
    """(floats, ints, flags) of the exact cone's buffers for n contacts."""
    k = 3 * contacts
    floats = FLOAT_HEADER + 6 * k + contacts + 21 * contacts + 12 + 6 * contacts + 84  # G, mu, Newton's
    floats += 12 * k + 18 + 2 * k + k * k + _ipm_work_size(k)  # the fallback's setup and interior point
    return floats, INT_HEADER + 6, 1


@njit(cache=True, nogil=True, _nrt=False)
def exact_call(g_in, w, mu, fwork, iwork, flags, forces, step):
    """One grasp on the exact cones (module text): the batch code (or REALTIME_BAD_*), the forces
    in ``forces`` (n x 3, NaN without an answer), the iterations at ``iwork[I_ITERATIONS]``."""
    contacts = iwork[I_CONTACTS]
    k = 3 * contacts
    if not _finite(g_in, w):
        return REALTIME_BAD_DATA
    at = FLOAT_HEADER
    g_flat, at = _take(fwork, at, 6 * k)
    mu_copy, at = _take(fwork, at, contacts)
    gram, at = _take(fwork, at, 21 * contacts)
    lam, at = _take(fwork, at, 6)
    ray, at = _take(fwork, at, 6)
    scratch, at = _take(fwork, at, 6 * contacts + 84)
    qr_a, at = _take(fwork, at, 6 * k)
    qr_v, at = _take(fwork, at, 6 * k)
    small, at = _take(fwork, at, 18)
    f_p, at = _take(fwork, at, k)
    z, at = _take(fwork, at, k)
    basis_flat, at = _take(fwork, at, k * k)
    ipm_work, at = _take(fwork, at, _ipm_work_size(k))
    g = g_flat.reshape((6, k))
    if not step:
        if not _read_mu(mu, contacts, mu_copy):
            return REALTIME_BAD_MU
        for r in range(6):
            for j in range(k):
                g[r, j] = g_in[r, j]
    out = forces.reshape(k)
    tol, newton_steps, certificate = fwork[F_ACCURACY], iwork[I_NEWTON_STEPS], fwork[F_CERTIFICATE]
    warm = step and iwork[I_WARM] != 0
    code, its = _newton_grasp(g, w, mu_copy, tol, newton_steps, certificate, out, gram, lam, ray, scratch, warm)
    if warm and code != BATCH_OPTIMAL:  # a start that led nowhere: again from lam = 0
        code, its = _newton_grasp(g, w, mu_copy, tol, newton_steps, certificate, out, gram, lam, ray, scratch, False)
    iwork[I_WARM] = 1 if code == BATCH_OPTIMAL else 0
    if code in (BATCH_CAPPED, BATCH_NUMERICAL) and iwork[I_FALLBACK] != 0:
        settings = (tol, newton_steps, True, iwork[I_MAX_ITER], fwork[F_RANK_TOL], fwork[F_RANGE_TOL], certificate)
        perm = iwork[INT_HEADER : INT_HEADER + 6]
        factor = (qr_a.reshape((6, k)), qr_v.reshape((6, k)), small[:6], small[6:12], small[12:], perm)
        buffers = (factor, f_p, z, basis_flat, ipm_work)
        code, its = _fallback_grasp(g, w, mu_copy, settings, buffers, its, out)
    iwork[I_CODE] = code
    iwork[I_ITERATIONS] = its
    return code
