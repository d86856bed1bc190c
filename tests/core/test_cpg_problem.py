"""The variable-speed `cpg-gru` problem: configuration, scoring, determinism, batched = single."""

from __future__ import annotations

import numpy as np
import pytest

from catgait_core import make_problem
from catgait_core.cpg import genome as cg
from catgait_core.cpg.calibration import calibrate_gait
from catgait_core.cpg.ptrnn import WeightInit
from catgait_core.problems.cpg_gru import velocity_targets
from catgait_core.reference import reference_params
from catgait_core.trajectory import joint_trajectory

PERIODS = {"speeds": [0.3, 0.5], "periods": [1.0, 0.8]}


@pytest.fixture(scope="module")
def genomes() -> np.ndarray:
    gait = calibrate_gait(np.array([0.5, 0.75, 0.25]), np.full(4, 0.8), period=0.8)
    cpg = np.concatenate([gait.phase12, gait.duty8, gait.phase12, gait.duty8, [0.4], [20.0]])
    return np.stack([np.concatenate([cpg, WeightInit(seed).sample()]) for seed in (0, 1)])


def test_defaults_follow_the_thesis() -> None:
    p = make_problem("cpg-gru")
    assert (p.n_var, p.n_obj) == (2407, 2)
    assert p.objective_names == ("torque", "speed_error")
    assert p.constraint_names == ("fall", "lateral_drift", "torque_limit")
    assert p.config["speed_start"] == 1.0 and p.config["speed_end"] == 2.0 and p.config["seconds"] == 8.0
    v = p.speed_profile()
    assert v.shape == (8000,) and v[0] == 1.0 and v[-1] == 2.0
    np.testing.assert_array_equal(p.xl, cg.bounds()[0])
    assert p.var_names[40] == "v_transition[0]" and len(p.var_names) == 2407
    assert p.seed_genomes().shape == (0, 2407)


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"colour": 1}, "unknown cpg-gru option"),
        ({"seconds": -1}, "seconds"),
        ({"period_model": {"speeds": [1.0]}}, "period_model"),
        ({"period_model": {"speeds": [2.0, 1.0], "periods": [0.3, 0.3]}}, "period_model|v1 < v2"),
        ({"init_genome": [0.0] * 10}, "init_genome"),
        ({"seed_count": 0}, "seed_count"),
        ({"warmup": -0.5}, "warmup"),
    ],
)
def test_bad_configuration_is_rejected(config, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make_problem("cpg-gru", **config)


def test_seed_population_around_the_initial_genome(genomes) -> None:
    p = make_problem("cpg-gru", init_genome=list(genomes[0]), seed_count=5, seed_spread=0.001)
    seeds = p.seed_genomes()
    assert seeds.shape == (5, 2407)
    np.testing.assert_array_equal(seeds[0], genomes[0])
    assert np.all((seeds >= p.xl) & (seeds <= p.xu))
    spread = np.std(seeds[1:] - seeds[0], axis=0) / (p.xu - p.xl)
    assert 0.0005 < float(np.median(spread)) < 0.002
    np.testing.assert_array_equal(p.seed_genomes(), seeds)  # deterministic


def test_trial_starts_after_the_controller_warm_up(genomes) -> None:
    """With `warmup` W the trial's targets are the controller's targets from W on: the same as a run
    without warm-up over W + T cut at W, since v(t) holds v(0) during the warm-up."""
    warm = make_problem("cpg-gru", speed_start=0.4, speed_end=0.4, seconds=1.0, period_model=PERIODS, warmup=0.5)
    cold = make_problem("cpg-gru", speed_start=0.4, speed_end=0.4, seconds=1.5, period_model=PERIODS, warmup=0.0)
    q_warm, _ = warm.joint_targets(genomes)
    q_cold, _ = cold.joint_targets(genomes)
    assert q_warm.shape == (2, 1000, 12) and warm.config["warmup"] == 0.5
    np.testing.assert_array_equal(q_warm, q_cold[:, 500:])


def test_velocity_targets_remove_millisecond_spikes() -> None:
    t = np.arange(2000) * 1e-3
    q = np.sin(2 * np.pi * t)[:, None] * np.ones((1, 12))
    q[1000] += 0.05  # a one-step glitch: 100 rad/s in a raw difference
    qd = velocity_targets(q, 1e-3, 0.011)
    assert np.abs(qd - 2 * np.pi * np.cos(2 * np.pi * t)[:, None]).max() < 5.0


def test_reference_trajectory_tracks_its_speed() -> None:
    """The scoring itself: the fixed-speed reference walk fed as joint targets walks at 0.3 m/s."""
    p = make_problem("cpg-gru", speed_start=0.3, speed_end=0.3, seconds=3.0, period_model=PERIODS)
    q = joint_trajectory(reference_params(), 3.0).q
    ev, trace = p.rollout_targets(q)
    assert ev.feasible and not ev.metrics["fell"]
    assert ev.objectives[1] < 0.03  # RMS speed error, m/s
    assert 5.0 < ev.objectives[0] < 15.0  # torque objective of the walk (fixed-speed: ≈ 8.3)
    achieved = ev.metrics["speed_trace"]["achieved"]
    assert len(achieved) == len(ev.metrics["speed_trace"]["target"]) == 30


def test_evaluation_is_deterministic_and_batch_independent(genomes) -> None:
    p = make_problem("cpg-gru", speed_start=0.3, speed_end=0.5, seconds=1.5, period_model=PERIODS)
    single = [p.evaluate(x) for x in genomes]
    batch = p.evaluate_batch(genomes)
    again = p.evaluate(genomes[1])
    for a, b in zip(single, batch, strict=True):
        np.testing.assert_array_equal(a.objectives, b.objectives)
        np.testing.assert_array_equal(a.constraints, b.constraints)
    np.testing.assert_array_equal(again.objectives, single[1].objectives)
    for ev in single:
        assert np.all(np.isfinite(ev.objectives)) and ev.constraints.shape == (3,)
        if ev.metrics["fell"]:  # an untrained PT-RNN: the lost part of the trial counts as standing
            lost = 1.0 - ev.metrics["duration"] / 1.5
            assert ev.constraints[0] == pytest.approx(lost)
            assert ev.objectives[1] >= 0.3 * np.sqrt(lost) - 1e-9
            assert ev.metrics["fall_speed"] is not None
