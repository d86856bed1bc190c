"""The speed climb's plan: stage parsing, windows, carried genomes, seeds and the union front."""

from __future__ import annotations

import numpy as np
import pytest

from catgait_core import genome
from catgait_core.climb import (
    AUTO_GAP,
    AUTO_WIDTH,
    I_SPEED,
    Stage,
    StageOutcome,
    carriers,
    parse_stages,
    stage_seeds,
    union_front,
    window_after,
)
from catgait_core.gaits import speed_ladder
from catgait_core.problems.fixed_speed import FixedSpeedProblem
from catgait_core.reference import reference_genome

NAMES = FixedSpeedProblem().constraint_names


def outcome(speeds: list[float], torques: list[float], fell: list[bool], saturated: list[bool]) -> StageOutcome:
    """A population of scaled reference genomes with the given measured speeds and constraint pattern."""
    X = np.stack([reference_genome() for _ in speeds])
    X[:, I_SPEED] = np.array(speeds) + 0.05  # targets a little above what was measured, as in real runs
    G = np.full((len(speeds), len(NAMES)), -0.1)
    G[:, NAMES.index("fall")] = np.where(fell, 0.3, -0.1)
    G[:, NAMES.index("torque_limit")] = np.where(saturated, 0.01, -0.1)
    F = np.column_stack([torques, -np.array(speeds)])
    return StageOutcome.from_population(X, F, G, NAMES)


def test_parse_stages() -> None:
    stages = parse_stages("open:40x30, 1.9-2.1:24x12 ,auto:32x15*3,1.2-:8x2")
    assert stages[0] == Stage(pop=40, generations=30)
    assert stages[1] == Stage(pop=24, generations=12, speed_min=1.9, speed_max=2.1)
    assert stages[2:5] == [Stage(pop=32, generations=15, auto=True)] * 3
    assert stages[5] == Stage(pop=8, generations=2, speed_min=1.2)
    assert sum(s.rollouts for s in stages) == 1200 + 288 + 3 * 480 + 16


@pytest.mark.parametrize("text", ["", "1.9-2.1", "2.1-1.9:24x12", "auto:2x5", "fast:24x12", "-:24x0", "-:24x12*"])
def test_parse_stages_rejects(text: str) -> None:
    with pytest.raises(ValueError, match="stage"):
        parse_stages(text)


def test_outcome_walked_is_neither_fell_nor_drifted() -> None:
    o = outcome([0.5, 1.0, 1.5], [10, 20, 30], fell=[False, True, False], saturated=[False, False, True])
    assert o.feasible.tolist() == [True, False, False]
    assert o.walked.tolist() == [True, False, True]  # a saturated gait walked: worth continuing from
    np.testing.assert_array_equal(o.speed, [0.5, 1.0, 1.5])


def test_auto_window_sits_above_the_fastest_feasible() -> None:
    o = outcome([0.5, 1.6, 2.3], [10, 20, 30], fell=[False, False, True], saturated=[False, False, False])
    auto = Stage(pop=8, generations=2, auto=True)
    lo, hi = window_after(auto, [o])
    assert lo == pytest.approx(1.6 + AUTO_GAP) and hi == pytest.approx(1.6 + AUTO_GAP + AUTO_WIDTH)
    fixed = Stage(pop=8, generations=2, speed_min=1.0, speed_max=1.2)
    assert window_after(fixed, [o]) == (1.0, 1.2)
    top = float(genome.bounds()[1][I_SPEED])
    far = outcome([top], [1.0], fell=[False], saturated=[False])
    assert window_after(auto, [far])[1] <= top + 1e-9  # never past the genome's bound


def test_carriers_are_the_fastest_distinct_walkers() -> None:
    a = outcome([0.5, 1.0, 1.5], [10, 20, 30], fell=[False, False, True], saturated=[False, True, False])
    b = outcome([1.2, 0.7], [15, 12], fell=[False, False], saturated=[False, False])
    c = carriers([a, b, a], k=3)  # `a` twice: its genomes are carried once
    np.testing.assert_array_equal(c[:, I_SPEED], np.array([1.2, 1.0, 0.7]) + 0.05)
    assert carriers([], k=3).shape == (0, genome.N_VAR)


def test_stage_seeds_move_carriers_into_the_window_and_keep_ladder_inside() -> None:
    a = outcome([1.0, 1.5], [20, 30], fell=[False, False], saturated=[False, False])
    seeds = np.array(stage_seeds([a], (1.9, 2.3), k=2, limit=10))
    ladder = speed_ladder()
    inside = ladder[(ladder[:, I_SPEED] >= 1.9) & (ladder[:, I_SPEED] <= 2.3)]
    assert len(seeds) == 2 + len(inside)
    np.testing.assert_array_equal(seeds[:2, I_SPEED], [1.9, 1.9])  # clipped up, the rest kept
    np.testing.assert_array_equal(np.delete(seeds[:2], I_SPEED, axis=1), np.delete(a.X[[1, 0]], I_SPEED, axis=1))
    np.testing.assert_array_equal(seeds[2:], inside)
    assert len(stage_seeds([a], (1.9, 2.3), k=2, limit=1)) == 1
    open_seeds = np.array(stage_seeds([], (None, None), k=4, limit=100))  # the open stage: reference + ladder
    np.testing.assert_array_equal(open_seeds, np.vstack([reference_genome()[None, :], ladder]))


def test_union_front_is_feasible_non_dominated_slow_first() -> None:
    a = outcome([0.5, 1.0, 1.5], [10, 20, 5], fell=[False, False, True], saturated=[False, False, False])
    b = outcome([1.2, 0.7, 0.4], [25, 30, 9], fell=[False, False, False], saturated=[False, False, False])
    X, F = union_front([a, b])
    assert F.tolist() == [[9.0, -0.4], [10.0, -0.5], [20.0, -1.0], [25.0, -1.2]]  # 0.7 @ 30 is dominated
    assert X.shape == (4, genome.N_VAR)
    assert union_front([])[1].shape == (0, 2)
