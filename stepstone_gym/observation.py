"""The observation vector of ``stepstone_gym/RabbitStones-v1``, defined once, read by name.

The environment writes, and controllers and safety filters read, observations through
:class:`ObservationLayout`, so no consumer indexes the vector by hand. Everything is
relative to the stance foot: there is no absolute x position.

=======  ======================  =======  =============================================
index    name                    unit     meaning
=======  ======================  =======  =============================================
0-3      joint angles            rad      left hip, left knee, right hip, right knee
4-7      joint velocities        rad/s    same order
8        pitch                   rad      torso pitch from vertical, + leaning forward
9        pitch_rate              rad/s
10       hip_height              m        hip height above the stance foot
11-12    hip_velocity            m/s      hip horizontal and vertical velocity
13       stance                  -        stance leg flag: 0 left, 1 right
14       tau                     s        time since the current step started
15       phase                   -        gait phase s: 0 at theta_plus, 1 at theta_minus
16-17    swing_foot              m        swing foot (l_f, h_f) relative to the stance foot
18-19    window                  m        target landing window (l_min, l_max)
20-21    window_rate             m/s      (dl_min/dtau, dl_max/dtau)
22-23    window_accel            m/s^2    (d2l_min/dtau2, d2l_max/dtau2)
(24)     payload                 kg       only with ``observe_payload=True``
=======  ======================  =======  =============================================

With ``preview = K > 0`` the preview follows (from ``b`` = 24, or 25 with the payload):
the target stone (stone 0) and the next K stones (stones 1..K), in that order.

===================  ==================  ======  ======================================
offset               name                unit    meaning
===================  ==================  ======  ======================================
b + 0 .. b + 9       stone0.profile      SI      the target stone's packed profile row
                                                 (:func:`~stepstone_gym.stones.
                                                 pack_profiles`: kind code 0-3, then
                                                 the kind's numbers, zero padded)
b + 10               stone0.half_width   m       its window half width
then per stone j = 1..K, 16 entries:
+0                   stone{j}.valid      -       1 if stone j exists, 0 past the last
                                                 stone (then every entry of j is 0)
+1 .. +10            stone{j}.profile    SI      its packed profile row
+11                  stone{j}.half_width m       its window half width
+12 .. +13           stone{j}.window     m       (l_min, l_max) at tau = the gait's
                                                 nominal step duration
+14 .. +15           stone{j}.window_rate m/s    their tau derivatives at that tau
===================  ==================  ======  ======================================

So ``24 (+1) + 11 + 16 K`` entries (67 for the default K = 2); K = 0 gives the 24 (25)
entries above exactly, and the observation of a smaller preview is a prefix of that of
a larger one. A profile row has :data:`PROFILE_WIDTH` = 10 entries: a ramp of at most
3 knots (any other kind fits); :meth:`DecodedObservation.preview_stones` rebuilds the
stones from it (:func:`~stepstone_gym.stones.unpack_profile`, the same bits).

Bounds: the stance flag and the valid flags lie in [0, 1], the kind codes in [0, 3],
tau and the half widths in [0, inf), the payload in the environment's payload range;
every other entry is unbounded (the robot has no joint limits, and a falling robot
leaves any nominal range), but always finite.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stepstone_gym import robot
from stepstone_gym.options import DEFAULT_PREVIEW
from stepstone_gym.robot import Leg
from stepstone_gym.stones import (
    FAMILIES,
    StoneSequence,
    StoneWindow,
    pack_profiles,
    packed_width,
    unpack_profile,
    window_kernel,
)
from stepstone_gym.validation import check_int

# The four actuated joints, in observation order (left hip, left knee, right hip,
# right knee); their qpos entries are contiguous, which lets the environment copy them
# as one slice.
JOINT_QPOS = (
    robot.HIP_QPOS[Leg.LEFT], robot.KNEE_QPOS[Leg.LEFT],
    robot.HIP_QPOS[Leg.RIGHT], robot.KNEE_QPOS[Leg.RIGHT],
)
JOINT_SLICE = slice(JOINT_QPOS[0], JOINT_QPOS[-1] + 1)
assert tuple(range(robot.NQ)[JOINT_SLICE]) == JOINT_QPOS, "actuated qpos must be contiguous"

_FIELDS: tuple[tuple[str, int], ...] = (
    ("joint_angles", 4),
    ("joint_velocities", 4),
    ("pitch", 1),
    ("pitch_rate", 1),
    ("hip_height", 1),
    ("hip_velocity", 2),
    ("stance", 1),
    ("tau", 1),
    ("phase", 1),
    ("swing_foot", 2),
    ("window", 2),
    ("window_rate", 2),
    ("window_accel", 2),
)
_BASE_SIZE = sum(width for _, width in _FIELDS)

#: Knots of the longest ramp a previewed profile row holds.
PREVIEW_RAMP_KNOTS = 3
#: Entries of a previewed profile row (:func:`~stepstone_gym.stones.packed_width`).
PROFILE_WIDTH = packed_width(PREVIEW_RAMP_KNOTS)
#: Entries of the target stone's preview and of each next stone's.
CURRENT_STONE_SIZE = PROFILE_WIDTH + 1
NEXT_STONE_SIZE = 1 + PROFILE_WIDTH + 1 + 2 + 2


@dataclass(frozen=True)
class DecodedObservation:
    """One observation, by name (SI units, everything relative to the stance foot).

    Attributes:
        q: qpos-shaped configuration, (7,): root x = 0, root z = hip height above the
            stance foot (m), then pitch and the joint angles (rad), so that it can be
            fed to :class:`~stepstone_gym.model.RabbitModel` and the HZD controller.
        qd: qvel-shaped velocity, (7,): hip (x, z) velocity (m/s), pitch rate and joint
            rates (rad/s).
        stance: the stance leg.
        tau: time since the step started, s.
        phase: gait phase s (not clipped).
        p_sw: swing foot (l_f, h_f) relative to the stance foot, (2,), m.
        window: the target landing window relative to the stance foot, with its tau
            derivatives; ``center`` is the window's midpoint.
        payload: payload mass in kg, or None when it is hidden.
        stone_rows: packed profile rows of the target stone and the next K stones,
            (K + 1, PROFILE_WIDTH) (zero rows past the last stone); (0, PROFILE_WIDTH)
            without a preview.
        stone_half_widths: their half widths, (K + 1,), m (0 past the last stone).
        next_valid: which of the next K stones exist, (K,) bool.
        next_windows: the next stones' (l_min, l_max, l_min_dot, l_max_dot) at the
            gait's nominal step duration, (K, 4), m and m/s.
    """

    q: np.ndarray
    qd: np.ndarray
    stance: Leg
    tau: float
    phase: float
    p_sw: np.ndarray
    window: StoneWindow
    payload: float | None
    stone_rows: np.ndarray
    stone_half_widths: np.ndarray
    next_valid: np.ndarray
    next_windows: np.ndarray

    @property
    def preview(self) -> int:
        """K, the number of next stones the observation previews."""
        return len(self.next_valid)

    def preview_stones(self) -> StoneSequence:
        """The target stone and the next stones that exist, rebuilt from the preview.

        Their profiles evaluate to the same bits as the environment's.

        Raises:
            ValueError: if the observation has no preview (``preview=0``).
        """
        if not len(self.stone_rows):
            raise ValueError("the observation has no stone preview (preview=0): make the "
                             "environment with preview >= 1")
        # The target, then the next stones up to the first absent one (flags 1...1 0...0).
        n = 1 + int(np.argmin(np.r_[self.next_valid, False]))
        return StoneSequence(steps=tuple(unpack_profile(row) for row in self.stone_rows[:n]),
                             half_widths=tuple(self.stone_half_widths[:n].tolist()))


class ObservationLayout:
    """Named slices of the observation vector, its bounds and its decoder.

    Each field ``joint_angles``, ``joint_velocities``, ``pitch``, ``pitch_rate``,
    ``hip_height``, ``hip_velocity``, ``stance``, ``tau``, ``phase``, ``swing_foot``,
    ``window``, ``window_rate`` and ``window_accel`` is an attribute of the same name:
    the slice of that field (the module docstring gives their units).

    Args:
        observe_payload: append the payload mass (kg) after the base entries.
        payload_range: (low, high) payload bounds in kg, used for that entry's bounds.
        preview: K, the next stones previewed (>= 0; 0: no preview block).

    Attributes:
        payload: slice of the payload entry, or None when it is hidden.
        preview_block: slice of the whole preview (empty for K = 0).
        stone_profile: per stone 0..K, the slice of its profile row.
        stone_half_width: per stone 0..K, the slice of its half width.
        next_valid, next_window, next_window_rate: per next stone 1..K, the slices of
            its flag, window and window rates (index j - 1 for stone j).
        size: length of the vector (``24 (+1) + 11 + 16 K``; 24 or 25 for K = 0).
        names: one name per entry, e.g. ``"joint_angles[0]"``, ``"stone1.valid"``.
    """

    def __init__(
        self, observe_payload: bool = False, payload_range: tuple[float, float] = (0.0, 15.0),
        preview: int = DEFAULT_PREVIEW,
    ) -> None:
        self.preview = check_int("preview", preview, minimum=0)
        start = 0
        names: list[str] = []

        def add(name: str, width: int) -> slice:
            nonlocal start
            names.extend([name] if width == 1 else [f"{name}[{i}]" for i in range(width)])
            start += width
            return slice(start - width, start)

        fields = list(_FIELDS) + ([("payload", 1)] if observe_payload else [])
        for name, width in fields:
            setattr(self, name, add(name, width))
        if not observe_payload:
            self.payload: slice | None = None
        self.observe_payload = bool(observe_payload)
        base = start
        profile, half_width = [], []
        valid, window, window_rate = [], [], []
        for j in range(self.preview + 1 if self.preview else 0):
            if j:
                valid.append(add(f"stone{j}.valid", 1))
            profile.append(add(f"stone{j}.profile", PROFILE_WIDTH))
            half_width.append(add(f"stone{j}.half_width", 1))
            if j:
                window.append(add(f"stone{j}.window", 2))
                window_rate.append(add(f"stone{j}.window_rate", 2))
        self.preview_block = slice(base, start)
        self.stone_profile, self.stone_half_width = tuple(profile), tuple(half_width)
        self.next_valid, self.next_window = tuple(valid), tuple(window)
        self.next_window_rate = tuple(window_rate)
        self.size = start
        self.names = tuple(names)
        self.low = np.full(self.size, -np.inf)
        self.high = np.full(self.size, np.inf)
        self.low[self.stance], self.high[self.stance] = 0.0, 1.0
        self.low[self.tau] = 0.0
        if self.payload is not None:
            self.low[self.payload], self.high[self.payload] = payload_range
        for s in self.next_valid:
            self.low[s], self.high[s] = 0.0, 1.0
        for s in self.stone_profile:  # the kind code (an absent stone's zero row: 0)
            self.low[s.start], self.high[s.start] = 0.0, float(len(FAMILIES) - 1)
        for s in self.stone_half_width:
            self.low[s] = 0.0
        # decode() gathers q and qd with one fancy index each: obs[src] -> q[dst].
        idx = np.arange(self.size)
        self._q_dst = np.array([*JOINT_QPOS, robot.PITCH, robot.ROOT_Z])
        self._q_src = np.r_[idx[self.joint_angles], idx[self.pitch], idx[self.hip_height]]
        self._qd_dst = np.array([*JOINT_QPOS, robot.PITCH, robot.ROOT_X, robot.ROOT_Z])
        self._qd_src = np.r_[idx[self.joint_velocities], idx[self.pitch_rate],
                             idx[self.hip_velocity]]
        assert self.window.stop == self.window_rate.start == self.window_accel.start - 2
        self._window6 = slice(self.window.start, self.window_accel.stop)
        # The preview's groups as index arrays (empty for K = 0).
        self._rows = np.array([idx[s] for s in profile], dtype=np.int64).reshape(-1, PROFILE_WIDTH)
        self._half_widths = np.array([s.start for s in half_width], dtype=np.int64)
        self._valid = np.array([s.start for s in valid], dtype=np.int64)
        self._next4 = np.array([np.r_[idx[w], idx[r]] for w, r in zip(window, window_rate,
                                                                        strict=True)],
                               dtype=np.int64).reshape(-1, 4)

    def preview_entries(self, stones: StoneSequence, index: int, tau_next: float) -> np.ndarray:
        """The preview block of a step on stone ``index`` (constant during the step).

        Args:
            stones: the episode's stones.
            index: the target stone's index, ``0 <= index < len(stones)``.
            tau_next: the tau at which the next stones' windows are evaluated (the
                gait's nominal step duration), s.

        Returns:
            The entries of :attr:`preview_block`, (size of the block,).

        Raises:
            ValueError: if a previewed profile packs to more than :data:`PROFILE_WIDTH`
                numbers (a ramp of more than :data:`PREVIEW_RAMP_KNOTS` knots).
        """
        # Written through the layout's own slices into a whole observation (once a step).
        out = np.zeros(self.size)
        if not self.preview:
            return out[self.preview_block]
        shown = range(index, min(index + self.preview + 1, len(stones)))
        try:
            rows = pack_profiles(tuple(stones.steps[i] for i in shown), PROFILE_WIDTH)
        except ValueError:
            raise ValueError(
                f"preview={self.preview} shows profiles of at most {PROFILE_WIDTH} packed "
                f"numbers (ramps of at most {PREVIEW_RAMP_KNOTS} knots); stones "
                f"{list(shown)} hold a longer one: use preview=0 or shorter ramps") from None
        for j, (i, row) in enumerate(zip(shown, rows, strict=True)):
            half_width = stones.half_widths[i]
            out[self.stone_profile[j]] = row
            out[self.stone_half_width[j].start] = half_width
            if j:
                w = window_kernel(row, half_width, tau_next)
                out[self.next_valid[j - 1].start] = 1.0
                out[self.next_window[j - 1]] = w[0], w[1]
                out[self.next_window_rate[j - 1]] = w[2], w[3]
        return out[self.preview_block].copy()

    def encode(
        self, out: np.ndarray, q: Sequence[float], qd: Sequence[float], hip_height: float,
        stance: int, tau: float, phase: float, l_f: float, h_f: float,
        window: Sequence[float], payload: float | None = None,
        preview: np.ndarray | None = None,
    ) -> np.ndarray:
        """Write one observation into ``out`` (the environment's hot path: no allocation).

        Args:
            out: the buffer, shape (size,), float64.
            q: world-frame qpos, (7,) (lists are fastest); its root position is unused.
            qd: qvel, (7,).
            hip_height: hip height above the stance foot, m.
            stance: stance leg flag (0 left, 1 right).
            tau: time since the step started, s.
            phase: gait phase s.
            l_f: swing foot x relative to the stance foot, m.
            h_f: swing foot height relative to the stance foot, m.
            window: (l_min, l_max, l_min_dot, l_max_dot, l_min_ddot, l_max_ddot), SI.
            payload: payload mass, kg (written only when the layout observes it).
            preview: the step's :meth:`preview_entries` (written only with a preview).

        Returns:
            ``out``.
        """
        a, b, c, d = JOINT_QPOS
        # In the order of _FIELDS (decode() reads the same slices back).
        out[:_BASE_SIZE] = (
            q[a], q[b], q[c], q[d], qd[a], qd[b], qd[c], qd[d],
            q[robot.PITCH], qd[robot.PITCH], hip_height, qd[robot.ROOT_X], qd[robot.ROOT_Z],
            stance, tau, phase, l_f, h_f, *window,
        )
        if self.payload is not None:
            out[self.payload.start] = payload
        if self.preview:
            out[self.preview_block] = preview
        return out

    def encode_batch(
        self, out: np.ndarray, q: np.ndarray, qd: np.ndarray, hip_height: np.ndarray,
        stance: np.ndarray, tau: np.ndarray, phase: np.ndarray, swing: np.ndarray,
        window: np.ndarray, payload: np.ndarray | None = None,
        preview: np.ndarray | None = None,
    ) -> np.ndarray:
        """:meth:`encode` for a batch of n robots: row k is ``encode`` of robot k.

        Args:
            out: the buffer, (n, size), float64.
            q: world-frame qpos, (n, 7); the root position is unused.
            qd: qvel, (n, 7).
            hip_height: hip height above the stance foot, (n,), m.
            stance: stance leg flags, (n,).
            tau: time since the step started, (n,), s.
            phase: gait phase s, (n,).
            swing: swing foot (l_f, h_f) relative to the stance foot, (n, 2), m.
            window: (l_min, l_max, l_min_dot, l_max_dot, l_min_ddot, l_max_ddot), (n, 6).
            payload: payload masses, (n,), kg (written only when the layout observes it).
            preview: each robot's :meth:`preview_entries`, (n, block size) (written
                only with a preview).

        Returns:
            ``out``.
        """
        out[:, self.joint_angles] = q[:, JOINT_SLICE]
        out[:, self.joint_velocities] = qd[:, JOINT_SLICE]
        out[:, self.pitch.start] = q[:, robot.PITCH]
        out[:, self.pitch_rate.start] = qd[:, robot.PITCH]
        out[:, self.hip_height.start] = hip_height
        out[:, self.hip_velocity] = qd[:, (robot.ROOT_X, robot.ROOT_Z)]
        out[:, self.stance.start] = stance
        out[:, self.tau.start] = tau
        out[:, self.phase.start] = phase
        out[:, self.swing_foot] = swing
        out[:, self._window6] = window
        if self.payload is not None:
            out[:, self.payload.start] = payload
        if self.preview:
            out[:, self.preview_block] = preview
        return out

    def decode(self, obs: np.ndarray) -> DecodedObservation:
        """Read an observation by name.

        Args:
            obs: one observation, shape (size,).

        Raises:
            ValueError: if the shape does not match the layout.
        """
        obs = np.asarray(obs, dtype=float)
        if obs.shape != (self.size,):
            raise ValueError(f"observation must have shape ({self.size},) (observe_payload="
                             f"{self.observe_payload}, preview={self.preview}), got {obs.shape}")
        q = np.zeros(robot.NQ)
        qd = np.zeros(robot.NQ)
        q[self._q_dst] = obs[self._q_src]
        qd[self._qd_dst] = obs[self._qd_src]
        l_min, l_max, l_min_dot, l_max_dot, l_min_ddot, l_max_ddot = obs[self._window6].tolist()
        window = StoneWindow(
            l_min=l_min, l_max=l_max, l_min_dot=l_min_dot, l_max_dot=l_max_dot,
            l_min_ddot=l_min_ddot, l_max_ddot=l_max_ddot, center=0.5 * (l_min + l_max),
        )
        return DecodedObservation(
            q=q, qd=qd, stance=Leg(int(round(obs[self.stance.start]))),
            tau=float(obs[self.tau.start]), phase=float(obs[self.phase.start]),
            p_sw=obs[self.swing_foot].copy(), window=window,
            payload=None if self.payload is None else float(obs[self.payload.start]),
            stone_rows=obs[self._rows], stone_half_widths=obs[self._half_widths],
            next_valid=obs[self._valid] == 1.0, next_windows=obs[self._next4],
        )
