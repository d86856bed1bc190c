"""The thesis's published results, kept as data with their source, for side-by-side comparisons.

Zhornyak, "Minimum Torque Gait Transitions in Quadruped Rovers Using Central Pattern Generators",
BASc thesis, University of Toronto, 2020. Fig. 10c: the fixed-speed Pareto front after 2000
generations (torque objective against speed), digitised once by eye.
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from typing import Any

import numpy as np

N_JOINTS = 12


@lru_cache(maxsize=1)
def fig10c() -> dict[str, Any]:
    """{"source", "method", "columns", "points"} of the digitised Fig. 10c."""
    data: dict[str, Any] = json.loads(resources.files("catgait_core.data.thesis").joinpath("fig10c.json").read_text())
    return data


def fig10c_points() -> np.ndarray:
    """(n, 2) array of (speed m/s, torque objective), slowest first."""
    pts = np.asarray(fig10c()["points"], dtype=np.float64)
    return pts[np.argsort(pts[:, 0], kind="stable")]


def fig10c_torque_at(speed: float) -> float | None:
    """The thesis's front torque at `speed`, linearly interpolated; None outside its 0.19-2.51 m/s span."""
    pts = fig10c_points()
    if not pts[0, 0] <= speed <= pts[-1, 0]:
        return None
    return float(np.interp(speed, pts[:, 0], pts[:, 1]))
