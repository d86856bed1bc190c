"""The 43-variable fixed-speed gait genome (thesis Table 3): names, units, bounds, encode/decode.

Layout (flat float64 vector, this order; version 1):
  Pa  theta1_aep_<leg>, theta2_aep_<leg>, theta3_aep_<leg>            12  [rad] joint angles at touchdown
  Pb  psidot_aep_<leg>, psidot_pep_<leg>                               8  [rad/s] foot-link rate at AEP/PEP
      psi_net_<leg>                                                    4  [rad] net foot-link rotation in stance
      z_net_<leg>                                                      4  [m] net rise of the hip in stance
      clearance_<leg>                                                  4  [m] toe clearance at mid-swing
  Pc  stride_length, body_pitch, lateral_velocity                      3  [m], [rad], [m/s]
  G   duty_<leg> (4), phase_FR, phase_HL, phase_HR (relative to FL)    7  [-], [cycles]
  V   speed                                                            1  [m/s] target forward speed
Legs in the order FL, FR, HL, HR. Angles follow the conventions of `catgait_core.kinematics`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from catgait_core.rover import LEG_NAMES

GENOME_VERSION = 1


@dataclass(frozen=True)
class Variable:
    name: str
    unit: str
    lower: float
    upper: float
    description: str


def _per_leg(stem: str, unit: str, bounds: dict[str, tuple[float, float]], text: str) -> list[Variable]:
    return [Variable(f"{stem}_{leg}", unit, *bounds["front" if k < 2 else "hind"], f"{text} ({leg})")
            for k, leg in enumerate(LEG_NAMES)]


def _same(lo: float, hi: float) -> dict[str, tuple[float, float]]:
    return {"front": (lo, hi), "hind": (lo, hi)}


# Joint-angle bounds enclose the reachable stance workspace of each leg type with its knee branch
# (front knee behind the hip-ankle line: theta2 > 0; hind knee in front: theta2 < 0).
VARIABLES: tuple[Variable, ...] = tuple(
    _per_leg("theta1_aep", "rad", {"front": (-2.4, -0.6), "hind": (-1.2, 0.6)}, "hip angle at AEP")
    + _per_leg("theta2_aep", "rad", {"front": (0.3, 2.6), "hind": (-2.6, -0.3)}, "knee angle at AEP")
    + _per_leg("theta3_aep", "rad", {"front": (-2.6, 0.0), "hind": (-0.8, 1.6)}, "ankle angle at AEP")
    + _per_leg("psidot_aep", "rad/s", _same(-6.0, 6.0), "foot-link angular velocity at AEP")
    + _per_leg("psidot_pep", "rad/s", _same(-6.0, 6.0), "foot-link angular velocity at PEP")
    + _per_leg("psi_net", "rad", _same(-0.8, 0.8), "net foot-link rotation during stance")
    + _per_leg("z_net", "m", _same(-0.03, 0.03), "net rise of the hip during stance")
    + _per_leg("clearance", "m", _same(0.005, 0.06), "toe clearance at mid-swing")
    + [
        Variable("stride_length", "m", 0.10, 0.60, "stride length lambda"),
        Variable("body_pitch", "rad", -0.15, 0.15, "body pitch psi_B (nose up positive)"),
        Variable("lateral_velocity", "m/s", -0.10, 0.10, "initial out-of-sagittal body velocity"),
    ]
    + _per_leg("duty", "-", _same(0.35, 0.95), "duty factor beta")
    + [
        Variable("phase_FR", "cycle", 0.0, 1.0, "touchdown phase of FR relative to FL"),
        Variable("phase_HL", "cycle", 0.0, 1.0, "touchdown phase of HL relative to FL"),
        Variable("phase_HR", "cycle", 0.0, 1.0, "touchdown phase of HR relative to FL"),
        Variable("speed", "m/s", 0.10, 3.50, "target forward speed V"),
    ]
)
VAR_NAMES: tuple[str, ...] = tuple(v.name for v in VARIABLES)
N_VAR = len(VARIABLES)
assert N_VAR == 43

# Lateral-sequence order FL 0, HR 1/4, FR 1/2, HL 3/4: bounds used when a problem asks to stay in it.
LATERAL_SEQUENCE_PHASE_BOUNDS: dict[str, tuple[float, float]] = {
    "phase_FR": (0.40, 0.60),
    "phase_HL": (0.65, 0.85),
    "phase_HR": (0.15, 0.35),
}


def bounds(lateral_sequence: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of the 43 variables."""
    lo = np.array([v.lower for v in VARIABLES])
    hi = np.array([v.upper for v in VARIABLES])
    if lateral_sequence:
        for name, (a, b) in LATERAL_SEQUENCE_PHASE_BOUNDS.items():
            i = VAR_NAMES.index(name)
            lo[i], hi[i] = a, b
    return lo, hi


@dataclass(frozen=True)
class GaitParams:
    """A decoded genome; per-leg arrays have shape (4,) in leg order."""

    theta_aep: np.ndarray  # (4, 3)
    psidot_aep: np.ndarray
    psidot_pep: np.ndarray
    psi_net: np.ndarray
    z_net: np.ndarray
    clearance: np.ndarray
    stride_length: float
    body_pitch: float
    lateral_velocity: float
    duty: np.ndarray
    phase: np.ndarray  # (4,), phase[0] = 0 for FL
    speed: float

    @property
    def cycle_period(self) -> float:
        return self.stride_length / self.speed


def decode(x: np.ndarray) -> GaitParams:
    """Vector -> GaitParams (no validation; use `Problem.check_genome` for that)."""
    x = np.asarray(x, dtype=np.float64)
    if x.shape != (N_VAR,):
        raise ValueError(f"a fixed-speed genome has {N_VAR} values, got shape {x.shape}")
    return GaitParams(
        theta_aep=x[0:12].reshape(3, 4).T.copy(),
        psidot_aep=x[12:16].copy(),
        psidot_pep=x[16:20].copy(),
        psi_net=x[20:24].copy(),
        z_net=x[24:28].copy(),
        clearance=x[28:32].copy(),
        stride_length=float(x[32]),
        body_pitch=float(x[33]),
        lateral_velocity=float(x[34]),
        duty=x[35:39].copy(),
        phase=np.concatenate([[0.0], x[39:42]]),
        speed=float(x[42]),
    )


def encode(p: GaitParams) -> np.ndarray:
    """GaitParams -> vector; `decode(encode(p)) == p`."""
    return np.concatenate(
        [
            np.asarray(p.theta_aep).T.reshape(-1),
            p.psidot_aep, p.psidot_pep, p.psi_net, p.z_net, p.clearance,
            [p.stride_length, p.body_pitch, p.lateral_velocity],
            p.duty, np.asarray(p.phase)[1:4], [p.speed],
        ]
    ).astype(np.float64)


def from_mapping(values: Mapping[str, float]) -> np.ndarray:
    """{name: value} with exactly the 43 names -> vector; ValueError names unknown/missing names."""
    unknown = sorted(set(values) - set(VAR_NAMES))
    missing = [n for n in VAR_NAMES if n not in values]
    if unknown:
        raise ValueError(f"unknown genome variable(s): {', '.join(unknown)}")
    if missing:
        raise ValueError(f"missing genome variable(s): {', '.join(missing)}")
    out = np.empty(N_VAR)
    for i, name in enumerate(VAR_NAMES):
        v = values[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"genome variable {name} must be a number, got {v!r}")
        out[i] = float(v)
    return out


def to_mapping(x: np.ndarray) -> dict[str, float]:
    return {name: float(v) for name, v in zip(VAR_NAMES, np.asarray(x, dtype=np.float64), strict=True)}
