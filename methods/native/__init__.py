"""graspbench's own methods: the paper's dual and its exact-cone twin, the first-order and
active-set dual methods, KKT enumeration, the SOCP interior point and the batched solvers. Their
compiled kernels are in ``methods.compiled``."""
