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
                 min_period_s: float = 0.06, max_period_s: float = 4.0) -> dict[str, Any]:
    """Realised duty factors, phase offsets and stride frequency, from the toe contacts.

    The first `warmup_s` seconds are skipped so the start-up transient does not bias the figures;
    contacts and gaps shorter than `debounce_s` are chatter. The stride period is the lag of the
    first strong peak of the FL contact signal's autocorrelation (robust to a toe that briefly loses
    contact mid-stance, which would fool edge counting); the phase offset of leg k is the circular mean,
    in cycles, of its touchdowns (ends of swing gaps) after FL's. NaN where the trial is too short.
    The shortest period looked for, `min_period_s`, is 0.06 s: the fastest gaits cycle in 0.12-0.13 s
    (8 Hz), and with a 0.15 s floor their autocorrelation's first peak was the second one (half the
    real frequency, twice the real stride). A period must hold a stance and a swing of at least
    `debounce_s` each, so 0.06 s is still above anything chatter can fake.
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
    whole = (raw.shape[0] // lag) * lag  # duty factors over whole strides only (no partial-cycle bias)
    for k, leg in enumerate(LEG_NAMES):
        out[f"duty_{leg}"] = float(raw[:whole, k].mean())
    td_fl = swing_touchdowns(contacts[:, 0] > 0.5, lag)
    for k, leg in enumerate(LEG_NAMES[1:], start=1):
        td = swing_touchdowns(contacts[:, k] > 0.5, lag)
        if td_fl.size == 0 or td.size == 0:
            continue
        # phase of each touchdown of leg k after the nearest earlier FL touchdown, circular mean
        prev = np.searchsorted(td_fl, td, side="right") - 1
        ok = prev >= 0
        if not ok.any():
            prev, ok = np.zeros_like(td), np.ones(td.size, dtype=bool)  # before FL's first: wrap around
        out[f"phase_{leg}"] = _circular_mean(np.mod((td[ok] - td_fl[prev[ok]]) / lag, 1.0))
    return out


def swing_touchdowns(contact: np.ndarray, period_samples: int) -> np.ndarray:
    """Touchdown samples: ends of the *swing* gaps, i.e. of contact gaps that are the longest within
    half a stride around them. A toe that lifts briefly in stance (the front toes of the reference walk
    do, right after touchdown) makes a shorter gap nearby, which is not a swing."""
    starts, lengths, values = _runs(contact)
    gaps = [(int(st), int(ln)) for st, ln, v in zip(starts, lengths, values, strict=True)
            if not v and st > 0 and st + ln < contact.size]
    if not gaps:
        return np.empty(0, dtype=int)
    mids = np.array([st + ln / 2 for st, ln in gaps])
    lens = np.array([ln for _, ln in gaps])
    half = period_samples / 2
    interior = (mids - half >= 0) & (mids + half <= contact.size)  # the whole +-half stride is observed
    swing = np.zeros(len(gaps), dtype=bool)
    for i, mid in enumerate(mids):
        swing[i] = interior[i] and lens[i] >= lens[np.abs(mids - mid) < half].max()
    if swing.any():  # gaps near the ends: swings only if as long as the interior ones
        typical = float(np.median(lens[swing]))
        swing |= ~interior & (lens >= 0.9 * typical)
    return np.array([st + ln for (st, ln), sw in zip(gaps, swing, strict=True) if sw], dtype=int)


def _circular_mean(phases: np.ndarray) -> float:
    ang = 2 * np.pi * phases
    return float((np.arctan2(np.sin(ang).mean(), np.cos(ang).mean()) / (2 * np.pi)) % 1.0)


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
