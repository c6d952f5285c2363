"""The bench's targets in groups, each group a function of (quick) run in this order; ``--only``
picks groups by name."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator

from graspbench.problems import warm_up

from . import adapters, contacts, exact, pyramid, realtime
from .measure import Target, quiet_machine


def _repeats(quick: bool) -> int:
    return 30 if quick else 300


def _cells(quick: bool) -> list[tuple[int, int]]:
    return [(3, 4), (5, 16)] if quick else [(3, 4), (3, 8), (4, 8), (4, 16), (5, 8), (5, 16)]


def _adapters(quick: bool) -> Iterator[Target]:
    yield adapters.target_harness(_repeats(quick))
    yield from adapters.target_adapters([(3, 4), (5, 16)], 5 if quick else 20)
    yield from adapters.target_dual_class_overhead(5 if quick else 20)


def _pyramid(quick: bool) -> Iterator[Target]:
    repeats, cells = _repeats(quick), _cells(quick)
    yield from pyramid.target_setup(cells, repeats, ("dual-active-set", "qp-daqp", "qp-quadprog"))
    yield from pyramid.target_paper_numba(repeats)
    yield from pyramid.target_dual_vs_daqp(cells, repeats, 2 if quick else 5)
    kernel_cells = pyramid.KERNEL_CELLS_QUICK if quick else pyramid.KERNEL_CELLS
    yield from pyramid.target_kernel_vs_daqp(kernel_cells, 1 if quick else 5, 15 if quick else 41)


def _batch(quick: bool) -> Iterator[Target]:
    repeats = _repeats(quick)
    yield from pyramid.target_batch(1000 if quick else 10_000, repeats)
    yield from pyramid.target_growth(repeats)


def _exact(quick: bool) -> Iterator[Target]:
    repeats = _repeats(quick)
    yield from exact.target_exact_speed((3, 5, 8), repeats, 2 if quick else 6)
    yield from exact.target_exact_iterations()
    yield from exact.target_exact_batch(1000 if quick else 10_000, repeats)
    crossover_faces = (8, 32) if quick else (4, 8, 16, 24, 32, 48, 64, 96, 128)
    yield from exact.target_exact_crossover((3, 5, 8), crossover_faces, repeats, 2 if quick else 5)


GROUPS: dict[str, Callable[[bool], Iterable[Target]]] = {
    "adapters": _adapters,
    "pyramid": _pyramid,
    "batch": _batch,
    "exact": _exact,
    "realtime": realtime.realtime_targets,
    "contacts": contacts.contact_targets,
}


def check_groups(names: Iterable[str]) -> list[str]:
    """The group names, in GROUPS' order; ValueError (one line) for an unknown one."""
    wanted = set(names)
    unknown = sorted(wanted - set(GROUPS))
    if unknown:
        raise ValueError(f"unknown bench group {unknown[0]!r}; choose from {', '.join(GROUPS)}")
    return [name for name in GROUPS if name in wanted]


def run_targets(quick: bool, only: Iterable[str] | None = None) -> list[Target]:
    """Every target of the groups ``only`` (default all), measured with one BLAS thread and the
    garbage collector off."""
    names = list(GROUPS) if only is None else check_groups(only)
    with quiet_machine():
        warm_up()
        return [target for name in names for target in GROUPS[name](quick)]
