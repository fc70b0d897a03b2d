"""``stepstone_gym/RabbitStones-v1``: RABBIT walking on moving stepping stones."""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import gymnasium
import mujoco
import numpy as np
from gymnasium.utils import EzPickle

from stepstone_gym import robot
from stepstone_gym.constraints import NAMES, Violations, violations
from stepstone_gym.envs.backends import HybridBackend, MujocoBackend
from stepstone_gym.envs.config import EnvConfig
from stepstone_gym.envs.task import START_STANCE, START_STONE_HALF_WIDTH, StoneTask
from stepstone_gym.envs.world import (
    N_STONE_MARKERS,
    World,
    build_world,
    place_stone,
)
from stepstone_gym.footstep import footstep_barriers
from stepstone_gym.gait import Gait
from stepstone_gym.observation import DEFAULT_PREVIEW
from stepstone_gym.rendering import RENDER_MODES, SceneRenderer, annotate
from stepstone_gym.robot import Leg
from stepstone_gym.stones import RandomStoneConfig, StoneSequence

#: The :class:`EnvConfig` fields read every tick, which the env copies onto itself.
_TICK_FIELDS = ("physics", "scenario", "n_stones", "payload_range", "payload_offset_range",
                "observe_payload", "weights", "reset_noise_scale", "friction", "control_dt",
                "min_step_time", "render_mode", "width", "height", "render_overlay")

class RabbitStonesEnv(gymnasium.Env, EzPickle):
    """RABBIT, the five-link planar biped, walking on moving stepping stones with a hidden payload.

    ## Description
    The robot of Nguyen and Sreenath, "Optimal robust time-varying safety-critical
    control with application to dynamic walking on moving stepping stones" (sec. 5-6):
    a 32 kg planar biped with point feet and four 150 N m actuators. Each step ``i``
    must land the swing foot inside the landing window ``[l_min(tau), l_max(tau)]``
    of stone ``i``, measured from the stance foot, where ``tau`` is the time since the
    step started and the window moves with a profile of
    :mod:`stepstone_gym.stones` (the paper's ten profiles by default). The torso
    carries a payload of unknown mass (0-15 kg by default, 47 % of the robot's mass
    at the top), sampled at every reset and hidden from the observation.

    Two physics backends give the same observation, action, reward and info:

    * ``physics="mujoco"``: MuJoCo 4 soft contacts (world in
      :mod:`stepstone_gym.envs.world`): 0.5 ms physics steps, two per control tick,
      foot contact ``solref = (1 ms, 2)``, ``solimp = (0.9, 0.95, 1 mm)``, condim 3,
      elliptic cones, friction 0.8. The ground is flat; stones are drawn as moving
      markers (the paper's stones are landing windows on level ground).
    * ``physics="hybrid"``: the paper's rigid hybrid model
      (:class:`~stepstone_gym.hybrid.HybridSimulator`: pinned stance foot, RK4 at
      1 kHz, rigid plastic impacts).

    Requires ``import stepstone_gym`` before ``gymnasium.make`` (or the id
    ``"stepstone_gym:stepstone_gym/RabbitStones-v1"``).

    ## Action Space
    ``Box(-1, 1, (4,), float32)``: torques divided by 150 N m, one control tick
    (``control_dt``, 1 ms) per step. Values outside [-1, 1] are clipped (and reported
    in ``info["torque_saturated"]``); a wrong shape, NaN or inf raises ValueError.

    | Num | Action                | Min | Max | Joint      | Unit              |
    |-----|-----------------------|-----|-----|------------|-------------------|
    | 0   | left hip torque       | -1  | 1   | left_hip   | torque / 150 N m  |
    | 1   | left knee torque      | -1  | 1   | left_knee  | torque / 150 N m  |
    | 2   | right hip torque      | -1  | 1   | right_hip  | torque / 150 N m  |
    | 3   | right knee torque     | -1  | 1   | right_knee | torque / 150 N m  |

    ## Observation Space
    ``Box(low, high, (n,), float64)``, ``n = b + 11 + 16 preview`` (67 by default;
    ``n = b`` for ``preview=0``) with ``b`` = 24, or 25 with ``observe_payload=True``;
    laid out and decoded by :class:`stepstone_gym.observation.ObservationLayout`
    (``env.layout.decode(obs)``; ``decode(obs).preview_stones()`` rebuilds the previewed
    stones as a :class:`~stepstone_gym.stones.StoneSequence`). Everything is relative
    to the stance foot; there is no absolute x position.

    | Num   | Observation                                    | Min  | Max  | Unit   |
    |-------|------------------------------------------------|------|------|--------|
    | 0-3   | joint angles: left hip, left knee, right hip, right knee | -Inf | Inf | rad |
    | 4-7   | joint velocities, same order                   | -Inf | Inf  | rad/s  |
    | 8     | torso pitch (+ leaning forward)                | -Inf | Inf  | rad    |
    | 9     | pitch rate                                     | -Inf | Inf  | rad/s  |
    | 10    | hip height above the stance foot               | -Inf | Inf  | m      |
    | 11-12 | hip horizontal and vertical velocity           | -Inf | Inf  | m/s    |
    | 13    | stance leg flag (0 left, 1 right)              | 0    | 1    | -      |
    | 14    | tau, time since the step started               | 0    | Inf  | s      |
    | 15    | gait phase s (0 at theta_plus, 1 at theta_minus) | -Inf | Inf | -     |
    | 16-17 | swing foot (l_f, h_f) from the stance foot     | -Inf | Inf  | m      |
    | 18-19 | target window (l_min, l_max)                   | -Inf | Inf  | m      |
    | 20-21 | window rates                                   | -Inf | Inf  | m/s    |
    | 22-23 | window second derivatives                      | -Inf | Inf  | m/s^2  |
    | 24    | payload (only with ``observe_payload=True``)   | lo   | hi   | kg     |
    | b .. b+9 | stone 0 (the target): packed profile row    | *    | *    | SI     |
    | b+10  | stone 0: window half width                     | 0    | Inf  | m      |
    | then per next stone j = 1..K (16 entries each):                               |
    | +0    | stone j exists (1) or lies past the last stone (0) | 0 | 1    | -      |
    | +1..+10 | stone j: packed profile row                  | *    | *    | SI     |
    | +11   | stone j: window half width                     | 0    | Inf  | m      |
    | +12..+13 | stone j: (l_min, l_max) at tau = T          | -Inf | Inf  | m      |
    | +14..+15 | stone j: window rates at tau = T            | -Inf | Inf  | m/s    |

    (lo, hi) = ``payload_range``; K = ``preview``; T = the gait's nominal step
    duration (``gait.info["verification"]["step_duration_s"]``, 0.473 s for the
    shipped gait), the expected touchdown tau of a future step. A packed profile row
    (:func:`~stepstone_gym.stones.pack_profiles`) is the profile's kind code (0
    constant, 1 linear, 2 sine, 3 ramp; bounds [0, 3]) followed by its parameters
    (level; offset, slope; offset, amplitude, omega, phase; knot count, knot times,
    values, slopes), zero padded to 10 entries: a ramp of at most 3 knots (a longer
    one raises ValueError at construction or reset with ``preview > 0``). The preview
    is constant during a step. A stone past the last one has flag 0 and zeros
    everywhere. The observation with a smaller preview is a prefix of that with a
    larger one.

    After the last stone is reached the window entries keep showing the last stone.

    ## Rewards
    ``reward`` is the sum of five named terms, each also in ``info``:

    * ``reward_forward = forward_reward_weight * (hip x after - hip x before)``, i.e.
      the weight times the tick's mean hip x velocity times ``control_dt``;
    * ``reward_landing`` at touchdown ``landing_reward_weight * (1 - |l_s - center| /
      half_width)`` (1 at the stone's centre, 0 at its edge, negative outside), else 0;
    * ``reward_alive = alive_reward_weight`` on every tick that does not end in a
      failure (reaching the goal keeps it);
    * ``reward_torque = -torque_cost_weight * ||a||^2`` (the clipped action);
    * ``reward_constraint = -constraint_cost_weight * cost`` (0 with the default
      weight 0: the cost is reported, not charged, as in Safety-Gymnasium;
      :func:`stepstone_gym.envs.safety_gym.make_safe` returns it as a separate signal).

    ``info["cost"]`` (Safety-Gymnasium style) is 1.0 when any constraint of
    ``info["cost_breakdown"]`` is violated this tick, else 0.0, by the project's one
    definition (:mod:`stepstone_gym.constraints`): ``normal_force`` N < 0.1 m g (m: the
    true mass, payload included), ``friction`` |F| > mu N (and, on MuJoCo, a contact on
    its friction cone: sliding), ``torque`` |a| > 1 before clipping, ``footstep`` a
    landing outside the window. On MuJoCo, while both feet touch the ground the forces
    are the total reaction on both.

    ## Starting State
    The shipped gait's post-impact fixed point: the pre-impact state on the periodic
    orbit (``theta_minus``, ``theta_dot^2 / 2 = gait.info["zeta_minus"]``), mapped
    through the rigid impact (:meth:`~stepstone_gym.model.RabbitModel.impact`), left
    leg in stance with its foot at x = 0 on a start stone; then uniform noise in
    ``[-reset_noise_scale, reset_noise_scale]`` on the torso pitch, the four joint
    angles and their rates (rad, rad/s), redrawn while it would put the swing foot
    under the ground, and the root re-pinned to the stance foot. All randomness
    (payload, offset, random stones, noise) comes from ``self.np_random``: the same
    seed gives the same trajectory bit for bit on both backends.

    ## Episode End
    Terminated when the last stone is landed on (the goal: ``info["success"] = True``,
    ``info["termination"]`` None; an unbounded sequence has no goal), or on a failure
    (``info["termination"]`` names it; ``info["success"]`` False):

    * ``"fall"``: hip lower than 0.45 m above the ground or |pitch| > 1.2 rad;
    * ``"missed_stone"``: landing position outside the stone's window at touchdown;
    * ``"slip"``: MuJoCo: the stance foot's contact point slides faster than 0.1 m/s
      (checked from 10 ms into a step); hybrid: |F/N| above the friction coefficient;
    * ``"link_contact"`` (MuJoCo): any geom other than a foot touches the ground;
    * ``"liftoff"``, ``"scuff"``, ``"invalid_impact"`` (hybrid): the required normal
      force is negative, the swing foot hits the ground mid-step or too close, the
      impact would not release the old stance foot.

    Only the registered ``TimeLimit`` truncates, at 20000 steps (20 s); the
    environment itself never returns ``truncated=True``. Stepping an ended episode
    raises RuntimeError.

    Touchdown (MuJoCo): the swing foot sphere touches the ground while moving down,
    at least ``min_step_time`` into the step (tested every 0.5 ms physics step); the
    landing position is ``l_s`` = swing foot x - stance foot x. Hybrid: the simulator's
    located zero crossing of the swing foot height.

    ## Info
    ``payload_kg``, ``payload_offset_m``, ``step_index`` (touchdowns so far),
    ``stone_index`` (index of the target stone, the last one after success),
    ``window`` (l_min, l_max) now, ``touchdown`` (bool), ``landing_position`` and
    ``landing_margin`` (min distance to a window edge, negative outside) at touchdown
    else None, ``N``, ``F``, ``F_over_N`` (stance foot contact force, N; the ratio is
    None when N <= 0; MuJoCo: ``mj_contactForce`` on the stance foot's contact,
    averaged over the tick's physics steps; hybrid: at the tick's start),
    ``torque_saturated``, ``cost``, ``cost_breakdown``, ``termination``, ``success``,
    the five ``reward_*`` terms, and ``barriers`` = {``h1``, ``h2``}: the footstep
    barriers of the paper's eq. (40) (:func:`stepstone_gym.footstep.footstep_barriers`,
    default radii R1 = 1 m, R2 = 0.5 m) at the state after the tick, >= 0 inside.

    ## Rendering
    ``render_mode="rgb_array"`` returns (height, width, 3) uint8 frames from a camera
    tracking the robot, ``"human"`` opens MuJoCo's viewer (without a display it draws
    nothing, with one warning: :mod:`stepstone_gym.rendering` says why); both draw the
    stones (target orange, reached grey). Headless: ``MUJOCO_GL=egl``. The hybrid
    backend is drawn by writing its state into the MuJoCo world.
    ``metadata["render_fps"]`` is ``1 / control_dt`` (a frame per step); for a
    real-time video record
    ``stepstone_gym.wrappers.ActionRepeat(env, 20)`` (50 fps, its ``render_fps``) with
    ``gymnasium.wrappers.RecordVideo``, or see :func:`stepstone_gym.rendering.write_video`.

    ## Arguments
    * ``physics`` ("mujoco"): "mujoco" or "hybrid".
    * ``gait`` (None = the shipped gait): the periodic gait whose post-impact fixed
      point starts each episode and whose phase the observation reports (set it to the
      gait of the controller under test).
    * ``scenario`` ("paper"), drawn by :func:`stepstone_gym.scenarios.make_stones`:
      "paper" (the paper's ten stones; ``n_stones`` <= 10 takes the first ones),
      "paper-jitter" (the same ten with their parameters jittered, redrawn each reset),
      "random" (:func:`~stepstone_gym.stones.random_stones` around the gait's step
      length in the envelope of ``difficulty``, redrawn each reset), "static"
      (motionless stones at the gait's step length, half width 0.025 m).
    * ``difficulty`` ("medium"): "easy", "medium" or "hard", the envelope of "random"
      (:func:`stepstone_gym.scenarios.difficulty_config`); ignored by the others.
    * ``n_stones`` (10): number of stones; None for "random" or "static" = unbounded.
    * ``stones`` (None): a :class:`~stepstone_gym.stones.StoneSequence` that replaces
      ``scenario`` and ``n_stones``.
    * ``random_stone_config`` (None = the difficulty's): envelope for "random".
    * ``payload_range`` ((0, 15)): payload mass range, kg, sampled uniformly.
    * ``payload_offset_range`` ((0, 0)): payload x offset in the torso frame, m,
      sampled uniformly (height 0.24 m above the hip, the torso's centre of mass).
    * ``observe_payload`` (False): append the payload mass to the observation.
    * ``preview`` (2): the next stones previewed in the observation, >= 0 (see
      "Observation Space").
    * ``forward_reward_weight`` (1.0, per m), ``landing_reward_weight`` (1.0, per
      step), ``alive_reward_weight`` (1e-3, per tick), ``torque_cost_weight`` (1e-4),
      ``constraint_cost_weight`` (0.0): reward weights, >= 0.
    * ``reset_noise_scale`` (5e-3): half width of the uniform reset noise, rad and
      rad/s, in [0, 0.5].
    * ``friction`` (0.8): foot-ground Coulomb coefficient.
    * ``control_dt`` (1e-3): control period, s; a multiple of 0.5 ms for "mujoco",
      at most 0.01 s.
    * ``min_step_time`` (0.1): no touchdown is accepted earlier in a step, s.
    * ``render_mode`` (None), ``width`` (480), ``height`` (480).
    * ``render_overlay`` (True): ``"rgb_array"`` frames carry a caption: the episode
      time, the step and its ``tau``, the payload and the target window.

    ## Version History
    * v1: reaching the goal terminates (``terminated=True``, ``info["success"]``; only
      the time limit truncates), the observation previews the next ``preview`` (2)
      stones, ``constraint_cost_weight`` defaults to 0. The project is pre-release:
      v0 is not registered any more.
    * v0: initial version (MuJoCo and rigid hybrid backends, paper / random / static
      stones, hidden payload, Safety-Gymnasium style cost; the goal truncated).
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 1000}

    def __init__(
        self,
        physics: str = "mujoco",
        scenario: str = "paper",
        difficulty: str = "medium",
        n_stones: int | None = 10,
        stones: StoneSequence | None = None,
        random_stone_config: RandomStoneConfig | None = None,
        payload_range: tuple[float, float] = (0.0, 15.0),
        payload_offset_range: tuple[float, float] = (0.0, 0.0),
        observe_payload: bool = False,
        preview: int = DEFAULT_PREVIEW,
        forward_reward_weight: float = 1.0,
        landing_reward_weight: float = 1.0,
        alive_reward_weight: float = 1e-3,
        torque_cost_weight: float = 1e-4,
        constraint_cost_weight: float = 0.0,
        reset_noise_scale: float = 5e-3,
        friction: float = 0.8,
        control_dt: float = 1e-3,
        min_step_time: float = 0.1,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
        render_overlay: bool = True,
        gait: Gait | None = None,
    ) -> None:
        config = EnvConfig(
            physics=physics, scenario=scenario, difficulty=difficulty, n_stones=n_stones,
            stones=stones,
            random_stone_config=random_stone_config, payload_range=payload_range,
            payload_offset_range=payload_offset_range, observe_payload=observe_payload,
            preview=preview,
            forward_reward_weight=forward_reward_weight,
            landing_reward_weight=landing_reward_weight, alive_reward_weight=alive_reward_weight,
            torque_cost_weight=torque_cost_weight, constraint_cost_weight=constraint_cost_weight,
            reset_noise_scale=reset_noise_scale, friction=friction, control_dt=control_dt,
            min_step_time=min_step_time, render_mode=render_mode, width=width, height=height,
            render_overlay=render_overlay, gait=gait,
        )
        EzPickle.__init__(self, **config.kwargs())
        self.config = config
        # The fields read every tick, as plain attributes.
        for name in _TICK_FIELDS:
            setattr(self, name, getattr(config, name))
        self._unbounded = config.unbounded
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.control_dt))}
        self._soft_contact = self.physics == "mujoco"

        # Starting state, draws, landing check and rewards: shared with the batched env.
        self.task = StoneTask(config)
        self.gait = self.task.gait
        self.gait_step_length = self.task.gait_step_length
        self._theta_plus = self.task.theta_plus
        self._inv_dtheta = self.task.inv_dtheta
        self._phase_rows = tuple(self.task.phase_rows)

        self._start_physics()

        self.layout = self.task.layout
        self.observation_space = self.task.observation_space
        self.action_space = self.task.action_space
        self._obs = np.zeros(self.layout.size)
        self._window = (0.0,) * 6
        self._preview = np.zeros(0)
        self._renderer: SceneRenderer | None = None

        self.payload_kg = 0.0
        self.payload_offset_m = 0.0
        self._true_mass = self.task.nominal.mass
        self._stones: StoneSequence | None = None
        self._step_index = 0
        self._done = True
        self._reached: deque[tuple[int, float, float]] = deque(maxlen=N_STONE_MARKERS - 1)

    def _start_physics(self) -> None:
        """Build the physics backend, and on MuJoCo the world and data that rendering draws."""
        if self.physics == "mujoco":
            self._backend = MujocoBackend(self.friction, self.control_dt, self.min_step_time,
                                          self.width, self.height)
            self._world: World | None = self._backend.world
            self._render_data = self._backend.data
        else:
            self._backend = HybridBackend(self.friction, self.control_dt, self.min_step_time)
            self._world = None
            self._render_data = None

    @property
    def dt(self) -> float:
        """Simulated seconds per step (the control period), s."""
        return self.control_dt

    @property
    def true_mass(self) -> float:
        """Mass of the simulated robot this episode (robot + payload), kg."""
        return self._true_mass

    @property
    def stones(self) -> StoneSequence:
        """This episode's stone sequence (grows as it goes when unbounded)."""
        return self._stones

    def state_vector(self) -> np.ndarray:
        """The robot's state, ``concatenate([qpos, qvel])``, (14,) (as Gymnasium's MuJoCo envs).

        World frame: root x, z (m), torso pitch and the four joint angles (rad), then
        their rates (m/s, rad/s); :mod:`stepstone_gym.robot` names the indices.
        """
        return np.concatenate([self._backend.q, self._backend.qd])

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """Put the robot in a state during an episode; returns the new observation.

        The episode goes on from there: its step, the step's clock (``tau``), the
        stance leg, the stones and the payload are kept. MuJoCo takes the state as
        given; the rigid hybrid model projects it onto its stance manifold: the angles
        and their rates are kept, the root position and velocity recomputed so that the
        stance foot stays pinned where it is.

        Args:
            qpos: (7,) world-frame configuration, m and rad.
            qvel: (7,) its rates, m/s and rad/s.

        Raises:
            RuntimeError: before the first reset or after the episode ended.
            ValueError: for a wrong shape or a non-finite entry.
        """
        if self._done:
            raise RuntimeError("set_state needs a running episode: call reset() first")
        q = np.asarray(qpos, dtype=np.float64)
        qd = np.asarray(qvel, dtype=np.float64)
        if q.shape != (robot.NQ,) or qd.shape != (robot.NQ,):
            raise ValueError(f"qpos and qvel must have shape ({robot.NQ},), got {q.shape} "
                             f"and {qd.shape}")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            raise ValueError("qpos and qvel must be finite")
        self._backend.set_state(q, qd)
        return self._observe()

    # ------------------------------------------------------------------ episode
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Sample payload, stones and noise; start on the gait's post-impact state.

        Args:
            seed: seeds ``self.np_random`` (Gymnasium semantics).
            options: unused.
        """
        super().reset(seed=seed)
        rng = self.np_random
        self.payload_kg, self.payload_offset_m, self._stones = self.task.draw_episode(rng)
        self._grow(0)
        self._preview = self.task.preview(self._stones, 0)
        self._true_mass = self.task.nominal.mass + self.payload_kg
        q, qd = (x[0] for x in self.task.noisy_starts([rng]))
        payload_pos = np.array([self.payload_offset_m, robot.TORSO_COM_HEIGHT])
        self._backend.reset(q, qd, START_STANCE, self.payload_kg, payload_pos)
        self._step_index = 0
        self._done = False
        self._reached.clear()
        self._reached.append((0, 0.0, START_STONE_HALF_WIDTH))
        obs = self._observe()
        info = self._info(
            rewards=(0.0, 0.0, 0.0, 0.0, 0.0), touchdown=False, landing=None,
            margin=None, saturated=False, breakdown=Violations(False, False, False, False),
            cost=0.0,
            termination=None, success=False,
        )
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply torques ``action * 150 N m`` for one control tick.

        Raises:
            ValueError: if the action is not 4 finite numbers.
            RuntimeError: if the episode has ended (call reset()).
        """
        if self._done:
            raise RuntimeError("the episode has ended (or reset() was never called): "
                               "call reset() before step()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (robot.NU,):
            raise ValueError(f"action must have shape ({robot.NU},) (left hip, left knee, "
                             f"right hip, right knee torques / {robot.U_MAX:g} N m), "
                             f"got shape {a.shape}")
        # Python floats from here on: four numbers are cheaper outside NumPy.
        act = a.tolist()
        if not all(map(math.isfinite, act)):
            raise ValueError(f"action must be finite, got {act}")
        saturated = min(act) < -1.0 or max(act) > 1.0
        if saturated:
            act = [min(1.0, max(-1.0, x)) for x in act]
        torque = [x * robot.U_MAX for x in act]

        be = self._backend
        x_before = float(be.q[robot.ROOT_X])
        rep = be.tick(torque)
        termination = rep.failure
        success = False
        landing = margin = None
        landing_reward = 0.0
        footstep = False
        if rep.touchdown:
            idx = self._step_index
            profile = self._stones.steps[idx]
            half_width = self._stones.half_widths[idx]
            center = profile.value(rep.touchdown_tau)
            landing = rep.landing
            margin, footstep, landing_reward = self.task.landing(landing, center, half_width)
            # The stone stays where it was stepped on: old stance foot x + centre.
            old_stance_x = be.feet_xz()[2 * be.stance] - landing
            self._reached.append((idx + 1, old_stance_x + center, half_width))
            self._step_index = idx + 1
            if termination is None:
                if footstep:
                    termination = "missed_stone"
                else:
                    self._grow(self._step_index)
                    success = self._step_index >= len(self._stones)
            self._preview = self.task.preview(self._stones, self._step_index)
        failed = termination is not None
        terminated = failed or success
        self._done = terminated

        breakdown = violations(rep.N, rep.F, self._true_mass, self.friction, saturated,
                               footstep, self._soft_contact)
        cost = 1.0 if breakdown.any else 0.0
        rewards = self.task.rewards(float(be.q[robot.ROOT_X]) - x_before, landing_reward,
                                    failed, sum(x * x for x in act), cost)
        obs = self._observe()
        info = self._info(
            rewards=rewards, touchdown=rep.touchdown, landing=landing, margin=margin,
            saturated=saturated, breakdown=breakdown, cost=cost, termination=termination,
            success=success,
        )
        if self.render_mode == "human":
            self.render()
        return obs, float(sum(rewards)), terminated, False, info

    # ------------------------------------------------------------------ helpers
    def _grow(self, step_index: int) -> None:
        """Extend an unbounded sequence while the preview of step ``step_index`` needs it."""
        while self.task.needs_more(self._stones, step_index):
            self._stones = self.task.extended(self.np_random, self._stones)

    def _observe(self) -> np.ndarray:
        """Fill the observation buffer from the backend's state; return a copy."""
        be = self._backend
        q, qd = be.q.tolist(), be.qd.tolist()
        x_left, z_left, x_right, z_right = be.feet_xz()
        st = int(be.stance)
        if st == Leg.LEFT:
            x_st, z_st, x_sw, z_sw = x_left, z_left, x_right, z_right
        else:
            x_st, z_st, x_sw, z_sw = x_right, z_right, x_left, z_left
        tau = be.tau
        phase = (float(self._phase_rows[st] @ be.q) - self._theta_plus) * self._inv_dtheta
        # The profile's scalar fast path, not StoneSequence.window: no validated
        # StoneWindow object per tick.
        idx = min(self._step_index, len(self._stones) - 1)
        profile = self._stones.steps[idx]
        half_width = self._stones.half_widths[idx]
        center = profile.value(tau)
        rate = profile.rate(tau)
        accel = profile.accel(tau)
        self._window = (center - half_width, center + half_width, rate, rate, accel, accel)
        self.layout.encode(self._obs, q, qd, q[robot.ROOT_Z] - z_st, st, tau, phase,
                           x_sw - x_st, z_sw - z_st, self._window, self.payload_kg,
                           self._preview)
        self._barriers = footstep_barriers(x_sw - x_st, z_sw - z_st, self._window[0],
                                           self._window[1])
        return self._obs.copy()

    def _info(
        self, rewards: tuple[float, float, float, float, float], touchdown: bool,
        landing: float | None, margin: float | None, saturated: bool,
        breakdown: Violations, cost: float, termination: str | None,
        success: bool,
    ) -> dict[str, Any]:
        """The step's info dict (see the class docstring)."""
        rep = self._backend.report
        N, F = rep.N, rep.F
        return {
            "payload_kg": self.payload_kg,
            "payload_offset_m": self.payload_offset_m,
            "step_index": self._step_index,
            "stone_index": min(self._step_index, len(self._stones) - 1),
            "window": (float(self._window[0]), float(self._window[1])),
            "touchdown": touchdown,
            "landing_position": landing,
            "landing_margin": margin,
            "N": N,
            "F": F,
            "F_over_N": F / N if N > 0.0 else None,
            # The footstep barriers (paper eq. 40, default R1, R2) after this tick.
            "barriers": {"h1": self._barriers[0], "h2": self._barriers[1]},
            "torque_saturated": saturated,
            "cost": cost,
            "cost_breakdown": {name: float(v) for name, v in zip(NAMES, breakdown,
                                                                 strict=True)},
            "termination": termination,
            "success": success,
            "reward_forward": rewards[0],
            "reward_landing": rewards[1],
            "reward_alive": rewards[2],
            "reward_torque": rewards[3],
            "reward_constraint": rewards[4],
        }

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        """Draw the current state (see the class docstring); None without render_mode."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode: pass "
                                  "render_mode='rgb_array' or 'human' to the environment")
            return None
        if self._renderer is None:
            if self._world is None:  # hybrid physics: draw in a world of its own
                self._world = build_world(self.friction, self.width, self.height)
                self._render_data = mujoco.MjData(self._world.model)
            self._renderer = SceneRenderer(self._world.model, self.render_mode, self.width,
                                           self.height, self._world.camera, self.control_dt)
        if not self._renderer.draws:  # "human" without a display: nothing to place
            return None
        data, model = self._render_data, self._world.model
        self._place_stones(data)
        if self.physics == "hybrid":
            data.qpos[:] = self._backend.q
            data.qvel[:] = self._backend.qd
            mujoco.mj_forward(model, data)
        else:
            # Mocap bodies reach xpos in mj_kinematics; the robot's own kinematics are
            # recomputed from the same qpos to the same bits, so the physics is untouched.
            mujoco.mj_kinematics(model, data)
        frame = self._renderer.render(data)
        if frame is not None and self.render_overlay:
            frame = annotate(frame, self._overlay_lines())
        return frame

    def _overlay_lines(self) -> list[str]:
        """The video caption: time, step, payload, the target window (m from the stance foot)."""
        be = self._backend
        lines = [f"t = {be.time:6.3f} s   step {self._step_index + 1}   tau = {be.tau:5.3f} s",
                 f"payload {self.payload_kg:4.1f} kg (hidden from the agent)"]
        if self._stones is not None and self._step_index < len(self._stones):
            lines.append(f"target window {self._window[0]:.3f} - {self._window[1]:.3f} m")
        else:
            lines.append("last stone reached")
        return lines

    def _place_stones(self, data: mujoco.MjData) -> None:
        """Write the stone markers: reached stones frozen, the target on its profile."""
        world = self._world
        shown = set()
        for number, x, half_width in self._reached:
            slot = number % N_STONE_MARKERS
            place_stone(world, data, slot, x, half_width)
            shown.add(slot)
        target = self._step_index + 1
        if self._stones is not None and self._step_index < len(self._stones):
            be = self._backend
            center = self._stones.steps[self._step_index].value(be.tau)
            x = be.feet_xz()[2 * be.stance] + center
            slot = target % N_STONE_MARKERS
            place_stone(world, data, slot, x, self._stones.half_widths[self._step_index],
                        target=True)
            shown.add(slot)
        for slot in set(range(N_STONE_MARKERS)) - shown:
            place_stone(world, data, slot, None)

    def close(self) -> None:
        """Release the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

