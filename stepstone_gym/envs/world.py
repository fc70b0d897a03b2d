"""The MuJoCo world of ``RabbitStones-v1``: the one robot MJCF on flat ground with stones.

The world is built with :class:`mujoco.MjSpec` from ``assets/rabbit.xml`` (the robot is
loaded, never copied) and changed in three ways:

* **Ground.** The robot file's flat floor is kept. The paper's stepping stones are
  landing windows ``[l_min(tau), l_max(tau)]`` on level ground, and the hybrid backend
  (:mod:`stepstone_gym.hybrid`) has no gaps to fall into, so both backends share flat
  ground and a missed stone is a rule (the landing check), not a hole.
* **Stones.** :data:`N_STONE_MARKERS` mocap bodies with one thin box each, visual only
  (``contype = conaffinity = 0``: the physics never touches them). They are placed by
  :func:`place_stone` at render time: the target stone slides with its profile during
  the step and stays where it was once stepped on; the oldest marker is reused.
* **Foot force sensors.** One MuJoCo contact sensor per foot (floor on foot, net force
  in the world frame, and the number of contacts): the environment reads the stance
  force and counts contacts from ``sensordata`` instead of walking the contact list.
* **Foot contact.** See the constants below. The feet get ``priority = 1`` so that their
  parameters, not a mix with the floor's defaults, define the foot-ground contact:
  MuJoCo averages ``solref`` of the two geoms otherwise, and the floor's default
  0.02 s time constant made the landing foot skid about 1.5 cm and sink 3.5 mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from stepstone_gym import robot

PHYSICS_TIMESTEP = 0.0005
"""s: 0.5 ms, two MuJoCo steps per 1 ms control tick (the robot file's own value)."""

FOOT_SOLREF = (2 * PHYSICS_TIMESTEP, 2.0)
"""(time constant s, damping ratio) of the foot contact.

The time constant is twice the timestep, the stiffest MuJoCo integrates stably. The
damping ratio is 2 because the gait's swing foot lands at about 3.5 m/s forward and
1 m/s down: at damping ratio 1 the discrete-time contact threw the foot back up at
0.2 m/s, at 2 it stays down with no rebound (measured on the gait's impact).
"""

FOOT_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)
"""Impedance (dmin, dmax, width m, midpoint, power). dmin = 0.9 lets the loaded foot
settle about 10 um deep; with dmin = 0.95 it hovered below 1 um deep and dropped out
of contact for whole 0.5 ms steps near the end of a stance (N read 0 while the rigid
model said 200 N). Stiffer from 1 mm deep (dmax 0.95)."""

FOOT_CONDIM = 3
"""Normal force plus planar friction (no torsional or rolling friction: point feet)."""


def contact_time_constant(solref: tuple[float, float] = FOOT_SOLREF,
                          solimp: tuple[float, ...] = FOOT_SOLIMP) -> float:
    """The foot contact's slowest time constant, s: how long a penetration takes to settle.

    MuJoCo's contact drives its penetration r by ``r'' = -b r' - k r`` with
    ``b = 2 / (d_max T)`` and ``k = d / (d_max^2 T^2 zeta^2)`` (``T``, ``zeta`` =
    ``solref``; ``d`` the impedance, ``d_min`` at the surface). Overdamped (zeta = 2),
    the slow root sets how long the impact's penetration (0.1-0.4 mm on the shipped
    gaits) takes to recover, while the foot's contact force differs from the rigid
    model's: about 7.9 ms as shipped.
    """
    T, zeta = solref
    d_min, d_max = solimp[0], solimp[1]
    b = 2.0 / (d_max * T)
    k = d_min / (d_max**2 * T**2 * zeta**2)
    disc = b * b - 4.0 * k
    slow = 0.5 * (b - np.sqrt(disc)) if disc >= 0.0 else 0.5 * b
    return float(1.0 / slow)


TOUCHDOWN_TRANSIENT_S = 4.0 * contact_time_constant()
"""s: the touchdown transient, the time after a touchdown in which the soft contact has
not settled (four slow time constants: e^-4, under 2 % of the impact's penetration
left; about 32 ms). The falsification reports count the violations inside it apart."""


CONE = mujoco.mjtCone.mjCONE_ELLIPTIC
"""Elliptic friction cones: the friction force is bounded by exactly mu N (a pyramidal
cone approximates it). Noslip iterations were tried and changed nothing measurable
(in stance the foot's contact point moves below 1 mm/s), so they are off."""

N_STONE_MARKERS = 4
"""Stones drawn at once: the start stone or the last three reached, and the target."""

CAMERA = "stones_track"
"""Camera tracking the robot's centre of mass from the side, 2.8 m away, looking 15
degrees down so that the stones on the ground are seen from above."""
_CAMERA_POS = (0.4, -2.8, 0.45)  # m, from the robot's centre of mass at the initial pose
_CAMERA_TILT = np.radians(15.0)

_REDUCE_NETFORCE = 3  # contact sensor reduction: one net force in the world frame

STONE_SIZE_Y = 0.15  # m, half depth of a stone box across the walking plane
STONE_HALF_HEIGHT = 0.004  # m
STONE_HIDDEN_Z = -1.0  # m, where unused markers wait, under the floor
TARGET_RGBA = (0.95, 0.55, 0.1, 1.0)
REACHED_RGBA = (0.55, 0.6, 0.65, 1.0)


@dataclass(frozen=True)
class World:
    """A compiled world and the ids the environment resolves once.

    Attributes:
        model: the compiled MuJoCo model.
        foot_site: site id of the left and right foot point, indexed by Leg.
        foot_sensor: ``sensordata`` address of each foot's contact sensor, indexed by
            Leg: [adr] = number of foot-ground contacts, [adr + 1 : adr + 4] = the
            ground's net force on the foot, world (x, y, z), N.
        foot_radius: radius of the foot spheres, m.
        contact_height: foot-site height at which the foot sphere touches the ground, m.
        stone_mocap: mocap index of each stone marker.
        stone_geom: geom id of each stone marker.
        stone_z: height of a visible marker's centre (its top just above the floor), m.
        camera: id of the tracking camera :data:`CAMERA`.
    """

    model: mujoco.MjModel
    foot_site: tuple[int, int]
    foot_sensor: tuple[int, int]
    foot_radius: float
    contact_height: float
    stone_mocap: tuple[int, ...]
    stone_geom: tuple[int, ...]
    stone_z: float
    camera: int


def build_world(friction: float = 0.8, width: int = 640, height: int = 480) -> World:
    """Compile the world: robot, ground, stone markers, foot contact parameters.

    Args:
        friction: Coulomb coefficient of the foot-ground contact.
        width: widest offscreen image the model must support, pixels.
        height: tallest offscreen image the model must support, pixels.
    """
    spec = mujoco.MjSpec.from_file(robot.XML_PATH)
    spec.option.timestep = PHYSICS_TIMESTEP
    spec.option.cone = CONE
    for name in robot.FOOT_GEOM:
        geom = spec.geom(name)
        geom.solref = FOOT_SOLREF
        geom.solimp = FOOT_SOLIMP
        geom.condim = FOOT_CONDIM
        geom.friction = (friction, geom.friction[1], geom.friction[2])
        geom.priority = 1
    data_fields = (1 << int(mujoco.mjtConDataField.mjCONDATA_FOUND)) | (
        1 << int(mujoco.mjtConDataField.mjCONDATA_FORCE)
    )
    for name in robot.FOOT_GEOM:
        # geom1 = floor, geom2 = foot: the force is the floor's on the foot; "netforce"
        # sums the foot's contacts in the world frame.
        spec.add_sensor(
            name=f"{name}_contact", type=mujoco.mjtSensor.mjSENS_CONTACT,
            objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=robot.FLOOR_GEOM,
            reftype=mujoco.mjtObj.mjOBJ_GEOM, refname=name,
            intprm=(data_fields, _REDUCE_NETFORCE, 1),
        )
    floor = spec.geom(robot.FLOOR_GEOM)
    floor_top = float(floor.pos[2])
    stone_z = floor_top + STONE_HALF_HEIGHT + 1e-4  # a hair above the floor: no z-fighting
    for k in range(N_STONE_MARKERS):
        body = spec.worldbody.add_body(name=f"stone{k}", mocap=True, pos=(0.0, 0.0, STONE_HIDDEN_Z))
        body.add_geom(
            name=f"stone{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
            size=(0.025, STONE_SIZE_Y, STONE_HALF_HEIGHT), contype=0, conaffinity=0,
            rgba=REACHED_RGBA,
        )
    spec.body(robot.TORSO_BODY).add_camera(
        name=CAMERA, mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM, pos=_CAMERA_POS,
        xyaxes=(1.0, 0.0, 0.0, 0.0, np.sin(_CAMERA_TILT), np.cos(_CAMERA_TILT)),
    )
    spec.visual.global_.offwidth = max(int(width), spec.visual.global_.offwidth)
    spec.visual.global_.offheight = max(int(height), spec.visual.global_.offheight)
    model = spec.compile()

    def geom_id(name: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)

    foot_site = tuple(
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n) for n in robot.FOOT_SITE
    )
    stone_geom = tuple(geom_id(f"stone{k}") for k in range(N_STONE_MARKERS))
    stone_mocap = tuple(int(model.body_mocapid[model.geom_bodyid[g]]) for g in stone_geom)
    foot_radius = float(model.geom_size[geom_id(robot.FOOT_GEOM[0]), 0])
    foot_sensor = tuple(
        int(model.sensor_adr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, f"{n}_contact")])
        for n in robot.FOOT_GEOM
    )
    return World(
        model=model, foot_site=foot_site, foot_sensor=foot_sensor, foot_radius=foot_radius,
        contact_height=floor_top + foot_radius, stone_mocap=stone_mocap, stone_geom=stone_geom,
        stone_z=stone_z,
        camera=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA),
    )


def place_stone(
    world: World, data: mujoco.MjData, slot: int, x: float | None, half_width: float = 0.025,
    target: bool = False,
) -> None:
    """Show stone marker ``slot`` centred at world x, or hide it (``x=None``).

    Args:
        world: the world the data belongs to.
        data: the MjData to write the mocap position into.
        slot: marker index, 0 <= slot < N_STONE_MARKERS.
        x: world x of the stone's centre, m; None hides the marker.
        half_width: half the stone's length along x, m.
        target: colour it as the stone to land on next.
    """
    pos = data.mocap_pos[world.stone_mocap[slot]]
    if x is None:
        pos[:] = (0.0, 0.0, STONE_HIDDEN_Z)
        return
    pos[:] = (x, 0.0, world.stone_z)
    geom = world.stone_geom[slot]
    world.model.geom_size[geom, 0] = half_width
    world.model.geom_rgba[geom] = TARGET_RGBA if target else REACHED_RGBA
    # The renderer culls by bounding radius; keep it in step with the resized box.
    world.model.geom_rbound[geom] = float(np.linalg.norm(world.model.geom_size[geom]))
