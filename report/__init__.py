"""Reports from result tables (pandas). Never imports ``runners`` or ``methods``."""
