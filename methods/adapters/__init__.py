"""Adapters of external solvers (one module per solver, qpsolvers style) and ``qp_data``, the QP and
cone data they share with :class:`~graspbench.methods.adapters.qp_data.ExternalQpMethod`, the base
class for wrapping a QP solver."""
