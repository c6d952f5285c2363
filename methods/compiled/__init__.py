"""Compiled code of ``methods``: the numba kernels (``kernels``, ``cone_kernels``), the batch loops
(``batch_kernel``, ``cone_batch_kernel``, and ``setup_lanes``, the SIMD-lane null-space setup only
the batch uses), the one optional-numba mechanism (``jit``) and the kernels' return codes
(``codes``). Holds no methods; the drivers in ``methods.native`` import these modules on first use,
so that importing ``methods`` never imports numba."""
