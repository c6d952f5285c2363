"""The return codes of the compiled kernels, named once: the kernels return them (numba reads
module-level integers as compile-time constants) and the Python drivers compare against them.
Nothing else defines a code; ``tests/test_kernel_codes.py`` checks that no driver compares a code
with a bare number and that no other module defines one of these names.

The kernels of one kind share one set of codes, so that a driver and the numpy reference of a
kernel read the same names; a code of a per-grasp batch is its kernel's own code, plus
``BATCH_UNBALANCEABLE`` for a wrench outside range(G).
"""

from __future__ import annotations

# First-order kernels on the pyramid's dual (the paper's fixed step, safe step, FISTA, BB) and
# their numpy references: (lam, step, iterations, code).
CONVERGED = 0
CAPPED = 1  # the iteration cap
BLOWUP = 2  # ||lam|| or a step beyond the blow-up bound (or NaN)
RAY = 3  # a direction that may be a Farkas ray; the driver certifies it
STALLED = 4  # no ascent direction left before the stopping rule held (rounding)

# First-order kernels on the exact cone's dual (paper-dual-exact, dual-exact-fista): the same
# meanings as the pyramid's, without STALLED.
EXACT_CONVERGED = CONVERGED
EXACT_CAPPED = CAPPED
EXACT_BLOWUP = BLOWUP
EXACT_RAY = RAY

# The dual active set (dual-active-set, the batch's core).
AS_OPTIMAL = 0
AS_CAPPED = 1
AS_INFEASIBLE = 2  # a dual ray that the kernel certified
AS_NUMERICAL = 3

# KKT enumeration (kkt-enum).
KKT_FOUND = 0
KKT_BUDGET = 1  # more systems than the budget, or as many dependent skips
KKT_NONE = 2  # every active set tried: no KKT point, the pyramid admits no forces

# The SOCP interior point (socp-ipm, the exact-cone batch's core).
IPM_OPTIMAL = 0
IPM_CAPPED = 1
IPM_INFEASIBLE = 2
IPM_NUMERICAL = 3

# The semismooth Newton method on the exact cone's six-dimensional dual (dual-exact-newton, the
# exact-cone batch's first try): it gives up (to the interior point) rather than guess.
NEWTON_OPTIMAL = 0
NEWTON_GAVE_UP = 1  # the step cap
NEWTON_INFEASIBLE = 2  # a dual ray that the kernel certified
NEWTON_NUMERICAL = 3  # a failed factorization or a non-finite phi

# Per-grasp codes of both batches (batched, batched_exact): their cores' codes as they are, and
# a wrench outside range(G).
BATCH_OPTIMAL = AS_OPTIMAL
BATCH_CAPPED = AS_CAPPED
BATCH_INFEASIBLE = AS_INFEASIBLE
BATCH_NUMERICAL = AS_NUMERICAL
BATCH_UNBALANCEABLE = 4

# The real-time solver's calls (methods.compiled.realtime_kernel): a batch code, or bad data
# found before anything is solved (the driver raises ValueError).
REALTIME_BAD_DATA = -1  # a NaN or an infinity in G or w
REALTIME_BAD_MU = -2  # a friction coefficient that is not finite and positive
