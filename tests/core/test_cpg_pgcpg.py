"""PG-CPG (thesis §3.2.1, Fig. 8, eqs. 13–16): structure, gait reproduction, speed, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from catgait_core.cpg import pgcpg
from catgait_core.cpg.calibration import calibrate_gait, read_gait
from catgait_core.cpg.pgcpg import CPGParams, PeriodModel, generate_pattern

LATERAL = np.array([0.5, 0.75, 0.25])  # FR, HL, HR touchdown relative to FL
PHASE_TOL = 0.01  # cycles
DUTY_TOL = 0.01
PERIOD_TOL = 0.002  # relative


def params_for(gait1, gait2, v_t: float = 1.5, rate: float = 20.0) -> CPGParams:
    return CPGParams(
        phase1=gait1.phase12[None],
        duty1=gait1.duty8[None],
        phase2=gait2.phase12[None],
        duty2=gait2.duty8[None],
        v_transition=np.array([v_t]),
        blend_rate=np.array([rate]),
    )


@pytest.fixture(scope="module")
def gaits():
    slow = calibrate_gait(LATERAL, np.full(4, 0.8), period=0.36)
    fast = calibrate_gait(np.array([0.45, 0.70, 0.20]), np.array([0.70, 0.70, 0.72, 0.72]), period=0.26)
    return slow, fast


def test_eq13_phase_matrix() -> None:
    delta = np.array([0.1, -0.2, 0.05, 0.3])
    A = pgcpg.phase_matrix_from_skews(delta)
    A0 = pgcpg.phase_matrix_from_skews(np.zeros(4))
    np.testing.assert_allclose(A - A0, (delta[:, None] - delta[None, :]) * (1 - np.eye(4)))
    # a common shift of the skews changes nothing (3 effective degrees of freedom)
    np.testing.assert_allclose(pgcpg.phase_matrix_from_skews(delta + 0.7), A)
    # A0: each neuron is inhibited least by its predecessor in the lateral sequence FL, HR, FR, HL
    design = pgcpg.DEFAULT_DESIGN
    for leg, prev in {0: 2, 3: 0, 1: 3, 2: 1}.items():
        assert design.previous_leg(leg) == prev
        assert A0[leg, prev] == design.a_successor
    np.testing.assert_array_equal(pgcpg.phase_matrix(pgcpg.phase_entries(A)), A)


def test_connection_matrix_structure() -> None:
    phase12 = pgcpg.phase_entries(pgcpg.phase_matrix_from_skews(np.zeros(4)))
    duty8 = pgcpg.duty_entries_from_skews(np.array([0.0, 0.5, 1.0, 1.5])).reshape(8)
    A = pgcpg.connection_matrix(phase12, duty8)
    design = pgcpg.DEFAULT_DESIGN
    assert A.shape == (12, 12) and np.all(np.diag(A) == 0.0) and np.all(A >= 0.0)
    for leg in range(4):
        sw, st = pgcpg.swing_index(leg), pgcpg.stance_index(leg)
        assert A[st, design.previous_leg(leg)] == design.pattern_weight
        assert A[sw, leg] == design.swing_weight
        assert A[st, sw] + A[sw, st] == pytest.approx(2 * design.a_pair)
    assert np.all(A[:4, 4:] == 0.0)  # layer 2 does not feed back into the phase generator
    assert np.count_nonzero(A[4:, :4]) == 8  # two pattern connections per pair


def test_blend_weight_is_eq16() -> None:
    v = np.array([1.0, 1.5, 2.0])
    np.testing.assert_allclose(pgcpg.blend_weight(v, 1.5, 10.0), 1.0 / (1.0 + np.exp(-10.0 * (v - 1.5))))
    assert pgcpg.blend_weight(np.array([-1e3, 1e3]), 0.0, 100.0).tolist() == [0.0, 1.0]


def test_period_model_hits_anchor_periods() -> None:
    model = PeriodModel(speeds=(1.15, 1.87), periods=(0.36, 0.26))
    np.testing.assert_allclose(model.period(np.array([1.15, 1.87])), [0.36, 0.26])
    assert model.stride(3.0) == pytest.approx(1.87 * 0.26)  # constant stride outside the anchors
    with pytest.raises(ValueError):
        PeriodModel(speeds=(1.0, 0.5), periods=(0.3, 0.3))


@pytest.mark.parametrize("which", ["slow", "fast"])
def test_pattern_reproduces_gait(gaits, which: str) -> None:
    """A lateral-sequence walk with β = 0.8, and an unequal faster gait, read back off x(t)."""
    slow, fast = gaits
    targets = {
        "slow": (np.r_[0.0, LATERAL], np.full(4, 0.8), 1.15, 0.36),
        "fast": (np.array([0.0, 0.45, 0.70, 0.20]), np.array([0.70, 0.70, 0.72, 0.72]), 1.87, 0.26),
    }
    phase, duty, speed, period = targets[which]
    model = PeriodModel(speeds=(1.15, 1.87), periods=(0.36, 0.26))
    trace = generate_pattern(params_for(slow, fast), np.full(6000, speed), model)
    assert trace.pattern.shape == (1, 6000, 8)
    np.testing.assert_array_equal(trace.pattern, trace.x[..., 4:])  # states of the duty generator
    assert np.all(trace.outputs >= 0.0) and np.any(trace.pattern < 0.0)
    gait = read_gait(trace.x, start=2000)
    assert gait.locked[0]
    np.testing.assert_allclose(gait.phase[0], phase, atol=PHASE_TOL)
    np.testing.assert_allclose(gait.duty[0], duty, atol=DUTY_TOL)
    assert gait.period[0] == pytest.approx(period, rel=PERIOD_TOL)


def test_speed_ramp_follows_period_model_and_blends(gaits) -> None:
    slow, fast = gaits
    model = PeriodModel(speeds=(1.15, 1.87), periods=(0.36, 0.26))
    speed = np.linspace(1.0, 2.0, 8000)
    trace = generate_pattern(params_for(slow, fast), speed, model)
    for start in range(1500, 8000, 1300):
        window = read_gait(trace.x, start, start + 1300)
        assert window.locked[0]
        mid = speed[start + 650]
        assert window.period[0] == pytest.approx(float(model.period(mid)), rel=0.03)
    early, late = read_gait(trace.x, 1500, 3000), read_gait(trace.x, 6800, 8000)
    assert early.duty[0, 0] == pytest.approx(0.8, abs=0.02)  # slower gait before v_T
    assert late.duty[0, 0] == pytest.approx(0.7, abs=0.02)  # faster gait after it


def test_batch_results_do_not_depend_on_batch_mates(gaits) -> None:
    slow, fast = gaits
    one = params_for(slow, fast)
    rng = np.random.default_rng(3)
    batch = CPGParams(
        phase1=np.vstack([one.phase1 + rng.uniform(0, 0.1, (2, 12)), one.phase1]),
        duty1=np.vstack([one.duty1 + rng.uniform(0, 0.1, (2, 8)), one.duty1]),
        phase2=np.repeat(one.phase2, 3, axis=0),
        duty2=np.repeat(one.duty2, 3, axis=0),
        v_transition=np.array([1.4, 1.6, 1.5]),
        blend_rate=np.array([10.0, 30.0, 20.0]),
    )
    model = PeriodModel(speeds=(1.15, 1.87), periods=(0.36, 0.26))
    speed = np.linspace(1.0, 2.0, 3001)
    together = generate_pattern(batch, speed, model)
    alone = generate_pattern(one, speed, model)
    np.testing.assert_array_equal(together.x[2], alone.x[0])
    np.testing.assert_array_equal(generate_pattern(one, speed, model).x, alone.x)  # repeatable


def test_startup_selects_lateral_sequence_for_any_skew() -> None:
    """The square-wave start-up sets the ordering; random skews keep it (no other pattern appears)."""
    rng = np.random.default_rng(11)
    skews = rng.uniform(-0.25, 0.25, (12, 4))
    phase12 = pgcpg.phase_entries(pgcpg.phase_matrix_from_skews(skews))
    duty8 = pgcpg.duty_entries_from_skews(rng.uniform(0.0, 1.5, (12, 4))).reshape(12, 8)
    params = CPGParams(phase12, duty8, phase12, duty8, np.full(12, 1.5), np.full(12, 10.0))
    model = PeriodModel(speeds=(0.5, 1.0), periods=(0.5, 0.4))
    gait = read_gait(generate_pattern(params, np.full(5000, 0.8), model).x, start=2500)
    assert np.all(gait.locked)
    order = np.argsort(gait.phase, axis=1)
    np.testing.assert_array_equal(order, np.tile([0, 3, 1, 2], (12, 1)))  # FL, HR, FR, HL
