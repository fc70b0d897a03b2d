import math

import numpy as np
import pytest
from scipy.linalg import solve_continuous_lyapunov

from safety_filter.core.qp import DEFAULT_BACKEND, QPStatus, available_backends
from safety_filter.core.robust_qp import (
    ConstraintGroup,
    FilterStatus,
    RobustCBFCLFQP,
    RobustQPConfig,
    Uncertainty,
)
from safety_filter.exceptions import InvalidInputError

M_IN = M_U = 3
GROUPS = (
    ConstraintGroup("cbf", 3, channel="task", priority=2),
    ConstraintGroup("state", 2, channel="output", priority=1),
    ConstraintGroup("plain", 2, channel=None, priority=0),
)
K = {"task": 2, "output": M_IN}


def make_uncertainty(rng, scale=1.0, centred=False):
    """Random boxes; ``centred``: with random (nonzero) centres too."""
    out = {}
    for name, k in K.items():
        centre = {}
        if centred:
            centre = dict(Delta1_center=rng.uniform(-0.3, 0.3, k),
                          Delta2_center=rng.uniform(-0.1, 0.1, (k, M_IN)))
        out[name] = Uncertainty(rng.uniform(0.0, 0.3 * scale, k),
                                rng.uniform(0.0, 0.1 * scale, (k, M_IN)), **centre)
    return out


def random_tick(rng, uncertainty):
    """Rows robustly feasible at mu = 0, objective pulling mu far away."""
    rows = {}
    for group in GROUPS:
        n_g = group.n_rows
        b = rng.standard_normal((n_g, M_IN))
        if group.channel is None:
            w, worst = None, np.zeros(n_g)
        else:
            w = rng.standard_normal((n_g, K[group.channel]))
            box = uncertainty[group.channel]
            worst = np.abs(w) @ box.Delta1_max - w @ box.Delta1_center
        rows[group.name] = (worst + rng.uniform(0.1, 1.0, n_g), b, w)
    Lg_V = rng.standard_normal(M_IN)
    clf = (-1.0, -Lg_V, Lg_V)
    M = rng.standard_normal((M_IN, M_IN))
    H_mu = 2.0 * np.eye(M_IN) + 0.2 * M @ M.T
    mu_des = 5.0 * rng.standard_normal(M_IN)
    u0 = rng.standard_normal(M_U)
    U = np.eye(M_U) + 0.3 * rng.standard_normal((M_U, M_IN))
    return dict(
        H_mu=H_mu,
        f_mu=-H_mu @ mu_des,
        u0=u0,
        U=U,
        u_min=u0 - 20.0,
        u_max=u0 + 20.0,
        rows=rows,
        clf=clf,
    )


def make_qp(uncertainty, **kw):
    config = RobustQPConfig(
        m_in=M_IN, m_u=M_U, groups=GROUPS, uncertainty=uncertainty, clf_channel="output", **kw
    )
    return RobustCBFCLFQP(config)


def sample_box(rng, box, n_samples):
    """Uncertainties inside the box: half on random vertices, half uniform inside."""
    k = box.Delta1_max.shape[0]
    sign1 = rng.choice([-1.0, 1.0], (n_samples, k))
    sign2 = rng.choice([-1.0, 1.0], (n_samples, k, M_IN))
    inside = np.arange(n_samples) >= n_samples // 2
    sign1[inside] = rng.uniform(-1.0, 1.0, (inside.sum(), k))
    sign2[inside] = rng.uniform(-1.0, 1.0, (inside.sum(), k, M_IN))
    return (box.Delta1_center + sign1 * box.Delta1_max,
            box.Delta2_center + sign2 * box.Delta2_max)


def true_row_values(a, b, w, mu, D1, D2, extra=0.0):
    """a + b.mu + w.(Delta1 + Delta2 mu) for every row and every sample: (S, n_g)."""
    error = D1 + D2 @ mu  # (S, k)
    return a + b @ mu + extra + error @ w.T


def worst_vertex(w_row, mu, box):
    D1 = box.Delta1_center - np.sign(w_row) * box.Delta1_max
    D2 = box.Delta2_center - np.sign(np.outer(w_row, mu)) * box.Delta2_max
    return D1[None], D2[None]


@pytest.mark.parametrize("centred", [False, True])
@pytest.mark.parametrize("backend", available_backends())
def test_robust_rows_hold_for_every_sampled_uncertainty(backend, centred):
    rng = np.random.default_rng(11)
    active_somewhere = False
    for _ in range(8):
        uncertainty = make_uncertainty(rng, centred=centred)
        qp = make_qp(uncertainty, backend=backend)
        tick = random_tick(rng, uncertainty)
        result = qp.solve(**tick)
        assert result.status is FilterStatus.OPTIMAL
        assert result.qp_status is QPStatus.SOLVED
        mu = result.mu
        blocks = [(name, *tick["rows"][name], 0.0) for name in ("cbf", "state")]
        blocks.append(
            (
                "clf",
                np.array([tick["clf"][0]]),
                tick["clf"][1][None],
                -tick["clf"][2][None],  # the CLF row's uncertain part is -w . Delta
                result.delta,
            )
        )
        channel = {"cbf": "task", "state": "output", "clf": "output"}
        for name, a, b, w, extra in blocks:
            box = uncertainty[channel[name]]
            D1, D2 = sample_box(rng, box, 1000)
            values = true_row_values(a, b, w, mu, D1, D2, extra)
            assert values.min() >= -1e-7, name
            for i in range(a.shape[0]):
                worst = true_row_values(
                    a[i : i + 1],
                    b[i : i + 1],
                    w[i : i + 1],
                    mu,
                    *worst_vertex(w[i], mu, box),
                    extra,
                )
                assert worst.min() >= -1e-7
                assert worst.min() <= values[:, i].min() + 1e-12  # it is the worst case
                if name != "clf":
                    # The reported margin is exactly that worst case.
                    assert result.margins[name][i] == pytest.approx(worst[0, 0], abs=1e-9)
                active_somewhere |= worst.min() < 1e-6 and name != "clf"
        # Plain rows and input bounds, no uncertainty.
        a, b, _ = tick["rows"]["plain"]
        assert np.all(a + b @ mu >= -1e-7)
        np.testing.assert_allclose(result.u, tick["u0"] + tick["U"] @ mu)
        assert np.all(result.u >= tick["u_min"] - 1e-7)
        assert np.all(result.u <= tick["u_max"] + 1e-7)
        np.testing.assert_allclose(
            result.margins["input"], np.minimum(result.u - tick["u_min"], tick["u_max"] - result.u)
        )
        assert result.margins["clf"][0] + result.delta >= -1e-7
    assert active_somewhere  # the robust rows did bind, so the test could fail


def test_backends_agree_on_robust_instances():
    rng = np.random.default_rng(5)
    for _ in range(10):
        uncertainty = make_uncertainty(rng)
        tick = random_tick(rng, uncertainty)
        mus = [make_qp(uncertainty, backend=name).solve(**tick).mu for name in available_backends()]
        for mu in mus[1:]:
            np.testing.assert_allclose(mu, mus[0], atol=1e-5)


def scalar_qp(robust):
    config = RobustQPConfig(
        m_in=1,
        m_u=1,
        groups=[ConstraintGroup("limit", 1, channel="acc")],
        uncertainty={"acc": Uncertainty([0.2], [[0.1]])},
        use_clf=False,
        robust=robust,
    )
    return RobustCBFCLFQP(config)


def scalar_tick():
    # Row 1 - mu >= 0 (mu <= 1) with w = 1 on the channel; mu_des = 5.
    return dict(
        H_mu=np.eye(1),
        f_mu=np.array([-5.0]),
        u0=np.zeros(1),
        U=np.eye(1),
        u_min=np.array([-10.0]),
        u_max=np.array([10.0]),
        rows={"limit": (np.array([1.0]), np.array([[-1.0]]), np.array([[1.0]]))},
    )


def test_robust_terms_matter_and_match_the_closed_form():
    nominal = scalar_qp(robust=False).solve(**scalar_tick())
    robust = scalar_qp(robust=True).solve(**scalar_tick())
    # Nominal: mu = 1. Robust: 1 - mu - 0.2 - 0.1 |mu| >= 0  =>  mu = 0.8 / 1.1.
    assert nominal.mu[0] == pytest.approx(1.0, abs=1e-7)
    assert robust.mu[0] == pytest.approx(0.8 / 1.1, abs=1e-6)
    # The true acceleration error Delta1 = -0.2, Delta2 = -0.1 breaks the nominal solution.
    true_row = lambda mu: 1.0 - mu + (-0.2 - 0.1 * mu)  # noqa: E731
    assert true_row(nominal.mu[0]) < -0.2
    assert true_row(robust.mu[0]) >= -1e-7
    assert nominal.margins["limit"][0] == pytest.approx(0.0, abs=1e-7)  # nominal margin
    assert robust.margins["limit"][0] == pytest.approx(0.0, abs=1e-6)  # worst-case margin


def double_integrator_clf(m):
    F = np.block([[np.zeros((m, m)), np.eye(m)], [np.zeros((m, m)), np.zeros((m, m))]])
    G = np.vstack([np.zeros((m, m)), np.eye(m)])
    Kp, Kd = 4.0, 4.0
    A_cl = F - G @ np.hstack([Kp * np.eye(m), Kd * np.eye(m)])
    Q = np.eye(2 * m)
    P = solve_continuous_lyapunov(A_cl.T, -Q)
    lam = 1.0 / np.linalg.eigvalsh(P).max()
    return F, G, P, lam


@pytest.mark.parametrize("backend", available_backends())
def test_robust_clf_holds_under_a_known_uniform_gain_error(backend):
    # True outputs: y_ddot = (1 + d) mu, i.e. Delta1 = 0, Delta2 = d I with |d| <= 0.3.
    m, d_max = 2, 0.3
    F, G, P, lam = double_integrator_clf(m)
    qps = {
        robust: RobustCBFCLFQP(
            RobustQPConfig(
                m_in=m,
                m_u=m,
                uncertainty={"output": Uncertainty(np.zeros(m), d_max * np.eye(m))},
                clf_channel="output",
                robust=robust,
                backend=backend,
            )
        )
        for robust in (True, False)
    }
    rng = np.random.default_rng(9)
    worst_nominal = -math.inf
    for _ in range(100):
        eta = rng.standard_normal(2 * m)
        V = eta @ P @ eta
        Lf_V = eta @ (F.T @ P + P @ F) @ eta
        Lg_V = 2.0 * eta @ P @ G
        clf = (-(Lf_V + lam * V), -Lg_V, Lg_V)
        tick = dict(
            H_mu=2.0 * np.eye(m),
            f_mu=np.zeros(m),
            u0=np.zeros(m),
            U=np.eye(m),
            u_min=np.full(m, -1e3),
            u_max=np.full(m, 1e3),
            rows={},
            clf=clf,
        )
        robust = qps[True].solve(**tick)
        nominal = qps[False].solve(**tick)
        for d in (-d_max, 0.0, d_max):
            V_dot_true = Lf_V + Lg_V @ ((1.0 + d) * robust.mu)
            assert V_dot_true + lam * V <= robust.delta + 1e-7
        V_dot_true = Lf_V + Lg_V @ ((1.0 - d_max) * nominal.mu)
        worst_nominal = max(worst_nominal, V_dot_true + lam * V - nominal.delta)
    assert worst_nominal > 1e-2  # without the robust terms the true CLF condition fails


def test_layout_adds_s_only_for_nonzero_Delta2():
    def n_vars(Delta2_max, robust=True):
        uncertainty = {"output": Uncertainty(np.full(M_IN, 0.1), Delta2_max)}
        config = RobustQPConfig(
            m_in=M_IN, m_u=M_U, uncertainty=uncertainty, clf_channel="output", robust=robust
        )
        return RobustCBFCLFQP(config).n

    assert n_vars(np.zeros((M_IN, M_IN))) == M_IN + 1
    assert n_vars(np.full((M_IN, M_IN), 0.1)) == 2 * M_IN + 1
    assert n_vars(np.full((M_IN, M_IN), 0.1), robust=False) == M_IN + 1


def test_a_solved_tick_reports_everything_and_nan_data_is_refused():
    rng = np.random.default_rng(0)
    uncertainty = make_uncertainty(rng)
    qp = make_qp(uncertainty)
    tick = random_tick(rng, uncertainty)
    result = qp.solve(**tick)
    assert result.ok and result.backend == DEFAULT_BACKEND and result.iterations >= 0
    assert 0.0 < result.backend_time_s < result.solve_time_s
    assert set(result.slacks) == {"cbf", "state", "plain"}
    assert all(np.all(s == 0.0) for s in result.slacks.values())
    assert set(result.margins) == {"cbf", "state", "plain", "clf", "input"}
    a, b, w = tick["rows"]["cbf"]
    bad = dict(tick, rows=dict(tick["rows"], cbf=(np.where(np.arange(a.size) == 0, np.nan, a),
                                                  b, w)))
    with pytest.raises(InvalidInputError, match="NaN"):
        qp.solve(**bad)
    assert qp.solve(**tick).ok  # nothing was lost: the next good tick solves


def test_nominal_mode_ignores_missing_bounds_and_w():
    config = RobustQPConfig(
        m_in=1,
        m_u=1,
        groups=[ConstraintGroup("g", 1, channel="unknown")],
        use_clf=False,
        robust=False,
    )
    qp = RobustCBFCLFQP(config)
    tick = scalar_tick()
    tick["rows"] = {"g": (np.array([1.0]), np.array([[-1.0]]), None)}
    assert qp.solve(**tick).mu[0] == pytest.approx(1.0, abs=1e-7)


# ---------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "Delta1_max, Delta2_max",
    [
        ([-0.1], [[0.0]]),
        ([0.1], [[np.nan]]),
        ([np.inf], [[0.0]]),
        ([[0.1]], [[0.0]]),
        ([0.1, 0.1], [[0.0]]),
        ([0.1], [0.0]),
    ],
)
def test_uncertainty_validation(Delta1_max, Delta2_max):
    with pytest.raises(InvalidInputError):
        Uncertainty(Delta1_max, Delta2_max)


def test_uncertainty_is_immutable_copy():
    source = np.array([0.1, 0.2])
    box = Uncertainty(source, np.zeros((2, 1)))
    source[0] = 5.0
    assert box.Delta1_max[0] == 0.1
    with pytest.raises(ValueError):
        box.Delta1_max[0] = 1.0


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(name="", n_rows=1),
        dict(name="clf", n_rows=1),
        dict(name="input", n_rows=1),
        dict(name="g", n_rows=0),
        dict(name="g", n_rows=1.5),
        dict(name="g", n_rows=1, channel=""),
        dict(name="g", n_rows=1, priority=0.5),
    ],
)
def test_group_validation(kwargs):
    with pytest.raises(InvalidInputError):
        ConstraintGroup(**kwargs)


BOX = {"output": Uncertainty(np.zeros(2), np.zeros((2, 2)))}


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(m_in=0), "m_in"),
        (dict(m_u=True), "m_u"),
        (dict(groups=[ConstraintGroup("g", 1)] * 2), "unique"),
        (dict(groups=["g"]), "ConstraintGroup"),
        (dict(uncertainty={"output": (0.1, 0.1)}), "Uncertainty"),
        (dict(uncertainty={"output": Uncertainty(np.zeros(2), np.zeros((2, 3)))}), "columns"),
        (dict(groups=[ConstraintGroup("g", 1, channel="task")]), "task"),
        (dict(clf_channel="output", use_clf=False), "use_clf"),
        (
            dict(
                clf_channel="task", uncertainty={"task": Uncertainty(np.zeros(3), np.zeros((3, 2)))}
            ),
            "k = m_in",
        ),
        (dict(clf_penalty=0.0), "clf_penalty"),
        (dict(clf_penalty=math.inf), "clf_penalty"),
        (dict(backend="gurobi"), "not available"),
        (dict(infeasible_policy="ignore"), "infeasible_policy"),
        (dict(relax_weight_base=-1.0), "relax_weight_base"),
        (dict(relax_weight_ratio=0.5), "relax_weight_ratio"),
        (dict(aux_regularization=0.0), "aux_regularization"),
    ],
)
def test_config_validation(kwargs, message):
    base = dict(m_in=2, m_u=2, uncertainty=BOX)
    with pytest.raises(InvalidInputError, match=message):
        RobustQPConfig(**{**base, **kwargs})


def test_bad_backend_options_are_reported():
    config = RobustQPConfig(m_in=1, m_u=1, use_clf=False, backend_options={"iter_limit": 0})
    with pytest.raises(InvalidInputError, match="iter_limit"):
        RobustCBFCLFQP(config)


def test_relax_weights_follow_priorities():
    config = RobustQPConfig(
        m_in=1,
        m_u=1,
        use_clf=False,
        relax_weight_base=10.0,
        relax_weight_ratio=100.0,
        groups=[
            ConstraintGroup("a", 1, priority=5),
            ConstraintGroup("b", 1, priority=-3),
            ConstraintGroup("c", 1, priority=5),
        ],
    )
    assert config.relax_weights == {"a": 1000.0, "b": 10.0, "c": 1000.0}


def solve_with(qp, tick, **changes):
    return qp.solve(**{**tick, **changes})


@pytest.fixture
def setup():
    rng = np.random.default_rng(2)
    uncertainty = make_uncertainty(rng)
    return make_qp(uncertainty), random_tick(rng, uncertainty)


def replace_row(tick, name, index, value):
    rows = dict(tick["rows"])
    part = list(rows[name])
    part[index] = value
    rows[name] = tuple(part)
    return rows


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(H_mu=np.eye(2)), "H_mu must have shape"),
        (dict(f_mu=np.zeros((3, 1))), "f_mu must have shape"),
        (dict(U=np.eye(3)[:, :2]), "U must have shape"),
        (dict(u_min=np.zeros(2)), "u_min must have shape"),
        (dict(clf=None), "pass clf"),
        (dict(clf=(0.0, np.zeros(3))), "tuple"),
        (dict(clf=(np.zeros(2), np.zeros(3), np.zeros(3))), "clf: a"),
        (dict(clf=(0.0, np.zeros(3), np.zeros(2))), "clf: w"),
        (dict(f_mu=np.array([0.0, np.nan, 0.0])), "f_mu contains"),
        (dict(U=np.full((3, 3), np.inf)), "U contains"),
        (dict(u0=np.array([np.nan, 0.0, 0.0])), "u0 contains"),
        (dict(u_min=np.array([np.nan, 0.0, 0.0])), "NaN"),
        (dict(u_min=np.full(3, 50.0)), "u_min <= u_max"),
        (dict(u_max=np.full(3, -np.inf)), "u_min <= u_max"),
        (dict(u_min=np.full(3, np.inf), u_max=np.full(3, np.inf)), "u_min <= u_max"),
    ],
)
def test_solve_argument_validation(setup, change, message):
    qp, tick = setup
    with pytest.raises(InvalidInputError, match=message):
        solve_with(qp, tick, **change)
    assert solve_with(qp, tick).ok  # a bad tick leaves no trace in the next one


@pytest.mark.parametrize(
    "name, index, value, message",
    [
        ("cbf", 0, np.zeros(2), "a must have shape"),
        ("cbf", 1, np.zeros((3, 2)), "b must have shape"),
        ("cbf", 2, np.zeros((3, 3)), "w must have shape"),
        ("cbf", 2, None, "need w"),
        ("plain", 2, np.zeros((2, 1)), "must be None"),
        ("state", 0, np.array([np.nan, 1.0]), "'state'\\]: a contains"),
        ("state", 0, np.array([np.inf, 1.0]), "'state'\\]: a contains"),
        ("cbf", 1, np.full((3, 3), np.nan), "'cbf'\\]: b contains"),
        ("cbf", 2, np.full((3, 2), np.inf), "'cbf'\\]: w contains"),
    ],
)
def test_row_validation(setup, name, index, value, message):
    qp, tick = setup
    with pytest.raises(InvalidInputError, match=message):
        solve_with(qp, tick, rows=replace_row(tick, name, index, value))


def test_group_keys_must_match(setup):
    qp, tick = setup
    missing = {k: v for k, v in tick["rows"].items() if k != "cbf"}
    with pytest.raises(InvalidInputError, match="missing \\['cbf'\\]"):
        solve_with(qp, tick, rows=missing)
    renamed = {**missing, "cbf2": tick["rows"]["cbf"]}
    with pytest.raises(InvalidInputError, match="unknown \\['cbf2'\\]"):
        solve_with(qp, tick, rows=renamed)
    with pytest.raises(InvalidInputError, match="tuple"):
        solve_with(qp, tick, rows={**tick["rows"], "cbf": (1.0, 2.0)})


def test_clf_must_be_none_without_clf():
    qp = scalar_qp(robust=True)
    with pytest.raises(InvalidInputError, match="must be None"):
        qp.solve(**scalar_tick(), clf=(0.0, np.zeros(1), None))
