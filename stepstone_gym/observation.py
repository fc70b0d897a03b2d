"""The observation vector of ``stepstone_gym/RabbitStones-v0``, defined once, read by name.

The environment writes, and controllers and safety filters read, observations through
:class:`ObservationLayout`, so no consumer indexes the vector by hand. Everything is
relative to the stance foot: there is no absolute x position.

=====  ======================  =======  ===============================================
index  name                    unit     meaning
=====  ======================  =======  ===============================================
0-3    joint angles            rad      left hip, left knee, right hip, right knee
4-7    joint velocities        rad/s    same order
8      pitch                   rad      torso pitch from vertical, + leaning forward
9      pitch_rate              rad/s
10     hip_height              m        hip height above the stance foot
11-12  hip_velocity            m/s      hip horizontal and vertical velocity
13     stance                  -        stance leg flag: 0 left, 1 right
14     tau                     s        time since the current step started
15     phase                   -        gait phase s: 0 at theta_plus, 1 at theta_minus
16-17  swing_foot              m        swing foot (l_f, h_f) relative to the stance foot
18-19  window                  m        target landing window (l_min, l_max)
20-21  window_rate             m/s      (dl_min/dtau, dl_max/dtau)
22-23  window_accel            m/s^2    (d2l_min/dtau2, d2l_max/dtau2)
24     payload                 kg       only with ``observe_payload=True``
=====  ======================  =======  ===============================================

Bounds: the stance flag lies in [0, 1], tau in [0, inf) and the payload in the
environment's payload range; every other entry is unbounded (the robot has no joint
limits, and a falling robot leaves any nominal range), but always finite.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stepstone_gym import robot
from stepstone_gym.robot import Leg
from stepstone_gym.stones import StoneWindow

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
    """

    q: np.ndarray
    qd: np.ndarray
    stance: Leg
    tau: float
    phase: float
    p_sw: np.ndarray
    window: StoneWindow
    payload: float | None


class ObservationLayout:
    """Named slices of the observation vector, its bounds and its decoder.

    Args:
        observe_payload: append the payload mass (kg) as the last entry.
        payload_range: (low, high) payload bounds in kg, used for that entry's bounds.

    Attributes:
        joint_angles: slice of the field (the module docstring gives its unit).
        joint_velocities: slice of the field (the module docstring gives its unit).
        pitch: slice of the field (the module docstring gives its unit).
        pitch_rate: slice of the field (the module docstring gives its unit).
        hip_height: slice of the field (the module docstring gives its unit).
        hip_velocity: slice of the field (the module docstring gives its unit).
        stance: slice of the field (the module docstring gives its unit).
        tau: slice of the field (the module docstring gives its unit).
        phase: slice of the field (the module docstring gives its unit).
        swing_foot: slice of the field (the module docstring gives its unit).
        window: slice of the field (the module docstring gives its unit).
        window_rate: slice of the field (the module docstring gives its unit).
        window_accel: slice of the field (the module docstring gives its unit).
        payload: slice of the payload entry, or None when it is hidden.
        size: length of the vector (24, or 25 with the payload).
        names: one name per entry, e.g. ``"joint_angles[0]"``.
    """

    def __init__(
        self, observe_payload: bool = False, payload_range: tuple[float, float] = (0.0, 15.0)
    ) -> None:
        start = 0
        names: list[str] = []
        fields = list(_FIELDS) + ([("payload", 1)] if observe_payload else [])
        for name, width in fields:
            setattr(self, name, slice(start, start + width))
            names.extend([name] if width == 1 else [f"{name}[{i}]" for i in range(width)])
            start += width
        if not observe_payload:
            self.payload: slice | None = None
        self.observe_payload = bool(observe_payload)
        self.size = start
        self.names = tuple(names)
        self.low = np.full(self.size, -np.inf)
        self.high = np.full(self.size, np.inf)
        self.low[self.stance], self.high[self.stance] = 0.0, 1.0
        self.low[self.tau] = 0.0
        if self.payload is not None:
            self.low[self.payload], self.high[self.payload] = payload_range
        # decode() gathers q and qd with one fancy index each: obs[src] -> q[dst].
        idx = np.arange(self.size)
        self._q_dst = np.array([*JOINT_QPOS, robot.PITCH, robot.ROOT_Z])
        self._q_src = np.r_[idx[self.joint_angles], idx[self.pitch], idx[self.hip_height]]
        self._qd_dst = np.array([*JOINT_QPOS, robot.PITCH, robot.ROOT_X, robot.ROOT_Z])
        self._qd_src = np.r_[idx[self.joint_velocities], idx[self.pitch_rate],
                             idx[self.hip_velocity]]
        assert self.window.stop == self.window_rate.start == self.window_accel.start - 2
        self._window6 = slice(self.window.start, self.window_accel.stop)

    def encode(
        self, out: np.ndarray, q: Sequence[float], qd: Sequence[float], hip_height: float,
        stance: int, tau: float, phase: float, l_f: float, h_f: float,
        window: Sequence[float], payload: float | None = None,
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
        return out

    def encode_batch(
        self, out: np.ndarray, q: np.ndarray, qd: np.ndarray, hip_height: np.ndarray,
        stance: np.ndarray, tau: np.ndarray, phase: np.ndarray, swing: np.ndarray,
        window: np.ndarray, payload: np.ndarray | None = None,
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
            raise ValueError(f"observation must have shape ({self.size},), got {obs.shape}")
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
        )
