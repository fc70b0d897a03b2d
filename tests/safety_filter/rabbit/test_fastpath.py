"""The compiled tick and rollouts (safety_filter.rabbit.fastpath) against the Python path."""

import math

import numpy as np
import pytest

from agents.experiments.reproduce import ReproduceSettings, reproduce, settings_agent
from safety_filter.core.robust_qp import FilterStatus
from safety_filter.rabbit.controller import HZDConfig, HZDController
from safety_filter.rabbit.fastpath import (
    CompiledHZDController,
    UnsupportedConfigError,
    make_controller,
    unsupported,
)
from safety_filter.rabbit.library import (
    GaitLibrary,
    RolloutPlanner,
    _compiled_rollout_step,
    _rollout_step,
    shipped_library,
)
from safety_filter.rabbit.rows import RabbitUncertainty
from stepstone_gym.hybrid import HybridSimulator
from stepstone_gym.model import RabbitModel
from stepstone_gym.robot import Leg
from stepstone_gym.stones import (
    RampProfile,
    StoneSequence,
    paper_stones,
    random_stones,
    window_kernel,
)

TOL = 1e-9


@pytest.fixture(scope="module")
def runs():
    """The paper's experiment at 15 kg with the Python agent and with the compiled one."""
    settings = ReproduceSettings(payload_kg=15.0)
    out = {}
    for compiled in (False, True):
        agent = settings_agent(settings, compiled=compiled)
        assert isinstance(agent.controller, CompiledHZDController) is compiled
        log, report = reproduce(settings, agent=agent)
        out[compiled] = log, report, agent
    return out


def _close(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape
    np.testing.assert_allclose(a, b, rtol=0.0, atol=TOL)


def _same_tick(a, b):
    """A Python HZDOutput and a compiled tick agree (u, status, mu, slacks, the rest)."""
    assert b.qp.status is a.qp.status and b.qp.qp_status is a.qp.qp_status
    assert b.fallback == a.fallback and b.qp.iterations == a.qp.iterations
    for x, y in ((a.u, b.u), (a.qp.mu, b.qp.mu), (a.qp.u, b.qp.u), (a.y, b.y),
                 (a.y_dot, b.y_dot), ([a.V, a.s, a.qp.delta], [b.V, b.s, b.qp.delta])):
        _close(x, y)
    assert a.qp.slacks.keys() == b.qp.slacks.keys()
    assert a.qp.margins.keys() == b.qp.margins.keys()
    for key in a.qp.slacks:
        _close(a.qp.slacks[key], b.qp.slacks[key])
    for key in a.qp.margins:
        _close(a.qp.margins[key], b.qp.margins[key])
    if a.barriers is None:
        assert b.barriers is None
    else:
        _close(a.barriers, b.barriers)


def _states(log, n_perturbed, seed=0):
    """The walk's states (every other tick) and randomly perturbed ones, with windows."""
    stones = paper_stones()
    rng = np.random.default_rng(seed)
    states = [(log.q[i], log.qd[i], Leg(log.stance[i]),
               stones.window(log.step_index[i], log.tau[i])) for i in range(0, len(log.t), 2)]
    for i in rng.integers(len(log.t), size=n_perturbed):
        scale = rng.choice([0.1, 0.3, 1.0])
        q, qd = log.q[i].copy(), log.qd[i].copy()
        q[2:] += rng.normal(0.0, 0.05 * scale, 5)
        qd[2:] += rng.normal(0.0, 2.0 * scale, 5)
        tau = max(0.0, log.tau[i] + rng.normal(0.0, 0.05 * scale))
        states.append((q, qd, Leg(log.stance[i]), stones.window(log.step_index[i], tau)))
    return states


@pytest.mark.parametrize("controller", ["robust", "nominal"])
def test_compiled_tick_equals_the_python_tick(runs, controller):
    config = HZDConfig.paper(controller)
    python, compiled = HZDController(config), CompiledHZDController(config)
    seen = set()
    for q, qd, stance, window in _states(runs[False][0], 1500):
        a = python.control(q, qd, stance, window)
        b = compiled.control(q, qd, stance, window)
        _same_tick(a, b)
        seen.add(a.qp.status)
    assert seen == {FilterStatus.OPTIMAL, FilterStatus.RELAXED}  # the relaxed QP ran too


def test_compiled_tick_with_the_fail_policy_and_its_typed_output(runs):
    config = HZDConfig(footstep=True, contact=True, robust=True, infeasible_policy="fail")
    python, compiled = HZDController(config), CompiledHZDController(config)
    failed = 0
    for q, qd, stance, window in _states(runs[False][0], 400, seed=1)[::4]:
        a = python.control(q, qd, stance, window)
        b = compiled.control(q, qd, stance, window)
        _same_tick(a, b)
        failed += b.fallback
    assert failed > 0  # the saturated u* ran too
    typed = b.typed()
    _same_tick(a, typed)
    assert a.tick.rows.keys() == typed.tick.rows.keys()
    for key, rows in a.tick.rows.items():
        for x, y in zip(rows, typed.tick.rows[key], strict=True):
            _close(x, y)
    _close(a.tick.factors.Zeta, typed.tick.factors.Zeta)


def test_control_and_control_from_share_the_warm_start(runs):
    """Mixing the two paths on one controller gives the Python sequence exactly."""
    python, compiled = HZDController(HZDConfig.paper()), CompiledHZDController(HZDConfig.paper())
    for k, (q, qd, stance, window) in enumerate(_states(runs[False][0], 200)[-300:]):
        a = python.control(q, qd, stance, window)
        b = (compiled.control(q, qd, stance, window) if k % 2 else
             compiled.control_from(*compiled.query(q, qd, stance), q, qd, window))
        assert np.array_equal(a.u, b.u) and a.qp.iterations == b.qp.iterations


def test_reproduce_with_the_compiled_agent_equals_the_python_one(runs):
    (py_log, py_report, py_agent), (c_log, c_report, c_agent) = runs[False], runs[True]
    assert c_report == py_report
    assert py_report["steps_completed"] == 10 and py_report["failure"] is None
    for name in ("t", "q", "qd", "u", "contact", "swing", "tau", "stance", "windows",
                 "step_index", "relaxed", "certified"):
        _close(getattr(py_log, name), getattr(c_log, name))
    for logs in ("slacks", "violations"):
        a, b = getattr(py_log, logs), getattr(c_log, logs)
        assert a.keys() == b.keys()
        for key in a:
            _close(a[key], b[key])
    assert [vars(td) for td in c_log.touchdowns] == [vars(td) for td in py_log.touchdowns]
    assert (c_log.termination, c_log.success) == (py_log.termination, py_log.success)
    # The planner: the same choices from the same rollout scores on the paper stones.
    assert c_agent.choices == py_agent.choices and len(set(py_agent.choices)) > 1
    for a, b in zip(py_agent.scores, c_agent.scores, strict=True):
        assert np.array_equal(np.isnan(a), np.isnan(b))
        _close(a[~np.isnan(a)], b[~np.isnan(b)])


def _sim_state(sim):
    return (sim.q, sim.qd, sim.stance, sim.t, sim.step_start, sim.foot_x, sim.steps,
            sim.failure)


@pytest.mark.parametrize("max_step_time", [1.0, 0.2])
def test_compiled_rollout_step_equals_the_python_one(runs, max_step_time):
    """Scores and the simulator's state after a step, landings and failures alike."""
    log = runs[False][0]
    stones = paper_stones()
    gaits = [e.gait for e in shipped_library(robust=False)]
    planner = RolloutPlanner(max_step_time=max_step_time)
    rng = np.random.default_rng(2)
    starts = np.flatnonzero(np.diff(log.stance) != 0) + 1
    outcomes = set()
    for k, i in enumerate(starts[:6]):
        gait = gaits[k % len(gaits)]
        python = HZDController(HZDConfig.paper(), gait=gait)
        compiled = CompiledHZDController(HZDConfig.paper(), gait=gait)
        for mass in (0.0, 15.0):
            sims = [HybridSimulator(RabbitModel(mass)) for _ in range(2)]
            qd = log.qd[i] + (rng.normal(0.0, 1.5, 7) if k % 3 == 2 else 0.0)
            for sim in sims:
                sim.reset(log.q[i], qd, Leg(log.stance[i]))
            step = int(log.step_index[i])
            a = _rollout_step(python, sims[0], stones, step, planner)
            b = _compiled_rollout_step(compiled, sims[1], stones, step, planner)
            assert abs(a - b) <= TOL
            for x, y in zip(_sim_state(sims[0]), _sim_state(sims[1]), strict=True):
                if isinstance(x, np.ndarray):
                    _close(x, y)
                else:
                    assert x == y
            outcomes.add(a >= 0.0)
    assert outcomes == ({True, False} if max_step_time == 1.0 else {False})


def test_unsupported_configurations_raise():
    for config in (HZDConfig.paper(bounds="calibrated"), HZDConfig.paper(backend="daqp"),
                   HZDConfig(infeasible_policy="raise")):
        assert unsupported(config) is not None
        with pytest.raises(UnsupportedConfigError, match="compiled controller"):
            CompiledHZDController(config)
    calibrated = HZDConfig.paper(bounds="calibrated")
    ctrl = make_controller(calibrated, uncertainty=RabbitUncertainty.load())
    assert type(ctrl) is HZDController
    assert type(make_controller(HZDConfig.paper())) is CompiledHZDController
    assert type(make_controller(HZDConfig.paper(), compiled=False)) is HZDController
    library = GaitLibrary(shipped_library(robust=True), calibrated)
    assert all(type(c) is HZDController for c in library.controllers)


def test_compiled_errors_are_the_python_ones(runs):
    log = runs[False][0]
    compiled = CompiledHZDController(HZDConfig.paper())
    window = paper_stones().window(0, 0.1)
    with pytest.raises(np.linalg.LinAlgError, match="singular"):
        compiled.control(np.full(7, math.nan), log.qd[0], Leg.LEFT, window)
    with pytest.raises(ValueError, match="stone window"):
        compiled.control(log.q[0], log.qd[0], Leg.LEFT)


def test_window_kernel_is_the_stone_window():
    ramp = StoneSequence(steps=(RampProfile(((0.1, 0.3), (0.2, 0.5), (0.4, 0.45))),),
                         half_widths=(0.02,))
    taus = [*np.linspace(-0.1, 1.2, 131).tolist(), 0.0, 0.1, 0.2, 0.4]
    for stones in (paper_stones(), random_stones(np.random.default_rng(3), 20), ramp):
        packed = stones.packed
        for i in range(len(stones)):
            for tau in taus:
                w = stones.window(i, tau)
                assert window_kernel(*packed.step(i), tau) == (
                    w.l_min, w.l_max, w.l_min_dot, w.l_max_dot, w.l_min_ddot, w.l_max_ddot,
                    w.center)
