"""The two physics backends of ``RabbitStones-v1`` behind one small interface.

Both advance RABBIT by one control tick under a zero-order-hold torque and report
what happened in a reused :class:`TickReport`:

* :class:`MujocoBackend`: MuJoCo's soft-contact simulation of the world of
  :mod:`stepstone_gym.envs.world`, ``control_dt / 0.5 ms`` physics steps per tick.
* :class:`HybridBackend`: the paper's rigid hybrid model
  (:class:`~stepstone_gym.hybrid.HybridSimulator`), whose touchdown, contact force and
  failures this module only translates.

State conventions are those of :mod:`stepstone_gym.robot`: world-frame qpos/qvel (7,),
the stance leg, and ``tau``, the time since the current step started.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from stepstone_gym import robot
from stepstone_gym.envs.world import World, build_world
from stepstone_gym.hybrid import HybridConfig, HybridSimulator
from stepstone_gym.model import RabbitModel, apply_robot_options
from stepstone_gym.robot import Leg

_SITE = mujoco.mjtObj.mjOBJ_SITE

MIN_HIP_HEIGHT = 0.45
"""m: the robot has fallen when the hip is lower above the ground."""

MAX_PITCH = 1.2
"""rad: the robot has fallen when the torso pitches further from vertical."""

SLIP_SPEED = 0.1
"""m/s: MuJoCo backend, the stance foot slips when its contact point slides faster.

Normal walking on the shipped gait keeps it below 1 mm/s; a foot pushed beyond
the friction cone reaches this within a few ms."""

SETTLE_DEPTH = 1e-5
"""m: MuJoCo backend, the robot starts this much lower than the pinned state, about
the stance foot's static penetration (10 um), so that its contact carries the robot from the
first physics step (at exactly zero depth MuJoCo leaves the contact inactive for a
step and the first tick reads N = 0)."""

SLIP_GRACE = 0.01
"""s: no slip check this early in a step: the landing foot arrives at ~3.5 m/s and the
soft contact takes 1-2 ms to stop it (the rigid model stops it instantly)."""


@dataclass
class TickReport:
    """What one control tick did (one object per episode, overwritten every tick).

    Attributes:
        touchdown: the swing foot landed during the tick (the stance leg has flipped).
        landing: step length l_s at touchdown, swing foot x minus stance foot x, m.
        touchdown_tau: time into the step at touchdown, s.
        F: tangential (+x) force of the ground on the stance foot (MuJoCo: both feet
            while both touch the ground), N.
        N: normal force of the ground on the stance foot, N. MuJoCo: the mean over
            the tick's physics steps (near zero load the stiff contact chatters between
            touching and not from one 0.5 ms step to the next), on both feet while both
            touch the ground; hybrid: at the tick's start.
        failure: name of the failure that ends the episode, or None.
    """

    touchdown: bool = False
    landing: float = math.nan
    touchdown_tau: float = math.nan
    F: float = 0.0
    N: float = 0.0
    failure: str | None = None


class MujocoBackend:
    """MuJoCo soft-contact physics.

    Touchdown: the swing foot sphere touches the ground (its site at or below
    ``World.contact_height``: exact for a sphere on a plane) while moving down, at least
    ``min_step_time`` into the step; tested after every physics step. Failures:
    ``"fall"``, ``"slip"`` (:data:`SLIP_SPEED`, :data:`SLIP_GRACE`) and
    ``"link_contact"`` (any geom other than a foot touching the ground).

    The data is kept "after ``mj_step1``" between ticks: positions, velocities and
    contacts describe the current state (``mj_step`` would leave them describing the
    state before the last integration), and each physics step is ``mj_step2`` then
    ``mj_step1``.

    Args:
        friction: foot-ground Coulomb coefficient.
        control_dt: control period, s, a multiple of the 0.5 ms physics timestep.
        min_step_time: earliest touchdown in a step, s.
        width, height: largest image the renderer will ask for, pixels.
    """

    def __init__(
        self, friction: float, control_dt: float, min_step_time: float, width: int, height: int
    ) -> None:
        self.world: World = build_world(friction, width, height)
        self.model = self.world.model
        self.data = mujoco.MjData(self.model)
        h = self.model.opt.timestep
        self.n_substeps = int(round(control_dt / h))
        self.timestep = h
        self._min_step_substeps = int(math.ceil(min_step_time / h - 1e-9))
        self._slip_grace_substeps = int(math.ceil(SLIP_GRACE / h - 1e-9))
        # Views and buffers resolved once: every attribute access on MjData builds a view.
        self.q, self.qd = self.data.qpos, self.data.qvel
        self._ctrl = self.data.ctrl
        self._site_xpos = self.data.site_xpos
        self._sensordata = self.data.sensordata
        self._vel6 = np.zeros(6)
        self.report = TickReport()
        self.stance = Leg.LEFT
        self._substep = 0
        self._step_start = 0

    @property
    def tau(self) -> float:
        """Time since the current step started, s."""
        return (self._substep - self._step_start) * self.timestep

    @property
    def time(self) -> float:
        """Time since the episode started, s."""
        return self._substep * self.timestep

    def feet_xz(self) -> tuple[float, float, float, float]:
        """World (x_left, z_left, x_right, z_right) of the foot points, m."""
        left, right = self.world.foot_site
        xpos = self._site_xpos
        return xpos[left, 0], xpos[left, 2], xpos[right, 0], xpos[right, 2]

    def reset(
        self, q: np.ndarray, qd: np.ndarray, stance: Leg, payload_mass: float,
        payload_pos: np.ndarray,
    ) -> None:
        """Start from a state (already on the stance manifold) with a given payload."""
        m, d = self.model, self.data
        apply_robot_options(m, payload_mass, payload_pos, rotor_inertia=False)
        mujoco.mj_resetData(m, d)
        # Masses changed: recompute the constants derived from them (subtree masses and
        # the inverse weights that scale the contact regularization).
        mujoco.mj_setConst(m, d)
        d.qpos[:] = q
        d.qpos[robot.ROOT_Z] -= SETTLE_DEPTH
        d.qvel[:] = qd
        mujoco.mj_forward(m, d)
        self.stance = Leg(stance)
        self._substep = 0
        self._step_start = 0
        self.report = TickReport()

    def set_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Put the robot in a state mid-episode (the step's clock and stance kept).

        Args:
            q: qpos, (7,), world frame (root x, z in m; angles in rad).
            qd: qvel, (7,), m/s and rad/s.
        """
        self.q[:] = q
        self.qd[:] = qd
        mujoco.mj_forward(self.model, self.data)

    def tick(self, u: np.ndarray) -> TickReport:
        """Advance one control period with torques u (4,), N m, in actuator order."""
        m, d, rep, w = self.model, self.data, self.report, self.world
        xpos = self._site_xpos
        rep.touchdown = False
        rep.landing = rep.touchdown_tau = math.nan
        rep.failure = None
        rep.F = rep.N = 0.0
        self._ctrl[:] = u
        for _ in range(self.n_substeps):
            mujoco.mj_step2(m, d)
            # Constraint forces exist only between step2 and the next step1.
            self._add_contact_forces()
            mujoco.mj_step1(m, d)
            self._substep += 1
            sw_site = w.foot_site[1 - self.stance]
            if (
                not rep.touchdown
                and self._substep - self._step_start >= self._min_step_substeps
                and xpos[sw_site, 2] <= w.contact_height
            ):
                mujoco.mj_objectVelocity(m, d, _SITE, sw_site, self._vel6, 0)
                if self._vel6[5] < 0.0:
                    rep.touchdown = True
                    rep.landing = float(xpos[sw_site, 0] - xpos[w.foot_site[self.stance], 0])
                    rep.touchdown_tau = self.tau
                    self.stance = self.stance.other
                    self._step_start = self._substep
        rep.F /= self.n_substeps
        rep.N /= self.n_substeps
        if rep.failure is None:
            rep.failure = self._check_failure()
        return rep

    def _add_contact_forces(self) -> None:
        """Add the ground's force to the report; flag link contacts.

        The stance foot's force, or in double support (both feet touching) the total
        on both feet (:mod:`stepstone_gym.constraints`).
        """
        sensors, adr, rep = self._sensordata, self.world.foot_sensor, self.report
        a = adr[self.stance]
        rep.F += sensors[a + 1]
        rep.N += sensors[a + 3]
        b = adr[1 - self.stance]
        if sensors[b] > 0:
            rep.F += sensors[b + 1]
            rep.N += sensors[b + 3]
        # Only the floor collides with anything: contacts the feet do not account for
        # are a link's.
        if self.data.ncon > sensors[adr[0]] + sensors[adr[1]]:
            rep.failure = "link_contact"

    def _check_failure(self) -> str | None:
        q = self.q
        if q[robot.ROOT_Z] < MIN_HIP_HEIGHT or abs(q[robot.PITCH]) > MAX_PITCH:
            return "fall"
        st_site = self.world.foot_site[self.stance]
        if (
            self._substep - self._step_start >= self._slip_grace_substeps
            and self._site_xpos[st_site, 2] <= self.world.contact_height
        ):
            v = self._vel6
            mujoco.mj_objectVelocity(self.model, self.data, _SITE, st_site, v, 0)
            # Velocity of the sphere's contact point: the site (its centre) plus the
            # rolling term omega_y x (0, 0, -radius).
            if abs(v[3] - self.world.foot_radius * v[1]) > SLIP_SPEED:
                return "slip"
        return None


def hybrid_config(friction: float, control_dt: float, min_step_time: float) -> HybridConfig:
    """The hybrid simulator's settings for the environment's arguments.

    One RK4 step per control tick; the falls of :data:`MIN_HIP_HEIGHT` and
    :data:`MAX_PITCH`, as on MuJoCo.
    """
    return HybridConfig(
        dt=control_dt, substeps=1, friction_coefficient=friction,
        min_hip_height=MIN_HIP_HEIGHT, max_pitch=MAX_PITCH, min_step_time=min_step_time,
    )


class HybridBackend:
    """The paper's rigid hybrid model.

    The simulated model carries the payload, set in place at every reset. Failures
    are :class:`~stepstone_gym.hybrid.Failure` values (``"fall"``, ``"slip"``,
    ``"liftoff"``, ``"scuff"``, ``"invalid_impact"``).

    Args:
        friction: Coulomb coefficient of the slip check.
        control_dt: control period, s (one RK4 step per tick).
        min_step_time: earliest touchdown in a step, s.
    """

    def __init__(self, friction: float, control_dt: float, min_step_time: float) -> None:
        self.config = hybrid_config(friction, control_dt, min_step_time)
        self.report = TickReport()
        self.sim: HybridSimulator | None = None

    @property
    def q(self) -> np.ndarray:
        """qpos, (7,)."""
        return self.sim.q

    @property
    def qd(self) -> np.ndarray:
        """qvel, (7,)."""
        return self.sim.qd

    @property
    def stance(self) -> Leg:
        """The stance leg."""
        return self.sim.stance

    @property
    def tau(self) -> float:
        """Time since the current step started, s."""
        return self.sim.tau

    @property
    def time(self) -> float:
        """Time since the episode started, s."""
        return self.sim.t

    def feet_xz(self) -> tuple[float, float, float, float]:
        """World (x_left, z_left, x_right, z_right) of the foot points, m."""
        return tuple(self.sim.model.foot_positions(self.sim.q).ravel().tolist())

    def reset(
        self, q: np.ndarray, qd: np.ndarray, stance: Leg, payload_mass: float,
        payload_pos: np.ndarray,
    ) -> None:
        """Start from a state with a given payload (the stance foot at x = 0)."""
        if self.sim is None:
            self.sim = HybridSimulator(RabbitModel(payload_mass, payload_pos), self.config)
        else:
            # Rebuilding a RabbitModel parses the MJCF (1.7 ms): set the payload in place.
            self.sim.model.set_payload(payload_mass, payload_pos)
        self.sim.reset(q, qd, stance, foot_x=0.0)
        self.report = TickReport()

    def set_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Put the robot in a state mid-episode (the step's clock and stance kept).

        The rigid model's stance foot is pinned: the state is projected onto the stance
        manifold with the foot where it is (:meth:`~stepstone_gym.model.RabbitModel.pin`).

        Args:
            q: qpos, (7,), world frame (root x, z in m; angles in rad).
            qd: qvel, (7,), m/s and rad/s.
        """
        sim = self.sim
        sim.q, sim.qd = sim.model.pin(q, qd, sim.stance, (sim.foot_x, 0.0))

    def tick(self, u: np.ndarray) -> TickReport:
        """Advance one control period with torques u (4,), N m, in actuator order."""
        res = self.sim.step(u)
        rep = self.report
        rep.F, rep.N = float(res.contact[0]), float(res.contact[1])
        event = res.touchdown
        rep.touchdown = event is not None
        rep.landing = event.step_length if event is not None else math.nan
        rep.touchdown_tau = event.duration if event is not None else math.nan
        rep.failure = None if res.failure is None else res.failure.value
        return rep
