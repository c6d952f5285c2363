"""The real-time solver (``graspbench.RealtimeSolver``): a controller loop of 10 000 calls on a moving
4-contact grasp, every answer checked against an independent reference (Clarabel called here
directly on the problem in its natural form: its status, and for an optimum the balance, the
cones and the forces); no allocation per call; one-line ValueErrors for bad arguments."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")
clarabel = pytest.importorskip("clarabel")
sp = pytest.importorskip("scipy.sparse")

import graspbench  # noqa: E402
from graspbench.problems import Contact, Grasp  # noqa: E402
from graspbench.problems.pyramid import pyramid_faces  # noqa: E402

N, FACES, CALLS = 4, 8, 10_000
# Four fingertips well below the equator of a unit sphere, at these azimuths (inward normals): every
# cone points upwards, so a wrench that pulls the object up cannot be held.
AZIMUTHS = np.array([0.1, 1.7, 3.2, 4.6])
ELEVATION = -0.9


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def base_frames() -> tuple[np.ndarray, np.ndarray]:
    """Positions (n x 3) and frames [normal t1 t2] (n x 3 x 3, columns) at t = 0."""
    positions, frames = [], []
    for a in AZIMUTHS:
        p = np.array([np.cos(a) * np.cos(ELEVATION), np.sin(a) * np.cos(ELEVATION), np.sin(ELEVATION)])
        normal = -p
        t1 = np.cross([0.0, 0.0, 1.0], normal)
        t1 /= np.linalg.norm(t1)
        positions.append(p)
        frames.append(np.column_stack([normal, t1, np.cross(normal, t1)]))
    return np.array(positions), np.array(frames)


POSITIONS, FRAMES = base_frames()
HESSIAN = sp.identity(3 * N, format="csc") * 2.0
AXES = np.random.default_rng(5).normal(size=(N, 3))


def grasp_matrix(positions: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """G (6 x 3n): contact i's force R_i f_i and its moment p_i x R_i f_i."""
    blocks = []
    for p, frame in zip(positions, frames, strict=True):
        skew = np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])
        blocks.append(np.vstack([frame, skew @ frame]))
    return np.hstack(blocks)


def grasp_at(t: float) -> np.ndarray:
    """The contacts slide on the sphere: each turns about its own axis by a few degrees."""
    positions, frames = [], []
    for i in range(N):
        turn = rotation(AXES[i], 0.08 * np.sin(0.9 * t + i))
        positions.append(turn @ POSITIONS[i])
        frames.append(turn @ FRAMES[i])
    return grasp_matrix(np.array(positions), np.array(frames))


def wrench_at(t: float) -> np.ndarray:
    """Gravity, a lateral push and a lift that for part of the time pulls harder than the weight (the
    grasp cannot hold it then: about 40% of the calls are infeasible)."""
    lift = -1.0 + 1.3 * np.sin(0.35 * t)
    return np.array([0.5 * np.sin(0.7 * t), 0.3 * np.cos(0.45 * t), lift, 0.1 * np.sin(t), 0.05, 0.02 * np.cos(t)])


def mu_at(t: float) -> np.ndarray:
    return 0.6 + 0.05 * np.sin(0.3 * t + np.arange(N))


def constraint_matrix(g: np.ndarray, mu: np.ndarray, faces: int | None) -> sp.csc_matrix:
    """[G; C] in CSC, C block-diagonal: each contact's pyramid faces, or -diag(mu, 1, 1) (the cone's
    rows: s = -C f in the second-order cone). Built from its pattern (scipy's vstack and block_diag
    cost more than the solve)."""
    k = 3 * N
    if faces is None:
        cone = np.zeros((k, 1))
        cone[:, 0] = -1.0
        cone[0::3, 0] = -mu
        cone_rows = 6 + np.arange(k)[:, None]
    else:
        cone = np.concatenate([pyramid_faces(faces, float(m)).T for m in mu])  # row j: column j's faces
        cone_rows = 6 + (np.arange(k) // 3)[:, None] * faces + np.arange(faces)[None, :]
    per = 6 + cone.shape[1]
    indices = np.concatenate([np.broadcast_to(np.arange(6), (k, 6)), cone_rows], axis=1).ravel()
    data = np.concatenate([g.T, cone], axis=1).ravel()
    rows = 6 + (k if faces is None else N * faces)
    return sp.csc_matrix((data, indices, np.arange(0, k * per + 1, per)), shape=(rows, k))


def reference(g: np.ndarray, w: np.ndarray, mu: np.ndarray, faces: int | None) -> tuple[str, np.ndarray | None]:
    """Clarabel on min ||f||^2 s.t. G f = -w and f in the pyramids (``faces``) or the cones."""
    k = 3 * N
    if faces is None:
        cones = [clarabel.ZeroConeT(6)] + [clarabel.SecondOrderConeT(3) for _ in range(N)]
    else:
        cones = [clarabel.ZeroConeT(6), clarabel.NonnegativeConeT(N * faces)]
    a = constraint_matrix(g, np.broadcast_to(mu, (N,)), faces)
    rhs = np.zeros(a.shape[0])
    rhs[:6] = -w
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    solution = clarabel.DefaultSolver(HESSIAN, np.zeros(k), a, rhs, cones, settings).solve()
    status = str(solution.status)
    if status in ("Solved", "AlmostSolved"):  # almost: within Clarabel's reduced tolerances (1e-5)
        return "optimal", np.asarray(solution.x)
    if status in ("PrimalInfeasible", "AlmostPrimalInfeasible"):
        return "infeasible", None
    return status, None


def check_answer(status: str, f: np.ndarray, g: np.ndarray, w: np.ndarray, mu: np.ndarray, faces: int | None) -> str:
    """'' if the answer agrees with the reference, else what is wrong."""
    expected, forces = reference(g, w, mu, faces)
    if faces is None and expected == "infeasible" and status == "forces_unbounded":
        expected = status  # a dual ray on the exact cones: no forces below a radius (the exact batch's claim)
    if status != expected:
        return f"status {status}, reference {expected}"
    if status != "optimal":
        return "" if np.all(np.isnan(f)) else "forces given without an answer"
    x = f.ravel()
    scale = max(1.0, float(np.linalg.norm(w)))
    if not np.linalg.norm(g @ x + w) <= 1e-8 * scale:
        return f"balance residual {np.linalg.norm(g @ x + w):.2e}"
    if faces is None:
        violation = np.max(np.hypot(f[:, 1], f[:, 2]) - mu * f[:, 0])
    else:
        violation = max(float(np.max(pyramid_faces(faces, float(m)) @ fi)) for m, fi in zip(mu, f, strict=True))
    if not violation <= 1e-8 * scale:
        return f"cone violation {violation:.2e}"
    if not np.linalg.norm(x - forces) <= 1e-5 * max(1.0, float(np.linalg.norm(forces))):
        return f"forces differ from the reference's by {np.linalg.norm(x - forces):.2e}"
    return ""


def test_the_reference_builds_the_problem_it_says() -> None:
    g, mu = grasp_at(0.4), mu_at(0.4)
    blocks = sp.block_diag([pyramid_faces(FACES, float(m)) for m in mu])
    assert np.array_equal(constraint_matrix(g, mu, FACES).toarray(), sp.vstack([g, blocks]).toarray())
    cones = sp.block_diag([np.diag([-m, -1.0, -1.0]) for m in mu])
    assert np.array_equal(constraint_matrix(g, mu, None).toarray(), sp.vstack([g, cones]).toarray())


def test_the_grasp_matrix_here_is_the_libraries() -> None:
    """The test's own G (an independent reference) is graspbench's for the same contacts."""
    contacts = [
        Contact.create(p, frame[:, 0], 0.6, [frame[:, 1].tolist(), frame[:, 2].tolist()], f"c{i}")
        for i, (p, frame) in enumerate(zip(POSITIONS, FRAMES, strict=True))
    ]
    assert np.allclose(Grasp.from_contacts(contacts).grasp_matrix, grasp_matrix(POSITIONS, FRAMES), atol=1e-14)


@pytest.mark.parametrize(("method", "faces"), [("dual-active-set", FACES), ("dual-exact-newton", None)])
def test_a_controller_loop_of_ten_thousand_calls_is_right_every_time(method: str, faces: int | None) -> None:
    """Every call gets a new G, w and mu (solve), except every fourth, a new wrench on the last
    G (step); every answer is checked against Clarabel."""
    solver = graspbench.RealtimeSolver(method, N, faces=faces)
    statuses: dict[str, int] = {}
    wrong = []
    g, mu = grasp_at(0.0), mu_at(0.0)
    for i in range(CALLS):
        t = 0.01 * i
        w = wrench_at(t)
        if i % 4 == 3:
            status, f = solver.step(w)
        else:
            g, mu = grasp_at(t), mu_at(t)
            status, f = solver.solve(g, w, mu)
        assert f is solver.forces  # the solver's own array, overwritten
        statuses[status] = statuses.get(status, 0) + 1
        problem = check_answer(status, f, g, w, mu, faces)
        if problem:
            wrong.append(f"call {i} ({'step' if i % 4 == 3 else 'solve'}): {problem}")
    assert not wrong, f"{len(wrong)} wrong answers, first: {wrong[:5]}"
    refused = statuses.get("infeasible", 0) + statuses.get("forces_unbounded", 0)
    assert statuses.get("optimal", 0) > CALLS // 3 and refused > CALLS // 4, statuses


def test_the_daqp_baseline_answers_the_same_problem() -> None:
    """The baseline setting (DAQP's one-call API on arrays written from G, w and mu), on a shorter loop."""
    solver = graspbench.RealtimeSolver("qp-daqp", N, faces=FACES)
    wrong = []
    for i in range(400):
        t = 0.25 * i
        w = wrench_at(t)
        if i % 2:
            status, f = solver.step(w)  # on the last solve's G and mu
        else:
            g, mu = grasp_at(t), mu_at(t)
            status, f = solver.solve(g, w, mu)
        problem = check_answer(status, f, g, w, mu, FACES)
        if problem:
            wrong.append(f"call {i}: {problem}")
    assert not wrong, wrong[:5]


def test_a_call_allocates_nothing() -> None:
    """A call allocates nothing in compiled code (numba's allocation counters: its entry compiled
    without reference counting wraps no argument either); the forces come back in the solver's
    array or the caller's ``out``."""
    from numba.core.runtime import _nrt_python as nrt

    solvers = [graspbench.RealtimeSolver("dual-active-set", N, faces=FACES)]
    solvers.append(graspbench.RealtimeSolver("dual-exact-newton", N))
    g, w, mu = grasp_at(0.3), wrench_at(0.3), mu_at(0.3)
    out = np.empty((N, 3))
    was = nrt.memsys_stats_enabled()
    nrt.memsys_enable_stats()
    try:
        for s in solvers:
            before = nrt.memsys_get_stats_alloc()
            for _ in range(100):
                s.solve(g, w, mu)
                s.step(1.1 * w)
                assert s.solve(g, w, 0.6, out=out)[1] is out
            assert nrt.memsys_get_stats_alloc() == before
        # the counters do count: a batch call allocates its outputs and its workspaces
        from graspbench.methods.native.batched_exact import solve_exact_stacked

        before = nrt.memsys_get_stats_alloc()
        solve_exact_stacked(g[None], w[None], mu[None], threads=1)
        assert nrt.memsys_get_stats_alloc() - before > 10
    finally:
        if not was:
            nrt.memsys_disable_stats()


def test_mu_as_a_number_or_per_contact_and_any_strides() -> None:
    solver = graspbench.RealtimeSolver("dual-active-set", N, faces=FACES, pyramid="inner")
    g, w = grasp_at(0.0), wrench_at(0.0)
    _, first = solver.solve(g, w, 0.6)
    first = first.copy()
    assert np.array_equal(solver.solve(np.asfortranarray(g), list(w), np.full(N, 0.6))[1], first)
    assert np.array_equal(solver.solve(g.tolist(), w, np.float64(0.6))[1], first)
    assert solver.solve(g, w, [0.6, 0.6, 0.6, 0.3])[0] in ("optimal", "infeasible")


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: graspbench.RealtimeSolver("qp-clarabel", 4, faces=8), "covers"),
        (lambda: graspbench.RealtimeSolver("dual-active-set", 4), "give faces"),
        (lambda: graspbench.RealtimeSolver("dual-active-set", 4, faces=2), "face count"),
        (lambda: graspbench.RealtimeSolver("dual-active-set", 4, faces=8, pyramid="middle"), "pyramid"),
        (lambda: graspbench.RealtimeSolver("dual-exact-newton", 4, faces=8), "exact cones"),
        (lambda: graspbench.RealtimeSolver("dual-exact-newton", 0), "contacts"),
        (lambda: graspbench.RealtimeSolver("dual-exact-newton", 4, accuracy="best"), "accuracy"),
    ],
)
def test_bad_construction_raises_one_line(make, match) -> None:
    with pytest.raises(ValueError, match=match) as err:
        make()
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("method", ["dual-active-set", "dual-exact-newton", "qp-daqp"])
def test_bad_calls_raise_one_line(method: str) -> None:
    solver = graspbench.RealtimeSolver(method, N, faces=None if method == "dual-exact-newton" else FACES)
    g, w = grasp_at(0.0), wrench_at(0.0)
    with pytest.raises(ValueError, match="step"):
        solver.step(w)
    bad_g = g.copy()
    bad_g[2, 3] = np.nan
    calls = [
        (lambda: solver.solve(g[:, :9], w, 0.6), "6 x 12"),
        (lambda: solver.solve(g, w[:5], 0.6), "6 numbers"),
        (lambda: solver.solve(g, w, [0.6, 0.6]), "mu"),
        (lambda: solver.solve(g, w, -0.6), "mu"),
        (lambda: solver.solve(g, w, "a lot"), "mu"),
        (lambda: solver.solve(bad_g, w, 0.6), "finite"),
        (lambda: solver.solve(g, w, 0.6, out=np.empty((3, 4))), "out"),
        (lambda: solver.solve(g, w, 0.6, out=np.empty((4, 3), dtype=np.float32)), "out"),
    ]
    for call, match in calls:
        with pytest.raises(ValueError, match=match) as err:
            call()
        assert "\n" not in str(err.value)
    status, _ = solver.solve(g, w, 0.6)
    assert status in ("optimal", "infeasible", "forces_unbounded")
    with pytest.raises(ValueError, match="finite"):
        solver.step(np.full(6, np.inf))


@pytest.mark.parametrize("cone", ["pyramid", "exact"])
def test_one_grasp_gets_the_batchs_answer(cone: str) -> None:
    """The real-time call runs the batch's per-grasp code: on random grasps (feasible, infeasible
    and near the edge, where the Newton method hands over to the interior point) its status and
    forces are the batch's, a pinch grasp (rank 5) included."""
    from graspbench.methods.native.batched import solve_stacked, stack_problems
    from graspbench.methods.native.batched_exact import NEWTON_MAX_STEPS, solve_exact_stacked, stack_exact

    from .grasps import pinch_problem, sphere_problem

    problems = [sphere_problem(seed, n=4, mu=0.3, wrench_scale=scale) for seed in range(60) for scale in (0.2, 1.5)]
    if cone == "pyramid":
        batch = solve_stacked(*stack_problems(problems, FACES, "outer"), threads=1)
        solver = graspbench.RealtimeSolver("dual-active-set", 4, faces=FACES)
    else:
        batch = solve_exact_stacked(*stack_exact(problems), threads=1)
        solver = graspbench.RealtimeSolver("dual-exact-newton", 4)
    for i, p in enumerate(problems):
        status, f = solver.solve(p.grasp.grasp_matrix, p.wrench, p.grasp.mu)
        assert status == batch.statuses[i], i
        if cone == "pyramid":  # the same arithmetic
            assert np.array_equal(f.ravel(), batch.forces[i], equal_nan=True), i
            assert solver.iterations == batch.iterations[i], i
        else:  # the Newton kernel's fastmath may round differently where it is compiled into another caller
            assert np.allclose(f.ravel(), batch.forces[i], rtol=1e-9, atol=1e-12, equal_nan=True), i
    assert {"optimal", "infeasible" if cone == "pyramid" else "forces_unbounded"} <= set(batch.statuses)
    if cone == "exact":
        assert np.any(batch.iterations > NEWTON_MAX_STEPS)  # the interior point answered some
    pinch = pinch_problem()
    small = graspbench.RealtimeSolver(solver.method, 2, faces=solver.faces)
    status, f = small.solve(pinch.grasp.grasp_matrix, pinch.wrench, pinch.grasp.mu)
    if cone == "pyramid":
        expected = solve_stacked(*stack_problems([pinch], FACES, "outer"), threads=1)
    else:
        expected = solve_exact_stacked(*stack_exact([pinch]), threads=1)
    assert status == expected.statuses[0] == "optimal"
    assert np.allclose(f.ravel(), expected.forces[0], rtol=1e-9, atol=1e-12)
