"""The dual methods: paper-dual (numpy and numba), the first-order dual variants, the compiled dual
active set and the KKT enumeration, against qp-clarabel at accuracy high.

Facts copied from the paper examples (checked independently): with the exact contacts, mu 0.3,
m = 12 outer, alpha 0.7, eps 1e-4, lam0 = 0, the paper's iteration stops after 732 steps with
||f|| = 2.4867 (Example 1) and after 962 steps with ||f|| = 12.5731 (Example 2).
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import numpy as np
import pytest
from graspbench.methods import OptionError, Status, get_method
from graspbench.methods.base import ACCURACY
from graspbench.methods.native.reduced_dual import dual_lipschitz
from graspbench.problems import build_formulation
from graspbench.problems.model import Contact, Grasp, GraspProblem
from graspbench.problems.paper import paper_example
from graspbench.runners.scoring import score

HAVE_NUMBA = importlib.util.find_spec("numba") is not None
needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba (optional extra) not installed")

FIRST_ORDER = ("dual-safe-step", "dual-fista", "dual-bb")
EXACT = ("dual-active-set", "kkt-enum")
ALL_METHODS = ("paper-dual", *FIRST_ORDER, *EXACT)


@pytest.fixture(scope="module")
def prepared() -> dict:
    """One prepared instance per method (JIT compiles happen here, once)."""
    out = {}
    for name in ALL_METHODS:
        cls = get_method(name)
        method = cls()
        method.prepare(cls.resolve_options())
        out[name] = method
    if HAVE_NUMBA:
        get_method("paper-dual")().prepare(get_method("paper-dual").resolve_options({"backend": "numba"}))
    return out


def solve(prepared: dict, name: str, formulation, warm=None, **options):
    cls = get_method(name)
    return prepared[name].solve(formulation, cls.resolve_options(options), warm)


def reference(formulation) -> float | None:
    cls = get_method("qp-clarabel")
    result = cls().solve(formulation, cls.resolve_options({"accuracy": "high"}))
    return float(np.linalg.norm(result.forces)) if result.status is Status.OPTIMAL else None


def sphere_grasp(rng: np.random.Generator, n: int, wrench_scale: float = 0.3) -> GraspProblem:
    """n contacts on the unit sphere, inward normals, random (either-handed) tangent frames."""
    contacts = []
    for i in range(n):
        p = rng.normal(size=3)
        p /= np.linalg.norm(p)
        normal = -p
        a = rng.normal(size=3)
        t1 = a - a.dot(normal) * normal
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(normal, t1) * (1.0 if rng.random() < 0.5 else -1.0)
        contacts.append(Contact.create(p, normal, float(rng.uniform(0.4, 0.8)), [t1, t2], f"c{i}"))
    return GraspProblem.create(Grasp.from_contacts(contacts), rng.normal(size=6) * wrench_scale, f"sphere-{n}")


def feasible_grasps() -> list[GraspProblem]:
    """Three grasps (n = 3, 4, 5) that qp-clarabel solves at every m in {4, 8, 16}, both pyramids."""
    rng = np.random.default_rng(7)
    found = []
    for n in (3, 4, 5):
        while True:
            problem = sphere_grasp(rng, n)
            if all(reference(build_formulation(problem, m, p)) for m in (4, 8, 16) for p in ("outer", "inner")):
                found.append(problem)
                break
    return found


GRASPS = feasible_grasps()
CASES = [(g, m, p) for g in range(len(GRASPS)) for m in (4, 8, 16) for p in ("outer", "inner")]


def infeasible_grasp() -> GraspProblem:
    """Three contacts under the object pushing up (+z): they cannot pull it down (w lifts it)."""
    contacts = [
        Contact.create([np.cos(a), np.sin(a), -1.0], [0.0, 0.0, 1.0], 0.5, field_name=f"c{i}")
        for i, a in enumerate((0.0, 2.1, 4.2))
    ]
    return GraspProblem.create(Grasp.from_contacts(contacts), [0.0, 0.0, 1.0, 0.0, 0.0, 0.0], "lifted")


# --- paper-dual: the paper's examples, both backends -------------------------------------------------


@pytest.mark.parametrize(("example", "steps", "norm"), [(1, 732, 2.4867), (2, 962, 12.5731)])
@pytest.mark.parametrize("backend", ["numpy", pytest.param("numba", marks=needs_numba)])
def test_paper_examples_step_counts(prepared: dict, example: int, steps: int, norm: float, backend: str) -> None:
    formulation = build_formulation(paper_example(example), 12, "outer")
    result = solve(prepared, "paper-dual", formulation, backend=backend)
    assert result.status is Status.OPTIMAL
    assert result.iterations == steps
    assert score(formulation, result.forces).objective == pytest.approx(norm, abs=5e-5)


@needs_numba
@pytest.mark.parametrize("example", [1, 2])
def test_paper_numba_same_iterates(prepared: dict, example: int) -> None:
    formulation = build_formulation(paper_example(example), 12, "outer")
    by_numpy = solve(prepared, "paper-dual", formulation, backend="numpy")
    by_numba = solve(prepared, "paper-dual", formulation, backend="numba")
    assert by_numpy.iterations == by_numba.iterations
    np.testing.assert_allclose(by_numba.warm_state, by_numpy.warm_state, rtol=0, atol=1e-10)
    np.testing.assert_allclose(by_numba.forces, by_numpy.forces, rtol=0, atol=1e-10)


def test_numpy_backend_never_imports_numba() -> None:
    """Without numba (hidden: sys.modules['numba'] = None) backend=numpy runs the paper's steps,
    backend=numba is an OptionError, and the other dual methods fall back to their Python code.
    With numba, backend=numpy does not even import the kernels module."""
    without_numba = (
        "import sys\n"
        "sys.modules['numba'] = None\n"
        "from graspbench.methods import OptionError, get_method\n"
        "from graspbench.problems import build_formulation\n"
        "from graspbench.problems.paper import paper_example\n"
        "f = build_formulation(paper_example(1), 12)\n"
        "cls = get_method('paper-dual'); m = cls(); o = cls.resolve_options({'backend': 'numpy'}); m.prepare(o)\n"
        "assert m.solve(f, o).iterations == 732\n"
        "try:\n"
        "    cls.resolve_options({'backend': 'numba'})\n"
        "    raise SystemExit('backend=numba accepted without numba')\n"
        "except OptionError as err:\n"
        "    assert 'numba' in str(err)\n"
        "for name in ('dual-fista', 'dual-active-set', 'kkt-enum'):\n"
        "    cls = get_method(name); m = cls(); o = cls.resolve_options(); m.prepare(o)\n"
        "    assert m.solve(f, o).status == 'optimal', name\n"
    )
    subprocess.run([sys.executable, "-c", without_numba], check=True, timeout=600)
    numpy_only = (
        "import sys\n"
        "from graspbench.methods.native.paper_dual import PaperDual\n"
        "from graspbench.problems import build_formulation\n"
        "from graspbench.problems.paper import paper_example\n"
        "f = build_formulation(paper_example(1), 12)\n"
        "m = PaperDual(); o = m.resolve_options({'backend': 'numpy'}); m.prepare(o)\n"
        "assert m.solve(f, o).iterations == 732\n"
        "assert 'graspbench.methods.compiled.kernels' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", numpy_only], check=True, timeout=600)


def test_numba_backend_without_numba_is_an_option_error(monkeypatch: pytest.MonkeyPatch) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "numba" else real(name, *a))
    for name in ("paper-dual", "dual-fista", "dual-active-set", "kkt-enum"):
        with pytest.raises(OptionError, match="numba"):
            get_method(name).resolve_options({"backend": "numba"})
    assert get_method("paper-dual").resolve_options({"backend": "numpy"})["backend"] == "numpy"
    with pytest.raises(OptionError):
        get_method("dual-bb").resolve_options({"backend": "fortran"})


@needs_numba
def test_paper_tight_eps_matches_reference(prepared: dict) -> None:
    for g, m, p in CASES[::2]:
        formulation = build_formulation(GRASPS[g], m, p)
        alpha = 1.0 / dual_lipschitz(formulation)
        result = solve(prepared, "paper-dual", formulation, backend="numba", alpha=alpha, eps=1e-10, max_iter=2_000_000)
        assert result.status is Status.OPTIMAL, (g, m, p, result.message)
        ref = reference(formulation)
        assert score(formulation, result.forces).objective == pytest.approx(ref, rel=1e-6)


@needs_numba
def test_paper_default_step_diverges_at_32_faces(prepared: dict) -> None:
    """0.7 > 2/L at m = 32: the divergence is reported as numerical_error with the reason. A fixed
    point of the projected step is still the optimum, so where the iteration does settle (the
    active faces' curvature can be below 2/alpha) 'optimal' must be right, to eps level."""
    rng = np.random.default_rng(21)
    diverged = settled = 0
    while diverged + settled < 8:
        formulation = build_formulation(sphere_grasp(rng, int(rng.integers(3, 6))), 32, "outer")
        ref = reference(formulation)
        if ref is None:
            continue
        assert 2.0 / dual_lipschitz(formulation) < 0.7
        result = solve(prepared, "paper-dual", formulation, backend="numba")
        if result.status is Status.OPTIMAL:
            settled += 1
            assert score(formulation, result.forces).objective == pytest.approx(ref, rel=1e-3)
        else:
            diverged += 1
            assert result.status is Status.NUMERICAL_ERROR and result.forces is None
            assert "exceeds 2/L" in result.message
    assert diverged >= 6


# --- every method on random feasible grasps ---------------------------------------------------------


@pytest.mark.parametrize(("g", "m", "pyramid"), CASES)
def test_dual_active_set_matches_reference(prepared: dict, g: int, m: int, pyramid: str) -> None:
    formulation = build_formulation(GRASPS[g], m, pyramid)
    result = solve(prepared, "dual-active-set", formulation)
    assert result.status is Status.OPTIMAL, result.message
    metrics = score(formulation, result.forces)
    assert metrics.objective == pytest.approx(reference(formulation), rel=1e-6)
    assert metrics.equilibrium_residual < 1e-9
    assert metrics.pyramid_violation <= 1e-9


# Exponential: n = 3 at every m, n = 4 at m = 4 (n = 5 needs more than the default budget).
@pytest.mark.parametrize(("g", "m", "pyramid"), [c for c in CASES if c[0] == 0 or (c[0] == 1 and c[1] == 4)])
def test_kkt_enum_matches_reference(prepared: dict, g: int, m: int, pyramid: str) -> None:
    formulation = build_formulation(GRASPS[g], m, pyramid)
    result = solve(prepared, "kkt-enum", formulation)
    assert result.status is Status.OPTIMAL, result.message
    assert result.iterations == result.info["systems_solved"] >= 1
    metrics = score(formulation, result.forces)
    assert metrics.objective == pytest.approx(reference(formulation), rel=1e-6)
    assert metrics.pyramid_violation <= 1e-9
    # the same active set as the dual active-set method's optimum (or one with the same forces)
    exact = solve(prepared, "dual-active-set", formulation)
    np.testing.assert_allclose(result.forces, exact.forces, atol=1e-7)


@pytest.mark.parametrize("name", FIRST_ORDER)
@pytest.mark.parametrize("accuracy", ["mid", "high"])
def test_first_order_within_accuracy(prepared: dict, name: str, accuracy: str) -> None:
    tol = ACCURACY[accuracy]
    capped = 0
    for g, m, p in CASES:
        formulation = build_formulation(GRASPS[g], m, p)
        result = solve(prepared, name, formulation, accuracy=accuracy)
        if result.status is Status.ITERATION_LIMIT and accuracy == "high":
            capped += 1  # allowed at high accuracy on hard grasps, but never with forces
            assert result.forces is None
            continue
        assert result.status is Status.OPTIMAL, (g, m, p, result.message)
        ref = reference(formulation)
        metrics = score(formulation, result.forces)
        # What the stopping rule guarantees: the pyramid violation, the gap above the optimum...
        assert metrics.pyramid_violation <= tol
        assert metrics.objective <= ref * (1.0 + tol)
        # ...and below it only as far as the violation lets the forces shrink.
        assert metrics.objective >= ref * (1.0 - 100.0 * tol)
        assert metrics.equilibrium_residual < 1e-9
    assert capped <= len(CASES) // 4


def test_first_order_iteration_cap_is_honest(prepared: dict) -> None:
    formulation = build_formulation(GRASPS[2], 16, "outer")
    for name in FIRST_ORDER:
        result = solve(prepared, name, formulation, accuracy="high", max_iter=3)
        assert result.status is Status.ITERATION_LIMIT and result.forces is None
        assert result.iterations == 3
        # the last dual iterate is a warm state to resume from
        resumed = solve(prepared, name, formulation, result.warm_state, accuracy="high")
        cold = solve(prepared, name, formulation, accuracy="high")
        if resumed.status is Status.OPTIMAL and cold.status is Status.OPTIMAL:
            assert score(formulation, resumed.forces).objective == pytest.approx(
                score(formulation, cold.forces).objective, rel=1e-6
            )


# --- infeasible grasps, degenerate grasps -----------------------------------------------------------


@pytest.mark.parametrize("m", [4, 8, 16])
def test_infeasible_grasps_never_optimal(prepared: dict, m: int) -> None:
    formulation = build_formulation(infeasible_grasp(), m, "outer")
    assert formulation.equilibrium_feasible and reference(formulation) is None
    for name in ALL_METHODS:
        result = solve(prepared, name, formulation)
        assert result.status is not Status.OPTIMAL and result.forces is None, name
        if name != "paper-dual" or m < 16:
            assert result.status is Status.INFEASIBLE, (name, result.status, result.message)
    if HAVE_NUMBA:
        result = solve(prepared, "paper-dual", formulation, backend="numba")
        assert result.status in (Status.INFEASIBLE, Status.NUMERICAL_ERROR)


def test_random_infeasible_grasps_never_optimal(prepared: dict) -> None:
    rng = np.random.default_rng(3)
    checked = 0
    while checked < 3:
        problem = sphere_grasp(rng, 3)
        formulation = build_formulation(problem, 8, "outer")
        if reference(formulation) is not None:
            continue
        checked += 1
        for name in (*FIRST_ORDER, *EXACT):
            result = solve(prepared, name, formulation)
            assert result.status in (Status.INFEASIBLE, Status.ITERATION_LIMIT), (name, result.message)
        assert solve(prepared, "dual-active-set", formulation).status is Status.INFEASIBLE
        assert solve(prepared, "kkt-enum", formulation).status is Status.INFEASIBLE


def null_space_free_problem(inside: bool) -> GraspProblem:
    """Two contacts with an invertible 6 x 6 G: f_p = -G^-1 w is the only balancing force."""
    rng = np.random.default_rng(11)
    g = rng.normal(size=(6, 6)) + 3.0 * np.eye(6)
    force = np.array([1.0, 0.1, -0.2, 2.0, 0.3, 0.4]) if inside else np.array([1.0, 0.9, 0.0, 2.0, 0.0, 0.0])
    return GraspProblem.create(Grasp.from_matrix(g, 0.5), -g @ force, "no-null-space")


@pytest.mark.parametrize("inside", [True, False])
def test_null_dim_zero(prepared: dict, inside: bool) -> None:
    formulation = build_formulation(null_space_free_problem(inside), 8, "outer")
    assert formulation.null_dim == 0
    for name in ALL_METHODS:
        result = solve(prepared, name, formulation)
        if inside:
            assert result.status is Status.OPTIMAL, (name, result.message)
            np.testing.assert_allclose(result.forces, formulation.particular, atol=1e-9)
        else:
            assert result.status is Status.INFEASIBLE, (name, result.message)


def test_rank_deficient_pinch(prepared: dict) -> None:
    contacts = [Contact.create([1.0, 0, 0], [-1.0, 0, 0], 0.5), Contact.create([-1.0, 0, 0], [1.0, 0, 0], 0.5)]
    grasp = Grasp.from_contacts(contacts)
    holdable = build_formulation(GraspProblem.create(grasp, [0.0, 0.0, -0.2, 0.0, 0.05, 0.0]), 8, "outer")
    assert holdable.rank == 5
    ref = reference(holdable)
    for name in (*FIRST_ORDER, *EXACT):
        result = solve(prepared, name, holdable)
        assert result.status is Status.OPTIMAL, (name, result.message)
        assert score(holdable, result.forces).objective == pytest.approx(ref, rel=1e-5)
    # a torque about the pinch axis is outside range(G): infeasible for everyone
    twisted = build_formulation(GraspProblem.create(grasp, [0.0, 0.0, 0.0, 0.1, 0.0, 0.0]), 8, "outer")
    for name in ALL_METHODS:
        assert solve(prepared, name, twisted).status is Status.INFEASIBLE


# --- budget, warm starts, inputs, fallbacks ---------------------------------------------------------


def test_kkt_enum_budget_exhausted(prepared: dict) -> None:
    formulation = build_formulation(GRASPS[2], 16, "outer")
    result = solve(prepared, "kkt-enum", formulation, budget=5)
    assert result.status is Status.BUDGET_EXHAUSTED and result.forces is None
    assert result.iterations == 5


def test_dual_active_set_cycle_guard(prepared: dict) -> None:
    formulation = build_formulation(GRASPS[2], 16, "outer")
    assert solve(prepared, "dual-active-set", formulation).iterations > 2
    result = solve(prepared, "dual-active-set", formulation, max_iter=2)
    assert result.status is Status.ITERATION_LIMIT and result.forces is None
    assert result.iterations == 2


def test_dual_active_set_warm_start_along_a_trajectory(prepared: dict) -> None:
    problem = GRASPS[1]
    rng = np.random.default_rng(5)
    state = None
    for _ in range(5):
        problem = problem.with_wrench(problem.wrench + rng.normal(size=6) * 0.01)
        formulation = build_formulation(problem, 8, "outer")
        cold = solve(prepared, "dual-active-set", formulation)
        warm = solve(prepared, "dual-active-set", formulation, state)
        assert cold.status is warm.status is Status.OPTIMAL
        np.testing.assert_allclose(warm.forces, cold.forces, atol=1e-9)
        again = solve(prepared, "dual-active-set", formulation, warm.warm_state)
        assert again.iterations == 0
        # a dual vector of any dual method is a warm start too
        from_lam = solve(prepared, "dual-active-set", formulation, cold.info["dual"])
        np.testing.assert_allclose(from_lam.forces, cold.forces, atol=1e-9)
        state = warm.warm_state


@pytest.mark.parametrize("name", ["paper-dual", *FIRST_ORDER])
def test_first_order_warm_start_same_answer(prepared: dict, name: str) -> None:
    formulation = build_formulation(GRASPS[0], 8, "outer")
    cold = solve(prepared, name, formulation)
    assert cold.status is Status.OPTIMAL
    again = solve(prepared, name, formulation, cold.warm_state)
    assert again.status is Status.OPTIMAL and again.iterations <= 1
    np.testing.assert_allclose(again.forces, cold.forces, atol=1e-4 if name == "paper-dual" else 1e-6)
    moved = build_formulation(GRASPS[0].with_wrench(GRASPS[0].wrench * 1.01), 8, "outer")
    warm = solve(prepared, name, moved, cold.warm_state)
    fresh = solve(prepared, name, moved)
    assert warm.status is fresh.status is Status.OPTIMAL
    assert score(moved, warm.forces).objective == pytest.approx(score(moved, fresh.forces).objective, rel=1e-4)


def test_inputs_not_mutated(prepared: dict) -> None:
    formulation = build_formulation(GRASPS[1], 8, "inner")
    fields = ("reduced_matrix", "reduced_offset", "particular", "face_matrix", "grasp_matrix", "wrench")
    before = {f: getattr(formulation, f).copy() for f in fields}
    basis = formulation.null_space.basis.copy()
    for name in ALL_METHODS:
        first = solve(prepared, name, formulation)
        warm = None if first.warm_state is None else np.array(first.warm_state, copy=True)
        solve(prepared, name, formulation, first.warm_state)
        if warm is not None:
            np.testing.assert_array_equal(first.warm_state, warm)
        for f in fields:
            np.testing.assert_array_equal(getattr(formulation, f), before[f])
        np.testing.assert_array_equal(formulation.null_space.basis, basis)


@needs_numba
@pytest.mark.parametrize("name", ["dual-active-set", "kkt-enum", "dual-fista"])
def test_numpy_fallback_same_answer(prepared: dict, name: str) -> None:
    formulation = build_formulation(GRASPS[0], 4, "outer")
    compiled = solve(prepared, name, formulation, backend="numba")
    fallback_method = get_method(name)()
    options = get_method(name).resolve_options({"backend": "numpy"})
    fallback_method.prepare(options)
    fallback = fallback_method.solve(formulation, options)
    assert compiled.status is fallback.status is Status.OPTIMAL
    assert compiled.iterations == fallback.iterations
    np.testing.assert_allclose(fallback.forces, compiled.forces, atol=1e-9)


def test_deterministic(prepared: dict) -> None:
    formulation = build_formulation(GRASPS[2], 8, "outer")
    for name in (*FIRST_ORDER, *EXACT):
        a, b = solve(prepared, name, formulation), solve(prepared, name, formulation)
        assert a.iterations == b.iterations
        np.testing.assert_array_equal(a.forces, b.forces)


@needs_numba
def test_no_compile_inside_a_solve() -> None:
    """prepare() compiles every kernel a solve uses: solving adds no numba signature."""
    from graspbench.methods.compiled import kernels as _kernels

    methods = []
    for name in ALL_METHODS:
        cls = get_method(name)
        options = cls.resolve_options({"backend": "numba"})
        method = cls()
        method.prepare(options)
        methods.append((method, options))
    dispatchers = [k for k in vars(_kernels).values() if hasattr(k, "signatures")]
    before = [len(k.signatures) for k in dispatchers]
    for problem, m in ((GRASPS[0], 4), (GRASPS[1], 8), (infeasible_grasp(), 4)):
        formulation = build_formulation(problem, m, "outer")
        for method, options in methods:
            result = method.solve(formulation, options)
            method.solve(formulation, options, result.warm_state)
    assert [len(k.signatures) for k in dispatchers] == before
