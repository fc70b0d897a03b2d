"""The compiled kernels of the QP core and the CLF against their NumPy definitions."""

import numpy as np
import pytest

from safety_filter.core import kernels
from safety_filter.core.clf import RESCLF
from safety_filter.exceptions import InvalidInputError


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def test_mu_rows_is_the_affine_composition(rng):
    W, z0, Z = rng.normal(size=(3, 2)), rng.normal(size=2), rng.normal(size=(2, 4))
    u_star, U, offset = rng.normal(size=4), rng.normal(size=(4, 4)), rng.normal(size=3)
    a, b = kernels.mu_rows(W, z0, Z, u_star, U, offset)
    np.testing.assert_allclose(a, W @ (z0 + Z @ u_star) + offset, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(b, W @ Z @ U, rtol=1e-13, atol=1e-13)


def test_inverse_apply_matches_numpy_and_flags_singular_matrices(rng):
    M, v = rng.normal(size=(4, 4)), rng.normal(size=4)
    inv, x, ok = kernels.inverse_apply(M, v)
    assert ok
    np.testing.assert_allclose(inv, np.linalg.inv(M), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(x, -np.linalg.solve(M, v), rtol=1e-10, atol=1e-12)
    M[3] = 0.0  # exactly singular (like LAPACK getrf, only an exact zero pivot counts)
    assert not kernels.inverse_apply(M, v)[2]
    M[3, 0] = np.nan
    assert not kernels.inverse_apply(M, v)[2]


def test_solution_values_evaluate_mu_abs_mu_rows_and_clip(rng):
    m_in, s0, t0, n_f, m = 4, 5, 9, 2, 12
    x = rng.normal(size=11)
    A, l = rng.normal(size=(m, 11)), rng.normal(size=m)
    U, u0 = rng.normal(size=(4, 4)), rng.normal(size=4)
    zeta0, Zeta = rng.normal(size=n_f), rng.normal(size=(n_f, m_in))
    u_min, u_max = np.full(4, -0.5), np.full(4, 0.5)
    mu, u, values, input_margin = kernels.solution_values(
        x, m_in, s0, True, t0, zeta0, Zeta, U, u0, u_min, u_max, A, l, 10)
    z = np.zeros(11)
    z[:m_in], z[s0:s0 + m_in] = x[:m_in], np.abs(x[:m_in])
    z[t0:] = np.abs(zeta0 + Zeta @ x[:m_in])  # the worst case, not the solver's t
    u_ref = np.clip(U @ x[:m_in] + u0, u_min, u_max)
    np.testing.assert_array_equal(mu, x[:m_in])
    np.testing.assert_allclose(u, u_ref, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(values, (A @ z - l)[:10], rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(input_margin, np.minimum(u_ref - u_min, u_max - u_ref))
    _, _, values_no_s, _ = kernels.solution_values(
        x[:9], m_in, s0, False, 9, np.zeros(0), np.zeros((0, m_in)), U, u0, u_min, u_max,
        A[:, :9], l, 10)
    np.testing.assert_allclose(values_no_s, (A[:, :m_in] @ x[:m_in] - l)[:10], rtol=1e-13,
                               atol=1e-13)


def test_factor_rows_are_the_worst_case_over_the_parameter_box(rng):
    """Each row's bound equals the minimum of the row over the box's vertices."""
    n_g, m_in, k, n_f, t0 = 3, 4, 2, 2, 6
    a, b, w = rng.normal(size=n_g), rng.normal(size=(n_g, m_in)), rng.normal(size=(n_g, k))
    C, zeta0, Zeta = rng.normal(size=(k, n_f)), rng.normal(size=n_f), rng.normal(size=(n_f, m_in))
    lo, hi = np.array([0.0, 1.0]), np.array([2.0, 4.0])
    for sign in (1.0, -1.0):
        A, l = np.zeros((n_g, t0 + n_f)), np.zeros(n_g)
        kernels.factor_rows(A, l, 0, t0, a, b, w, sign, C, lo, hi, zeta0, Zeta)
        for mu in rng.normal(size=(20, m_in)):
            zeta = zeta0 + Zeta @ mu
            x = np.r_[mu, np.zeros(t0 - m_in), np.abs(zeta)]
            bound = A @ x - l
            vertices = [np.array([t1, t2]) for t1 in (lo[0], hi[0]) for t2 in (lo[1], hi[1])]
            rows = [a + b @ mu + sign * w @ C @ (theta * zeta) for theta in vertices]
            np.testing.assert_allclose(bound, np.min(rows, axis=0), rtol=1e-12, atol=1e-12)


def test_assembled_ok_finds_each_kind_of_bad_entry(rng):
    H, f, A = np.eye(3), rng.normal(size=3), rng.normal(size=(6, 3))
    u0 = rng.normal(size=2)
    l, u = np.full(6, -1.0), np.full(6, 1.0)
    assert kernels.assembled_ok(H, f, A, u0, l, u, 4, 6, 4)
    for array, index in ((H, (1, 2)), (f, 0), (A, (5, 1)), (u0, 1), (l, 3)):
        bad = array.copy()
        bad[index] = np.nan
        args = {"H": H, "f": f, "A": A, "u0": u0, "l": l}
        name = next(k for k, v in args.items() if v is array)
        args[name] = bad
        assert not kernels.assembled_ok(args["H"], args["f"], args["A"], args["u0"],
                                        args["l"], u, 4, 6, 4), name
    l_in = l.copy()
    l_in[5] = 2.0  # l > u on an input row
    assert not kernels.assembled_ok(H, f, A, u0, l_in, u, 4, 6, 4)
    l_in[5] = np.inf
    assert not kernels.assembled_ok(H, f, A, u0, l_in, np.full(6, np.inf), 4, 6, 4)


def test_clf_terms_match_the_quadratic_forms(rng):
    clf = RESCLF(4, 0.05)
    y, y_dot = rng.normal(size=4), rng.normal(size=4)
    cv = clf(y, y_dot)
    eta = np.r_[y, y_dot]
    assert cv.V == pytest.approx(eta @ clf.P_eps @ eta, rel=1e-13)
    assert cv.Lf_V == pytest.approx(eta @ (clf.F.T @ clf.P_eps + clf.P_eps @ clf.F) @ eta,
                                    rel=1e-12)
    np.testing.assert_allclose(cv.Lg_V, 2.0 * eta @ clf.P_eps @ clf.G, rtol=1e-13)
    with pytest.raises(InvalidInputError, match="shape"):
        clf(np.zeros(3), np.zeros(4))
