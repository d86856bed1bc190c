"""Gait metrics read off a rollout trace: what a researcher expects next to the two objectives."""

from __future__ import annotations

from typing import Any

import numpy as np

from catgait_core.rollout import RolloutTrace
from catgait_core.rover import GRAVITY, LEG_NAMES, ROVER


def _runs(signal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run-length encoding of a boolean signal: starts, lengths, values."""
    if signal.size == 0:
        return np.empty(0, int), np.empty(0, int), np.empty(0, bool)
    change = np.flatnonzero(np.diff(signal.astype(np.int8))) + 1
    starts = np.concatenate([[0], change])
    lengths = np.diff(np.concatenate([starts, [signal.size]]))
    return starts, lengths, signal[starts]


def debounce(contact: np.ndarray, min_samples: int) -> np.ndarray:
    """Clean a toe-contact signal: fill gaps and drop contacts shorter than `min_samples`.

    A toe that bounces or chatters at touchdown would otherwise count as several footfalls.
    """
    out = contact.astype(bool).copy()
    for value in (False, True):  # first fill short gaps, then drop short touches
        starts, lengths, values = _runs(out)
        for st, ln, v in zip(starts, lengths, values, strict=True):
            if v == value and ln < min_samples and st > 0 and st + ln < out.size:
                out[st : st + ln] = not value
    return out


def _xcorr(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Circular-free cross-correlation r[lag] = sum_t a[t] b[t + lag] for lag >= 0 (via FFT)."""
    n = a.size
    size = 1 << int(np.ceil(np.log2(2 * n)))
    fa = np.fft.rfft(a - a.mean(), size)
    fb = np.fft.rfft(b - b.mean(), size)
    return np.fft.irfft(np.conj(fa) * fb, size)[:n]


def gait_metrics(trace: RolloutTrace, *, warmup_s: float = 1.0, debounce_s: float = 0.03,
                 min_period_s: float = 0.15, max_period_s: float = 4.0) -> dict[str, Any]:
    """Realised duty factors, phase offsets and stride frequency, from the toe contacts.

    The first `warmup_s` seconds are skipped so the start-up transient does not bias the figures;
    contacts and gaps shorter than `debounce_s` are chatter. The stride period is the lag of the
    first strong peak of the FL contact signal's autocorrelation (robust to a toe that briefly loses
    contact mid-stance, which would fool edge counting); the phase offset of leg k is the lag that
    best aligns its contact signal with FL's, in cycles. NaN where the trial is too short to tell.
    """
    dt_s = trace.dt * trace.sample_every
    start = int(round(warmup_s / dt_s))
    raw = trace.contacts[start:] if trace.contacts.shape[0] > start + 2 else trace.contacts
    out: dict[str, Any] = {"stride_frequency": float("nan")}
    for k, leg in enumerate(LEG_NAMES):
        out[f"duty_{leg}"] = float(raw[:, k].mean()) if raw.shape[0] else float("nan")
    for leg in LEG_NAMES[1:]:
        out[f"phase_{leg}"] = float("nan")
    min_samples = max(1, int(round(debounce_s / dt_s)))
    lo, hi = int(min_period_s / dt_s), int(max_period_s / dt_s)
    if raw.shape[0] < 2 * lo:
        return out
    contacts = np.stack([debounce(raw[:, k], min_samples) for k in range(4)], axis=1).astype(float)
    fl = contacts[:, 0]
    auto = _xcorr(fl, fl)
    if auto[0] <= 0:
        return out
    auto = auto / auto[0]
    hi = min(hi, auto.size - 1)
    if hi <= lo:
        return out
    seg = auto[lo:hi]
    # first local maximum above 0.3 of the autocorrelation: the fundamental period
    peaks = np.flatnonzero((seg[1:-1] > seg[:-2]) & (seg[1:-1] >= seg[2:]) & (seg[1:-1] > 0.3)) + 1
    if peaks.size == 0:
        return out
    lag = lo + int(peaks[0])
    period = lag * dt_s
    out["stride_frequency"] = 1.0 / period
    for k, leg in enumerate(LEG_NAMES[1:], start=1):
        r = _xcorr(fl, contacts[:, k])[:lag]
        if np.ptp(contacts[:, k]) == 0:
            continue
        out[f"phase_{leg}"] = float(np.argmax(r)) / lag
    return out


def rollout_metrics(trace: RolloutTrace, planned_seconds: float, mass: float = ROVER.total_mass) -> dict[str, Any]:
    """Speed, cost of transport, fall, torque and joint-speed figures of one trace."""
    t_actual = trace.steps * trace.dt
    dx = float(trace.end_position[0] - trace.start_position[0])
    mean_speed = dx / t_actual if t_actual > 0 else 0.0
    power = trace.power_abs_sum * trace.dt / t_actual if t_actual > 0 else 0.0
    cot = power / (mass * GRAVITY * mean_speed) if mean_speed > 1e-6 else float("inf")
    m: dict[str, Any] = {
        "mean_speed": mean_speed,
        "distance": dx,
        "duration": t_actual,
        "planned_duration": planned_seconds,
        "mechanical_power": power,
        "cost_of_transport": cot,
        "fell": trace.fall_time is not None,
        "fall_time": trace.fall_time,
        "fall_reason": trace.fall_reason,
        "lateral_drift": trace.max_abs_y,
        "peak_torque": trace.peak_torque,
        "saturated_fraction": trace.saturated_fraction,
        "peak_joint_speed": trace.peak_joint_speed,
    }
    m.update(gait_metrics(trace))
    f = m["stride_frequency"]
    m["stride_length"] = mean_speed / f if np.isfinite(f) and f > 0 else float("nan")
    return m
