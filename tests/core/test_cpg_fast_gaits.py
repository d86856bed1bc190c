"""The wide duty generator and the ramp target of the fast-gait initialisation (docs/cpg.md §2, §7.5)."""

from __future__ import annotations

import numpy as np
import pytest

from catgait_core import genome as fixed_genome
from catgait_core import make_problem
from catgait_core.cpg import genome as cg
from catgait_core.cpg import pgcpg
from catgait_core.cpg.calibration import calibrate_gait
from catgait_core.cpg.init import fixed_speed_gait, pattern_lag
from catgait_core.cpg.ramp import joint_angles_at, pattern_phase, ramp_speeds, ramp_targets
from catgait_core.cpg.refine import walk_score
from catgait_core.gaits import library_gait
from catgait_core.problems.base import GenomeError
from catgait_core.trajectory import joint_trajectory


@pytest.fixture(scope="module")
def fast_pair() -> tuple[np.ndarray, np.ndarray]:
    return (library_gait("v1.25").x, library_gait("v2.00").x)


def test_default_design_is_the_one_every_stored_genome_was_calibrated_with() -> None:
    d = pgcpg.DEFAULT_DESIGN
    assert pgcpg.design_named("narrow") is d
    assert (d.b_swing, d.b_stance, d.a_pair, d.duty_range, d.duty_skew_range) == (6.0, 2.5, 2.0, (0.62, 0.90),
                                                                                  (-0.6, 1.95))
    assert make_problem("cpg-gru").design is d
    with pytest.raises(ValueError, match="duty_generator"):
        make_problem("cpg-gru", duty_generator="nope")


def test_wide_generator_holds_the_fast_gaits_duty_factors_the_default_cannot(fast_pair) -> None:
    fast = fixed_genome.decode(fast_pair[1])  # planned duty 0.44-0.46
    wide = calibrate_gait(np.asarray(fast.phase), np.asarray(fast.duty), fast.cycle_period, pgcpg.WIDE_DUTY_DESIGN)
    narrow = calibrate_gait(np.asarray(fast.phase), np.asarray(fast.duty), fast.cycle_period)
    assert np.max(np.abs(wide.achieved_duty - np.asarray(fast.duty))) < 0.005
    assert np.min(narrow.achieved_duty) > 0.6  # clipped to its reachable range


def test_genome_files_carry_the_duty_generator_only_when_not_the_default() -> None:
    x = np.concatenate([np.ones(cg.N_CPG), np.zeros(cg.N_GENES - cg.N_CPG)])
    assert "duty_generator" not in cg.to_dict(x)
    data = cg.to_dict(x, duty_generator="wide")
    assert cg.problem_config_of(data) == {"duty_generator": "wide"}
    assert cg.problem_config_of(cg.to_dict(x))["duty_generator"] == "narrow"
    with pytest.raises(GenomeError, match="duty_generator"):
        cg.duty_generator_of({**data, "duty_generator": "nope"})


def test_joint_angles_at_matches_the_sampled_trajectory(fast_pair) -> None:
    p = fixed_genome.decode(fast_pair[0])
    traj = joint_trajectory(p, 0.5)
    np.testing.assert_array_equal(joint_angles_at(p, np.arange(500) * 1e-3), traj.q)


def test_ramp_target_at_constant_speed_is_the_aligned_anchor(fast_pair) -> None:
    """At the slow anchor's constant speed (σ ≈ 0) the ramp target is the slow gait delayed by the pattern
    lag, i.e. what the constant-speed fit uses; the pattern's phase advances once per period."""
    slow43, fast43 = fast_pair
    slow, fast = fixed_genome.decode(slow43), fixed_genome.decode(fast43)
    model = pgcpg.PeriodModel(speeds=(slow.speed, fast.speed), periods=(slow.cycle_period, fast.cycle_period))
    s1 = calibrate_gait(np.asarray(slow.phase), np.asarray(slow.duty), slow.cycle_period, pgcpg.WIDE_DUTY_DESIGN)
    s2 = calibrate_gait(np.asarray(fast.phase), np.asarray(fast.duty), fast.cycle_period, pgcpg.WIDE_DUTY_DESIGN)
    genes = np.concatenate([s1.phase12, s1.duty8, s2.phase12, s2.duty8, [0.5 * (slow.speed + fast.speed)], [8.0]])
    params = cg.decode_batch(np.concatenate([genes, np.zeros(cg.N_GENES - cg.N_CPG)])[None])[0]
    speeds = ramp_speeds(slow.speed, slow.speed, 3.0, 1.0)
    trace = pgcpg.generate_pattern(params, speeds[None], model, pgcpg.WIDE_DUTY_DESIGN)
    settle = int(np.ceil(3 * slow.cycle_period / 1e-3))
    phi = pattern_phase(trace.pattern[0], np.asarray(slow.phase), settle)
    rate = (phi[-1] - phi[2000]) / ((speeds.size - 1 - 2000) * 1e-3)  # after the start-up's transient
    assert rate == pytest.approx(1.0 / slow.cycle_period, rel=5e-3)
    target = ramp_targets(slow43, fast43, trace.pattern[0], np.zeros(speeds.size), settle)
    gait = fixed_speed_gait(slow43, speeds.size * 1e-3)
    lag = pattern_lag(trace.pattern[0], gait, 4 * gait.period)
    aligned = fixed_speed_gait(slow43, speeds.size * 1e-3, lag).joints
    # mid-trial, after the start-up's transient (the pattern's phase then drifts by ~0.1 % of the period
    # against the fixed-period target, which the ramp target follows and the constant-speed one cannot)
    err = np.degrees(np.sqrt(np.mean((target[2000:3000] - aligned[2000:3000]) ** 2)))
    assert err < 1.0


def test_a_ramp_check_is_scored_by_its_tracking_error() -> None:
    ramp = {"speed": 1.5, "ramp": [1.0, 2.0], "seconds": 8.0, "fall_time": None, "mean_speed": 1.5, "torque": 100.0,
            "tracking_error": 0.1}
    # the mean speed of a ramp says little (a walk that lags early and overshoots late has the right mean)
    assert walk_score([{**ramp, "tracking_error": 0.3}]) > walk_score([ramp])
    assert walk_score([{**ramp, "fall_time": 6.0}]) > walk_score([{**ramp, "tracking_error": 0.5}])


def test_drift_weight_scores_only_a_ramps_drift_beyond_its_limit() -> None:
    ramp = {"speed": 1.5, "ramp": [1.0, 2.0], "seconds": 8.0, "fall_time": None, "mean_speed": 1.5, "torque": 100.0,
            "tracking_error": 0.1, "lateral_drift": 0.5, "drift_limit": 0.25}
    assert walk_score([ramp], 2.0) == pytest.approx(walk_score([ramp]) + 2.0)  # one limit's worth beyond it
    assert walk_score([{**ramp, "lateral_drift": 0.2}], 2.0) == walk_score([ramp])  # within the limit: free
    constant = {"speed": 1.2, "seconds": 8.0, "fall_time": None, "mean_speed": 1.2, "torque": 70.0}
    assert walk_score([constant], 2.0) == walk_score([constant])
