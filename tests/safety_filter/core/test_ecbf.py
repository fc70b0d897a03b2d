import math

import numpy as np
import pytest

from safety_filter.core.ecbf import tv_ecbf_row
from safety_filter.core.robust_qp import (
    ConstraintGroup,
    FilterStatus,
    RobustCBFCLFQP,
    RobustQPConfig,
)
from safety_filter.exceptions import InvalidInputError

GAMMA1, GAMMA = 8.0, 12.0


# Moving disc: stay inside radius r(t) around the centre c(t), h = r^2 - |p - c|^2.
def centre(t):
    return np.array([0.3 * math.sin(1.3 * t), 0.2 * math.cos(0.7 * t)])


def centre_dot(t):
    return np.array([0.39 * math.cos(1.3 * t), -0.14 * math.sin(0.7 * t)])


def centre_ddot(t):
    return np.array([-0.507 * math.sin(1.3 * t), -0.098 * math.cos(0.7 * t)])


def radius(t):
    return 1.0 + 0.1 * math.sin(2.0 * t)


def radius_dot(t):
    return 0.2 * math.cos(2.0 * t)


def radius_ddot(t):
    return -0.4 * math.sin(2.0 * t)


def disc_h(t, p):
    d = p - centre(t)
    return radius(t) ** 2 - d @ d


def disc_partials(t, p):
    d = p - centre(t)
    r, rd, rdd = radius(t), radius_dot(t), radius_ddot(t)
    cd, cdd = centre_dot(t), centre_ddot(t)
    h_t = 2 * r * rd + 2 * d @ cd
    h_tt = 2 * rd**2 + 2 * r * rdd - 2 * cd @ cd + 2 * d @ cdd
    return dict(
        h=disc_h(t, p),
        h_t=h_t,
        h_tt=h_tt,
        h_p=-2 * d,
        h_pt=2 * cd,
        h_pp=-2 * np.eye(2),
    )


def test_derivatives_match_finite_differences_along_a_trajectory():
    rng = np.random.default_rng(4)
    for _ in range(20):
        t0 = rng.uniform(0.0, 5.0)
        p0 = centre(t0) + 0.5 * rng.standard_normal(2)
        v0 = rng.standard_normal(2)
        pdd0 = rng.standard_normal(2)
        Pdd = rng.standard_normal((2, 3))
        mu = rng.standard_normal(3)
        acc = pdd0 + Pdd @ mu

        def h_along(tau, p0=p0, v0=v0, acc=acc, t0=t0):
            return disc_h(t0 + tau, p0 + v0 * tau + 0.5 * acc * tau**2)

        row = tv_ecbf_row(
            **disc_partials(t0, p0), p_dot=v0, pdd0=pdd0, Pdd=Pdd, gamma1=GAMMA1, gamma=GAMMA
        )
        e = 1e-4
        h_dot_fd = (h_along(e) - h_along(-e)) / (2 * e)
        h_ddot_fd = (h_along(e) - 2 * h_along(0.0) + h_along(-e)) / e**2
        h_ddot = row.a + row.b @ mu - (GAMMA1 + GAMMA) * row.h_dot - GAMMA * GAMMA1 * row.h
        assert row.h == pytest.approx(h_along(0.0))
        assert row.h_dot == pytest.approx(h_dot_fd, rel=1e-6, abs=1e-6)
        assert h_ddot == pytest.approx(h_ddot_fd, rel=1e-5, abs=1e-5)
        # B = h_dot + gamma1 h and the row is B_dot + gamma B (eq. 23-24).
        assert row.B == pytest.approx(row.h_dot + GAMMA1 * row.h)
        B_dot = h_ddot + GAMMA1 * row.h_dot
        assert row.a + row.b @ mu == pytest.approx(B_dot + GAMMA * row.B)
        np.testing.assert_allclose(row.w, -2 * (p0 - centre(t0)))
        np.testing.assert_allclose(row.b, row.w @ Pdd)


def wall(t, kind):
    if kind == "linear":
        return 1.0 + 0.4 * t, 0.4, 0.0
    return 1.0 + 0.3 * math.sin(2.0 * t), 0.6 * math.cos(2.0 * t), -1.2 * math.sin(2.0 * t)


@pytest.mark.parametrize("kind", ["linear", "sine"])
def test_double_integrator_stays_behind_a_moving_wall(kind):
    # x_ddot = mu, x <= w(t): h = w(t) - x, p = x, p_ddot = 0 + 1 * mu.
    qp = RobustCBFCLFQP(
        RobustQPConfig(
            m_in=1, m_u=1, groups=[ConstraintGroup("wall", 1)], use_clf=False, robust=False
        )
    )
    mu_des = 4.0  # pushes into the wall
    dt, x, v = 1e-3, 0.0, 0.0
    h_min, h_trace, intervention = math.inf, [], 0.0
    for step in range(4000):
        t = step * dt
        w, w_dot, w_ddot = wall(t, kind)
        row = tv_ecbf_row(
            h=w - x,
            h_t=w_dot,
            h_tt=w_ddot,
            h_p=[-1.0],
            h_pt=[0.0],
            h_pp=[[0.0]],
            p_dot=[v],
            pdd0=[0.0],
            Pdd=[[1.0]],
            gamma1=GAMMA1,
            gamma=GAMMA,
        )
        result = qp.solve(
            H_mu=np.eye(1),
            f_mu=np.array([-mu_des]),
            u0=np.zeros(1),
            U=np.eye(1),
            u_min=np.array([-100.0]),
            u_max=np.array([100.0]),
            rows={"wall": (np.array([row.a]), row.b.reshape(1, 1), None)},
        )
        assert result.status is FilterStatus.OPTIMAL
        mu = result.mu[0]
        intervention = max(intervention, mu_des - mu)
        x, v = x + v * dt + 0.5 * mu * dt**2, v + mu * dt
        h_min = min(h_min, wall(t + dt, kind)[0] - x)
        h_trace.append(wall(t + dt, kind)[0] - x)
    assert h_min >= -1e-4
    # The filter was actually needed: the system rode up to the wall, braking hard.
    assert min(h_trace[1000:]) < 0.02
    assert intervention > mu_des


def test_invalid_arguments():
    base = dict(
        h=1.0,
        h_t=0.0,
        h_tt=0.0,
        h_p=[1.0, 0.0],
        h_pt=[0.0, 0.0],
        h_pp=np.zeros((2, 2)),
        p_dot=[0.0, 0.0],
        pdd0=[0.0, 0.0],
        Pdd=np.eye(2),
        gamma1=1.0,
        gamma=1.0,
    )
    tv_ecbf_row(**base)
    for key, value in [
        ("gamma", 0.0),
        ("gamma1", -1.0),
        ("gamma", math.nan),
        ("h_pt", [0.0]),
        ("h_pp", np.zeros((2, 3))),
        ("Pdd", np.ones((3, 2))),
        ("p_dot", [[0.0, 0.0]]),
        ("h_p", np.zeros((2, 2))),
        ("h", math.nan),
    ]:
        with pytest.raises(InvalidInputError):
            tv_ecbf_row(**{**base, key: value})
