"""The compiled Goldfarb-Idnani solver (safety_filter.core.dense_qp) and its backend.

Its answers are checked three ways: against DAQP and quadprog (independent
implementations), by a KKT / Farkas check computed here from the returned x and
multipliers, and on the QPs that the project's own robust controller solves.
"""

import gymnasium as gym
import numpy as np
import pytest
from numba import njit

import stepstone_gym  # noqa: F401  (registers the environments)
from agents.hzd import HZDAgent, HZDConfig
from safety_filter.core import dense_qp
from safety_filter.core.qp import (
    BACKENDS,
    INF_BOUND,
    ActiveSetBackend,
    DAQPBackend,
    QPStatus,
    QuadprogBackend,
    make_backend,
)
from safety_filter.core.robust_qp import FilterStatus
from safety_filter.exceptions import SolverError

TOL = 1e-9  # the kernel's default primal tolerance


def kernel_solve(H, f, A, l, u, active=None, max_iter=dense_qp.DEFAULT_MAX_ITER, ws=None):
    """One kernel solve; returns (status, iterations, x, y, active)."""
    n, m = len(f), len(l)
    work, iwork = dense_qp.make_workspace(n) if ws is None else ws
    active = np.zeros(m, dtype=np.int8) if active is None else active
    x, y = np.empty(n), np.empty(m)
    l = np.maximum(l, -INF_BOUND)
    u = np.minimum(u, INF_BOUND)
    status, iterations = dense_qp.solve(H, f, A, l, u, active, x, y, work, iwork, max_iter, TOL)
    return status, iterations, x, y, active


def random_qp(rng, n, m, infeasible=False):
    """Strictly convex QP with every kind of row, feasible at a known point x0 unless
    ``infeasible``, in which case the last row contradicts a combination of rows 0-2.

    Returns:
        H, f, A, l, u.
    """
    M = rng.standard_normal((n, n))
    H = M @ M.T + 0.5 * np.eye(n)
    f = 3.0 * rng.standard_normal(n)
    A = rng.standard_normal((m, n))
    x0 = rng.standard_normal(n)
    Ax0 = A @ x0
    l = Ax0 - rng.uniform(0.0, 1.0, m)
    u = Ax0 + rng.uniform(0.0, 1.0, m)
    kind = rng.integers(0, 6, m)
    kind[:3] = 5  # two-sided: the rows the infeasible variant combines
    l[kind == 0] = -np.inf  # upper bound only
    u[kind == 1] = np.inf  # lower bound only
    l[kind == 2] = -INF_BOUND  # absent by magnitude
    eq = kind == 3
    l[eq] = u[eq] = Ax0[eq]
    # Duplicate and parallel rows (scaled, possibly flipped copies), consistent at x0.
    for _ in range(rng.integers(0, 4)):
        i, j = rng.choice(np.arange(3, m - 1), 2, replace=False)
        c = rng.choice([1.0, -2.0, 0.5, 3.0])
        A[j] = c * A[i]
        if rng.random() < 0.3:
            l[j] = u[j] = c * Ax0[i]
        else:
            ends = c * (Ax0[i] + np.array([-1.0, 1.0]) * rng.uniform(0.0, 1.0, 2))
            l[j], u[j] = np.sort(ends)
        Ax0[j] = A[j] @ x0
    if infeasible:
        # w . (A[:3] x) <= w . u[:3] < w . u[:3] + gap <= (w @ A[:3]) x: no x satisfies all.
        w = rng.uniform(0.5, 1.5, 3)
        A[-1] = w @ A[:3]
        l[-1] = w @ u[:3] + rng.uniform(0.1, 1.0)
        u[-1] = np.inf
    return H, f, A, l, u


def dependent_equalities(A, l, u):
    """Whether the equality rows are linearly dependent (quadprog then fails)."""
    eq = l == u
    return np.count_nonzero(eq) > np.linalg.matrix_rank(A[eq]) if eq.any() else False


def check_kkt(H, f, A, l, u, x, y):
    """Optimality of x, certified by the multipliers y (H x + f + A'y = 0, signs, slack)."""
    Ax = A @ x
    lo, hi = l > -INF_BOUND, u < INF_BOUND
    assert np.all(l[lo] - Ax[lo] <= 1e-8 * np.maximum(1.0, np.abs(l[lo])))
    assert np.all(Ax[hi] - u[hi] <= 1e-8 * np.maximum(1.0, np.abs(u[hi])))
    residual = H @ x + f + A.T @ y
    scale = np.abs(H) @ np.abs(x) + np.abs(f) + np.abs(A.T) @ np.abs(y)
    assert np.max(np.abs(residual)) <= 1e-10 * max(1.0, np.max(scale))
    # A negative multiplier pushes up from a finite lower bound that is attained, a
    # positive one down from an attained upper bound; every other row has y = 0.
    below, above = y < 0, y > 0
    assert np.all(lo[below]) and np.all(hi[above])
    assert np.all(np.abs(Ax - l)[below] <= 1e-8 * np.maximum(1.0, np.abs(l[below])))
    assert np.all(np.abs(Ax - u)[above] <= 1e-8 * np.maximum(1.0, np.abs(u[above])))


def check_farkas(A, l, u, y):
    """y proves infeasibility: A'y = 0 and sum_{y>0} y u + sum_{y<0} y l < 0."""
    below, above = y < 0, y > 0
    scale = np.max(np.abs(y))
    assert scale > 0.0
    assert np.all(l[below] > -INF_BOUND) and np.all(u[above] < INF_BOUND)
    assert np.max(np.abs(A.T @ y)) <= 1e-10 * scale * max(1.0, np.max(np.abs(A)))
    assert y[above] @ u[above] + y[below] @ l[below] < -1e-6 * scale


def test_random_qps_agree_with_daqp_and_quadprog_and_satisfy_kkt():
    rng = np.random.default_rng(20261201)
    counts = {"solved": 0, "infeasible": 0, "quadprog": 0}
    for trial in range(3000):
        n, m = int(rng.integers(9, 26)), int(rng.integers(15, 46))
        H, f, A, l, u = random_qp(rng, n, m, infeasible=trial % 3 == 0)
        status, _, x, y, active = kernel_solve(H, f, A, l, u)
        daqp_solution = DAQPBackend(n, m).solve(H, f, A, l, u)
        if trial % 3 == 0:
            assert status == dense_qp.INFEASIBLE, trial
            assert daqp_solution.status is QPStatus.INFEASIBLE, trial
            assert np.all(np.isnan(x)) and not active.any()
            check_farkas(A, l, u, y)
            counts["infeasible"] += 1
        else:
            assert status == dense_qp.SOLVED, trial
            assert daqp_solution.status is QPStatus.SOLVED, trial
            scale = max(1.0, np.max(np.abs(x)))
            assert np.max(np.abs(x - daqp_solution.x)) <= 1e-7 * scale, trial
            check_kkt(H, f, A, l, u, x, y)
            # Multipliers live on the reported active set, on the reported side.
            inequality = l != u
            assert np.all(active[y != 0] != 0)
            assert np.all(active[(y < 0) & inequality] == -1)
            assert np.all(active[(y > 0) & inequality] == 1)
            counts["solved"] += 1
        if not dependent_equalities(A, l, u):  # quadprog rejects dependent equalities
            quadprog_solution = QuadprogBackend(n, m).solve(H, f, A, l, u)
            assert quadprog_solution.status is daqp_solution.status, trial
            if status == dense_qp.SOLVED:
                assert np.max(np.abs(x - quadprog_solution.x)) <= 1e-7 * scale, trial
            counts["quadprog"] += 1
    assert counts["solved"] == 2000 and counts["infeasible"] == 1000
    assert counts["quadprog"] > 2500


def test_ill_conditioned_diagonal_hessian():
    # Like the safety filter's QP: weights 2 (inputs), 2e3 (CLF relaxation) and 1e-8
    # (auxiliary |mu| bounds) give cond(H) = 2e11; the dependence test must not call
    # rows dependent that differ only in the stiff directions.
    rng = np.random.default_rng(5)
    for _ in range(300):
        n, m = 14, 30
        H = np.diag(10.0 ** rng.uniform(-8, 3, n))
        f = rng.standard_normal(n) * 10.0 ** rng.uniform(-2, 2, n)
        A = rng.standard_normal((m, n)) * 10.0 ** rng.uniform(-1, 2, (m, 1))
        x0 = rng.standard_normal(n)
        Ax0 = A @ x0
        l = Ax0 - rng.uniform(0.0, 1.0, m)
        u = np.where(rng.random(m) < 0.5, np.inf, Ax0 + rng.uniform(0.0, 1.0, m))
        status, _, x, y, _ = kernel_solve(H, f, A, l, u)
        assert status == dense_qp.SOLVED
        check_kkt(H, f, A, l, u, x, y)
        reference = DAQPBackend(n, m).solve(H, f, A, l, u)
        assert reference.status is QPStatus.SOLVED
        np.testing.assert_allclose(x, reference.x, rtol=0, atol=1e-7 * max(1, np.abs(x).max()))


@pytest.fixture(scope="module")
def controller_run():
    """The paper's robust controller in the hybrid environment, with every QP it solved."""
    agent = HZDAgent(compiled=False)  # the Python path, whose QP backends are recorded
    qp = agent.controller.qp
    recorded = {"main": [], "relaxed": []}
    main_statuses = []  # DAQP's status of each tick's first QP

    def record(backend, key):
        solve = backend.solve

        def recording_solve(H, f, A, l, u, *, check=True):
            recorded[key].append(tuple(np.array(a) for a in (H, f, A, l, u)))
            solution = solve(H, f, A, l, u, check=check)
            if key == "main":
                main_statuses.append(solution.status)
            return solution

        backend.solve = recording_solve

    record(qp._backend, "main")
    record(qp._relaxed, "relaxed")
    env = gym.make("stepstone_gym/RabbitStones-v1", physics="hybrid")
    obs, _ = env.reset(seed=0)
    observations, actions, statuses = [], [], []
    for _ in range(3000):  # 3 s; seed 0 ends earlier (about 2.6 s)
        action, _ = agent.predict(obs)
        observations.append(obs)
        actions.append(action)
        statuses.append(agent.last.qp.status)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    env.close()
    return recorded, observations, np.array(actions), statuses, main_statuses


def test_controller_qps_agree_with_daqp(controller_run):
    recorded = controller_run[0]
    # The run must exercise infeasible ticks and the relaxed QP, or it proves little.
    assert len(recorded["main"]) > 2000 and len(recorded["relaxed"]) > 10
    n_infeasible = n_daqp_short = 0
    for qps in recorded.values():
        n, m = qps[0][0].shape[0], qps[0][2].shape[0]
        warm = ActiveSetBackend(n, m)  # warm-started through the sequence, as in the loop
        for H, f, A, l, u in qps:
            # DAQP cold: its warm-started answers were seen to be off by up to 1e-2 in
            # the weakly penalised auxiliary variables (objective curvature 1e-8).
            reference = DAQPBackend(n, m).solve(H, f, A, l, u)
            solution = warm.solve(H, f, A, l, u)
            assert solution.status is reference.status
            if reference.status is QPStatus.SOLVED:
                status, _, x, y, _ = kernel_solve(H, f, A, l, u)
                check_kkt(H, f, A, np.maximum(l, -INF_BOUND), np.minimum(u, INF_BOUND), x, y)
                scale = max(1.0, np.max(np.abs(reference.x)))
                if np.max(np.abs(solution.x - reference.x)) > 1e-7 * scale:
                    # DAQP stopped short on the relaxed QP's flat directions (delta and
                    # the slacks weigh 2e-3 and 1e-8): ours is optimal by the KKT
                    # certificate above, and lower.
                    assert solution.objective <= reference.objective
                    n_daqp_short += 1
            else:
                assert reference.status is QPStatus.INFEASIBLE
                status, _, _, y, _ = kernel_solve(H, f, A, l, u)
                assert status == dense_qp.INFEASIBLE
                check_farkas(A, np.maximum(l, -INF_BOUND), np.minimum(u, INF_BOUND), y)
                n_infeasible += 1
    # Every infeasible tick was relaxed (DAQP's inaccurate warm answers add a few more).
    assert 10 < n_infeasible <= len(recorded["relaxed"])
    assert n_daqp_short <= 2


def test_controller_runs_end_to_end_on_the_activeset_backend(controller_run):
    _, observations, actions, statuses, daqp_statuses = controller_run
    config = HZDConfig(footstep=True, contact=True, robust=True, backend="activeset")
    agent = HZDAgent(config=config)
    assert type(agent.controller.qp._backend) is ActiveSetBackend
    # The same observations give the same torques and QP outcomes as with DAQP, except
    # where DAQP's warm-started answer failed the feasibility check (INACCURATE) and the
    # tick went to the relaxed QP: the exact solver solves those as posed.
    n_inaccurate = 0
    for obs, action, status, daqp_status in zip(
        observations, actions, statuses, daqp_statuses, strict=True
    ):
        mine, _ = agent.predict(obs)
        assert agent.last.qp.backend == "activeset"
        if daqp_status is QPStatus.INACCURATE:
            assert agent.last.qp.status is FilterStatus.OPTIMAL
            n_inaccurate += 1
            continue
        assert agent.last.qp.status is status
        np.testing.assert_allclose(mine, action, rtol=0, atol=1e-6)
    assert n_inaccurate <= 3
    # And it drives the environment itself.
    env = gym.make("stepstone_gym/RabbitStones-v1", physics="hybrid")
    obs, _ = env.reset(seed=1)
    for _ in range(500):
        action, _ = agent.predict(obs)
        assert agent.last.qp.ok and not agent.last.fallback
        obs, _, terminated, truncated, _ = env.step(action)
        assert not (terminated or truncated)
    env.close()


def drifting_qps(rng, n, m, ticks):
    """QPs whose cost, rows and feasible point drift smoothly, feasible at every tick."""
    M = rng.standard_normal((n, n))
    H = M @ M.T + 0.5 * np.eye(n)
    f0, A0, x0 = 3.0 * rng.standard_normal(n), rng.standard_normal((m, n)), np.zeros(n)
    below, above = rng.uniform(0.0, 1.0, m), rng.uniform(0.0, 1.0, m)
    kind = rng.integers(0, 5, m)  # 0: upper only, 1: lower only, 2: equality, else both
    phases = rng.uniform(0.0, 2 * np.pi, (3, m, n))
    for t in range(ticks):
        A = A0 + 0.05 * np.sin(0.01 * t + phases[0])
        x0 = np.sin(0.01 * t + phases[1, 0])
        f = f0 + 2.0 * np.sin(0.01 * t + phases[2, 0])
        Ax0 = A @ x0
        l, u = Ax0 - below, Ax0 + above
        l[kind == 0] = -np.inf
        u[kind == 1] = np.inf
        l[kind == 2] = u[kind == 2] = Ax0[kind == 2]
        yield H, f, A, l, u


def test_warm_start_through_a_drifting_sequence_matches_cold_solves():
    rng = np.random.default_rng(3)
    ws = dense_qp.make_workspace(12)
    active = np.zeros(30, dtype=np.int8)
    warm_iterations = cold_iterations = 0
    for H, f, A, l, u in drifting_qps(rng, 12, 30, 400):
        status, iterations, x, y, _ = kernel_solve(H, f, A, l, u, active=active, ws=ws)
        cold_status, cold, x_cold, _, active_cold = kernel_solve(H, f, A, l, u)
        assert status == cold_status == dense_qp.SOLVED
        np.testing.assert_allclose(x, x_cold, rtol=0, atol=1e-9 * max(1, np.abs(x).max()))
        assert np.array_equal(active, active_cold)
        check_kkt(H, f, A, l, u, x, y)
        warm_iterations += iterations
        cold_iterations += cold
    assert cold_iterations > 2000  # a busy active set ...
    assert warm_iterations < 0.2 * cold_iterations  # ... that the warm start carries over


def test_solution_is_a_fixed_point_of_the_warm_start():
    rng = np.random.default_rng(4)
    H, f, A, l, u = random_qp(rng, 10, 25)
    status, _, x, _, active = kernel_solve(H, f, A, l, u)
    assert status == dense_qp.SOLVED and active.any()
    again, iterations, x_again, _, active_again = kernel_solve(H, f, A, l, u, active=active)
    assert again == dense_qp.SOLVED and iterations == 0
    assert np.array_equal(active_again, active)
    np.testing.assert_allclose(x_again, x, rtol=0, atol=1e-12)


WARM_PATTERNS = ("random", "all_lower", "all_upper", "flipped", "every_side")


@pytest.mark.parametrize("pattern", WARM_PATTERNS)
def test_wrong_warm_start_gives_the_cold_answer(pattern):
    rng = np.random.default_rng(WARM_PATTERNS.index(pattern))
    for trial in range(150):
        n, m = int(rng.integers(9, 20)), int(rng.integers(15, 40))
        H, f, A, l, u = random_qp(rng, n, m, infeasible=trial % 4 == 0)
        status, _, x, _, active = kernel_solve(H, f, A, l, u)
        if pattern == "random":
            warm = rng.integers(-1, 2, m)
        elif pattern == "all_lower":
            warm = -np.ones(m)
        elif pattern == "all_upper":
            warm = np.ones(m)
        elif pattern == "flipped":
            warm = -active.astype(int) + (active == 0) * rng.integers(-1, 2, m)
        else:  # alternating sides on every row, absent bounds included
            warm = np.where(np.arange(m) % 2 == 0, -1, 1)
        warm = warm.astype(np.int8)
        warm_status, _, x_warm, y_warm, _ = kernel_solve(H, f, A, l, u, active=warm)
        assert warm_status == status
        if status == dense_qp.SOLVED:
            np.testing.assert_allclose(x_warm, x, rtol=0, atol=1e-9 * max(1, np.abs(x).max()))
            check_kkt(H, f, A, l, u, x_warm, y_warm)
        else:
            assert status == dense_qp.INFEASIBLE
            check_farkas(A, np.maximum(l, -INF_BOUND), np.minimum(u, INF_BOUND), y_warm)


def test_a_warm_attempt_that_fails_is_repeated_cold():
    # min |x|^2/2 s.t. 1 <= x_i <= 2: a cold start adds the five lower bounds (5
    # iterations). Starting at the upper bounds first drops those five, so with
    # max_iter = 5 the warm attempt runs out and only the cold retry can succeed.
    H, f, A = np.eye(5), np.zeros(5), np.eye(5)
    l, u = np.ones(5), 2.0 * np.ones(5)
    status, cold, x, _, active = kernel_solve(H, f, A, l, u, max_iter=5)
    assert status == dense_qp.SOLVED and cold == 5 and np.all(active == -1)
    warm = np.ones(5, dtype=np.int8)
    status, iterations, x_warm, _, _ = kernel_solve(H, f, A, l, u, active=warm, max_iter=5)
    assert status == dense_qp.SOLVED
    assert iterations == 10  # 5 warm (dropping the upper bounds) + 5 cold
    np.testing.assert_allclose(x_warm, np.ones(5), atol=1e-14)


def test_iteration_limit():
    H, f, A = np.eye(5), np.zeros(5), np.eye(5)
    l, u = np.ones(5), np.full(5, np.inf)
    status, iterations, x, _, active = kernel_solve(H, f, A, l, u, max_iter=2)
    assert status == dense_qp.MAX_ITER and iterations == 2
    assert np.all(np.isnan(x)) and not active.any()
    backend = ActiveSetBackend(5, 5, iter_limit=2)
    assert backend.solve(H, f, A, l, u).status is QPStatus.MAX_ITER


def test_equality_and_two_sided_rows_and_multiplier_signs():
    # min |x - p|^2/2 with x0 + x1 = 1 (equality), -0.2 <= x2 <= 0.2 (two-sided) and
    # x3 >= 1 (one-sided), x4 free: x = (0.5 + (p0 - p1)/2, 0.5 - (p0 - p1)/2, 0.2, 1, p4).
    p = np.array([3.0, -1.0, 5.0, -2.0, 0.7])
    A = np.array([[1.0, 1, 0, 0, 0], [0, 0, 1, 0, 0], [0, 0, 0, 1, 0]])
    l = np.array([1.0, -0.2, 1.0])
    u = np.array([1.0, 0.2, np.inf])
    status, _, x, y, active = kernel_solve(np.eye(5), -p, A, l, u)
    assert status == dense_qp.SOLVED
    np.testing.assert_allclose(x, [2.5, -1.5, 0.2, 1.0, 0.7], atol=1e-14)
    # y from x - p + A'y = 0: (p0 + p1 - 1)/2 = 0.5 on the equality, p2 - 0.2 = 4.8 > 0
    # at the upper side of x2, p3 - 1 = -3 < 0 at the lower side of x3.
    np.testing.assert_allclose(y, [0.5, 4.8, -3.0], atol=1e-14)
    assert active[1] == 1 and active[2] == -1 and active[0] != 0


def test_hessian_change_refactorises():
    rng = np.random.default_rng(6)
    H1, f, A, l, u = random_qp(rng, 9, 20)
    H2 = H1 + np.diag(rng.uniform(1.0, 2.0, 9))
    ws = dense_qp.make_workspace(9)
    for H in (H1, H2, H1):
        _, _, x_shared, _, _ = kernel_solve(H, f, A, l, u, ws=ws)
        _, _, x_fresh, _, _ = kernel_solve(H, f, A, l, u)
        np.testing.assert_array_equal(x_shared, x_fresh)


@njit
def _solve_many(H, F, A, l, u, active, x, y, work, iwork):
    """A compiled caller: solves a sequence of QPs that differ in f, warm-started."""
    total = 0
    for k in range(F.shape[0]):
        status, iterations = dense_qp.solve(H, F[k], A, l, u, active, x, y, work, iwork)
        if status != dense_qp.SOLVED:
            return -1
        total += iterations
    return total


def test_callable_from_compiled_code():
    rng = np.random.default_rng(7)
    H, f, A, l, u = random_qp(rng, 10, 20)
    l, u = np.maximum(l, -INF_BOUND), np.minimum(u, INF_BOUND)
    F = f + 0.01 * np.arange(50)[:, None]
    work, iwork = dense_qp.make_workspace(10)
    active, x, y = np.zeros(20, dtype=np.int8), np.empty(10), np.empty(20)
    assert _solve_many(H, F, A, l, u, active, x, y, work, iwork) >= 0
    _, _, x_cold, _, _ = kernel_solve(H, F[-1], A, l, u)
    np.testing.assert_allclose(x, x_cold, rtol=0, atol=1e-9 * max(1, np.abs(x).max()))


def test_backend_is_registered_with_its_options():
    assert BACKENDS["activeset"] is ActiveSetBackend
    backend = make_backend("activeset", 3, 2, primal_tol=1e-8, iter_limit=50)
    assert isinstance(backend, ActiveSetBackend)
    with pytest.raises(Exception, match="primal_tol"):
        make_backend("activeset", 3, 2, primal_tol=0.0)
    with pytest.raises(Exception, match="iter_limit"):
        make_backend("activeset", 3, 2, iter_limit=0)


def test_backend_reports_infeasible_and_recovers():
    rng = np.random.default_rng(8)
    backend = ActiveSetBackend(12, 30)
    H, f, A, l, u = random_qp(rng, 12, 30)
    assert backend.solve(H, f, A, l, u).status is QPStatus.SOLVED
    assert backend.active.any()
    H, f, A, l, u = random_qp(rng, 12, 30, infeasible=True)
    infeasible = backend.solve(H, f, A, l, u)
    assert infeasible.status is QPStatus.INFEASIBLE
    assert np.all(np.isnan(infeasible.x)) and not backend.active.any()  # next start: cold
    check_farkas(A, np.maximum(l, -INF_BOUND), np.minimum(u, INF_BOUND), backend.y)
    H, f, A, l, u = random_qp(rng, 12, 30)
    recovered = backend.solve(H, f, A, l, u)
    assert recovered.status is QPStatus.SOLVED
    np.testing.assert_allclose(recovered.x, DAQPBackend(12, 30).solve(H, f, A, l, u).x,
                               rtol=0, atol=1e-7 * max(1, np.abs(recovered.x).max()))


def test_crossed_and_unsatisfiable_bounds_are_infeasible():
    H, f, A = np.eye(2), np.zeros(2), np.eye(2)
    backend = ActiveSetBackend(2, 2)
    for l, u in (([0.0, 1.0], [1.0, 0.5]), ([np.inf, 0.0], [np.inf, 1.0]),
                 ([0.0, -np.inf], [1.0, -np.inf])):
        # check=False: the kernel's own guard, not the backend's input validation.
        solution = backend.solve(H, f, A, np.array(l), np.array(u), check=False)
        assert solution.status is QPStatus.INFEASIBLE


def test_non_finite_data_is_an_error():
    H, f, A = np.eye(3), np.ones(3), np.eye(3)
    l, u = -np.ones(3), np.ones(3)
    backend = ActiveSetBackend(3, 3)
    for name in ("H", "f", "A", "l"):
        data = {"H": H.copy(), "f": f.copy(), "A": A.copy(), "l": l.copy(), "u": u.copy()}
        data[name][(1, 0) if name in ("H", "A") else 1] = np.nan  # H: its lower triangle
        status, _, x, _, _ = kernel_solve(**data)
        assert status == dense_qp.NOT_FINITE, name
        assert np.all(np.isnan(x))
        if name != "H":  # a NaN Hessian fails the factorisation: SolverError below
            assert backend.solve(**data, check=False).status is QPStatus.ERROR
    # A NaN in the one active row after a warm start is caught as well.
    A_nan = A.copy()
    A_nan[0, 0] = np.nan
    status, _, _, _, _ = kernel_solve(H, -3 * f, A_nan, l, u, active=np.ones(3, np.int8))
    assert status == dense_qp.NOT_FINITE


@pytest.mark.parametrize("H", [np.diag([1.0, 0.0]), np.diag([1.0, -1.0]),
                               np.array([[1.0, 1.0], [1.0, 1.0]])])
def test_semidefinite_or_indefinite_hessian_is_rejected(H):
    A, l, u = np.ones((1, 2)), np.zeros(1), np.ones(1)
    status, _, x, _, _ = kernel_solve(H, np.zeros(2), A, l, u)
    assert status == dense_qp.NOT_POSITIVE_DEFINITE and np.all(np.isnan(x))
    with pytest.raises(SolverError, match="positive definite"):
        ActiveSetBackend(2, 1).solve(H, np.zeros(2), A, l, u)


def test_mismatched_shapes_are_refused_untouched():
    H, f, A, l, u = np.eye(3), np.ones(3), np.eye(3), -np.ones(3), np.ones(3)
    work, iwork = dense_qp.make_workspace(3)
    good = (H, f, A, l, u, np.zeros(3, np.int8), np.empty(3), np.empty(3), work, iwork)
    wrong = {0: np.eye(4), 2: np.eye(4, 3), 4: np.ones(2), 5: np.zeros(2, np.int8),
             7: np.empty(4), 8: dense_qp.make_workspace(4)[0], 9: np.zeros(3, np.int64)}
    for position, bad in wrong.items():
        args = list(good)
        args[position] = bad
        x = args[6]
        x[:] = 7.0
        assert dense_qp.solve(*args) == (dense_qp.BAD_SHAPE, 0), position
        assert np.all(x == 7.0)
    assert dense_qp.solve(*good)[0] == dense_qp.SOLVED
