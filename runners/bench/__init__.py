"""``graspbench bench``'s targets, each measured side by side in one run (the command is
``runners.commands.bench``; the tests import from here, never from a command).

Ratios, not absolute times, are the targets (these machines are noisy): every target compares
two things measured in the same process, interleaved, with one BLAS thread and the garbage
collector off. Nothing here is a test; the tests check correctness. Modules: ``measure`` (the
tools and the grasps), ``adapters``, ``pyramid``, ``exact``, ``realtime`` (the targets by subject),
``suite`` (the groups and their order), ``readme`` (text, JSON and the README's table).
"""
