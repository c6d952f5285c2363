"""The QP / LP / SOCP solver adapters against the Clarabel references (issue 3, sections 3-6).

Every grasp is built here: random contacts on a sphere (inward normals, mu in [0.5, 0.8], a small
gravity-like wrench) checked feasible for every pyramid with the exact-cone reference, the paper's
two static examples, a rank-5 pinch and grasps that cannot hold their wrench.
"""

from __future__ import annotations

import json
import subprocess
import sys
from functools import cache

import numpy as np
import pytest
from graspbench.methods import Cone, Method, Objective, OptionError, Status, get_method
from graspbench.problems import Contact, Formulation, Grasp, GraspProblem, build_formulation
from graspbench.problems.paper import paper_example
from graspbench.runners.scoring import score
from scipy.optimize import linprog

L2_PYRAMID = ["qp-osqp", "qp-proxqp", "qp-piqp", "qp-daqp", "qp-quadprog", "qp-highs", "qp-cvxpy"]
L2_EXACT = ["socp-scs", "socp-cvxpy"]
LINEAR = ["lp-sum-normal", "lp-max-normal", "socp-sum-normal", "socp-max-normal"]
ALL = L2_PYRAMID + L2_EXACT + LINEAR
SOLVER_MODULE = {
    "qp-osqp": "osqp",
    "qp-proxqp": "proxsuite",
    "qp-piqp": "piqp",
    "qp-daqp": "daqp",
    "qp-quadprog": "quadprog",
    "qp-highs": "highspy",
    "qp-cvxpy": "cvxpy",
    "socp-scs": "scs",
    "socp-cvxpy": "cvxpy",
    "lp-sum-normal": "highspy",
    "lp-max-normal": "highspy",
    "socp-sum-normal": "clarabel",
    "socp-max-normal": "clarabel",
    "qp-clarabel": "clarabel",
    "socp-clarabel": "clarabel",
}
FACES = (4, 8, 16)
PYRAMIDS = ("outer", "inner")
FORMS = ("reduced", "full")
REL_TOL = 1e-6  # objective agreement with the reference at accuracy=high
EQ_TOL = 1e-6  # ||G f + w|| / max(1, ||w||) for the L2 methods
LP_TOL = 1e-7  # equilibrium and pyramid / cone feasibility of the linear objectives


def method(name: str) -> type[Method]:
    pytest.importorskip(SOLVER_MODULE[name])
    return get_method(name)


def solve(name: str, formulation: Formulation, warm_start: object = None, **options: object):
    cls = method(name)
    return cls().solve(formulation, cls.resolve_options(options), warm_start)


def sphere_problem(seed: int, n: int, mu_scale: float = 1.0) -> GraspProblem:
    rng = np.random.default_rng(seed)
    contacts = []
    for i in range(n):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        contacts.append(Contact.create(d, -d, mu_scale * rng.uniform(0.5, 0.8), None, f"c{i}"))
    force = np.array([0.0, 0.0, -0.3]) + rng.normal(scale=0.05, size=3)  # gravity, perturbed
    wrench = np.concatenate([force, rng.normal(scale=0.03, size=3)])
    return GraspProblem.create(Grasp.from_contacts(contacts), wrench, f"sphere-{seed}")


@cache
def random_problems() -> tuple[GraspProblem, ...]:
    """One feasible grasp each of 3, 4 and 5 contacts. The inner m-pyramid (m >= 3) contains the
    cone of friction mu/2, so a grasp that holds its wrench at mu/2 is feasible for every pyramid."""
    found, seed = [], 0
    for n in (3, 4, 5):
        while True:
            seed += 1
            half = build_formulation(sphere_problem(seed, n, 0.5), 4)
            if solve("socp-sum-normal", half).status is Status.OPTIMAL:
                found.append(sphere_problem(seed, n))
                break
    return tuple(found)


def all_problems() -> list[GraspProblem]:
    return [*random_problems(), paper_example(1), paper_example(2)]


@cache
def formulation(index: int, faces: int, pyramid: str) -> Formulation:
    return build_formulation(all_problems()[index], faces, pyramid)


@cache
def reference(index: int, faces: int, pyramid: str, exact: bool) -> np.ndarray:
    result = solve("socp-clarabel" if exact else "qp-clarabel", formulation(index, faces, pyramid))
    assert result.status is Status.OPTIMAL, result.message  # every test grasp is feasible
    return result.forces


CASES = [(i, m, p) for i in range(5) for m in FACES for p in PYRAMIDS]


def pinch() -> GraspProblem:
    """Two opposed fingertips: G has rank 5 (no torque about the finger axis); gravity is in range."""
    contacts = [Contact.create([1.0, 0, 0], [-1.0, 0, 0], 0.6), Contact.create([-1.0, 0, 0], [1.0, 0, 0], 0.6)]
    return GraspProblem.create(Grasp.from_contacts(contacts), [0.01, 0.0, -0.5, 0.0, 0.02, 0.0], "pinch")


def cannot_hold() -> list[GraspProblem]:
    """Grasps whose wrench lies in range(G) but outside every friction pyramid and cone."""
    # Two contacts pushing the same way (+z) against a wrench that needs a force along -z (rank 5).
    same_way = [Contact.create([1.0, 0, 0], [0, 0, 1.0], 0.6), Contact.create([-1.0, 0, 0], [0, 0, 1.0], 0.6)]
    # Three contacts on the lower cap of a sphere: every cone points up (rank 6), the wrench needs -z.
    cap = []
    for angle in (0.3, 2.4, 4.4):
        p = np.array([0.5 * np.cos(angle), 0.5 * np.sin(angle), -np.sqrt(0.75)])
        cap.append(Contact.create(p, -p, 0.5))
    # Three fingers pushing up on a plate that is pushed up further (structured zeros in R).
    plate = [Contact.create([np.cos(a), np.sin(a), 0.0], [0, 0, 1.0], 0.5) for a in (0.0, 2.1, 4.2)]
    up = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    return [
        GraspProblem.create(Grasp.from_contacts(same_way), up, "same-way"),
        GraspProblem.create(Grasp.from_contacts(cap), up, "lower-cap"),
        GraspProblem.create(Grasp.from_contacts(plate), up, "plate"),
    ]


def test_methods_registered_with_honest_flags() -> None:
    for name in ALL:
        cls = method(name)
        assert cls.available()
        assert SOLVER_MODULE[name] in cls.requires
        assert cls.cone is (Cone.EXACT if name.startswith("socp") else Cone.PYRAMID)
        expected = Objective.L2
        if "sum-normal" in name:
            expected = Objective.SUM_NORMAL
        elif "max-normal" in name:
            expected = Objective.MAX_NORMAL
        assert cls.objective is expected
        defaults = cls.resolve_options()
        assert defaults["accuracy"] == "high" and defaults["form"] == "reduced"
        cls().prepare(defaults)  # imports the solver (and silences HiGHS's banner) ahead of timings


@pytest.mark.parametrize("name", ALL)
def test_options_are_checked(name: str) -> None:
    cls = method(name)
    for bad in ({"accuracy": "extreme"}, {"form": "dual"}, {"no_such_option": 1}):
        with pytest.raises(OptionError):
            cls.resolve_options(bad)


@pytest.mark.parametrize("name", L2_PYRAMID + L2_EXACT)
def test_l2_methods_agree_with_the_references(name: str) -> None:
    exact = name.startswith("socp")
    for form in FORMS:
        for index, faces, pyramid in CASES:
            f = formulation(index, faces, pyramid)
            result = solve(name, f, form=form)
            where = f"{name} form={form} problem {index} m={faces} {pyramid}: {result.message}"
            assert result.status is Status.OPTIMAL, where
            got = score(f, result.forces)
            ref = score(f, reference(index, faces, pyramid, exact))
            assert abs(got.objective - ref.objective) <= REL_TOL * ref.objective, where
            assert got.equilibrium_residual <= EQ_TOL, where
            assert (got.cone_violation if exact else got.pyramid_violation) <= EQ_TOL, where


def normal_objective(name: str, forces: np.ndarray) -> float:
    fn = np.asarray(forces)[0::3]
    return float(fn.sum() if "sum-normal" in name else fn.max())


@pytest.mark.parametrize("name", LINEAR)
def test_linear_objectives_are_feasible_and_below_the_l2_optimum(name: str) -> None:
    exact = name.startswith("socp")
    for form in FORMS:
        for index, faces, pyramid in CASES:
            if exact and (faces, pyramid) != (8, "outer"):
                continue  # the exact cone does not depend on the pyramid
            f = formulation(index, faces, pyramid)
            result = solve(name, f, form=form)
            where = f"{name} form={form} problem {index} m={faces} {pyramid}: {result.message}"
            assert result.status is Status.OPTIMAL, where
            got = score(f, result.forces)
            assert got.equilibrium_residual <= LP_TOL, where
            assert (got.cone_violation if exact else got.pyramid_violation) <= LP_TOL, where
            l2 = reference(index, faces, pyramid, exact)
            assert normal_objective(name, result.forces) <= normal_objective(name, l2) * (1 + 1e-9), where


def independent_lp(f: Formulation, maximum: bool) -> float:
    """The pyramid LP written out here, in f (and t), through scipy's linprog."""
    n3 = f.n_vars
    n = n3 // 3
    rows = f.face_matrix.shape[0]
    if not maximum:
        cost = np.zeros(n3)
        cost[0::3] = 1.0
        res = linprog(
            cost,
            A_ub=f.face_matrix,
            b_ub=np.zeros(rows),
            A_eq=f.grasp_matrix,
            b_eq=-f.wrench,
            bounds=(None, None),
            method="highs",
        )
    else:
        cost = np.zeros(n3 + 1)
        cost[-1] = 1.0
        epigraph = np.hstack([np.eye(n3)[0::3], -np.ones((n, 1))])
        a_ub = np.vstack([np.hstack([f.face_matrix, np.zeros((rows, 1))]), epigraph])
        a_eq = np.hstack([f.grasp_matrix, np.zeros((6, 1))])
        res = linprog(
            cost, A_ub=a_ub, b_ub=np.zeros(rows + n), A_eq=a_eq, b_eq=-f.wrench, bounds=(None, None), method="highs"
        )
    assert res.status == 0, res.message
    return float(res.fun)


@pytest.mark.parametrize("name", ["lp-sum-normal", "lp-max-normal"])
def test_lp_values_are_the_optimum(name: str) -> None:
    for index, faces, pyramid in CASES[::3]:
        f = formulation(index, faces, pyramid)
        value = independent_lp(f, maximum="max" in name)
        for form in FORMS:
            result = solve(name, f, form=form)
            assert abs(normal_objective(name, result.forces) - value) <= 1e-7 * max(1.0, value), (form, index)


@pytest.mark.parametrize("name", ["socp-sum-normal", "socp-max-normal"])
def test_exact_cone_values_lie_between_inner_and_outer_pyramid_lps(name: str) -> None:
    """inner 16-pyramid < exact cone < outer 16-pyramid, so the optimal values are ordered the other way."""
    lp = name.replace("socp-", "lp-")
    for index in range(5):
        outer, inner = formulation(index, 16, "outer"), formulation(index, 16, "inner")
        exact_value = normal_objective(name, solve(name, outer).forces)
        low = normal_objective(lp, solve(lp, outer).forces)
        high = normal_objective(lp, solve(lp, inner).forces)
        assert low * (1 - 1e-7) <= exact_value <= high * (1 + 1e-7), (index, low, exact_value, high)


@pytest.mark.parametrize("name", ALL)
def test_grasps_that_cannot_hold_are_never_optimal(name: str) -> None:
    outside = GraspProblem.create(pinch().grasp, [0.0, 0.0, 0.0, 1.0, 0.0, 0.0], "torque-about-axis")
    for problem in [*cannot_hold(), outside]:
        for faces in (4, 16):
            f = build_formulation(problem, faces)
            # Only the last wrench lies outside range(G): the others need the solver to see it.
            assert f.equilibrium_feasible is (problem is not outside)
            # The references agree that these grasps cannot hold their wrench.
            assert solve("qp-clarabel", f).status is Status.INFEASIBLE
            assert solve("socp-clarabel", f).status is Status.INFEASIBLE
            for form in FORMS:
                result = solve(name, f, form=form)
                assert result.status in {Status.INFEASIBLE, Status.ITERATION_LIMIT}, (problem.name, form, result)
                assert result.forces is None


@pytest.mark.parametrize("name", ALL)
def test_rank_deficient_pinch_is_solved(name: str) -> None:
    exact = name.startswith("socp")
    for faces in FACES:
        f = build_formulation(pinch(), faces)
        assert f.rank == 5 and f.equilibrium_feasible
        ref = score(f, solve("socp-clarabel" if exact else "qp-clarabel", f).forces)
        for form in FORMS:
            result = solve(name, f, form=form)
            assert result.status is Status.OPTIMAL, (form, faces, result.message)
            got = score(f, result.forces)
            assert got.equilibrium_residual <= LP_TOL
            if name in LINEAR:
                assert (got.cone_violation if exact else got.pyramid_violation) <= LP_TOL
            else:
                assert abs(got.objective - ref.objective) <= REL_TOL * ref.objective


@pytest.mark.parametrize("name", ALL)
def test_single_contact_without_null_space(name: str) -> None:
    """One contact at the origin: rank 3, f = f_p is the only balancing force."""
    contact = Contact.create([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 0.5)
    inside = build_formulation(GraspProblem.create(Grasp.from_contacts([contact]), [0.1, 0, -1.0, 0, 0, 0]), 8)
    outside = build_formulation(GraspProblem.create(Grasp.from_contacts([contact]), [0.9, 0, -1.0, 0, 0, 0]), 8)
    assert inside.null_dim == 0 and outside.equilibrium_feasible
    for form in FORMS:
        result = solve(name, inside, form=form)
        assert result.status is Status.OPTIMAL, (form, result.message)
        assert np.allclose(result.forces, [1.0, -0.1, 0.0], atol=1e-7)  # G f = -w: fn along +z, ft1 along -x
        assert solve(name, outside, form=form).status is Status.INFEASIBLE


WARM = ["qp-osqp", "qp-proxqp", "qp-daqp", "socp-scs"]


@pytest.mark.parametrize("name", WARM)
def test_warm_start_gives_the_same_answer(name: str) -> None:
    assert method(name).supports_warm_start
    for form in FORMS:
        for index in range(3):
            base = formulation(index, 8, "outer")
            first = solve(name, base, form=form)
            assert first.warm_state is not None
            # A nearby wrench (a trajectory step) and the same problem again.
            nudged = build_formulation(GraspProblem.create(base.problem.grasp, base.wrench * 1.05 + 0.01), 8, "outer")
            for f in (base, nudged):
                cold = solve(name, f, form=form)
                warm = solve(name, f, warm_start=first.warm_state, form=form)
                assert cold.status is warm.status is Status.OPTIMAL
                a, b = score(f, cold.forces).objective, score(f, warm.forces).objective
                assert abs(a - b) <= REL_TOL * a, (form, index)


@pytest.mark.parametrize("name", WARM)
def test_a_warm_state_of_another_shape_is_ignored(name: str) -> None:
    small, large = formulation(0, 4, "outer"), formulation(2, 16, "outer")
    expected = score(large, reference(2, 16, "outer", name.startswith("socp"))).objective
    state = solve(name, small).warm_state
    for warm_start in (state, ("garbage",), None):
        result = solve(name, large, warm_start=warm_start)
        assert result.status is Status.OPTIMAL
        assert abs(score(large, result.forces).objective - expected) <= REL_TOL * expected


@pytest.mark.parametrize("name", ALL)
def test_inputs_are_not_mutated_and_answers_are_deterministic(name: str) -> None:
    f = formulation(1, 8, "inner")
    arrays = {
        key: np.array(getattr(f, key))
        for key in ("grasp_matrix", "wrench", "mu", "face_matrix", "particular", "reduced_matrix", "reduced_offset")
    }
    cls = method(name)
    options = cls.resolve_options({"form": "full"})
    before = dict(options)
    first = cls().solve(f, options)
    state = first.warm_state
    saved_state = None if state is None else [np.array(v) for v in state[1:]]
    second = cls().solve(f, options, warm_start=state)
    assert options == before
    for key, value in arrays.items():
        assert np.array_equal(getattr(f, key), value), key
    if saved_state is not None:
        assert all(np.array_equal(a, b) for a, b in zip(saved_state, state[1:], strict=True))
    if not cls.supports_warm_start:
        assert np.array_equal(first.forces, second.forces)
    assert np.array_equal(first.forces, cls().solve(f, options).forces)


@pytest.mark.parametrize("name", L2_PYRAMID + L2_EXACT)
def test_looser_accuracy_still_converges(name: str) -> None:
    exact = name.startswith("socp")
    f = formulation(2, 8, "outer")
    ref = score(f, reference(2, 8, "outer", exact)).objective
    for accuracy, tolerance in (("low", 1e-2), ("mid", 1e-4)):
        result = solve(name, f, accuracy=accuracy)
        assert result.status is Status.OPTIMAL, (accuracy, result.message)
        assert abs(score(f, result.forces).objective - ref) <= tolerance * ref, accuracy


def test_cvxpy_builds_each_shape_once() -> None:
    f = formulation(0, 4, "outer")
    other = build_formulation(GraspProblem.create(f.problem.grasp, f.wrench * 2.0), 4, "outer")
    solve("qp-cvxpy", f, form="full")
    again = solve("qp-cvxpy", other, form="full")
    assert again.info["compiled"] is False
    # New data in the cached problem: the answer is the new problem's, not the old one's.
    assert abs(score(other, again.forces).objective - 2.0 * score(f, solve("qp-clarabel", f).forces).objective) <= 1e-6


SILENT_SCRIPT = """
import json, sys
from graspbench.methods import get_method
from graspbench.problems import build_formulation
from graspbench.problems.paper import paper_example
f = build_formulation(paper_example(2), 8)
names = json.loads(sys.argv[1])
statuses = [str(get_method(n)().solve(f, get_method(n).resolve_options()).status) for n in names]
sys.stderr.write(json.dumps(statuses))
"""


def test_solvers_print_nothing() -> None:
    """HiGHS prints a banner on its first instance in a process; every adapter must stay silent."""
    out = subprocess.run(
        [sys.executable, "-c", SILENT_SCRIPT, json.dumps(ALL)], capture_output=True, text=True, timeout=600, check=True
    )
    assert out.stdout == ""
    assert json.loads(out.stderr) == ["optimal"] * len(ALL)
