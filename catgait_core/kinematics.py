"""Planar forward and inverse kinematics of one leg, vectorised over any leading shape.

Angle conventions (written down once, used everywhere; docs/conventions.md has a figure):
- Work in the leg's sagittal plane of the *body* frame: x forward, z up, origin at the hip.
- Thesis angles (Fig. 1, DH with a_j = L_j): theta1 is the absolute angle of the upper link measured
  from +x towards +z; theta2 and theta3 are relative angles of the next links. A leg hanging straight
  down has theta1 = -pi/2, theta2 = theta3 = 0. psi = theta1 + theta2 + theta3 is the absolute angle of
  the foot (metacarpal/metatarsal) link.
- URDF joint angles are q1 = theta1 + pi/2, q2 = theta2, q3 = theta3 (the URDF's links hang down at zero
  and its joints turn about -y, i.e. in the same sense as theta).
- Knee branch (Fig. 1): the front knee (elbow) lies behind the hip-ankle line (theta2 > 0), the hind knee
  in front of it (theta2 < 0).
"""

from __future__ import annotations

import numpy as np

from catgait_core.rover import ROVER, RoverModel

THETA1_OFFSET = np.pi / 2  # q1 = theta1 + THETA1_OFFSET


def knee_sign(leg: int) -> float:
    """+1 for front legs (knee behind the hip-ankle line), -1 for hind legs (knee in front)."""
    return 1.0 if leg < 2 else -1.0


def forward(
    leg: int, theta1: np.ndarray, theta2: np.ndarray, theta3: np.ndarray, model: RoverModel = ROVER
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Toe (x, z) in the hip frame and foot-link angle psi for the given thesis angles."""
    L1, L2, L3 = model.leg(leg).lengths
    a1 = np.asarray(theta1, dtype=np.float64)
    a2 = a1 + theta2
    psi = a2 + theta3
    x = L1 * np.cos(a1) + L2 * np.cos(a2) + L3 * np.cos(psi)
    z = L1 * np.sin(a1) + L2 * np.sin(a2) + L3 * np.sin(psi)
    return x, z, psi


def _ankle_and_knee_cosine(
    leg: int, x: np.ndarray, z: np.ndarray, psi: np.ndarray, model: RoverModel
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ankle position (hip frame) and cos(theta2) of the two-link solve for toe (x, z), foot angle psi."""
    L1, L2, L3 = model.leg(leg).lengths
    psi = np.asarray(psi, dtype=np.float64)
    ax = np.asarray(x, dtype=np.float64) - L3 * np.cos(psi)
    az = np.asarray(z, dtype=np.float64) - L3 * np.sin(psi)
    d2 = ax * ax + az * az
    return ax, az, (d2 - L1 * L1 - L2 * L2) / (2 * L1 * L2)


def reach_violation(leg: int, x: np.ndarray, z: np.ndarray, psi: np.ndarray, model: RoverModel = ROVER) -> np.ndarray:
    """The fourth output of `inverse` alone, |cos(theta2)| - 1 per sample (> 0: out of reach)."""
    c2 = _ankle_and_knee_cosine(leg, x, z, psi, model)[2]
    violation: np.ndarray = np.abs(c2) - 1.0
    return violation


def inverse(
    leg: int, x: np.ndarray, z: np.ndarray, psi: np.ndarray, model: RoverModel = ROVER
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Thesis angles (theta1, theta2, theta3) reaching toe (x, z) with foot angle psi.

    Never raises on an unreachable pose: the fourth output is the reach violation per sample,
    |cos(theta2)| - 1 (> 0 where the hip-ankle distance is out of the two-link range); the angles
    returned there are those of the nearest reachable pose (cosine clipped).
    """
    L1, L2, _ = model.leg(leg).lengths
    ax, az, c2 = _ankle_and_knee_cosine(leg, x, z, psi, model)
    psi = np.asarray(psi, dtype=np.float64)
    violation = np.abs(c2) - 1.0
    theta2 = knee_sign(leg) * np.arccos(np.clip(c2, -1.0, 1.0))
    theta1 = np.arctan2(az, ax) - np.arctan2(L2 * np.sin(theta2), L1 + L2 * np.cos(theta2))
    theta3 = psi - theta1 - theta2  # no wrapping: targets must stay continuous in time
    return theta1, theta2, theta3, violation


def to_joint_angles(theta1: np.ndarray, theta2: np.ndarray, theta3: np.ndarray) -> np.ndarray:
    """Stack thesis angles into URDF joint angles (..., 3)."""
    return np.stack([np.asarray(theta1) + THETA1_OFFSET, np.asarray(theta2), np.asarray(theta3)], axis=-1)
