"""The reference gait: a hand-set lateral-sequence walk that walks steadily (smoke test, demo, seed).

All legs: duty factor 0.8, touchdown order FL 0, HR 1/4, FR 1/2, HL 3/4 (lateral sequence), stride
0.3 m at 0.3 m/s (cycle 1 s). Each toe lands 0.12 m in front of its hip and lifts off 0.12 m behind it,
0.24 m below the hip, with the foot link vertical throughout stance and 3 cm of swing clearance. No
body pitch, no hip rise, no foot rotation, no initial lateral velocity.
"""

from __future__ import annotations

import numpy as np

from catgait_core import kinematics
from catgait_core.genome import GaitParams, encode

REFERENCE_SPEED = 0.3  # m/s
REFERENCE_STRIDE = 0.3  # m
REFERENCE_DUTY = 0.8
TOE_FORE = 0.12  # m in front of the hip at touchdown
TOE_DEPTH = 0.24  # m below the hip
FOOT_ANGLE = -np.pi / 2  # foot link vertical


def reference_params() -> GaitParams:
    theta = np.empty((4, 3))
    for k in range(4):
        th1, th2, th3, viol = kinematics.inverse(k, np.array(TOE_FORE), np.array(-TOE_DEPTH), np.array(FOOT_ANGLE))
        assert float(viol) < 0, "reference pose must be reachable"
        theta[k] = (float(th1), float(th2), float(th3))
    zeros = np.zeros(4)
    return GaitParams(
        theta_aep=theta,
        psidot_aep=zeros.copy(),
        psidot_pep=zeros.copy(),
        psi_net=zeros.copy(),
        z_net=zeros.copy(),
        clearance=np.full(4, 0.03),
        stride_length=REFERENCE_STRIDE,
        body_pitch=0.0,
        lateral_velocity=0.0,
        duty=np.full(4, REFERENCE_DUTY),
        phase=np.array([0.0, 0.5, 0.75, 0.25]),  # FL, FR, HL, HR
        speed=REFERENCE_SPEED,
    )


def reference_genome() -> np.ndarray:
    """The reference gait as a 43-vector."""
    return encode(reference_params())
