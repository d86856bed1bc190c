"""Gait metrics from toe contacts, on synthetic contact patterns with known answers."""

import numpy as np
import pytest

from catgait_core.metrics import debounce, gait_metrics
from catgait_core.rollout import RolloutTrace


def synthetic_trace(duty, phase, period=0.8, seconds=6.0, relift=False, chatter=False, dt=1e-3, every=2):
    n = int(seconds / dt / every)
    t = np.arange(n) * dt * every
    contacts = np.zeros((n, 4), dtype=bool)
    for k in range(4):
        cyc = np.mod(t / period - phase[k], 1.0)
        contacts[:, k] = cyc < duty[k]
        if relift:  # a short lift right after touchdown, as the reference walk's front toes do
            contacts[:, k] &= ~((cyc > 0.1) & (cyc < 0.2))
    if chatter:  # 1-sample dropouts inside stance
        contacts[::37, :] = False
    return RolloutTrace(
        steps=n * every,
        planned_steps=n * every,
        dt=dt,
        torque_sq_sum=0.0,
        power_abs_sum=0.0,
        peak_torque=0.0,
        saturated_fraction=0.0,
        peak_joint_speed=0.0,
        start_position=np.zeros(3),
        end_position=np.zeros(3),
        max_abs_y=0.0,
        fall_time=None,
        fall_reason=None,
        fall_margin=-1.0,
        contacts=contacts,
        base_x=np.zeros(n),
        sample_every=every,
    )


@pytest.mark.parametrize("relift", [False, True])
@pytest.mark.parametrize("chatter", [False, True])
def test_phase_offsets_and_stride_frequency_are_recovered(relift, chatter):
    duty, phase = (0.8, 0.75, 0.85, 0.7), (0.0, 0.5, 0.75, 0.25)
    m = gait_metrics(synthetic_trace(duty, phase, relift=relift, chatter=chatter))
    assert m["stride_frequency"] == pytest.approx(1 / 0.8, rel=0.01)
    for leg, expected in (("FR", 0.5), ("HL", 0.75), ("HR", 0.25)):
        assert m[f"phase_{leg}"] == pytest.approx(expected, abs=0.01)
    if not relift and not chatter:
        for leg, expected in zip(("FL", "FR", "HL", "HR"), duty, strict=True):
            assert m[f"duty_{leg}"] == pytest.approx(expected, abs=0.01)


def test_an_8_hz_gait_is_seen_at_8_hz_not_half_of_it():
    # the fastest library gaits cycle in 0.12-0.13 s with duty 0.42-0.46
    m = gait_metrics(synthetic_trace((0.45, 0.43, 0.42, 0.42), (0.0, 0.5, 0.75, 0.25), period=0.124))
    assert m["stride_frequency"] == pytest.approx(1 / 0.124, rel=0.02)
    assert m["phase_HL"] == pytest.approx(0.75, abs=0.02)


def test_too_short_a_trial_gives_nan_not_an_error():
    m = gait_metrics(synthetic_trace((0.8,) * 4, (0, 0.5, 0.75, 0.25), seconds=1.2))
    assert np.isnan(m["phase_FR"]) and np.isnan(m["stride_frequency"])


def test_debounce_fills_short_gaps_and_drops_short_touches():
    sig = np.array([1, 1, 0, 1, 1, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 1], dtype=bool)
    out = debounce(sig, 2)
    assert out.tolist() == [1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1]
