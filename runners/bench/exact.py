"""Targets on the exact cones: dual-exact-newton against Clarabel and against dual-active-set, the
steps of the exact methods, the exact batch's throughput, and where the pyramid stops being faster.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
from graspbench.methods import Status
from graspbench.problems import Formulation, build_formulation
from graspbench.problems.paper import paper_example

from .measure import (
    Target,
    alternating_rounds,
    exact_feasible,
    interleaved_ratio,
    random_grasps,
    solve_phase_ratio,
    solver,
)
from .pyramid import setup_and_solve_loop
from .realtime import arrays, clarabel_natural_solver


def clarabel_bare_solve(f: Formulation) -> Callable[[], Any]:
    """Clarabel's best call on the reduced exact-cone problem (the data socp-clarabel builds, the
    solver object set up once): what is left is ``solver.solve()``, a cold solve every call."""
    import clarabel
    import scipy.sparse as sp
    from graspbench.methods.adapters.clarabel_solver import clarabel_settings
    from graspbench.methods.adapters.qp_data import cone_data

    cd = cone_data(f, "reduced")
    a = np.vstack([cd.eq_matrix, -(cd.scale[:, None] * cd.basis)])
    rhs = np.concatenate([cd.eq_rhs, cd.scale * cd.offset])
    rhs = rhs / max(float(np.max(np.abs(rhs))), 1e-300)
    cones = [clarabel.SecondOrderConeT(3) for _ in range(f.n_contacts)]
    p = sp.identity(cd.dim, format="csc") * 2.0
    solver = clarabel.DefaultSolver(p, np.zeros(cd.dim), sp.csc_matrix(a), rhs, cones, clarabel_settings("high", 200))
    return solver.solve


def exact_verified(result: Any, expected: Any, f: Formulation) -> bool:
    """The bench's accuracy bar: relative objective gap <= 1e-8 to socp-clarabel at high accuracy
    and cone violation <= 1e-9 (relative to max(1, ||w||), as the runner scores it)."""
    from ..scoring import score

    if result.status is not Status.OPTIMAL or expected.status is not Status.OPTIMAL:
        return False
    a, b = np.linalg.norm(result.forces), np.linalg.norm(expected.forces)
    return abs(a - b) <= 1e-8 * b and score(f, result.forces).cone_violation <= 1e-9


FASTEST_EXACT = "dual-exact-newton"


def target_exact_speed(sizes: tuple[int, ...], repeats: int, problems_per_n: int, faces: int = 16) -> Iterator[Target]:
    """The fastest exact-cone method (``FASTEST_EXACT``; its solve phase against socp-ipm's is printed
    per n) against Clarabel (through socp-clarabel, and its bare solve on a prebuilt solver
    object, the stricter baseline) and against dual-active-set at m = 16, each pair timed in
    alternating blocks on the same grasp; medians over the grasps per n.

    Against the bare solve, each side is timed at its solve phase (the fair-timing issue's "its best
    call"): Clarabel's ``solver.solve()`` with its constructor done untimed (its copy, equilibration,
    KKT assembly and its symbolic factorization, and our ``cone_data`` conversion for it), against
    dual-exact-newton's ``solve_built`` with its ``build`` done untimed (the buffer: G, w and mu copied,
    G_i G_i^T per contact and the least-squares multipliers of f_p, the start: data of the shared
    setup, no iteration). Both solve phases do all the iterative work (every factorization and
    step, and the interior point where the Newton method gives up); the whole-call ratio (its build,
    solve and result against the same bare solve) is printed beside it."""
    fast, fast_options = solver(FASTEST_EXACT)
    clarabel_method, clarabel_options = solver("socp-clarabel")
    das, das_options = solver("dual-active-set")
    rounds = max(10, repeats // 10)
    adapter, bare, bare_whole, pyramid, pyramid_whole, details, unverified, checked = [], [], [], [], [], [], 0, 0
    for n in sizes:
        problems = exact_feasible(random_grasps(3 * problems_per_n, n, seed=900 + n), faces)[:problems_per_n]
        per_adapter, per_bare, per_pyramid, per_time, per_solve_time, per_bare_whole = [], [], [], [], [], []
        per_pyramid_whole, per_ipm, per_natural = [], [], []
        for problem in problems:
            f = build_formulation(problem, faces)
            result, expected = fast.solve(f, fast_options), clarabel_method.solve(f, clarabel_options)
            checked += 1
            unverified += not exact_verified(result, expected, f)
            ours = functools.partial(fast.solve, f, fast_options)
            theirs = functools.partial(clarabel_method.solve, f, clarabel_options)
            ratio, _, fast_time = interleaved_ratio(theirs, ours, rounds)
            per_adapter.append(ratio)
            per_time.append(fast_time)
            built = fast.build(f, fast_options)
            ours_solve = functools.partial(fast.solve_built, built, fast_options)
            # Clarabel's bare solve in both forms, its faster one the baseline (the fair-timing rule):
            # our reduced null-space form, and its natural sparse one (f the variable, G f = -w)
            reduced_solve = clarabel_bare_solve(f)
            natural_solve = clarabel_natural_solver(n)(*arrays(problem)).solve
            ratio, _, solve_time = interleaved_ratio(reduced_solve, ours_solve, rounds)
            natural_ratio = interleaved_ratio(natural_solve, ours_solve, rounds)[0]
            per_natural.append(natural_ratio)
            per_bare.append(min(ratio, natural_ratio))
            per_solve_time.append(solve_time)
            bare_solve = reduced_solve if ratio <= natural_ratio else natural_solve
            per_bare_whole.append(interleaved_ratio(bare_solve, ours, rounds)[0])
            per_pyramid.append(solve_phase_ratio(FASTEST_EXACT, "dual-active-set", f, max(5, rounds // 3)))
            per_ipm.append(solve_phase_ratio(FASTEST_EXACT, "socp-ipm", f, max(5, rounds // 3)))
            per_pyramid_whole.append(interleaved_ratio(ours, functools.partial(das.solve, f, das_options), rounds)[0])
        adapter.append(float(np.median(per_adapter)))
        bare.append(float(np.median(per_bare)))
        bare_whole.append(float(np.median(per_bare_whole)))
        pyramid.append(float(np.median(per_pyramid)))
        pyramid_whole.append(float(np.median(per_pyramid_whole)))
        details.append(
            f"n={n}: {FASTEST_EXACT} {np.median(per_time) * 1e6:.1f} us "
            f"(its solve phase {np.median(per_solve_time) * 1e6:.1f} us), "
            f"{adapter[-1]:.1f}x socp-clarabel (spread {min(per_adapter):.1f}-{max(per_adapter):.1f}), solve phase "
            f"{bare[-1]:.1f}x Clarabel's bare solve in its faster form ({min(per_bare):.1f}-{max(per_bare):.1f}; "
            f"its natural form alone {np.median(per_natural):.1f}x; whole call "
            f"{bare_whole[-1]:.1f}x), solve phase {pyramid[-1]:.2f}x dual-active-set's m={faces} "
            f"({min(per_pyramid):.2f}-{max(per_pyramid):.2f}; whole call {pyramid_whole[-1]:.2f}x), solve phase "
            f"{np.median(per_ipm):.2f}x socp-ipm's; {len(problems)} grasps"
        )
    tail = f"; answers off the accuracy bar (gap <= 1e-8, cone violation <= 1e-9): {unverified} of {checked}"
    worst_adapter, worst_bare = min(adapter), min(bare)
    yield Target(
        f"{FASTEST_EXACT} speed-up over socp-clarabel, cold (n = 3, 5, 8, worst n of the per-n medians)",
        worst_adapter,
        10.0,
        worst_adapter >= 10.0 and unverified == 0,
        "x",
        "; ".join(details) + tail,
    )
    yield Target(
        f"{FASTEST_EXACT} speed-up over Clarabel's bare solve (prebuilt solver object), solve phase against solve, "
        "cold (worst n)",
        worst_bare,
        10.0,
        worst_bare >= 10.0 and unverified == 0,
        "x",
        "the stricter baseline of the fair-timing issue, in Clarabel's faster form (graspbench's reduced "
        "null-space form or its natural sparse one, f the variable with G f = -w: both measured): its own "
        "solve() with its setup (constructor: "
        f"copy, equilibration, KKT assembly and symbolic factorization) done untimed, against {FASTEST_EXACT}'s "
        "solve_built with its build (data conversion: the buffer, G_i G_i^T, the least-squares dual of f_p) "
        "done untimed; both do every "
        "iteration and the starting point in the timed call; "
        + ", ".join(f"n={n}: {b:.1f}x (whole call {w:.1f}x)" for n, b, w in zip(sizes, bare, bare_whole, strict=True)),
    )
    worst_pyramid = max(pyramid)
    yield Target(
        f"{FASTEST_EXACT} / dual-active-set at m={faces} median solve time, cold (worst n)",
        worst_pyramid,
        2.0,
        worst_pyramid <= 2.0 and unverified == 0,
        "x",
        ", ".join(
            f"n={n}: {r:.2f}x (whole call {w:.2f}x)" for n, r, w in zip(sizes, pyramid, pyramid_whole, strict=True)
        )
        + " (the exact cone against the pyramid: each method's solve phase in the runner's timing loop, fresh"
        " builds, alternating rounds; the whole call, build included, beside it)",
    )


def target_exact_iterations() -> Iterator[Target]:
    """The paper's fixed step on the pyramid (m = 12) and on the exact cone, beside the accelerated
    and interior-point exact methods, on the paper's Examples 1 and 2 (reported, no goal)."""
    names = (
        ("paper-dual", {"backend": "numba"}),
        ("paper-dual-exact", {"backend": "numba"}),
        ("dual-exact-fista", {}),
        ("socp-ipm", {}),
        ("dual-exact-newton", {}),
    )
    parts, exact_steps = [], 0
    for example in (1, 2):
        f = build_formulation(paper_example(example), 12)
        counts = []
        for name, given in names:
            method, options = solver(name, given)
            result = method.solve(f, options)
            if name == "paper-dual-exact" and example == 1:
                exact_steps = result.iterations
            note = "" if result.status is Status.OPTIMAL else f" ({result.status})"
            counts.append(f"{name} {result.iterations}{note}")
        parts.append(f"Example {example}: " + ", ".join(counts))
    yield Target(
        "paper-dual-exact steps on Example 1 (paper-dual at m=12 outer beside it; the rest on the exact cone)",
        float(exact_steps),
        float("nan"),
        True,
        " steps",
        "; ".join(parts),
    )


def target_exact_batch(count: int, repeats: int) -> Iterator[Target]:
    """Throughput of the batched exact cone (``solve --batch --cone exact``) on one thread against a
    Python loop of setup plus ``FASTEST_EXACT`` (the fastest single-grasp exact method) over a sample of the
    same grasps, round by round; the ratio of the fastest rounds, the median of the rounds' ratios
    beside it (as ``target_batch``)."""
    from graspbench.methods.native.batched_exact import prepare_exact_batch, solve_exact_stacked, stack_exact

    prepare_exact_batch()
    problems = random_grasps(count, 4, seed=42)
    data = stack_exact(problems)
    loop_sample = problems[: max(200, count // 10)]
    loop = setup_and_solve_loop(FASTEST_EXACT, None, loop_sample)
    rounds = max(3, repeats // 30)
    one_thread, looped = alternating_rounds([lambda: solve_exact_stacked(*data, threads=1), loop], rounds)
    looped *= count / len(loop_sample)
    ratio = float(looped.min() / one_thread.min())
    yield Target(
        f"batched exact-cone throughput / Python loop over {FASTEST_EXACT} (K={count}, n=4, one thread)",
        ratio,
        10.0,
        ratio >= 10.0,
        "x",
        f"batch on 1 thread {count / one_thread.min():,.0f} grasps/s; loop (setup + {FASTEST_EXACT}) "
        f"{count / looped.min():,.0f} grasps/s; fastest of {rounds} rounds each; the median of the rounds' "
        f"ratios is {np.median(looped / one_thread):.2f}x",
    )


def target_exact_crossover(
    sizes: tuple[int, ...], faces: tuple[int, ...], repeats: int, problems_per_n: int
) -> Iterator[Target]:
    """Per n: the smallest m at which dual-active-set on the outer m-pyramid is as slow as
    ``FASTEST_EXACT`` on the exact cones, by their solve phases as the runner times them (the report's ranking; the
    median over the grasps of their ratio) and, beside it, by their whole calls (build included),
    and the pyramid's error there: its optimum's relative gap to the exact one (a relaxation, so
    below it) and its forces' cone violation (reported, no goal)."""
    from ..scoring import score

    fast, fast_options = solver(FASTEST_EXACT)
    das, das_options = solver("dual-active-set")
    rounds = max(10, repeats // 10)
    parts, crossings = [], []
    for n in sizes:
        problems = exact_feasible(random_grasps(10 * problems_per_n, n, seed=700 + n), faces[0])[:problems_per_n]
        found: dict[str, tuple | None] = {"solve": None, "whole": None}
        curves: dict[str, list[str]] = {"solve": [], "whole": []}
        for m in faces:
            ratios: dict[str, list[float]] = {"solve": [], "whole": []}
            gaps, violations = [], []
            for problem in problems:
                f = build_formulation(problem, m)
                exact, pyramid = fast.solve(f, fast_options), das.solve(f, das_options)
                if exact.status is not Status.OPTIMAL or pyramid.status is not Status.OPTIMAL:
                    continue
                ratios["solve"].append(solve_phase_ratio("dual-active-set", FASTEST_EXACT, f, max(3, rounds // 5)))
                pyramid_call = functools.partial(das.solve, f, das_options)
                exact_call = functools.partial(fast.solve, f, fast_options)
                ratios["whole"].append(interleaved_ratio(pyramid_call, exact_call, rounds)[0])
                exact_norm = float(np.linalg.norm(exact.forces))
                gaps.append((float(np.linalg.norm(pyramid.forces)) - exact_norm) / exact_norm)
                violations.append(score(f, pyramid.forces).cone_violation)
            if not gaps:
                continue
            for kind, values in ratios.items():
                ratio = float(np.median(values))
                curves[kind].append(f"m={m} {ratio:.2f}")
                if found[kind] is None and ratio >= 1.0:
                    found[kind] = (m, ratio, min(gaps), max(violations))
        if not curves["solve"]:
            parts.append(f"n={n}: no grasp of the sample holds its wrench in the exact cones")
            continue
        words = []
        for kind, label in (("solve", "solve phases"), ("whole", "whole calls")):
            hit = found[kind]
            if hit is None:
                words.append(f"by {label} dual-active-set stays faster up to m={faces[-1]} ({', '.join(curves[kind])})")
            else:
                m, ratio, gap, violation = hit
                words.append(
                    f"by {label} m={m} (ratio pyramid/exact {ratio:.2f}; the outer pyramid's gap to the exact "
                    f"optimum down to {gap:.2e}, its forces leave the cone by up to {violation:.2e}; "
                    f"ratios {', '.join(curves[kind])})"
                )
        hit = found["solve"]
        crossings.append(float(faces[-1] if hit is None else hit[0]))  # at least the largest m tried
        parts.append(f"n={n}: " + "; ".join(words))
    yield Target(
        f"smallest m where dual-active-set (outer pyramid) is as slow as {FASTEST_EXACT} (exact), solve phases, "
        "worst n (the largest m tried where it never is)",
        max(crossings) if crossings else float("nan"),
        float("nan"),
        True,
        "",
        " | ".join(parts) + f"; {problems_per_n} grasps per n, medians over the grasps",
    )
