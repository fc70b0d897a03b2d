"""``RabbitStones-v1`` batched: N robots on the rigid hybrid physics, one compiled call a tick.

``gymnasium.make_vec("stepstone_gym/RabbitStones-v1", num_envs=N,
vectorization_mode="vector_entry_point", physics="hybrid")`` builds
:class:`RabbitStonesVectorEnv`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import njit

from stepstone_gym import planar, robot
from stepstone_gym.constraints import NAMES, violations
from stepstone_gym.envs.backends import hybrid_config
from stepstone_gym.envs.config import EnvConfig
from stepstone_gym.envs.task import START_STANCE, StoneTask
from stepstone_gym.footstep import footstep_barriers
from stepstone_gym.hybrid import FAILURES, step_batch
from stepstone_gym.stones import StoneSequence, pack_profiles, window_kernel
from stepstone_gym.validation import check_int

#: ``info["termination"]`` by code: the hybrid failures (:data:`~stepstone_gym.hybrid.FAILURES`),
#: then a landing outside the window.
TERMINATIONS: tuple[str | None, ...] = (*(None if f is None else f.value for f in FAILURES),
                                        "missed_stone")
_MISSED_STONE = len(TERMINATIONS) - 1
_TERMINATION_NAMES = np.array(TERMINATIONS, dtype=object)
# Stone table capacity steps: rows (stones) and columns (a packed profile's numbers).
_ROWS_CHUNK = 16
_MIN_WIDTH = 8

# The footstep barriers of the single environment's info, compiled from the same source
# (numba's hypot is the C library's: within an ulp of CPython's math.hypot).
_footstep_barriers = njit(cache=True)(footstep_barriers)


class _Tick(NamedTuple):
    """What one batched tick did, per robot: the info's tick entries, (n,) arrays."""

    touchdown: np.ndarray
    landing: np.ndarray  # m, NaN without a touchdown
    margin: np.ndarray  # m, NaN without a touchdown
    F: np.ndarray  # N
    N: np.ndarray  # N
    saturated: np.ndarray
    breakdown: np.ndarray  # (4, n) bool, the rows of constraints.NAMES
    cost: np.ndarray
    code: np.ndarray  # index into TERMINATIONS
    success: np.ndarray
    rewards: np.ndarray  # (5, n), the five reward terms

    @classmethod
    def blank(cls, n: int) -> _Tick:
        """The tick entries of a reset: no touchdown, force, violation or reward."""
        false = np.zeros(n, bool)
        return cls(touchdown=false, landing=np.full(n, np.nan), margin=np.full(n, np.nan),
                   F=np.zeros(n), N=np.zeros(n), saturated=false,
                   breakdown=np.zeros((len(NAMES), n), bool), cost=np.zeros(n),
                   code=np.zeros(n, np.int64), success=false, rewards=np.zeros((5, n)))

    def blanked(self, mask: np.ndarray) -> _Tick:
        """This tick with the robots of ``mask`` (n,) showing a reset's entries."""
        blank = _Tick.blank(len(mask))
        return _Tick(*(np.where(mask, reset, mine) for mine, reset in zip(self, blank,
                                                                         strict=True)))


class RabbitStonesVectorEnv(VectorEnv):
    """``num_envs`` independent RABBITs on moving stepping stones, stepped by one compiled call.

    ## Description
    The batched form of :class:`~stepstone_gym.envs.rabbit_stones.RabbitStonesEnv`
    with ``physics="hybrid"`` (the paper's rigid hybrid model): robot ``k`` follows,
    bit for bit, the trajectory of a single environment reset with the same seed and
    stepped with the same actions (observations, rewards, flags and info; the footstep
    barriers to an ulp), including the time limit and the autoreset of Gymnasium's
    ``SyncVectorEnv``. Each :meth:`step` advances every robot by one control tick in one
    numba call (:func:`stepstone_gym.hybrid.step_batch`: per robot the single
    environment's compiled tick, touchdown search, impact and failure checks, on its
    own packed model with its payload), then scores the batch with the single
    environment's rules (:class:`~stepstone_gym.envs.task.StoneTask`,
    :func:`stepstone_gym.constraints.violations`) in NumPy and observes it in a second
    compiled call. Only the rare per-robot events run in Python: resets (each robot
    draws from its own generator, as a single environment does) and touchdowns.

    MuJoCo is not batched here: its backend steps two MuJoCo physics steps per tick
    and tests touchdown, contact forces and slip in Python after each one, so a batch
    would be a loop over N MuJoCo models, no faster than Gymnasium's ``SyncVectorEnv``
    (``vectorization_mode="sync"``) or ``AsyncVectorEnv`` (``"async"``, one process
    per core); ``mujoco.rollout`` cannot stop at a touchdown or a failure inside a
    rollout. ``physics="mujoco"`` raises ValueError.

    ## Action Space
    ``Box(-1, 1, (num_envs, 4), float32)``: row k is robot k's action, as the single
    environment's (torques / 150 N m, clipped to [-1, 1], reported in
    ``info["torque_saturated"]``). A wrong shape or a NaN/inf in a row that is stepped
    raises ValueError.

    ## Observation Space
    ``Box(low, high, (num_envs, size), float64)``, row k laid out as the single
    environment's (``env.layout``, :class:`~stepstone_gym.observation.ObservationLayout`;
    ``size`` = 67 by default, 24 or 25 with ``preview=0``), the stone preview included.

    ## Rewards
    ``(num_envs,)`` float64: the single environment's five terms and their sum.

    ## Starting State
    As the single environment's, each robot drawing payload, offset, stones and noise
    from its own generator. ``reset(seed=s)`` seeds robot k with ``s + k`` (a list
    gives one seed per robot, None leaves the generators as they are), as
    ``SyncVectorEnv`` does.

    ## Episode End
    ``terminated`` and ``truncated``, (num_envs,) bool, as the single environment's
    (terminated: the last stone landed on, ``info["success"]``, or a failure:
    ``"fall"``, ``"missed_stone"``, ``"slip"``, ``"liftoff"``, ``"scuff"``,
    ``"invalid_impact"``); the only truncation is at ``max_episode_steps`` ticks per
    robot, as Gymnasium's ``TimeLimit`` (``gymnasium.make_vec`` passes the registered
    20000).

    Autoreset (``metadata["autoreset_mode"]``, the ``autoreset_mode`` argument):

    * ``AutoresetMode.NEXT_STEP`` (default, as ``SyncVectorEnv``): the step after a
      robot's episode ended resets it, ignores its action and returns its reset
      observation, reward 0, ``terminated = truncated = False`` and its reset info.
    * ``AutoresetMode.SAME_STEP``: a robot whose episode ends is reset in the same
      step; the returned observation and info are the reset's, the final ones are in
      ``info["final_obs"]`` (object array, None for the others) and
      ``info["final_info"]`` (the step's info, masked to the ended robots).
    * ``AutoresetMode.DISABLED``: stepping an ended robot raises RuntimeError; restart
      robots with ``reset(options={"reset_mask": mask})``.

    ## Info
    The single environment's keys, each an (num_envs,) array (``window``:
    (num_envs, 2)) with its ``_key`` mask, nested dicts (``cost_breakdown``,
    ``barriers``) likewise, as Gymnasium's vector environments batch infos. An entry
    that the single environment reports as None is masked out (``_key`` False): its
    value is NaN (``landing_position``, ``landing_margin``, ``F_over_N``) or None
    (``termination``, an object array of names). The ``cost_breakdown`` entries are
    0.0/1.0 floats, as in the single environment.

    ## Arguments
    * ``num_envs``: number of robots, >= 1.
    * ``max_episode_steps`` (None): ticks per episode before truncation; None: no
      limit (the registered spec passes 20000 through ``make_vec``).
    * ``autoreset_mode`` (``AutoresetMode.NEXT_STEP``): see "Episode End".
    * Every keyword argument of the single environment, validated by the same
      :class:`~stepstone_gym.envs.config.EnvConfig`; ``physics`` must be ``"hybrid"``
      and ``render_mode`` None (render a single environment instead).

    ## Version History
    * v1: the single environment's v1 (goal terminal, stone preview, cost weight 0).
    * v0: initial version.
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 **kwargs: Any) -> None:
        config = EnvConfig(**kwargs)
        if config.physics != "hybrid":
            raise ValueError(
                f"RabbitStonesVectorEnv batches physics='hybrid' only, got "
                f"physics={config.physics!r}: pass physics='hybrid', or vectorize MuJoCo "
                "with gymnasium.make_vec(..., vectorization_mode='sync' or 'async')")
        if config.render_mode is not None:
            raise ValueError("RabbitStonesVectorEnv does not render: render_mode must be None "
                             "(render a single RabbitStonesEnv)")
        self.num_envs = n = check_int("num_envs", num_envs, minimum=1)
        self.max_episode_steps = (None if max_episode_steps is None else
                                  check_int("max_episode_steps", max_episode_steps, minimum=1))
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.config = config
        self.task = task = StoneTask(config)
        self.layout = task.layout
        self.single_observation_space = task.observation_space
        self.single_action_space = task.action_space
        self.observation_space = batch_space(task.observation_space, n)
        self.action_space = batch_space(task.action_space, n)
        self.control_dt = config.control_dt
        self._friction = config.friction
        hybrid = hybrid_config(config.friction, config.control_dt, config.min_step_time)
        self._hybrid = hybrid.packed
        self._ip = task.nominal.packed[0]

        # Per robot: the simulator state (HybridSimulator's fields), the packed model
        # with its payload, the episode and its stone table.
        self._q, self._qd = np.zeros((n, robot.NQ)), np.zeros((n, robot.NQ))
        self._stance = np.full(n, int(START_STANCE), np.int64)
        self._t, self._step_start, self._foot_x = np.zeros(n), np.zeros(n), np.zeros(n)
        self._fp = np.tile(task.nominal.packed[1], (n, 1))
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._payload_kg, self._payload_offset_m = np.zeros(n), np.zeros(n)
        self._true_mass = np.full(n, task.nominal.mass)
        self._stones: list[StoneSequence | None] = [None] * n
        self._step_index = np.zeros(n, np.int64)
        self._n_stones = np.ones(n, np.int64)
        self._profiles = np.zeros((n, _ROWS_CHUNK, _MIN_WIDTH))
        self._half_widths = np.ones((n, _ROWS_CHUNK))
        self._elapsed = np.zeros(n, np.int64)
        self._ended = np.zeros(n, bool)  # the episode ended (autoreset or reset pending)
        self._started = False
        # Observation buffers (the second compiled call's outputs).
        self._hip_height, self._tau, self._phase = np.zeros(n), np.zeros(n), np.zeros(n)
        self._swing, self._window = np.zeros((n, 2)), np.zeros((n, 6))
        self._barriers = np.zeros((n, 2))
        # Each robot's stone preview, constant during a step (StoneTask.preview).
        block = self.layout.preview_block
        self._preview = np.zeros((n, block.stop - block.start))

    @property
    def dt(self) -> float:
        """Simulated seconds per step (the control period), s."""
        return self.control_dt

    @property
    def payload_kg(self) -> np.ndarray:
        """Each robot's payload this episode, (num_envs,), kg."""
        return self._payload_kg.copy()

    @property
    def true_mass(self) -> np.ndarray:
        """Each robot's mass this episode (robot + payload), (num_envs,), kg."""
        return self._true_mass.copy()

    @property
    def stones(self) -> list[StoneSequence | None]:
        """Each robot's stone sequence this episode (unbounded ones grow)."""
        return list(self._stones)

    # ------------------------------------------------------------------ episodes
    def reset(
        self, *, seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start new episodes for all robots, or those of ``options["reset_mask"]``.

        Args:
            seed: None (keep each robot's generator; unseeded ones draw fresh
                entropy), an int ``s`` (robot k gets ``s + k``) or one seed (or None)
                per robot.
            options: ``{"reset_mask": (num_envs,) bool array}`` restarts only those
                robots (the info masks mark them); nothing else is read.

        Returns:
            The observations (num_envs, size) and the reset info.
        """
        n = self.num_envs
        seeds = ([None] * n if seed is None else
                 [seed + k for k in range(n)] if isinstance(seed, int) else list(seed))
        if len(seeds) != n:
            raise ValueError(f"need one seed per environment ({n}), got {len(seeds)}")
        mask = np.ones(n, bool)
        if options is not None and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"])
            if mask.shape != (n,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(f"options['reset_mask'] must be a ({n},) bool array with a "
                                 f"True entry, got {options['reset_mask']!r}")
        if not self._started and not mask.all():
            raise RuntimeError("the first reset() must reset every environment")
        for k in np.flatnonzero(mask):
            if seeds[k] is not None or self._rngs[k] is None:
                self._rngs[k], _ = seeding.np_random(seeds[k])
        self._restart(np.flatnonzero(mask))
        self._started = True
        self._observe(mask)
        return self._observation(), self._info(_Tick.blank(n), mask)

    def _restart(self, idx: np.ndarray) -> None:
        """New episodes for the robots ``idx``, drawn from their generators."""
        task = self.task
        rngs = [self._rngs[k] for k in idx]
        # Each robot's generator draws payload, offset and stones, then the noise.
        episodes = [task.draw_episode(rng) for rng in rngs]
        for k, episode in zip(idx.tolist(), episodes, strict=True):
            self._set_stones(k, episode.stones)
            self._grow(k, 0)
            self._preview[k] = task.preview(self._stones[k], 0)
        # HybridSimulator.reset pins the start again on the robot's own model: the
        # identity on these starts, pinned at x = 0 (a payload does not move the feet).
        self._q[idx], self._qd[idx] = task.noisy_starts(rngs)
        payload_kg = np.array([episode.payload_kg for episode in episodes])
        offset = np.array([episode.payload_offset_m for episode in episodes])
        self._payload_kg[idx], self._payload_offset_m[idx] = payload_kg, offset
        self._true_mass[idx] = task.nominal.mass + payload_kg
        self._fp[idx] = task.nominal.payload_floats(
            payload_kg, np.column_stack([offset, np.full(len(idx), robot.TORSO_COM_HEIGHT)]))
        self._stance[idx] = int(START_STANCE)
        self._t[idx] = self._step_start[idx] = self._foot_x[idx] = 0.0
        self._step_index[idx] = 0
        self._elapsed[idx] = 0
        self._ended[idx] = False

    def _grow(self, k: int, step_index: int) -> None:
        """Extend robot k's unbounded sequence while the preview of step ``step_index`` needs it."""
        stones = old = self._stones[k]
        while self.task.needs_more(stones, step_index):
            stones = self.task.extended(self._rngs[k], stones)
        if stones is not old:
            self._set_stones(k, stones, start=len(old))

    def _set_stones(self, k: int, stones: StoneSequence, start: int = 0) -> None:
        """Make ``stones`` robot k's sequence; its profiles from ``start`` on are new."""
        if stones is self._stones[k]:  # the same fixed sequence as last episode
            return
        packed = pack_profiles(stones.steps[start:])
        rows, cols = self._profiles.shape[1:]
        width = packed.shape[1]
        if len(stones) > rows or width > cols:
            more_rows = -(-max(len(stones) - rows, 0) // _ROWS_CHUNK) * _ROWS_CHUNK
            profiles = np.zeros((self.num_envs, rows + more_rows, max(cols, width)))
            profiles[:, :rows, :cols] = self._profiles
            half_widths = np.ones((self.num_envs, rows + more_rows))
            half_widths[:, :rows] = self._half_widths
            self._profiles, self._half_widths = profiles, half_widths
        self._profiles[k, start:len(stones)] = 0.0
        self._profiles[k, start:len(stones), :width] = packed
        self._half_widths[k, start:len(stones)] = stones.half_widths[start:]
        self._n_stones[k] = len(stones)
        self._stones[k] = stones

    # ------------------------------------------------------------------ stepping
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                  np.ndarray, dict[str, Any]]:
        """Apply torques ``actions * 150 N m`` for one control tick, every robot.

        Args:
            actions: (num_envs, 4), row k for robot k.

        Returns:
            observations (num_envs, size), rewards (num_envs,), terminated and
            truncated (num_envs,) bool, and the info (class docstring).

        Raises:
            ValueError: if the actions have the wrong shape or a stepped row is not
                finite.
            RuntimeError: before the first reset(), or (``AutoresetMode.DISABLED``)
                when an ended robot is stepped.
        """
        n = self.num_envs
        if not self._started:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (n, robot.NU):
            raise ValueError(f"actions must have shape ({n}, {robot.NU}) (one row of left hip, "
                             f"left knee, right hip, right knee torques / {robot.U_MAX:g} N m "
                             f"per environment), got shape {a.shape}")
        restart = self._ended.copy()
        if restart.any() and self.autoreset_mode == AutoresetMode.DISABLED:
            raise RuntimeError(f"environments {np.flatnonzero(restart).tolist()} have ended: "
                               "reset them with reset(options={'reset_mask': mask})")
        active = ~restart
        bad = active & ~np.isfinite(a).all(axis=1)
        if bad.any():
            raise ValueError(f"actions must be finite, got {a[bad].tolist()} for environments "
                             f"{np.flatnonzero(bad).tolist()}")
        if restart.any():  # NEXT_STEP: the step after an end resets, ignoring the action
            self._restart(np.flatnonzero(restart))
        tick = self._tick(a, active)
        if restart.any():
            tick = tick.blanked(restart)
        terminated = (tick.code != 0) | tick.success
        self._elapsed[active] += 1
        truncated = np.zeros(n, bool)
        if self.max_episode_steps is not None:
            truncated |= self._elapsed >= self.max_episode_steps
        ended = terminated | truncated
        self._observe()
        if self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            last = self._observation()
            final_obs = np.full(n, None, dtype=object)
            for k in np.flatnonzero(ended):
                final_obs[k] = last[k]
            final_info = self._info(tick, ended)
            self._restart(np.flatnonzero(ended))
            self._observe(ended)
            obs = self._observation()
            info = self._info(tick.blanked(ended), np.ones(n, bool))
            info.update(final_obs=final_obs, _final_obs=ended.copy(), final_info=final_info,
                        _final_info=ended.copy())
        else:
            obs = self._observation()
            info = self._info(tick, np.ones(n, bool))
            self._ended = ended
        return obs, sum(tick.rewards), terminated, truncated, info

    def _tick(self, a: np.ndarray, active: np.ndarray) -> _Tick:
        """Advance the active robots one tick and score it (the single env's step)."""
        n, task = self.num_envs, self.task
        saturated = active & ((a < -1.0) | (a > 1.0)).any(axis=1)
        act = np.clip(a, -1.0, 1.0)
        x_before = self._q[:, robot.ROOT_X].copy()
        code = np.zeros(n, np.int64)
        lam = np.zeros((n, 2))
        touchdown = np.zeros(n, bool)
        step_length, duration = np.full(n, np.nan), np.full(n, np.nan)
        step_batch(active, self._q, self._qd, act * robot.U_MAX, self._stance, self._t,
                   self._step_start, self._foot_x, self._hybrid, self._ip, self._fp, code,
                   lam, touchdown, step_length, duration)
        margin = np.full(n, np.nan)
        footstep = np.zeros(n, bool)
        landing_reward = np.zeros(n)
        success = np.zeros(n, bool)
        for k in np.flatnonzero(touchdown):
            idx = int(self._step_index[k])
            stones = self._stones[k]
            center = stones.steps[idx].value(float(duration[k]))
            margin[k], footstep[k], landing_reward[k] = task.landing(
                float(step_length[k]), center, stones.half_widths[idx])
            self._step_index[k] = idx + 1
            if footstep[k]:
                code[k] = _MISSED_STONE
            elif code[k] == 0:
                self._grow(k, idx + 1)
                success[k] = idx + 1 >= len(self._stones[k])
            self._preview[k] = task.preview(self._stones[k], idx + 1)
        F, N = lam[:, 0], lam[:, 1]
        breakdown = violations(N, F, self._true_mass, self._friction, saturated, footstep,
                               False)
        cost = breakdown.any.astype(np.float64)
        # (((x0^2 + x1^2) + x2^2) + x3^2): the single env's sum, term by term.
        action_sq = act[:, 0] * act[:, 0] + act[:, 1] * act[:, 1]
        action_sq += act[:, 2] * act[:, 2]
        action_sq += act[:, 3] * act[:, 3]
        rewards = task.rewards(self._q[:, robot.ROOT_X] - x_before, landing_reward, code != 0,
                               action_sq, cost)
        landing = np.where(touchdown, step_length, np.nan)
        return _Tick(touchdown=touchdown, landing=landing, margin=margin, F=F, N=N,
                     saturated=saturated, breakdown=np.array(breakdown), cost=cost, code=code,
                     success=success, rewards=np.array(rewards))

    # ------------------------------------------------------------------ outputs
    def _observe(self, rows: np.ndarray | None = None) -> None:
        """Refresh the observation buffers of ``rows`` (bool mask; None: all) from the state."""
        rows = np.ones(self.num_envs, bool) if rows is None else rows
        _observe_batch(rows, self._q, self._stance, self._t, self._step_start, self._ip, self._fp,
                       self._step_index, self._n_stones, self._profiles, self._half_widths,
                       self.task.phase_rows, self.task.theta_plus, self.task.inv_dtheta,
                       self._hip_height, self._tau, self._phase, self._swing, self._window,
                       self._barriers)

    def _observation(self) -> np.ndarray:
        out = np.empty((self.num_envs, self.layout.size))
        return self.layout.encode_batch(out, self._q, self._qd, self._hip_height,
                                        self._stance, self._tau, self._phase, self._swing,
                                        self._window, self._payload_kg, self._preview)

    def _info(self, tick: _Tick, present: np.ndarray) -> dict[str, Any]:
        """The batched info (class docstring) of ``tick`` for the robots of ``present``."""
        info: dict[str, Any] = {}
        # The keys present for every robot of ``present`` share one read-only mask.
        present = present.copy()
        present.flags.writeable = False

        def put(into: dict[str, Any], key: str, value: Any, mask: np.ndarray = present):
            into[key], into["_" + key] = value, mask

        put(info, "payload_kg", self._payload_kg.copy())
        put(info, "payload_offset_m", self._payload_offset_m.copy())
        put(info, "step_index", self._step_index.copy())
        put(info, "stone_index", np.minimum(self._step_index, self._n_stones - 1))
        put(info, "window", self._window[:, :2].copy())
        put(info, "touchdown", tick.touchdown)
        put(info, "landing_position", tick.landing, present & tick.touchdown)
        put(info, "landing_margin", tick.margin, present & tick.touchdown)
        put(info, "N", tick.N)
        put(info, "F", tick.F)
        loaded = tick.N > 0.0
        ratio = np.divide(tick.F, tick.N, out=np.full(self.num_envs, np.nan), where=loaded)
        put(info, "F_over_N", ratio, present & loaded)
        barriers: dict[str, Any] = {}
        put(barriers, "h1", self._barriers[:, 0].copy())
        put(barriers, "h2", self._barriers[:, 1].copy())
        put(info, "barriers", barriers)
        put(info, "torque_saturated", tick.saturated)
        put(info, "cost", tick.cost)
        breakdown: dict[str, Any] = {}
        for name, violated in zip(NAMES, tick.breakdown, strict=True):
            put(breakdown, name, violated.astype(np.float64))
        put(info, "cost_breakdown", breakdown)
        terminated = tick.code != 0
        put(info, "termination", _TERMINATION_NAMES[tick.code], present & terminated)
        put(info, "success", tick.success)
        for name, value in zip(("reward_forward", "reward_landing", "reward_alive",
                                "reward_torque", "reward_constraint"), tick.rewards,
                               strict=True):
            put(info, name, value)
        return info


@njit(cache=True)
def _observe_batch(rows, q, stance, t, step_start, ip, fp, step_index, n_stones, profiles,
                   half_widths, phase_rows, theta_plus, inv_dtheta, hip_height, tau, phase,
                   swing, window, barriers):
    """The single environment's ``_observe`` quantities for the robots of ``rows``, in place.

    Args:
        rows: which robots to observe, (n,) bool.
        q: qpos, (n, 7).
        stance: stance legs, (n,).
        t: times, (n,), s.
        step_start: step start times, (n,), s.
        ip: packed integers, shared.
        fp: packed floats, (n, len(fp)).
        step_index: touchdowns so far, (n,).
        n_stones: stones in each sequence, (n,).
        profiles: packed stone profiles, (n, rows, width).
        half_widths: their half widths, (n, rows), m.
        phase_rows: ``theta = phase_rows[stance] @ q``, (2, 7).
        theta_plus: the gait's theta at the step's start, rad.
        inv_dtheta: 1 / (theta_minus - theta_plus), 1/rad.
        hip_height: out, hip above the stance foot, (n,), m.
        tau: out, time into the step, (n,), s.
        phase: out, gait phase, (n,).
        swing: out, swing foot (l_f, h_f) from the stance foot, (n, 2), m.
        window: out, target window (l_min, l_max, rates, second derivatives), (n, 6).
        barriers: out, footstep barriers (h1, h2), (n, 2), m.
    """
    zero_qd = np.zeros(q.shape[1])
    for i in range(q.shape[0]):
        if not rows[i]:
            continue
        pos, _ = planar.sites(q[i], zero_qd, ip, fp[i])
        st = stance[i]
        sw = 1 - st
        hip_height[i] = q[i, robot.ROOT_Z] - pos[st, 1]
        tau_i = t[i] - step_start[i]
        tau[i] = tau_i
        theta = 0.0  # the dot product term by term, as the single env's (BLAS) one
        for k in range(q.shape[1]):
            theta += phase_rows[st, k] * q[i, k]
        phase[i] = (theta - theta_plus) * inv_dtheta
        l_f, h_f = pos[sw, 0] - pos[st, 0], pos[sw, 1] - pos[st, 1]
        swing[i, 0], swing[i, 1] = l_f, h_f
        idx = min(step_index[i], n_stones[i] - 1)
        w = window_kernel(profiles[i, idx], half_widths[i, idx], tau_i)
        l_min, l_max = w[0], w[1]
        window[i, 0], window[i, 1], window[i, 2] = l_min, l_max, w[2]
        window[i, 3], window[i, 4], window[i, 5] = w[3], w[4], w[5]
        barriers[i, 0], barriers[i, 1] = _footstep_barriers(l_f, h_f, l_min, l_max)
