"""The rollout-in-the-loop refinement of an initialised genome's output offsets (real PyBullet rollouts,
kept short: 1 s trials at one speed, two generations of two candidates)."""

from __future__ import annotations

import numpy as np
import pytest

from catgait_core.cpg import anchors
from catgait_core.cpg.refine import N_OFFSETS, RefineConfig, refine_offsets, walk_score

pytestmark = pytest.mark.timeout(300)
CONFIG = RefineConfig(iterations=2, candidates=2, seconds=1.0, sigma_deg=2.0, seed=3)


def _problem(pm):  # type: ignore[no-untyped-def]
    from catgait_core import make_problem

    return make_problem("cpg-gru", speed_start=0.3, speed_end=0.3, seconds=CONFIG.seconds, period_model=pm)


@pytest.fixture(scope="module")
def refined():  # type: ignore[no-untyped-def]
    x, pm = anchors.initialised()
    return x, pm, refine_offsets(x, pm, [0.3], CONFIG)


def test_only_the_output_offsets_move_and_the_search_never_loses_ground(refined) -> None:
    x, pm, r = refined
    np.testing.assert_array_equal(r.genome[:-N_OFFSETS], x[:-N_OFFSETS])
    np.testing.assert_array_equal(r.genome[-N_OFFSETS:] - x[-N_OFFSETS:], r.offsets)
    assert r.rollouts == 1 + CONFIG.iterations * CONFIG.candidates
    scores = [h["score"] for h in r.history]
    assert scores == sorted(scores, reverse=True) and r.score == scores[-1] <= r.start_score
    assert walk_score(r.history[0]["rows"]) == r.start_score
    # the reported score is the returned genome's own: evaluated alone, it walks the same, bit for bit
    from catgait_core.cpg.refine import _rows

    (alone,) = _rows(r.genome[None], [(0.3, _problem(pm))], CONFIG.seconds)
    assert alone == r.history[-1]["rows"] and walk_score(alone) == r.score


def test_refinement_is_deterministic(refined) -> None:
    x, pm, r = refined
    again = refine_offsets(x, pm, [0.3], CONFIG)
    np.testing.assert_array_equal(again.genome, r.genome)
    assert again.score == r.score


def test_walk_score_ranks_falls_first_then_speed_error() -> None:
    walk = {"speed": 0.3, "seconds": 8.0, "fall_time": None, "mean_speed": 0.3, "torque": 10.0}
    assert walk_score([{**walk, "fall_time": 4.0}]) > walk_score([{**walk, "mean_speed": 0.15}]) > walk_score([walk])


def test_torque_target_costs_nothing_within_tolerance_and_log_ratio_beyond() -> None:
    walk = {"speed": 1.0, "seconds": 8.0, "fall_time": None, "mean_speed": 1.0, "torque": 60.0}
    plain = walk_score([walk])
    held = {**walk, "torque_target": 55.0}
    # off by default: a row's target changes nothing unless the weight is set
    assert walk_score([held]) == plain
    assert walk_score([held], torque_weight=3.0) == plain  # ×1.09, inside the 20 % tolerance
    for ratio in (2.0, 0.5):  # symmetric in ln Γ_T / target
        far = {**walk, "torque_target": 60.0 / ratio}
        expected = plain + 3.0 * (np.log(2.0) - np.log(1.2))
        assert walk_score([far], torque_weight=3.0) == pytest.approx(expected, rel=1e-12)
    assert walk_score([{**walk, "torque_target": 30.0}], torque_weight=3.0, torque_tolerance=1.0) == plain


def test_torque_targets_reach_the_rows_and_weight_zero_is_the_default_search(refined) -> None:
    """Targets with weight 0 leave the search bit-identical to the default; with a weight, the score is
    the targeted one and the search is still deterministic."""
    from dataclasses import replace

    x, pm, r = refined
    unweighted = refine_offsets(x, pm, [0.3], replace(CONFIG, torque_targets=(5.0,)))
    np.testing.assert_array_equal(unweighted.genome, r.genome)
    assert unweighted.score == r.score and unweighted.history[0]["rows"][0]["torque_target"] == 5.0
    held = replace(CONFIG, torque_targets=(5.0,), torque_weight=2.0)
    first, again = refine_offsets(x, pm, [0.3], held), refine_offsets(x, pm, [0.3], held)
    np.testing.assert_array_equal(first.genome, again.genome)
    rows = first.history[-1]["rows"]
    assert first.score == walk_score(rows, torque_weight=2.0) > walk_score(rows)  # its Γ_T is not near 5
    with pytest.raises(ValueError, match="torque_targets"):
        refine_offsets(x, pm, [0.3], replace(CONFIG, torque_targets=(5.0, 6.0)))
