import numpy as np
import pytest

from safety_filter.core.qp import BACKENDS, QPBackend, QPStatus, available_backends
from safety_filter.core.robust_qp import (
    ConstraintGroup,
    FilterStatus,
    RobustCBFCLFQP,
    RobustQPConfig,
    Uncertainty,
)
from safety_filter.exceptions import InfeasibleQPError, SolverError

U_MAX = 5.0


def make_qp(policy, backend="daqp", high="high", robust=True):
    groups = [
        ConstraintGroup("high", 1, channel="acc", priority=1 if high == "high" else 0),
        ConstraintGroup("low", 1, channel="acc", priority=0 if high == "high" else 1),
        ConstraintGroup("loose", 2, priority=0),
    ]
    config = RobustQPConfig(
        m_in=1,
        m_u=2,
        groups=groups,
        uncertainty={"acc": Uncertainty([0.1], [[0.05]])},
        use_clf=True,
        clf_channel="acc",
        robust=robust,
        backend=backend,
        infeasible_policy=policy,
    )
    return RobustCBFCLFQP(config)


def tick(high_bound=1.0, low_bound=-1.0, u0=(0.0, 0.0)):
    """'high': mu >= high_bound, 'low': mu <= low_bound; u = u0 + [1, -1] mu in [-5, 5]."""
    return dict(
        H_mu=np.eye(1),
        f_mu=np.zeros(1),
        u0=np.array(u0),
        U=np.array([[1.0], [-1.0]]),
        u_min=np.full(2, -U_MAX),
        u_max=np.full(2, U_MAX),
        rows={
            "high": (np.array([-high_bound]), np.array([[1.0]]), np.array([[1.0]])),
            "low": (np.array([low_bound]), np.array([[-1.0]]), np.array([[1.0]])),
            "loose": (np.array([100.0, 100.0]), np.array([[1.0], [-1.0]]), None),
        },
        clf=(-1.0, np.array([-1.0]), np.array([1.0])),
    )


def assert_inputs_within_bounds(result):
    assert np.all(np.abs(result.u) <= U_MAX + 1e-9)


@pytest.mark.parametrize("backend", available_backends())
def test_raise_policy_raises_with_the_failed_result(backend):
    with pytest.raises(InfeasibleQPError) as info:
        make_qp("raise", backend).solve(**tick())
    result = info.value.result
    assert result.status is FilterStatus.FAILED and not result.ok
    assert result.qp_status is QPStatus.INFEASIBLE
    assert np.all(np.isnan(result.u)) and np.all(np.isnan(result.mu))


@pytest.mark.parametrize("backend", available_backends())
def test_raise_policy_solves_feasible_ticks(backend):
    result = make_qp("raise", backend).solve(**tick(high_bound=-2.0, low_bound=2.0))
    assert result.status is FilterStatus.OPTIMAL
    assert_inputs_within_bounds(result)


@pytest.mark.parametrize("backend", available_backends())
@pytest.mark.parametrize("high", ["high", "low"])
def test_relax_policy_gives_way_on_the_lowest_priority_group(backend, high):
    low = "low" if high == "high" else "high"
    qp = make_qp("relax", backend, high=high)
    result = qp.solve(**tick())
    assert result.status is FilterStatus.RELAXED and result.ok
    assert result.qp_status is QPStatus.SOLVED
    assert result.slacks[high][0] == pytest.approx(0.0, abs=1e-6)
    assert result.slacks[low][0] > 1.0
    np.testing.assert_allclose(result.slacks["loose"], 0.0, atol=1e-6)
    # The higher-priority group holds robustly; the lower one is violated by its slack.
    assert result.margins[high][0] >= -1e-6
    assert result.margins[low][0] == pytest.approx(-result.slacks[low][0], abs=1e-6)
    assert_inputs_within_bounds(result)
    # Robust 'high' row: mu - 1 - 0.1 - 0.05 |mu| >= 0  =>  mu = 1.1 / 0.95; robust 'low'
    # row when 'low' has priority: -1 - mu - 0.1 - 0.05 |mu| >= 0  =>  mu = -1.1 / 0.95.
    expected = 1.1 / 0.95 if high == "high" else -1.1 / 0.95
    assert result.mu[0] == pytest.approx(expected, abs=1e-5)
    # The next feasible tick is OPTIMAL again, with zero slacks.
    again = qp.solve(**tick(high_bound=-2.0, low_bound=2.0))
    assert again.status is FilterStatus.OPTIMAL
    assert all(np.all(s == 0.0) for s in again.slacks.values())


@pytest.mark.parametrize("backend", available_backends())
def test_input_bounds_are_never_relaxed(backend):
    # 'high' asks mu >= 8 but |u| = |mu| <= 5: the group gives way, the bounds do not.
    result = make_qp("relax", backend).solve(**tick(high_bound=8.0, low_bound=10.0))
    assert result.status is FilterStatus.RELAXED
    assert result.mu[0] == pytest.approx(U_MAX, abs=1e-6)
    assert_inputs_within_bounds(result)
    assert result.slacks["high"][0] == pytest.approx(8.0 + 0.1 + 0.05 * U_MAX - U_MAX, abs=1e-5)
    np.testing.assert_allclose(result.margins["input"], 0.0, atol=1e-6)


@pytest.mark.parametrize("backend", available_backends())
def test_infeasible_input_bounds_fail_under_both_policies(backend):
    # u0 = (10, 10) with u = u0 + [1, -1] mu: u1 <= 5 needs mu <= -5, u2 <= 5 needs mu >= 5.
    bad = tick(high_bound=-2.0, low_bound=2.0, u0=(10.0, 10.0))
    result = make_qp("relax", backend).solve(**bad)
    assert result.status is FilterStatus.FAILED and not result.ok
    assert np.all(np.isnan(result.u)) and np.isnan(result.delta)
    assert all(np.all(np.isnan(m)) for m in result.margins.values())
    with pytest.raises(InfeasibleQPError):
        make_qp("raise", backend).solve(**bad)


class BrokenBackend(QPBackend):
    """Stands in for a solver library that fails."""

    name = "broken"

    def cold_start(self):
        pass

    def _solve(self, H, f, A, l, u):
        raise SolverError("library crashed")


def test_backend_errors_fail_or_raise(monkeypatch):
    monkeypatch.setitem(BACKENDS, "broken", BrokenBackend)
    result = make_qp("relax", "broken").solve(**tick(high_bound=-2.0, low_bound=2.0))
    assert result.status is FilterStatus.FAILED
    assert result.qp_status is QPStatus.ERROR
    with pytest.raises(SolverError, match="crashed"):
        make_qp("raise", "broken").solve(**tick(high_bound=-2.0, low_bound=2.0))


class MaxIterBackend(QPBackend):
    """Never converges."""

    name = "max_iter"

    def cold_start(self):
        pass

    def _solve(self, H, f, A, l, u):
        return np.zeros(self.n), QPStatus.MAX_ITER, 7


def test_unconverged_solves_are_never_passed_on(monkeypatch):
    monkeypatch.setitem(BACKENDS, "max_iter", MaxIterBackend)
    result = make_qp("relax", "max_iter").solve(**tick(high_bound=-2.0, low_bound=2.0))
    assert result.status is FilterStatus.FAILED
    assert result.qp_status is QPStatus.MAX_ITER
    assert result.iterations == 14  # both solves counted
    with pytest.raises(SolverError, match="max_iter"):
        make_qp("raise", "max_iter").solve(**tick(high_bound=-2.0, low_bound=2.0))


def test_nominal_mode_relaxes_the_same_way():
    result = make_qp("relax", robust=False).solve(**tick())
    assert result.status is FilterStatus.RELAXED
    assert result.mu[0] == pytest.approx(1.0, abs=1e-6)
    assert result.slacks["low"][0] == pytest.approx(2.0, abs=1e-6)
