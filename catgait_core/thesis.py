"""The thesis's published results, kept as data with their source, for side-by-side comparisons.

Zhornyak, "Minimum Torque Gait Transitions in Quadruped Rovers Using Central Pattern Generators",
BASc thesis, University of Toronto, 2020. Digitised once by eye: Fig. 10c, the fixed-speed Pareto front
after 2000 generations (torque objective against speed); Fig. 12d, the stance fraction of the cycle
(realised duty factor) against speed; Fig. 13, stride length against speed.
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from typing import Any

import numpy as np

N_JOINTS = 12


FIGURES = ("fig10c", "fig12d", "fig13")


@lru_cache(maxsize=len(FIGURES))
def figure(name: str) -> dict[str, Any]:
    """{"source", "method", "columns", "points"} of one digitised figure (`FIGURES`)."""
    if name not in FIGURES:
        raise KeyError(f"no digitised thesis figure {name!r}; there are: {', '.join(FIGURES)}")
    text = resources.files("catgait_core.data.thesis").joinpath(f"{name}.json").read_text()
    data: dict[str, Any] = json.loads(text)
    return data


def figure_points(name: str) -> np.ndarray:
    """(n, 2) array of one digitised figure's (speed m/s, value), slowest first."""
    pts = np.asarray(figure(name)["points"], dtype=np.float64)
    return pts[np.argsort(pts[:, 0], kind="stable")]


def fig10c() -> dict[str, Any]:
    """{"source", "method", "columns", "points"} of the digitised Fig. 10c."""
    return figure("fig10c")


def fig10c_points() -> np.ndarray:
    """(n, 2) array of (speed m/s, torque objective), slowest first."""
    return figure_points("fig10c")


def fig10c_torque_at(speed: float) -> float | None:
    """The thesis's front torque at `speed`, linearly interpolated; None outside its 0.19-2.51 m/s span."""
    pts = fig10c_points()
    if not pts[0, 0] <= speed <= pts[-1, 0]:
        return None
    return float(np.interp(speed, pts[:, 0], pts[:, 1]))
