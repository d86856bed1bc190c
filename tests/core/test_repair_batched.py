"""The batched stride repair and its batched reach check give, bit for bit, what the row-by-row
definitions give: stored jobs repaired row by row must resume and reproduce exactly."""

from __future__ import annotations

import numpy as np
import pytest

from catgait_core import cycle_reach, genome
from catgait_core.problems.fixed_speed import (
    REPAIR_BISECTIONS,
    REPAIR_MARGIN,
    FixedSpeedProblem,
    _cycle_reach,
    _scaled_motion,
)
from catgait_core.reference import reference_genome


def rowwise_repair(X: np.ndarray, xl: np.ndarray) -> np.ndarray:
    """The stride repair as it was written row by row (the definition stored jobs were made with)."""
    X = np.array(X, dtype=np.float64, copy=True).reshape(-1, genome.N_VAR)
    for i, row in enumerate(X):
        if _cycle_reach(row) <= -REPAIR_MARGIN:
            continue
        if _cycle_reach(_scaled_motion(row, 0.0, xl)) > -REPAIR_MARGIN:
            continue
        ok, bad = 0.0, 1.0
        for _ in range(REPAIR_BISECTIONS):
            mid = 0.5 * (ok + bad)
            if _cycle_reach(_scaled_motion(row, mid, xl)) <= -REPAIR_MARGIN:
                ok = mid
            else:
                bad = mid
        X[i] = _scaled_motion(row, ok, xl)
    return X


def _genomes(seed: int) -> np.ndarray:
    """Uniform samples of both boxes, perturbed reference walks (what a walking population breeds),
    rows on the bounds, zero and negative-zero motion, and rows on either side of the box."""
    rng = np.random.default_rng(seed)
    parts = []
    for lateral in (True, False):
        xl, xu = genome.bounds(lateral)
        parts.append(xl + rng.random((60, genome.N_VAR)) * (xu - xl))
        parts.append(np.where(rng.random((12, genome.N_VAR)) < 0.5, xl, xu))  # corners of the box
    xl, xu = genome.bounds(True)
    for spread in (0.005, 0.02, 0.1):
        parts.append(np.clip(reference_genome() + rng.normal(0.0, spread, (30, genome.N_VAR)) * (xu - xl), xl, xu))
    edge = np.repeat(reference_genome()[None, :], 8, axis=0)
    i_stride, i_speed = genome.VAR_NAMES.index("stride_length"), genome.VAR_NAMES.index("speed")
    edge[0, i_speed], edge[1, i_speed] = xl[i_speed], xu[i_speed]  # longest and shortest cycles
    edge[2, i_stride], edge[3, i_stride] = xl[i_stride], xu[i_stride]
    motion = [genome.VAR_NAMES.index(f"{s}_{leg}") for s in ("psidot_aep", "psidot_pep", "psi_net", "z_net")
              for leg in ("FL", "FR", "HL", "HR")]
    edge[4, motion], edge[5, motion] = 0.0, -0.0
    edge[6, genome.VAR_NAMES.index("phase_FR")] = 1.0  # a touchdown phase of a whole cycle
    edge[7] = xl + 1.5 * (xu - xl)  # outside the box
    parts.append(edge)
    outside = xl - 0.25 * (xu - xl) + rng.random((10, genome.N_VAR)) * 1.5 * (xu - xl)
    outside[:, [i_stride, i_speed]] = np.abs(outside[:, [i_stride, i_speed]]) + 0.05  # a cycle forward in time
    parts.append(outside)
    short = np.repeat(reference_genome()[None, :], 4, axis=0)  # cycles of 2 to 11 samples: fewer than COARSE
    short[:, i_speed] = xu[i_speed]
    short[:, i_stride] = [1e-4, 0.005, 0.02, 0.03]
    parts.append(short)
    return np.vstack(parts)


def _reference_reach(X: np.ndarray) -> np.ndarray:
    return np.array([_cycle_reach(x) for x in X])


def test_batched_reach_is_the_per_genome_reach_bit_for_bit() -> None:
    X = _genomes(3)
    expected = _reference_reach(X)
    got = cycle_reach.cycle_reach(X)
    assert got.tobytes() == expected.tobytes()
    # a row's answer does not depend on the rows it is batched with (blocks, order, padding)
    perm = np.random.default_rng(4).permutation(len(X))
    assert cycle_reach.cycle_reach(X[perm]).tobytes() == expected[perm].tobytes()
    assert cycle_reach.cycle_reach(X[5:6]).tobytes() == expected[5:6].tobytes()
    assert len(cycle_reach.cycle_reach(X[:0])) == 0


def test_batched_reach_takes_the_per_genome_path_where_a_cycle_is_not_a_sane_length() -> None:
    x = reference_genome()
    i_speed = genome.VAR_NAMES.index("speed")
    slow, nan_motion = x.copy(), x.copy()
    slow[i_speed] = 1e-3  # a ten-minute cycle: past the batched block size, same number
    nan_motion[genome.VAR_NAMES.index("psi_net_FL")] = np.nan  # one leg NaN: skipped, as Python's max skips it
    X = np.vstack([x, slow, nan_motion])
    assert cycle_reach.cycle_reach(X).tobytes() == _reference_reach(X).tobytes()
    stopped = x.copy()
    stopped[i_speed] = 0.0
    with pytest.raises(ZeroDivisionError):
        _cycle_reach(stopped)
    with pytest.raises(ZeroDivisionError):  # fails as the per-genome function does, not silently
        cycle_reach.cycle_reach(np.vstack([x, stopped]))
    backwards = x.copy()
    backwards[i_speed] = -x[i_speed]
    for check in (lambda: _cycle_reach(backwards), lambda: cycle_reach.cycle_reach(backwards[None, :])):
        with pytest.raises(ValueError):
            check()


@pytest.mark.parametrize("seed", [11, 12])
def test_batched_repair_is_the_rowwise_repair_bit_for_bit(seed: int) -> None:
    problem = FixedSpeedProblem()
    X = _genomes(seed)
    X = X[np.random.default_rng(seed).permutation(len(X))[:160]]
    expected = rowwise_repair(X, problem.xl)
    got = problem.repair(X)
    assert got.tobytes() == expected.tobytes()
    assert (got != X).any(axis=1).sum() >= 20  # the repair had work to do: bisected rows were compared
    assert problem.repair(got[:0]).shape == (0, genome.N_VAR)


def test_batched_repair_with_a_speed_window_and_free_phases() -> None:
    """Other jobs' bounds: the repair scales the stride towards that job's own lower bound."""
    problem = FixedSpeedProblem(lateral_sequence=False, speed_min=0.6, speed_max=1.4)
    rng = np.random.default_rng(21)
    X = problem.xl + rng.random((80, genome.N_VAR)) * (problem.xu - problem.xl)
    assert problem.repair(X).tobytes() == rowwise_repair(X, problem.xl).tobytes()


def test_within_margin_is_the_exact_comparison_also_on_the_boundary() -> None:
    """The coarse first look decides only rows that some sample already puts out; the rest are
    compared at every sample, so a row exactly on the margin is still in."""
    X = _genomes(5)
    r = _reference_reach(X)
    for margin in (0.02, 0.0, -0.01, float(-r[3]), float(-r[40]), float(-np.median(r))):
        assert np.array_equal(cycle_reach.within_margin(X, margin), r <= -margin)
    odd = np.repeat(X[:1], 4, axis=0)
    odd[0, genome.VAR_NAMES.index("psi_net_HL")] = np.nan  # the per-genome rule for non-finite rows
    odd[1, genome.VAR_NAMES.index("stride_length")] = 0.0  # a cycle of no time: every sample NaN
    odd[2, [genome.VAR_NAMES.index("stride_length"), genome.VAR_NAMES.index("speed")]] = -0.3, -0.8  # backwards
    odd[3, genome.VAR_NAMES.index("duty_FR")] = 1.0  # no swing
    with np.errstate(all="ignore"):  # a cycle of no time divides by zero, in either path
        assert np.array_equal(cycle_reach.within_margin(odd, 0.02), _reference_reach(odd) <= -0.02)
