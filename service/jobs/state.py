"""The optimiser state a committed generation holds: survivors plus everything needed to continue.

The runner captures it from pymoo and restores pymoo from it; storage writes and reads it. It is
plain arrays (no pickle), so it lives below both.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class AlgorithmState:
    """The survivors after generation `gen` plus everything needed to continue from there."""

    gen: int  # the generation whose survivors these are (1 = initial population)
    X: np.ndarray  # (n, n_var) float64
    F: np.ndarray  # (n, n_obj)
    G: np.ndarray  # (n, n_constr)
    CV: np.ndarray  # (n, 1)
    rank: np.ndarray  # (n,) int64; -1 = not ranked (infeasible survivor)
    crowding: np.ndarray  # (n,) float64, holds inf; NaN = not computed (infeasible survivor)
    origin: np.ndarray  # (n, 2) int64: (generation, index) where each survivor was evaluated
    rng_state: dict[str, Any]  # numpy bit-generator state (PCG64: 128-bit ints)
    n_iter: int
    n_eval: int
