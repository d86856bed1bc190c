"""A joint-space target for the PT-RNN along a speed ramp between the two anchor gaits (docs/cpg.md §7.5).

The eq. 17 fit only shows the PT-RNN the two anchors' constant-speed patterns; on the thesis's 1 -> 2
m/s ramp it meets patterns whose period changes every cycle and whose connections are blended, and its
output there is whatever the fit happened to leave. This module builds what the output should be
there, from the two anchors alone: at each step, the gait on the line between the two 43-vectors at
the CPG's own blend weight,

    θ*(t) = θ_{g(σ(v(t)))}(φ(t)),   g(f) = (1 − f) slow + f fast   (43-vectors, as `InitConfig.between`)

with σ the blend weight of eq. 16 (the one that blends A1 and A2) and φ(t) the gait phase read off the
pattern itself (each leg's stance onset is its touchdown, at the gait's phase offset), so the target's
touchdowns fall on the pattern's as in the aligned constant-speed fit. θ_g(φ) is gait g's trajectory
at time φ T_g (periodic); g is sampled at `grid` fractions and θ interpolated linearly between the two
nearest. Blending the two anchors' joint angles directly instead mixes a stance pose of one gait with a
swing pose of the other (their duty factors differ) and fell earlier on the ramp (docs/cpg.md §7.5).
"""

from __future__ import annotations

import numpy as np

from catgait_core import genome as fixed_genome
from catgait_core import kinematics
from catgait_core.cpg.matsuoka import DT
from catgait_core.genome import GaitParams
from catgait_core.rover import ROVER
from catgait_core.trajectory import leg_cartesian, leg_plans


def joint_angles_at(p: GaitParams, t: np.ndarray) -> np.ndarray:
    """The gait's 12 URDF joint targets at arbitrary times t (n,) -> (n, 12), as `joint_trajectory`."""
    t = np.asarray(t, dtype=np.float64)
    q = np.empty((t.size, 12))
    c, s = np.cos(p.body_pitch), np.sin(p.body_pitch)
    for k, plan in enumerate(leg_plans(p, ROVER)):
        cart = leg_cartesian(p, k, t, plan, rates=False)
        xl, zl = cart["x"], cart["z"]
        xb, zb = c * xl + s * zl, -s * xl + c * zl  # level -> body frame, as joint_trajectory
        th1, th2, th3, _ = kinematics.inverse(k, xb, zb, cart["psi"] - p.body_pitch, model=ROVER)
        q[:, 3 * k : 3 * k + 3] = kinematics.to_joint_angles(th1, th2, th3)
    return q


def _extrapolating_interp(t: np.ndarray, ts: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """np.interp, continued linearly with the first / last interval's slope outside [ts[0], ts[-1]]."""
    out: np.ndarray = np.asarray(np.interp(t, ts, ys), dtype=np.float64)
    lo, hi = t < ts[0], t > ts[-1]
    out[lo] = ys[0] + (t[lo] - ts[0]) * (ys[1] - ys[0]) / (ts[1] - ts[0])
    out[hi] = ys[-1] + (t[hi] - ts[-1]) * (ys[-1] - ys[-2]) / (ts[-1] - ts[-2])
    return out


def pattern_phase(pattern: np.ndarray, phase_offsets: np.ndarray, settle_steps: int = 0) -> np.ndarray:
    """Gait phase φ (cycles, unwrapped) at every step of one pattern (n, 8), from its stance onsets.

    Leg k's stance onsets (stance neuron state above swing neuron state) are its touchdowns, at gait
    phase `phase_offsets[k]` + a whole number; FL's onsets number the cycles, each leg's onsets are
    interpolated linearly and the four legs' phases averaged. Onsets before `settle_steps` (the
    square-wave start-up) are ignored; outside the onsets the phase is extrapolated linearly.
    """
    t = np.arange(pattern.shape[0], dtype=np.float64)
    per_leg = []
    fl = None
    for leg in range(4):
        stance = pattern[:, 2 * leg + 1] > pattern[:, 2 * leg]
        onsets = np.flatnonzero(~stance[:-1] & stance[1:]) + 1
        onsets = onsets[onsets >= settle_steps].astype(np.float64)
        if onsets.size < 2:
            raise ValueError(f"the pattern has fewer than two touchdowns of leg {leg} after the start-up")
        if fl is None:
            fl = onsets
            cycles = np.arange(onsets.size, dtype=np.float64)
        else:
            first = _extrapolating_interp(onsets[:1], fl, np.arange(fl.size, dtype=np.float64))[0]
            cycles = np.round(first - phase_offsets[leg]) + np.arange(onsets.size, dtype=np.float64)
        per_leg.append(_extrapolating_interp(t, onsets, cycles + phase_offsets[leg]))
    phase: np.ndarray = np.mean(per_leg, axis=0)
    return phase


def ramp_targets(
    slow43: np.ndarray, fast43: np.ndarray, pattern: np.ndarray, sigma: np.ndarray, settle_steps: int = 0,
    grid: int = 21,
) -> np.ndarray:
    """θ*(t) (n, 12) along one pattern (n, 8) of a ramp: the gait at blend weight σ (n,), at its phase."""
    slow43, fast43 = np.asarray(slow43, dtype=np.float64), np.asarray(fast43, dtype=np.float64)
    offsets = np.asarray(fixed_genome.decode(slow43).phase, dtype=np.float64)  # lateral sequence, FL = 0
    frac = np.mod(pattern_phase(pattern, offsets, settle_steps), 1.0)
    fractions = np.linspace(0.0, 1.0, grid)
    f = np.clip(np.asarray(sigma, dtype=np.float64), 0.0, 1.0)
    lower = np.clip(np.searchsorted(fractions, f, side="right") - 1, 0, grid - 2)
    w = (f - fractions[lower]) / (fractions[1] - fractions[0])
    out = np.zeros((f.size, 12))
    for j in np.unique(np.concatenate([lower, lower + 1])):
        weight = np.where(lower == j, 1.0 - w, 0.0) + np.where(lower + 1 == j, w, 0.0)
        rows = np.flatnonzero(weight > 0)
        if rows.size:
            gait = fixed_genome.decode((1.0 - fractions[j]) * slow43 + fractions[j] * fast43)
            out[rows] += weight[rows, None] * joint_angles_at(gait, frac[rows] * gait.cycle_period)
    return out


def ramp_speeds(start: float, end: float, seconds: float, warmup: float) -> np.ndarray:
    """The commanded speed at every controller step: `warmup` s at `start`, then the cpg-gru profile."""
    n = int(round(seconds / DT))
    ramp = start + (end - start) * np.arange(n) / max(n - 1, 1)  # as cpg_gru.SpeedProfile.sample
    out: np.ndarray = np.concatenate([np.full(int(round(warmup / DT)), start), ramp])
    return out


__all__ = ["joint_angles_at", "pattern_phase", "ramp_speeds", "ramp_targets"]
