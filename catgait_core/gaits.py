"""Gaits to start from: the reference walk scaled across speed, and the shipped gait library.

A random fixed-speed genome almost never walks (it is unreachable or tips over within half a second),
so a search seeded with one slow walk spends its budget near that walk's speed. Two sources of
walking genomes spread over the speed range:

- the *speed ladder*: the reference walk with its speed, stride and duty factor changed together by
  one hand-set law (stride 0.30-0.40 m below 1 m/s, shorter above; duty falling with speed as in the
  thesis's Fig. 12). These are guesses, not results: most of them above ~1.5 m/s fall, but they put
  a seed in every speed niche for the search to repair;
- the *gait library*: feasible gaits found by the project's own searches, shipped as package data
  (`catgait_core/data/gaits/library.json`) with the simulation settings and trial length they were
  evaluated under, so each re-evaluates to the same objectives bit for bit.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from functools import lru_cache
from importlib import resources
from typing import Any

import numpy as np

from catgait_core import genome, kinematics
from catgait_core.reference import FOOT_ANGLE, TOE_DEPTH, reference_params
from catgait_core.trajectory import aep_level_pose

LADDER_SPEEDS: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0)


def ladder_stride(speed: float) -> float:
    """Hand-set stride law (m): 0.30 m at walking pace, 0.40 m to 0.9 m/s, then shorter and quicker."""
    if speed <= 0.35:
        return 0.30
    if speed < 0.95:
        return 0.40
    if speed < 1.15:
        return 0.32
    return 0.26


def ladder_duty(speed: float) -> float:
    """Hand-set duty law: 0.8 at 0.3 m/s falling 0.18 per m/s; from 1.15 m/s 0.6 at 1.5 m/s falling
    0.3 per m/s, within [0.40, 0.80] (the shape of the thesis's Fig. 12d, fitted to hand trials)."""
    if speed < 1.15:
        return float(np.clip(0.8 - 0.18 * (speed - 0.3), 0.40, 0.80))
    return float(np.clip(0.6 - 0.3 * (speed - 1.5), 0.40, 0.60))


def scaled_reference(speed: float, stride: float | None = None, duty: float | None = None) -> np.ndarray:
    """The reference walk at `speed`, its toes landing half a stance step in front of the hips."""
    stride = ladder_stride(speed) if stride is None else stride
    duty = ladder_duty(speed) if duty is None else duty
    fore = 0.5 * duty * stride
    theta = np.empty((4, 3))
    for k in range(4):
        th1, th2, th3, _ = kinematics.inverse(k, np.array(fore), np.array(-TOE_DEPTH), np.array(FOOT_ANGLE))
        theta[k] = (float(th1), float(th2), float(th3))
    p = replace(reference_params(), theta_aep=theta, stride_length=stride, speed=speed, duty=np.full(4, duty))
    return genome.encode(p)


def speed_ladder(speeds: tuple[float, ...] = LADDER_SPEEDS) -> np.ndarray:
    """(len(speeds), 43) scaled copies of the reference walk, one per speed niche."""
    return np.stack([scaled_reference(v) for v in speeds])


@dataclass(frozen=True)
class LibraryGait:
    """One shipped gait and what it measured under the settings it was found with."""

    name: str
    speed: float  # measured mean speed (m/s)
    torque: float  # Gamma_T
    x: np.ndarray  # (43,)
    problem_config: dict[str, Any]  # the fixed-speed config (trial length, sim settings) it was evaluated with
    source: str  # how it was found (job spec summary)
    metrics: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name, "speed": self.speed, "torque": self.torque, "x": [float(v) for v in self.x],
            "problem_config": self.problem_config, "source": self.source, "metrics": self.metrics,
        }


LIBRARY_RESOURCE = "library.json"


@lru_cache(maxsize=1)
def _library_text() -> str:
    try:
        return resources.files("catgait_core.data.gaits").joinpath(LIBRARY_RESOURCE).read_text()
    except (FileNotFoundError, ModuleNotFoundError):
        return '{"gaits": []}'


def gait_library() -> list[LibraryGait]:
    """The shipped gaits, slowest first."""
    data = json.loads(_library_text())
    gaits = [
        LibraryGait(
            name=g["name"], speed=float(g["speed"]), torque=float(g["torque"]),
            x=np.asarray(g["x"], dtype=np.float64), problem_config=dict(g.get("problem_config") or {}),
            source=str(g.get("source", "")), metrics=dict(g.get("metrics") or {}),
        )
        for g in data.get("gaits", [])
    ]
    return sorted(gaits, key=lambda g: g.speed)


def library_gait(name: str) -> LibraryGait:
    """The shipped gait called `name`; KeyError lists the names there are."""
    for g in gait_library():
        if g.name == name:
            return g
    raise KeyError(f"no gait {name!r} in the library; there are: {', '.join(g.name for g in gait_library())}")


def restride(x: np.ndarray, stride: float, speed: float | None = None) -> np.ndarray:
    """`x` with stride `stride` (and target speed `speed`, default its own), each leg's stance kept
    centred where it was: the touchdown toe moves forward by half the added stance sweep (duty x added
    stride), at the same height and foot angle, its touchdown joint angles re-solved by inverse kinematics.

    Changing the stride alone keeps the touchdown pose, so the whole added sweep lands behind the hip
    and tips the body; and at a given speed the swing's peak acceleration scales as 1/stride
    (docs/science.md), so a search that can only lengthen the stride that way stays at short strides.
    A touchdown pose that leaves the workspace gets the nearest reachable angles (kinematics.inverse);
    the problem's repair then shrinks the stride back as far as needed.
    """
    p = genome.decode(x)
    c, s = np.cos(p.body_pitch), np.sin(p.body_pitch)
    theta = p.theta_aep.copy()
    for k in range(4):
        xa, za, psia = aep_level_pose(k, p.theta_aep[k], p.body_pitch, c, s)
        xa += 0.5 * p.duty[k] * (stride - p.stride_length)
        xb, zb = c * xa + s * za, -s * xa + c * za  # level -> body frame
        th1, th2, th3, _ = kinematics.inverse(k, np.array(xb), np.array(zb), np.array(psia - p.body_pitch))
        theta[k] = (float(th1), float(th2), float(th3))
    return genome.encode(replace(p, theta_aep=theta, stride_length=float(stride),
                                 speed=p.speed if speed is None else float(speed)))
