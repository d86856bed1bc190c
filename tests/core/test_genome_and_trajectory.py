"""Genome codec and bounds; Bezier trajectories C1-continuous at touchdown and lift-off."""

import numpy as np
import pytest

from catgait_core import genome, trajectory
from catgait_core.problems import make_problem
from catgait_core.problems.base import GenomeError
from catgait_core.reference import reference_genome


def random_genomes(n, seed=0):
    lo, hi = genome.bounds()
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, genome.N_VAR))


def test_layout_has_43_named_variables_with_units_and_bounds():
    assert genome.N_VAR == 43 and len(set(genome.VAR_NAMES)) == 43
    lo, hi = genome.bounds(lateral_sequence=False)
    assert np.all(lo < hi)
    assert all(v.unit for v in genome.VARIABLES)


def test_codec_round_trip():
    for x in random_genomes(20):
        np.testing.assert_array_equal(genome.encode(genome.decode(x)), x)
        np.testing.assert_array_equal(genome.from_mapping(genome.to_mapping(x)), x)


def test_mapping_rejects_unknown_and_missing_names():
    values = genome.to_mapping(reference_genome())
    with pytest.raises(ValueError, match="unknown"):
        genome.from_mapping({**values, "bogus": 1.0})
    values.pop("speed")
    with pytest.raises(ValueError, match="missing.*speed"):
        genome.from_mapping(values)


def test_problem_rejects_bad_genomes():
    problem = make_problem("fixed-speed", seconds=0.1)
    x = reference_genome()
    for bad, msg in [
        (x[:-1], "43 values"),
        (np.r_[x[:-1], np.nan], "not finite"),
        (np.r_[x[:-1], 99.0], "outside its bounds"),
    ]:
        with pytest.raises(GenomeError, match=msg):
            problem.check_genome(bad)


@pytest.mark.parametrize("seed", range(5))
def test_trajectories_are_c1_at_touchdown_and_liftoff(seed):
    for x in random_genomes(4, seed):
        p = genome.decode(x)
        eps = 1e-9
        for k in range(4):
            t_c = p.cycle_period
            t_td = (p.phase[k] + 2.0) * t_c  # a touchdown
            t_lo = t_td + p.duty[k] * t_c  # the following lift-off
            for t_event in (t_td, t_lo):
                before = trajectory.leg_cartesian(p, k, np.array([t_event - eps]))
                after = trajectory.leg_cartesian(p, k, np.array([t_event + eps]))
                assert before["stance"][0] != after["stance"][0]
                for name in ("x", "z", "psi"):
                    assert abs(before[name][0] - after[name][0]) < 1e-5, (name, k)
                    assert abs(before[f"{name}_dot"][0] - after[f"{name}_dot"][0]) < 1e-4, (name, k)


def test_stance_toe_moves_at_minus_v_and_swing_clears():
    p = genome.decode(reference_genome())
    t = np.linspace(0, 2 * p.cycle_period, 4001)
    c = trajectory.leg_cartesian(p, 0, t)
    st = c["stance"]
    np.testing.assert_allclose(c["x_dot"][st], -p.speed, atol=1e-9)
    swing_z = c["z"][~st]
    assert swing_z.max() == pytest.approx(-0.24 + 0.03, abs=1e-3)


def test_joint_trajectory_is_vectorised_and_reports_reach():
    p = genome.decode(reference_genome())
    tr = trajectory.joint_trajectory(p, 2.0)
    assert tr.q.shape == (2000, 12) and tr.reach_violation < 0
    far = genome.to_mapping(reference_genome())
    far.update(theta2_aep_FL=0.3, theta1_aep_FL=-0.6, stride_length=0.6)
    tr = trajectory.joint_trajectory(genome.decode(genome.from_mapping(far)), 2.0)
    assert tr.reach_violation > 0 and np.all(np.isfinite(tr.q))


def test_reach_only_path_gives_the_trajectory_reach_violation_bit_for_bit() -> None:
    """The stride repair asks reach_violation instead of building whole trajectories; it must say the
    same number, or repaired offspring (and every stored job) would change."""
    from catgait_core.gaits import speed_ladder
    from catgait_core.trajectory import reach_violation

    lo, hi = genome.bounds(True)
    rng = np.random.default_rng(5)
    X = np.vstack([lo + rng.random((60, genome.N_VAR)) * (hi - lo), speed_ladder()])
    for x in X:
        p = genome.decode(x)
        for seconds in (p.cycle_period + 2e-3, 0.5):
            assert reach_violation(p, seconds) == trajectory.joint_trajectory(p, seconds).reach_violation
