"""PT-RNN initialisation from two fixed-speed gaits (thesis §3.2.2, eq. 17)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from catgait_core import genome as fixed_genome
from catgait_core.cpg import genome as cg
from catgait_core.cpg import init
from catgait_core.cpg.pgcpg import generate_pattern
from catgait_core.cpg.ptrnn import PTRNN, batched_forward
from catgait_core.reference import reference_params


def test_trajectory_loss_is_eq17() -> None:
    theta = np.zeros((2, 4, 12))
    target = np.zeros((2, 4, 12))
    target[0, :, 0] = 0.1  # gait 1, one joint, off by 0.1 all the time
    target[1, 2, :] = 1.0  # gait 2, every joint off by 1 at one of four instants
    assert init.trajectory_loss(theta, target) == pytest.approx(0.01 + 12 / 4)


def test_input_and_output_folding_is_exact() -> None:
    torch.manual_seed(0)
    model = PTRNN().double()
    x = torch.rand(2, 50, 8, dtype=torch.float64) - 0.5
    mean, std = torch.tensor([0.1] * 8, dtype=torch.float64), torch.linspace(0.2, 2.0, 8, dtype=torch.float64)
    y_mean, y_std = torch.linspace(-1, 1, 12, dtype=torch.float64), torch.full((12,), 0.3, dtype=torch.float64)
    with torch.no_grad():
        expected = y_mean + y_std * model((x - mean) / std)
        init._fold_input_scaling(model, mean, std)
        init._fold_output_scaling(model, y_mean, y_std)
        torch.testing.assert_close(model(x), expected, rtol=1e-12, atol=1e-12)


@pytest.fixture(scope="module")
def small_init():
    slow = replace(reference_params(), speed=0.6)  # 0.5 s cycle: a short trial holds several cycles
    fast = replace(slow, speed=0.9, stride_length=0.4, duty=np.full(4, 0.7))
    config = init.InitConfig(seconds=2.5, max_epochs=250, time_budget=60.0)  # epoch-limited: deterministic
    return init.initialise(fixed_genome.encode(fast), fixed_genome.encode(slow), config), config


def test_initialisation_reaches_low_loss_on_small_budget(small_init) -> None:
    result, config = small_init
    first, last = result.history[0][2], result.history[-1][2]
    assert first > 2.0  # a fresh network is far off
    assert result.loss < 0.3 and result.loss < first / 10  # measured 0.13
    assert len(result.history) == config.max_epochs
    # the slower gait is gait 1 whatever the argument order; v_T is midway
    assert result.period_model.speeds == (0.6, 0.9)
    assert cg.decode(result.genome).v_transition == pytest.approx(0.75)
    assert max(c.error for c in result.calibrations) < 0.005
    assert last == pytest.approx(result.loss, rel=0.25)  # segment-wise training matches the full run


def test_initialised_genome_is_valid_and_reproduces_its_loss(small_init) -> None:
    result, config = small_init
    x = cg.validate(result.genome)  # inside the genome box, including the folded input weights
    params, weights = cg.decode_batch(np.vstack([x, x]))
    n = result.gaits[0].joints.shape[0]
    speeds = np.stack([np.full(n, result.gaits[0].speed), np.full(n, result.gaits[1].speed)])
    pattern = generate_pattern(params, speeds, result.period_model).pattern
    theta = batched_forward(weights, pattern).double().numpy()
    targets = np.stack([g.joints for g in result.gaits])
    trial = result.warmup_steps  # the loss is reported over the trial, after the controller's warm-up
    assert trial == round(config.warmup / 1e-3) and n == round((config.warmup + config.seconds) / 1e-3)
    assert init.trajectory_loss(theta[:, trial:], targets[:, trial:]) == pytest.approx(result.loss, rel=1e-9)


def test_equal_speeds_are_rejected() -> None:
    g = fixed_genome.encode(reference_params())
    with pytest.raises(ValueError, match="different speeds"):
        init.initialise(g, g, init.InitConfig(seconds=1.0, time_budget=1.0))


def test_lag_delays_the_trajectory_by_whole_steps() -> None:
    g = fixed_genome.encode(reference_params())  # 1 s cycle
    plain = init.fixed_speed_gait(g, 2.0)
    delayed = init.fixed_speed_gait(g, 2.0, lag=0.25)
    assert delayed.time_shift == pytest.approx(0.75) and plain.time_shift == 0.0
    assert delayed.joints.shape == plain.joints.shape
    np.testing.assert_allclose(delayed.joints[250:], plain.joints[:-250], atol=1e-9)  # θ*(t − 0.25 s)


def test_targets_are_aligned_with_the_pattern(small_init) -> None:
    """The PG-CPG's touchdowns lag the calibrated gait's by about a quarter cycle; the fitted targets are
    shifted so that the pattern and the trajectory touch down together."""
    result, config = small_init
    for k, gait in enumerate(result.gaits):
        unshifted = replace(gait, time_shift=0.0)
        settle = min((config.warmup + config.seconds) / 2, 4 * gait.period)  # as initialise measures it
        lag = init.pattern_lag(result.patterns[k], unshifted, settle)
        assert 0.1 < lag < 0.5  # measured 0.28 for the reference walk
        assert gait.time_shift == pytest.approx((1 - lag) * gait.period, abs=1e-3)
        residual = init.pattern_lag(result.patterns[k], gait, settle)
        assert min(residual, 1 - residual) < 1e-3 / gait.period + 1e-9


def test_interpolated_gaits_sit_on_the_period_model() -> None:
    """The gaits fitted between the anchors are the 43-vectors interpolated linearly; stride and speed
    interpolate together, so each one's cycle period is the period model's at its speed."""
    slow = replace(reference_params(), speed=0.6)
    fast = replace(slow, speed=0.9, stride_length=0.4, duty=np.full(4, 0.7))
    a, b = fixed_genome.encode(slow), fixed_genome.encode(fast)
    from catgait_core.cpg.pgcpg import PeriodModel

    model = PeriodModel(speeds=(0.6, 0.9), periods=(slow.cycle_period, fast.cycle_period))
    for f in (0.25, 0.5, 0.75):
        gait = init.fixed_speed_gait((1 - f) * a + f * b, 1.0)
        assert gait.speed == pytest.approx(0.6 + 0.3 * f)
        assert gait.period == pytest.approx(float(np.asarray(model.period(np.array([gait.speed])))[0]), rel=1e-12)


def test_between_and_stance_weight_change_the_fit_and_stay_deterministic() -> None:
    slow = replace(reference_params(), speed=0.6)
    fast = replace(slow, speed=0.9, stride_length=0.4, duty=np.full(4, 0.7))
    a, b = fixed_genome.encode(slow), fixed_genome.encode(fast)
    base = init.InitConfig(seconds=1.0, max_epochs=3, time_budget=60.0)
    plain = init.initialise(a, b, base).genome
    for config in (replace(base, between=(0.5,)), replace(base, stance_weight=5.0)):
        first, again = init.initialise(a, b, config), init.initialise(a, b, config)
        np.testing.assert_array_equal(first.genome, again.genome)
        assert not np.array_equal(first.genome, plain)
        assert first.patterns is not None and first.patterns.shape[0] == 2  # reported: the two anchors


def test_refinement_runs_after_the_fit_and_only_moves_the_output_offsets() -> None:
    slow = replace(reference_params(), speed=0.3)
    fast = replace(slow, speed=0.5, stride_length=0.4, duty=np.full(4, 0.7))
    a, b = fixed_genome.encode(slow), fixed_genome.encode(fast)
    base = init.InitConfig(seconds=1.0, max_epochs=3, time_budget=60.0)
    fitted = init.initialise(a, b, base)
    refined = init.initialise(a, b, replace(base, refine_generations=1, refine_candidates=2))
    assert fitted.refinement is None and refined.refinement is not None
    ref = refined.refinement
    assert ref.rollouts == 3 + 2 * 3  # the fitted genome, then 2 candidates, at both anchors and midway
    np.testing.assert_array_equal(refined.genome[:-12], fitted.genome[:-12])
    np.testing.assert_array_equal(refined.genome, ref.genome)
    assert ref.score <= ref.start_score
    # the reported reproduction and loss are the refined genome's own
    again = batched_forward(np.repeat(refined.genome[None, cg.N_CPG:], 2, axis=0), refined.patterns).double().numpy()
    np.testing.assert_array_equal(again, refined.reproduced)


def test_refinement_torque_weight_holds_the_anchors_to_their_sources() -> None:
    """With `refine_torque_weight` the anchors' checks carry their source gaits' fixed-speed Γ_T (the
    midway check none) and the score counts it; the fit itself is the same as without."""
    slow = replace(reference_params(), speed=0.3)
    fast = replace(slow, speed=0.5, stride_length=0.4, duty=np.full(4, 0.7))
    a, b = fixed_genome.encode(slow), fixed_genome.encode(fast)
    base = init.InitConfig(seconds=1.0, max_epochs=3, time_budget=60.0, refine_generations=1, refine_candidates=2)
    held = init.initialise(a, b, replace(base, refine_torque_weight=2.0))
    plain = init.initialise(a, b, base)
    assert held.refinement is not None and plain.refinement is not None
    first = held.refinement.history[0]["rows"]
    assert [r.get("torque_target") for r in first] == [*init.source_torques([a], 1.0), None,
                                                         *init.source_torques([b], 1.0)]
    assert "torque_target" not in plain.refinement.history[0]["rows"][0]
    np.testing.assert_array_equal(held.genome[:-12], plain.genome[:-12])
