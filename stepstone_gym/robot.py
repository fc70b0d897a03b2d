"""Named access to RABBIT's MJCF: indices, names and the stance-leg bookkeeping.

Every module reads RABBIT's coordinates through this file instead of raw indices.

Generalized coordinates (MuJoCo ``qpos`` = ``qvel`` layout, 7 entries):

======  ============  ======  =====================================================
index   name          unit    meaning
======  ============  ======  =====================================================
0       rootx         m       hip horizontal position
1       rootz         m       hip height
2       rooty         rad     torso pitch from vertical, positive leaning forward
3       left_hip      rad     left femur relative to the torso
4       left_knee     rad     left tibia relative to the left femur (flexion > 0)
5       right_hip     rad     right femur relative to the torso
6       right_knee    rad     right tibia relative to the right femur
======  ============  ======  =====================================================

Actuators (``ctrl``, N m) follow the joint order: left hip, left knee, right hip,
right knee. All hinges turn about +y: positive angles tilt upward links forward and
swing hanging links backward.

Stance-relative ("Westervelt") ordering of the actuated joints, used by the virtual
constraints: (stance hip, swing hip, stance knee, swing knee). The pinned Westervelt
coordinates ``q_W = (q1, ..., q5)`` are the negated angles in the order (stance hip,
swing hip, stance knee, swing knee, torso pitch), so that the phase variable
``theta = c q_W`` with ``c = (-1, 0, -1/2, 0, -1)`` equals the angle of the line from
the stance foot to the hip, from vertical, positive with the hip ahead of the foot:
``theta = pitch + hip_st + knee_st / 2`` (exact because femur and tibia have the same
length).
"""

from __future__ import annotations

from enum import IntEnum
from importlib import resources

import numpy as np

NQ = 7
NU = 4
ROOT_X, ROOT_Z, PITCH = 0, 1, 2

XML_PATH = str(resources.files("stepstone_gym") / "assets" / "rabbit.xml")

TORSO_BODY = "torso"
PAYLOAD_BODY = "payload"
FLOOR_GEOM = "floor"
TRACK_CAMERA = "track"
FEMUR_LENGTH = 0.4  # m
TIBIA_LENGTH = 0.4  # m
TORSO_LENGTH = 0.625  # m
TORSO_COM_HEIGHT = 0.24  # m above the hip
FOOT_RADIUS = 0.01  # m, the contact sphere of the MuJoCo backend
U_MAX = 150.0  # N m, peak actuator torque


class Leg(IntEnum):
    """A leg of RABBIT; also used as the stance-leg flag."""

    LEFT = 0
    RIGHT = 1

    @property
    def other(self) -> Leg:
        """The opposite leg."""
        return Leg(1 - self.value)

    @property
    def name_prefix(self) -> str:
        """Prefix of this leg's MJCF names (``"left"`` or ``"right"``)."""
        return "left" if self is Leg.LEFT else "right"


HIP_QPOS = (3, 5)  # indexed by Leg
KNEE_QPOS = (4, 6)
FOOT_SITE = ("left_foot", "right_foot")
FOOT_GEOM = ("left_foot", "right_foot")
TIBIA_BODY = ("left_tibia", "right_tibia")
LINK_GEOMS = ("torso", "left_femur", "left_tibia", "right_femur", "right_tibia")


def actuated_qpos(stance: Leg) -> np.ndarray:
    """Qpos indices of (stance hip, swing hip, stance knee, swing knee), shape (4,)."""
    sw = stance.other
    return np.array([HIP_QPOS[stance], HIP_QPOS[sw], KNEE_QPOS[stance], KNEE_QPOS[sw]])


def output_matrix(stance: Leg) -> np.ndarray:
    """H0: selects the stance-ordered actuated angles from qpos, shape (4, 7)."""
    H = np.zeros((NU, NQ))
    H[np.arange(NU), actuated_qpos(stance)] = 1.0
    return H


def phase_row(stance: Leg) -> np.ndarray:
    """C such that theta = c @ qpos (stance foot to hip angle, rad), shape (7,)."""
    c = np.zeros(NQ)
    c[PITCH] = 1.0
    c[HIP_QPOS[stance]] = 1.0
    c[KNEE_QPOS[stance]] = 0.5
    return c


_WESTERVELT_SIGN = -1.0


def to_westervelt(q: np.ndarray, stance: Leg) -> np.ndarray:
    """Pinned Westervelt coordinates (q1..q5) of a configuration.

    Args:
        q: qpos, shape (7,) (rad for angles; the root position is dropped).
        stance: the stance leg.

    Returns:
        q_W, shape (5,), rad: (stance hip, swing hip, stance knee, swing knee, torso)
        negated, so that theta = -q1 - q3/2 - q5.
    """
    idx = np.append(actuated_qpos(stance), PITCH)
    return _WESTERVELT_SIGN * np.asarray(q, dtype=float)[idx]


def from_westervelt(q_W: np.ndarray, stance: Leg, root: tuple[float, float] = (0.0, 0.0)):
    """Inverse of :func:`to_westervelt` with a given hip position.

    Args:
        q_W: Westervelt coordinates, shape (5,), rad.
        stance: the stance leg.
        root: hip (x, z) in m.

    Returns:
        qpos, shape (7,).
    """
    q = np.zeros(NQ)
    q[ROOT_X], q[ROOT_Z] = root
    idx = np.append(actuated_qpos(stance), PITCH)
    q[idx] = _WESTERVELT_SIGN * np.asarray(q_W, dtype=float)
    return q

