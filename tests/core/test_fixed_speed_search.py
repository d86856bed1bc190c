"""What the fixed-speed problem gives the search: repair of unreachable offspring, speed windows, seeds."""

from __future__ import annotations

import numpy as np
import pytest

from catgait_core import genome
from catgait_core.gaits import LADDER_SPEEDS, ladder_duty, scaled_reference, speed_ladder
from catgait_core.problems.fixed_speed import REPAIR_MARGIN, FixedSpeedProblem, _cycle_reach
from catgait_core.reference import reference_genome
from catgait_core.trajectory import joint_trajectory


def _uniform(problem: FixedSpeedProblem, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return problem.xl + rng.random((n, problem.n_var)) * (problem.xu - problem.xl)


def test_repair_makes_most_unreachable_genomes_reachable_and_leaves_reachable_ones_alone() -> None:
    problem = FixedSpeedProblem(seconds=2.0)
    X = _uniform(problem, 24, seed=5)
    before = np.array([joint_trajectory(genome.decode(x), 2.0).reach_violation > 0 for x in X])
    R = problem.repair(X)
    after = np.array([joint_trajectory(genome.decode(x), 2.0).reach_violation > 0 for x in R])
    assert before.sum() >= 6  # the box is mostly unreachable: the repair has work to do
    assert after.sum() <= before.sum() // 2  # the whole trial, not just the cycle the repair looked at
    assert not (after & ~before).any()  # never breaks a reachable genome
    inside = np.array([_cycle_reach(x) <= -REPAIR_MARGIN for x in X])
    assert R[inside].tobytes() == X[inside].tobytes()  # ...and leaves well-reachable ones untouched
    assert np.all(R >= problem.xl) and np.all(R <= problem.xu)
    assert problem.repair(X).tobytes() == R.tobytes()  # a pure function: resume repairs identically


def test_repair_can_be_switched_off() -> None:
    problem = FixedSpeedProblem(seconds=1.0, repair_stride=False)
    X = _uniform(problem, 5, seed=1)
    assert problem.repair(X).tobytes() == X.tobytes()


def test_speed_window_narrows_the_speed_bounds_and_keeps_seeds_inside() -> None:
    problem = FixedSpeedProblem(speed_min=1.4, speed_max=1.6, seeds="ladder")
    i = genome.VAR_NAMES.index("speed")
    assert (problem.xl[i], problem.xu[i]) == (1.4, 1.6)
    seeds = problem.seed_genomes()
    assert len(seeds) >= 1 and np.all((seeds[:, i] >= 1.4) & (seeds[:, i] <= 1.6))
    # a window with no seed in it gets the nearest seeds moved into it
    empty = FixedSpeedProblem(speed_min=0.11, speed_max=0.12).seed_genomes()
    assert len(empty) == 1 and 0.11 <= empty[0, i] <= 0.12


def test_explicit_seed_genomes_are_recorded_and_seeded_inside_the_window() -> None:
    i = genome.VAR_NAMES.index("speed")
    ladder = speed_ladder()
    problem = FixedSpeedProblem(seeds=ladder.tolist(), speed_min=0.9, speed_max=1.6)
    X = problem.seed_genomes()
    assert problem.describe()["config"]["seeds"] == ladder.tolist()
    assert X.tobytes() == ladder[(ladder[:, i] >= 0.9) & (ladder[:, i] <= 1.6)].tobytes()
    for bad in ([], [[1.0, 2.0]], [[float("nan")] * 43], "best", [["a"] * 43]):
        with pytest.raises(ValueError, match="seeds"):
            FixedSpeedProblem(seeds=bad)


def test_speed_push_raises_some_target_speeds_within_the_window_and_draws_nothing_when_off() -> None:
    i = genome.VAR_NAMES.index("speed")
    X = np.vstack([speed_ladder()[:8]] * 4)
    off = FixedSpeedProblem(speed_max=2.5)
    rng = np.random.default_rng(3)
    state = rng.bit_generator.state
    assert off.vary(X, rng).tobytes() == X.tobytes() and rng.bit_generator.state == state
    pushed = FixedSpeedProblem(speed_max=2.5, speed_push=0.5, speed_push_step=0.2)
    Y = pushed.vary(X, np.random.default_rng(3))
    assert Y.tobytes() == pushed.vary(X, np.random.default_rng(3)).tobytes()  # a function of the generator
    raised = Y[:, i] > X[:, i]
    assert 0 < raised.sum() < len(X)
    assert np.all(Y[:, i] <= np.minimum(X[:, i] * 1.2, 2.5)) and np.all(Y[:, i] >= X[:, i])
    others = np.arange(X.shape[1]) != i
    assert Y[:, others].tobytes() == X[:, others].tobytes()
    assert "speed_push" not in off.describe()["config"] and pushed.describe()["config"]["speed_push"] == 0.5


def test_cadence_keeping_push_lengthens_the_stride_with_the_speed_and_keeps_each_stance_centred() -> None:
    i, j = genome.VAR_NAMES.index("speed"), genome.VAR_NAMES.index("stride_length")
    X = np.vstack([speed_ladder()[4:8]] * 4)
    pushed = FixedSpeedProblem(speed_max=2.5, speed_push=0.5, speed_push_step=0.2, speed_push_keep="cadence")
    Y = pushed.vary(X, np.random.default_rng(3))
    assert Y.tobytes() == pushed.vary(X, np.random.default_rng(3)).tobytes()
    raised = Y[:, i] > X[:, i]
    assert 0 < raised.sum() < len(X) and Y[~raised].tobytes() == X[~raised].tobytes()
    # the cadence is kept, the stride grows in proportion
    np.testing.assert_allclose(Y[raised, j] / Y[raised, i], X[raised, j] / X[raised, i], rtol=1e-12)
    for x, y in zip(X[raised], Y[raised], strict=True):
        tx, ty = (joint_trajectory(p, p.cycle_period) for p in (genome.decode(x), genome.decode(y)))
        for k in range(4):  # stance centre (touchdown x minus half the sweep) stays where it was
            cx, cy = tx.toe_level[tx.stance[:, k], k, 0], ty.toe_level[ty.stance[:, k], k, 0]
            assert abs(0.5 * (cx.max() + cx.min()) - 0.5 * (cy.max() + cy.min())) < 2e-3
    assert pushed.describe()["config"]["speed_push_keep"] == "cadence"
    assert "speed_push_keep" not in FixedSpeedProblem(speed_push=0.5).describe()["config"]  # old jobs unchanged


def test_stride_push_lengthens_some_strides_at_the_same_speed_and_is_off_by_default() -> None:
    i, j = genome.VAR_NAMES.index("speed"), genome.VAR_NAMES.index("stride_length")
    X = np.vstack([speed_ladder()[4:8]] * 4)
    rng = np.random.default_rng(5)
    state = rng.bit_generator.state
    assert FixedSpeedProblem(speed_push=0.0).vary(X, rng).tobytes() == X.tobytes() and rng.bit_generator.state == state
    pushed = FixedSpeedProblem(stride_push=0.5, stride_push_step=0.1)
    Y = pushed.vary(X, np.random.default_rng(5))
    longer = Y[:, j] > X[:, j]
    assert 0 < longer.sum() < len(X) and Y[~longer].tobytes() == X[~longer].tobytes()
    assert np.all(Y[:, j] <= X[:, j] * 1.1) and Y[:, i].tobytes() == X[:, i].tobytes()
    assert pushed.describe()["config"]["stride_push"] == 0.5 and "stride_push" not in FixedSpeedProblem().config


@pytest.mark.parametrize(
    "config, message",
    [({"speed_min": 9.0}, "speed_min"), ({"speed_push": 1.5}, "speed_push"),
     ({"speed_push_step": -1}, "speed_push_step"), ({"speed_min": 1.5, "speed_max": 1.0}, "must not exceed"),
     ({"seeds": "best"}, "seeds must be one of"), ({"speed_max": True}, "speed_max"),
     ({"speed_push_keep": "phase"}, "speed_push_keep")],
)
def test_bad_search_options_are_rejected_with_their_name(config: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        FixedSpeedProblem(**config)


def test_bounds_contain_the_thesis_results() -> None:
    lo, hi = genome.bounds()
    assert hi[genome.VAR_NAMES.index("speed")] >= 3.0
    assert all(lo[genome.VAR_NAMES.index(f"duty_{leg}")] <= 0.40 for leg in ("FL", "FR", "HL", "HR"))


def test_speed_ladder_spans_the_range_inside_the_bounds_and_starts_from_the_reference() -> None:
    ladder = speed_ladder()
    lo, hi = genome.bounds()
    assert ladder.shape == (len(LADDER_SPEEDS), genome.N_VAR)
    assert np.all(ladder >= lo) and np.all(ladder <= hi)
    assert list(ladder[:, genome.VAR_NAMES.index("speed")]) == list(LADDER_SPEEDS)
    ref = genome.decode(reference_genome())
    at_ref = genome.decode(scaled_reference(ref.speed, stride=ref.stride_length, duty=float(ref.duty[0])))
    assert np.allclose(at_ref.theta_aep, ref.theta_aep)
    assert ladder_duty(3.0) < ladder_duty(0.3)


def test_out_of_bounds_message_prints_plain_numbers() -> None:
    x = reference_genome().copy()
    x[genome.VAR_NAMES.index("speed")] = 100.0
    with pytest.raises(ValueError) as err:
        FixedSpeedProblem().evaluate(x)
    assert "speed=100.0 is outside its bounds [0.1, 3.5]" in str(err.value) and "np.float64" not in str(err.value)
