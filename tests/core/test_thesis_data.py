"""The digitised thesis figures: each keeps its source and method and reads as the figure does."""

from __future__ import annotations

import numpy as np
import pytest

from catgait_core import thesis


@pytest.mark.parametrize("name", thesis.FIGURES)
def test_every_figure_cites_its_source_and_lies_in_the_thesis_speed_range(name: str) -> None:
    data = thesis.figure(name)
    assert "Zhornyak" in data["source"] and "Fig." in data["source"] and data["method"]
    pts = thesis.figure_points(name)
    assert pts.shape[1] == 2 == len(data["columns"]) and len(pts) >= 10
    assert np.all(np.diff(pts[:, 0]) >= 0) and 0.15 <= pts[0, 0] and pts[-1, 0] <= 2.6


def test_figures_read_as_the_thesis_describes_them() -> None:
    """Fig. 10c rises with speed; Fig. 12d falls from ~0.78 to ~0.5; Fig. 13 levels off at ~0.32 m."""
    torque = thesis.figure_points("fig10c")
    assert np.all(np.diff(torque[:, 1]) >= 0) and torque[-1, 1] > 5 * torque[0, 1]
    duty = thesis.figure_points("fig12d")
    assert duty[0, 1] == pytest.approx(0.78, abs=0.02) and np.all(duty[duty[:, 0] > 1.2, 1] < 0.55)
    stride = thesis.figure_points("fig13")
    fast = stride[stride[:, 0] > 1.1, 1]
    assert np.ptp(fast) < 0.015 and fast.mean() == pytest.approx(0.32, abs=0.01)
    assert thesis.fig10c_torque_at(1.0) == pytest.approx(np.interp(1.0, torque[:, 0], torque[:, 1]))


def test_an_unknown_figure_is_a_clear_error() -> None:
    with pytest.raises(KeyError, match="fig10c"):
        thesis.figure("fig99")
