import numpy as np
import pytest

from safety_filter.core.qp import (
    BACKENDS,
    DEFAULT_BACKEND,
    DAQPBackend,
    OSQPBackend,
    QPStatus,
    QuadprogBackend,
    available_backends,
    make_backend,
)
from safety_filter.exceptions import InvalidInputError, SolverError

ALL = available_backends()


def random_feasible_qp(rng, n=6, m=20):
    """Strictly convex QP around a known feasible point, with every kind of row."""
    M = rng.standard_normal((n, n))
    H = M @ M.T + 0.5 * np.eye(n)
    f = 3.0 * rng.standard_normal(n)
    A = rng.standard_normal((m, n))
    Ax0 = A @ rng.standard_normal(n)
    l = Ax0 - rng.uniform(0.0, 1.0, m)
    u = Ax0 + rng.uniform(0.0, 1.0, m)
    l[0:2] = u[0:2] = Ax0[0:2]  # equalities
    l[2:8] = -np.inf  # one-sided
    u[8:14] = np.inf
    return H, f, A, l, u


def reference_violation(A, x, l, u):
    Ax = A @ x
    return max(np.max(l - Ax), np.max(Ax - u), 0.0)


def test_default_backend_is_registered_and_available():
    assert DEFAULT_BACKEND == "activeset"
    assert DEFAULT_BACKEND in ALL
    assert {"activeset", "daqp", "osqp"} <= set(ALL)
    assert set(ALL) <= set(BACKENDS)


def test_make_backend_unknown_name():
    with pytest.raises(InvalidInputError, match="unknown QP backend"):
        make_backend("cvxopt", 2, 2)


@pytest.mark.parametrize("n, m, kw", [(0, 1, {}), (2, 0, {}), (2, 2, {"feas_tol": 0.0})])
def test_bad_construction_parameters(n, m, kw):
    with pytest.raises(InvalidInputError):
        make_backend("daqp", n, m, **kw)


@pytest.mark.parametrize("name", ALL)
def test_projection_onto_box(name):
    p = np.array([2.0, -3.0, 0.25, 0.9])
    lo, hi = -np.ones(4), np.ones(4)
    backend = make_backend(name, 4, 4)
    sol = backend.solve(np.eye(4), -p, np.eye(4), lo, hi)
    assert sol.status is QPStatus.SOLVED
    np.testing.assert_allclose(sol.x, np.clip(p, lo, hi), atol=1e-7)
    assert sol.max_violation <= 1e-7
    expected = 0.5 * sol.x @ sol.x - p @ sol.x
    assert sol.objective == pytest.approx(expected, abs=1e-9)
    assert sol.solve_time_s > 0.0


@pytest.mark.parametrize("name", ALL)
def test_projection_onto_halfspace_with_inactive_row(name):
    p = np.array([3.0, 1.0, -2.0])
    a, c = np.array([1.0, 2.0, -1.0]), 1.0
    # Row 0: a.x <= c (active); row 1: x_0 >= -10 (inactive); row 2: free row.
    A = np.vstack([a, [1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
    l = np.array([-np.inf, -10.0, -np.inf])
    u = np.array([c, np.inf, np.inf])
    sol = make_backend(name, 3, 3).solve(np.eye(3), -p, A, l, u)
    expected = p - max(0.0, a @ p - c) / (a @ a) * a
    assert sol.status is QPStatus.SOLVED
    np.testing.assert_allclose(sol.x, expected, atol=1e-7)


@pytest.mark.parametrize("name", ALL)
def test_equality_rows(name):
    rng = np.random.default_rng(3)
    p = rng.standard_normal(5)
    C = rng.standard_normal((2, 5))
    d = rng.standard_normal(2)
    sol = make_backend(name, 5, 2).solve(np.eye(5), -p, C, d, d)
    expected = p - C.T @ np.linalg.solve(C @ C.T, C @ p - d)
    assert sol.status is QPStatus.SOLVED
    np.testing.assert_allclose(sol.x, expected, atol=1e-6)
    np.testing.assert_allclose(C @ sol.x, d, atol=1e-6)


@pytest.mark.parametrize("name", ALL)
def test_infeasible_qp_is_detected_and_next_solve_recovers(name):
    backend = make_backend(name, 2, 2)
    A = np.array([[1.0, 0.0], [1.0, 0.0]])
    infeasible = backend.solve(
        np.eye(2), np.zeros(2), A, np.array([1.0, -np.inf]), np.array([np.inf, 0.0])
    )
    assert infeasible.status is QPStatus.INFEASIBLE
    assert not infeasible.solved
    # Whatever point comes back, it cannot satisfy both rows.
    assert infeasible.max_violation > 0.1
    # The warm start must not carry the failure into the next (feasible) tick.
    feasible = backend.solve(
        np.eye(2), np.zeros(2), A, np.array([1.0, -np.inf]), np.array([np.inf, 2.0])
    )
    assert feasible.status is QPStatus.SOLVED
    np.testing.assert_allclose(feasible.x, [1.0, 0.0], atol=1e-6)


def test_backends_agree_on_a_random_sequence():
    rng = np.random.default_rng(0)
    backends = {name: make_backend(name, 6, 20) for name in ALL}
    reference = "quadprog" if "quadprog" in backends else DEFAULT_BACKEND
    worst = 0.0
    for _ in range(200):
        H, f, A, l, u = random_feasible_qp(rng)
        sols = {name: backend.solve(H, f, A, l, u) for name, backend in backends.items()}
        for name, sol in sols.items():
            assert sol.status is QPStatus.SOLVED, name
            assert sol.max_violation <= 1e-6, name
            assert sol.max_violation == pytest.approx(
                reference_violation(A, sol.x, l, u), abs=1e-12
            )
            worst = max(worst, np.max(np.abs(sol.x - sols[reference].x)))
    assert worst <= 1e-5


@pytest.mark.parametrize("name", ALL)
def test_updates_reach_entries_that_were_zero_at_setup(name):
    # OSQP fixes its sparsity pattern at the first solve: zeros there must stay entries.
    rng = np.random.default_rng(8)
    backend = make_backend(name, 6, 20)
    first = backend.solve(np.eye(6), np.ones(6), np.eye(20, 6), -np.ones(20), np.ones(20))
    assert first.status is QPStatus.SOLVED
    for _ in range(3):
        H, f, A, l, u = random_feasible_qp(rng)
        updated = backend.solve(H, f, A, l, u)
        fresh = make_backend(name, 6, 20).solve(H, f, A, l, u)
        np.testing.assert_allclose(updated.x, fresh.x, atol=1e-6)


def test_daqp_matches_kkt_solution_of_the_active_set():
    # An exact active-set solver: the KKT system of the final active set reproduces x.
    rng = np.random.default_rng(7)
    backend = make_backend("daqp", 6, 20)
    for _ in range(50):
        H, f, A, l, u = random_feasible_qp(rng)
        x = backend.solve(H, f, A, l, u).x
        Ax = A @ x
        active = np.isclose(Ax, l, atol=1e-9) | np.isclose(Ax, u, atol=1e-9)
        Aa = A[active]
        b = np.where(np.isclose(Ax, l, atol=1e-9), l, u)[active]
        k = Aa.shape[0]
        K = np.block([[H, Aa.T], [Aa, np.zeros((k, k))]])
        z = np.linalg.lstsq(K, np.concatenate([-f, b]), rcond=None)[0]
        np.testing.assert_allclose(x, z[:6], atol=1e-8)


def test_osqp_loose_tolerance_is_reported_honestly():
    # OSQP with its 1e-3 tolerances says "solved" on these problems; our residual check
    # must downgrade every point that violates a row by more than feas_tol.
    rng = np.random.default_rng(1)
    loose = OSQPBackend(6, 20, eps_abs=1e-3, eps_rel=1e-3, polishing=False)
    statuses = []
    for _ in range(200):
        H, f, A, l, u = random_feasible_qp(rng)
        sol = loose.solve(H, f, A, l, u)
        statuses.append(sol.status)
        assert sol.max_violation == pytest.approx(reference_violation(A, sol.x, l, u), abs=1e-12)
        Ax = A @ sol.x
        lo, hi = np.isfinite(l), np.isfinite(u)
        relative = max(
            np.max((l - Ax)[lo] / np.maximum(np.abs(l[lo]), 1.0)),
            np.max((Ax - u)[hi] / np.maximum(np.abs(u[hi]), 1.0)),
        )
        if sol.status is QPStatus.SOLVED:
            assert relative <= loose.feas_tol
        else:
            assert sol.status is QPStatus.INACCURATE
            assert relative > loose.feas_tol
    assert statuses.count(QPStatus.INACCURATE) > 20


def test_osqp_tight_default_is_accurate():
    rng = np.random.default_rng(2)
    backend = OSQPBackend(6, 20)
    for _ in range(30):
        H, f, A, l, u = random_feasible_qp(rng)
        assert backend.solve(H, f, A, l, u).status is QPStatus.SOLVED


@pytest.mark.skipif("quadprog" not in ALL, reason="quadprog not installed")
def test_quadprog_needs_positive_definite_hessian():
    backend = QuadprogBackend(2, 1)
    H = np.diag([1.0, 0.0])
    with pytest.raises(SolverError, match="positive definite"):
        backend.solve(H, np.zeros(2), np.ones((1, 2)), np.zeros(1), np.ones(1))


@pytest.mark.parametrize("name", ["daqp", "osqp"])
def test_semidefinite_hessian(name):
    # min 1/2 x0^2 - x0  s.t. x0 <= x1 <= 0.5 (x1 has no cost): x0 = 0.5.
    A = np.array([[1.0, -1.0], [0.0, 1.0]])
    sol = make_backend(name, 2, 2).solve(
        np.diag([1.0, 0.0]),
        np.array([-1.0, 0.0]),
        A,
        np.array([-np.inf, -np.inf]),
        np.array([0.0, 0.5]),
    )
    assert sol.status is QPStatus.SOLVED
    assert sol.x[0] == pytest.approx(0.5, abs=1e-5)


@pytest.mark.parametrize("name", ALL)
def test_solution_array_is_read_only(name):
    sol = make_backend(name, 2, 1).solve(np.eye(2), np.ones(2), np.ones((1, 2)), [-1.0], [1.0])
    with pytest.raises(ValueError):
        sol.x[0] = 1.0


GOOD = (np.eye(2), np.zeros(2), np.ones((1, 2)), np.array([-1.0]), np.array([1.0]))


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize(
    "index, value, message",
    [
        (0, np.array([[1.0, np.nan], [0.0, 1.0]]), "H contains"),
        (1, np.array([np.inf, 0.0]), "f contains"),
        (2, np.array([[np.nan, 1.0]]), "A contains"),
        (3, np.array([np.nan]), "NaN"),
        (4, np.array([np.nan]), "NaN"),
        (3, np.array([np.inf]), "l must be"),
        (4, np.array([-np.inf]), "u must be"),
        (3, np.array([2.0]), "l > u"),
    ],
)
def test_invalid_values(name, index, value, message):
    args = list(GOOD)
    args[index] = value
    with pytest.raises(InvalidInputError, match=message):
        make_backend(name, 2, 1).solve(*args)


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize(
    "index, value",
    [
        (0, np.eye(3)),
        (1, np.zeros(3)),
        (2, np.ones((2, 2))),
        (2, np.ones(2)),
        (3, np.zeros(2)),
        (4, np.zeros((1, 1))),
    ],
)
def test_wrong_shapes(name, index, value):
    args = list(GOOD)
    args[index] = value
    with pytest.raises(InvalidInputError, match="must have shape"):
        make_backend(name, 2, 1).solve(*args)


def test_daqp_settings_survive_setup():
    backend = DAQPBackend(2, 1, primal_tol=1e-10, iter_limit=77)
    backend.solve(np.eye(2), np.ones(2), np.ones((1, 2)), np.array([-1.0]), np.array([1.0]))
    settings = backend._model.settings
    assert settings["primal_tol"] == 1e-10
    assert settings["iter_limit"] == 77
