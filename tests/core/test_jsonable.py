"""Metrics conversion: the short paths for plain floats give what the general conversion gives."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from catgait_core.problems.base import jsonable


def general(value: Any) -> Any:
    """The conversion written without short paths (what every stored result's metrics went through)."""
    if isinstance(value, dict):
        return {str(k): general(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [general(v) for v in value]
    if isinstance(value, np.ndarray):
        return [general(v) for v in value.tolist()]
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _typed(value: Any) -> Any:
    """The value with every leaf's type spelled out, so 1 == 1.0 == True cannot hide a difference."""
    if isinstance(value, dict):
        return {k: _typed(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_typed(v) for v in value]
    return (type(value).__name__, value)


def test_short_paths_give_the_general_conversion() -> None:
    rng = np.random.default_rng(0)
    floats = rng.normal(size=300).tolist()
    metrics = {
        "mean_speed": 0.71, "nan": float("nan"), "inf": -math.inf, "np": np.float64(2.5), "np32": np.float32(0.5),
        "fell": True, "npbool": np.bool_(False), "n": 3, "npint": np.int64(7), "none": None, "reason": "pitch",
        "trace": {"t": floats, "v": [*floats[:5], float("nan"), math.inf], "mixed": [1.0, np.float64(2.0), 3, None]},
        "array": np.array([1.0, np.nan, 3.0]),
        "huge": [1e308, 1e308], "big_nan": [1e308, 1e308, float("nan")],
        "tuple": (1.0, 2.0), "empty": [], "nested": [[1.0, 2.0], [np.nan]],
        4: "key made a string",
    }
    got, want = jsonable(metrics), general(metrics)
    assert _typed(got) == _typed(want)
    assert json.dumps(got, allow_nan=False) == json.dumps(want, allow_nan=False)
    for leaf in (0.25, float("nan"), math.inf, [], [0.5, float("nan")], [1e308, 1e308], "s", None, 2, True):
        assert _typed(jsonable(leaf)) == _typed(general(leaf))
    assert jsonable(floats) is not floats  # a copy: the caller's list is not handed on
