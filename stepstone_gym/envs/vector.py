"""``RabbitStones-v1`` batched: N robots on the rigid hybrid physics, one compiled call a tick.

``gymnasium.make_vec("stepstone_gym/RabbitStones-v1", num_envs=N,
vectorization_mode="vector_entry_point", physics="hybrid")`` builds
:class:`RabbitStonesVectorEnv`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numba
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import njit, prange

from stepstone_gym import planar, robot
from stepstone_gym.constraints import NAMES, violations
from stepstone_gym.envs.backends import hybrid_config
from stepstone_gym.envs.config import EnvConfig
from stepstone_gym.envs.task import START_STANCE, StoneTask, landing_terms, reward_terms
from stepstone_gym.footstep import footstep_barriers
from stepstone_gym.hybrid import FAILURES, NO_FAILURE, tick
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

# The single environment's rules, compiled from the same source for the robots' kernel:
# the footstep barriers of its info (numba's hypot is the C library's: within an ulp of
# CPython's math.hypot), the violations, the landing check and the reward terms (the same
# IEEE operations in the same order: the same bits).
_footstep_barriers = njit(cache=True)(footstep_barriers)
_violations = njit(cache=True)(violations)
_landing_terms = njit(cache=True)(landing_terms)
_reward_terms = njit(cache=True)(reward_terms)

#: The names of the five reward terms, in the order of StoneTask.rewards.
REWARD_NAMES = ("reward_forward", "reward_landing", "reward_alive", "reward_torque",
                "reward_constraint")
# Rows of a tick's float block (_Tick.values), written by _advance_robot.
_LANDING, _MARGIN, _N, _F, _F_OVER_N, _COST = range(6)
_N_VIOLATIONS, _N_REWARDS = len(NAMES), len(REWARD_NAMES)
_BREAKDOWN_START = _COST + 1  # the rows of constraints.NAMES, 0.0 / 1.0
_REWARDS_START = _BREAKDOWN_START + _N_VIOLATIONS
_REWARD = _REWARDS_START + _N_REWARDS  # their sum
_N_VALUES = _REWARD + 1
_BREAKDOWN = slice(_BREAKDOWN_START, _REWARDS_START)
_REWARDS = slice(_REWARDS_START, _REWARD)
#: A robot's column of the float block at a reset: no touchdown, force, violation or
#: reward (NaN: the entries the single environment reports as None).
_BLANK_VALUES = np.zeros(_N_VALUES)
_BLANK_VALUES[[_LANDING, _MARGIN, _F_OVER_N]] = np.nan
# Rows of a tick's bool block (_Tick.flags).
_TOUCHDOWN, _SATURATED, _SUCCESS = range(3)


class _Tick(NamedTuple):
    """What one batched tick did, per robot: the info's tick entries.

    Attributes:
        code: index into :data:`TERMINATIONS`, (n,) int.
        values: float entries, (_N_VALUES, n): landing position and margin (m, NaN
            without a touchdown), N, F (N), F/N (NaN unless N > 0), cost, the cost
            breakdown (0.0 / 1.0, rows of ``constraints.NAMES``), the five reward terms
            and the reward.
        flags: bool entries, (3, n): touchdown, torque saturated, success.
    """

    code: np.ndarray
    values: np.ndarray
    flags: np.ndarray

    @classmethod
    def empty(cls, n: int) -> _Tick:
        """Uninitialised blocks for a tick of n robots (the kernel fills every column)."""
        return cls(np.empty(n, np.int64), np.empty((_N_VALUES, n)), np.empty((3, n), bool))

    @classmethod
    def blank(cls, n: int) -> _Tick:
        """The tick entries of a reset: no touchdown, force, violation or reward."""
        return cls(np.zeros(n, np.int64), np.repeat(_BLANK_VALUES[:, None], n, axis=1),
                   np.zeros((3, n), bool))

    def blanked(self, mask: np.ndarray) -> _Tick:
        """A copy of this tick with the robots of ``mask`` (n,) showing a reset's entries."""
        return _Tick(np.where(mask, 0, self.code),
                     np.where(mask, _BLANK_VALUES[:, None], self.values),
                     self.flags & ~mask)


class RabbitStonesVectorEnv(VectorEnv):
    """``num_envs`` independent RABBITs on moving stepping stones, stepped by one compiled call.

    ## Description
    The batched form of :class:`~stepstone_gym.envs.rabbit_stones.RabbitStonesEnv`
    with ``physics="hybrid"`` (the paper's rigid hybrid model): robot ``k`` follows,
    bit for bit, the trajectory of a single environment reset with the same seed and
    stepped with the same actions (observations, rewards, flags and info; the footstep
    barriers to an ulp), including the time limit and the autoreset of Gymnasium's
    ``SyncVectorEnv``. Each :meth:`step` advances, scores and observes every robot in
    one numba call: per robot the single environment's compiled tick
    (:func:`stepstone_gym.hybrid.tick`: touchdown search, impact and failure checks,
    on its own packed model with its payload), then its rules compiled from the same
    source (the landing check and reward terms of
    :mod:`~stepstone_gym.envs.task`, :func:`stepstone_gym.constraints.violations`,
    the footstep barriers). Only the rare per-robot events run in Python: resets
    (each robot draws from its own generator, as a single environment does) and the
    episode bookkeeping of touchdowns.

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
    * ``threads`` (1): the numba threads that step the robots (``numba.prange``), 1 to
      ``numba.config.NUMBA_NUM_THREADS``; 1 steps them on the calling thread. The
      robots are independent: the results are the same bits for any number. More
      threads pay only on cores nothing else uses: each step waits for its slowest
      thread, and a thread that shares its core with a busy process waits for a time
      slice (milliseconds) every step.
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
                 threads: int = 1, **kwargs: Any) -> None:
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
        self.threads = check_int("threads", threads, minimum=1,
                                 maximum=numba.config.NUMBA_NUM_THREADS)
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
        # An array: numba's parallel loops take no tuples among their arguments.
        self._reward_weights = np.array(task.reward_weights)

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
        # The preview of an episode's first step, for the last sequence asked for: a
        # fixed or drawless sequence (the same object every episode) is previewed once.
        self._first_preview: tuple[StoneSequence | None, np.ndarray] = (None, self._preview[0])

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
            stones = self._stones[k]
            if stones is not self._first_preview[0]:
                self._first_preview = (stones, task.preview(stones, 0))
            self._preview[k] = self._first_preview[1]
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
        # Observes every robot after its tick (the restarted ones: their reset).
        tick = self._tick(a, active)
        terminated = (tick.code != 0) | tick.flags[_SUCCESS]
        self._elapsed += active
        truncated = np.zeros(n, bool)
        if self.max_episode_steps is not None:
            truncated |= self._elapsed >= self.max_episode_steps
        ended = terminated | truncated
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
        return obs, tick.values[_REWARD], terminated, truncated, info

    def _tick(self, a: np.ndarray, active: np.ndarray) -> _Tick:
        """Advance the active robots one tick, score and observe all (the single env's step).

        One compiled call steps, scores and observes every robot on what it knows (its
        stone table); the touchdowns, rare, then run the single environment's episode
        bookkeeping here (the step count, an unbounded sequence's growth, the goal and
        the next preview) and observe those robots again.
        """
        task, out = self.task, _Tick.empty(self.num_envs)
        threads = numba.get_num_threads()
        if threads != self.threads:  # the caller's setting, restored below
            numba.set_num_threads(self.threads)
        try:
            _advance_robots(active, a, self._qd, self._foot_x, self._hybrid, self._true_mass,
                            self._friction, task.weights["landing_reward_weight"],
                            self._reward_weights, _BLANK_VALUES, out.code, out.values,
                            out.flags, *self._observe_args())
        finally:
            if threads != self.threads:
                numba.set_num_threads(threads)
        touchdown = out.flags[_TOUCHDOWN]
        if touchdown.any():
            for k in np.flatnonzero(touchdown):
                idx = int(self._step_index[k]) + 1
                self._step_index[k] = idx
                if out.code[k] == 0:
                    self._grow(k, idx)
                    out.flags[_SUCCESS, k] = idx >= len(self._stones[k])
                self._preview[k] = task.preview(self._stones[k], idx)
            self._observe(touchdown)
        return out

    # ------------------------------------------------------------------ outputs
    def _observe(self, rows: np.ndarray | None = None) -> None:
        """Refresh the observation buffers of ``rows`` (bool mask; None: all) from the state."""
        rows = np.ones(self.num_envs, bool) if rows is None else rows
        _observe_batch(rows, *self._observe_args())

    def _observe_args(self) -> tuple[Any, ...]:
        """The arguments of :func:`_observe_robot` after the robot's index."""
        task = self.task
        return (self._q, self._stance, self._t, self._step_start, self._ip, self._fp,
                self._step_index, self._n_stones, self._profiles, self._half_widths,
                task.phase_rows, task.theta_plus, task.inv_dtheta, self._hip_height,
                self._tau, self._phase, self._swing, self._window, self._barriers)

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

        values, flags = tick.values, tick.flags
        touched = present & flags[_TOUCHDOWN]
        put(info, "payload_kg", self._payload_kg.copy())
        put(info, "payload_offset_m", self._payload_offset_m.copy())
        put(info, "step_index", self._step_index.copy())
        put(info, "stone_index", np.minimum(self._step_index, self._n_stones - 1))
        put(info, "window", self._window[:, :2].copy())
        put(info, "touchdown", flags[_TOUCHDOWN])
        put(info, "landing_position", values[_LANDING], touched)
        put(info, "landing_margin", values[_MARGIN], touched)
        put(info, "N", values[_N])
        put(info, "F", values[_F])
        put(info, "F_over_N", values[_F_OVER_N], present & (values[_N] > 0.0))
        barriers: dict[str, Any] = {}
        put(barriers, "h1", self._barriers[:, 0].copy())
        put(barriers, "h2", self._barriers[:, 1].copy())
        put(info, "barriers", barriers)
        put(info, "torque_saturated", flags[_SATURATED])
        put(info, "cost", values[_COST])
        breakdown: dict[str, Any] = {}
        for name, violated in zip(NAMES, values[_BREAKDOWN], strict=True):
            put(breakdown, name, violated)
        put(info, "cost_breakdown", breakdown)
        put(info, "termination", _TERMINATION_NAMES[tick.code], present & (tick.code != 0))
        put(info, "success", flags[_SUCCESS])
        for name, value in zip(REWARD_NAMES, values[_REWARDS], strict=True):
            put(info, name, value)
        return info


# One compiled kernel: a robot's tick and score stay in one frame, the batch's arrays one by one.
@njit(cache=True)
def _advance_robot(i, active, a, q, qd, stance, t, step_start, foot_x, hybrid, ip, fp,
                   true_mass, friction, step_index, profiles, half_widths, landing_weight,
                   reward_weights, blank, code, values, flags):
    """Robot ``i``'s tick and its score: the single environment's step, in place.

    Args:
        i: the robot.
        active: which robots tick, (n,) bool; an inactive robot gets the ``blank``
            entries and keeps its state.
        a: actions, (n, 4), in units of the torque limit (clipped here to [-1, 1]).
        q: qpos, (n, 7), updated.
        qd: qvel, (n, 7), updated.
        stance: stance legs, (n,) int, updated.
        t: times, (n,), s, updated.
        step_start: step start times, (n,), s, updated.
        foot_x: stance foot x, (n,), m, updated.
        hybrid: :attr:`~stepstone_gym.hybrid.HybridConfig.packed`, (8,).
        ip: packed integers, shared (one robot structure).
        fp: packed floats, one row per robot (its payload), (n, len(fp)).
        true_mass: robot plus payload, (n,), kg.
        friction: the friction coefficient of the violations.
        step_index: touchdowns so far, (n,) (read: the stone landed on).
        profiles: packed stone profiles, (n, rows, width).
        half_widths: their half widths, (n, rows), m.
        landing_weight: ``landing_reward_weight``.
        reward_weights: :attr:`~stepstone_gym.envs.task.StoneTask.reward_weights`, (4,).
        blank: the float column of a reset, (_N_VALUES,).
        code: out, index into TERMINATIONS, (n,) int.
        values: out, the tick's float entries (:class:`_Tick`), (_N_VALUES, n).
        flags: out, touchdown, saturated and success (False: set by the caller), (3, n).
    """
    flags[_SUCCESS, i] = False
    if not active[i]:
        code[i] = 0
        values[:, i] = blank
        flags[_TOUCHDOWN, i] = flags[_SATURATED, i] = False
        return
    u = np.empty(robot.NU)
    saturated = False
    action_sq = 0.0  # (((x0^2 + x1^2) + x2^2) + x3^2): the single env's sum, term by term
    for j in range(robot.NU):
        x = a[i, j]
        saturated = saturated or x < -1.0 or x > 1.0
        x = min(1.0, max(-1.0, x))
        u[j] = x * robot.U_MAX
        action_sq += x * x
    x_before = q[i, robot.ROOT_X]
    start = step_start[i]
    (c, lam, q_i, qd_i, t_i, start_i, stance_i, foot_x_i, touched, _, _, _, _,
     length) = tick(q[i], qd[i], u, stance[i], t[i], start, foot_x[i], hybrid, ip, fp[i])
    q[i], qd[i] = q_i, qd_i
    t[i], step_start[i], stance[i], foot_x[i] = t_i, start_i, stance_i, foot_x_i
    touchdown = touched and c == NO_FAILURE
    landing = margin = np.nan
    missed = False
    landing_reward = 0.0
    if touchdown:  # on the stone of this step, at the step's duration
        idx = step_index[i]
        center = window_kernel(profiles[i, idx], half_widths[i, idx], t_i - start)[6]
        landing = length
        margin, missed, landing_reward = _landing_terms(length, center, half_widths[i, idx],
                                                        landing_weight)
        if missed:
            c = _MISSED_STONE
    F, N = lam[0], lam[1]
    violated = _violations(N, F, true_mass[i], friction, saturated, missed, False)
    cost = 0.0
    for k in range(_N_VIOLATIONS):
        values[_BREAKDOWN_START + k, i] = 1.0 if violated[k] else 0.0
        if violated[k]:
            cost = 1.0
    rewards = _reward_terms(reward_weights, q_i[robot.ROOT_X] - x_before, landing_reward,
                            c != NO_FAILURE, action_sq, cost)
    total = 0.0  # sum(rewards), as the single env's
    for k in range(_N_REWARDS):
        values[_REWARDS_START + k, i] = rewards[k]
        total += rewards[k]
    code[i] = c
    values[_LANDING, i], values[_MARGIN, i] = landing, margin
    values[_N, i], values[_F, i] = N, F
    values[_F_OVER_N, i] = F / N if N > 0.0 else np.nan
    values[_COST, i], values[_REWARD, i] = cost, total
    flags[_TOUCHDOWN, i], flags[_SATURATED, i] = touchdown, saturated


# One compiled kernel: numba takes no record of arrays, so the batch's arrays come one by one.
@njit(cache=True, parallel=True)
def _advance_robots(active, a, qd, foot_x, hybrid, true_mass, friction, landing_weight,
                    reward_weights, blank, code, values, flags, q, stance, t, step_start, ip,
                    fp, step_index, n_stones, profiles, half_widths, phase_rows, theta_plus,
                    inv_dtheta, hip_height, tau, phase, swing, window, barriers):
    """:func:`_advance_robot`, then :func:`_observe_robot`, for every robot, in place.

    Over numba's threads (as many as ``numba.get_num_threads()`` of the caller): the
    robots share no state (each writes its own rows and columns; the tick allocates
    its own workspace), so the bits do not depend on the threads. The arguments are
    those of the two functions, each once; from ``q`` on, those of
    :func:`_observe_robot` (``RabbitStonesVectorEnv._observe_args``).
    """
    for i in prange(q.shape[0]):
        _advance_robot(i, active, a, q, qd, stance, t, step_start, foot_x, hybrid, ip, fp,
                       true_mass, friction, step_index, profiles, half_widths,
                       landing_weight, reward_weights, blank, code, values, flags)
        _observe_robot(i, q, stance, t, step_start, ip, fp, step_index, n_stones, profiles,
                       half_widths, phase_rows, theta_plus, inv_dtheta, hip_height, tau, phase,
                       swing, window, barriers)


# One compiled kernel: numba takes no record of arrays, so the batch's arrays come one by one.
@njit(cache=True)
def _observe_batch(rows, q, stance, t, step_start, ip, fp, step_index, n_stones, profiles,
                   half_widths, phase_rows, theta_plus, inv_dtheta, hip_height, tau, phase,
                   swing, window, barriers):
    """:func:`_observe_robot` for the robots of ``rows`` ((n,) bool), in place."""
    for i in range(q.shape[0]):
        if rows[i]:
            _observe_robot(i, q, stance, t, step_start, ip, fp, step_index, n_stones, profiles,
                           half_widths, phase_rows, theta_plus, inv_dtheta, hip_height, tau,
                           phase, swing, window, barriers)


# One compiled kernel: numba takes no record of arrays, so the batch's arrays come one by one.
@njit(cache=True)
def _observe_robot(i, q, stance, t, step_start, ip, fp, step_index, n_stones, profiles,
                   half_widths, phase_rows, theta_plus, inv_dtheta, hip_height, tau, phase,
                   swing, window, barriers):
    """The single environment's ``_observe`` quantities of robot ``i``, in place.

    Args:
        i: the robot.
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
    pos, _ = planar.sites(q[i], np.zeros(q.shape[1]), ip, fp[i])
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
