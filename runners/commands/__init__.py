"""The subcommands of ``graspbench``, one module each with ``add_parser(sub)`` and ``run(args)``
(``runners.cli`` ties them); the engine they share (config and sweeps, tasks, the worker pool,
the store, timing, scoring and checking) is the rest of ``runners``."""
