"""Reading gaits off PG-CPG patterns, and the inverse map gait -> connection strengths (§3.2.2).

Readout: leg k is in stance where its stance neuron's state exceeds its swing neuron's; touchdown is
the onset of stance. Phase offsets are touchdown times relative to FL's touchdown, as fractions of
FL's cycle (the fixed-speed genome's ϕ^k); the duty factor is the stance fraction of whole cycles.

Calibration: the skew -> (phase offsets, duty factors) map of the PG-CPG has no closed form (the
thesis read it off Fig. 5-like curves), so `calibrate_gait` solves it numerically with a damped
Newton iteration over 7 skews (3 free eq. 13 phase skews, δ_FL = 0, and 4 eq. 6 duty skews), each
iteration one batched simulation of 8 networks with finite-difference columns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from catgait_core.cpg.matsuoka import DT
from catgait_core.cpg.pgcpg import (
    DEFAULT_DESIGN,
    PGCPGDesign,
    connection_matrix,
    cycle_phase_of,
    duty_entries_from_skews,
    integrate,
    phase_entries,
    phase_matrix_from_skews,
    stance_index,
    swing_index,
)


@dataclass(frozen=True)
class GaitReadout:
    """Gait realised by a batch of patterns: per leg FL, FR, HL, HR."""

    phase: np.ndarray  # (B, 4) touchdown phase relative to FL (FL = 0), in [0, 1)
    duty: np.ndarray  # (B, 4) stance fraction of a cycle
    period: np.ndarray  # (B,) s, FL touchdown-to-touchdown
    locked: np.ndarray  # (B,) every leg touches down exactly once per FL cycle


def _onsets(active: np.ndarray) -> np.ndarray:
    return np.flatnonzero(~active[:-1] & active[1:]) + 1


def read_gait(x: np.ndarray, start: int = 0, stop: int | None = None, dt: float = DT) -> GaitReadout:
    """Phase offsets, duty factors and period of PG-CPG states x (B, n_steps, 12) in [start, stop)."""
    x = np.asarray(x)[:, start:stop]
    batch = x.shape[0]
    phase = np.full((batch, 4), np.nan)
    duty = np.full((batch, 4), np.nan)
    period = np.full(batch, np.nan)
    locked = np.zeros(batch, dtype=bool)
    for j in range(batch):
        stance = [x[j, :, stance_index(k)] > x[j, :, swing_index(k)] for k in range(4)]
        touchdowns = [_onsets(s) for s in stance]
        fl = touchdowns[0]
        if fl.size < 3 or min(t.size for t in touchdowns) < 2:
            continue
        n_cycles = fl.size - 1
        period[j] = (fl[-1] - fl[0]) * dt / n_cycles
        ok = True
        for k in range(4):
            td = touchdowns[k]
            whole = stance[k][td[0] : td[-1]]
            duty[j, k] = whole.mean()
            slot = np.searchsorted(fl, td, side="right") - 1
            inside = (slot >= 0) & (slot < n_cycles)
            counts = np.bincount(slot[inside], minlength=n_cycles)
            ok &= bool(np.all(counts == 1))
            frac = (td[inside] - fl[slot[inside]]) / (fl[slot[inside] + 1] - fl[slot[inside]])
            angle = np.angle(np.mean(np.exp(2j * np.pi * frac))) / (2 * np.pi)
            phase[j, k] = 0.0 if k == 0 else angle % 1.0
        locked[j] = ok
    return GaitReadout(phase=phase, duty=duty, period=period, locked=locked)


def simulate_constant(
    A: np.ndarray,
    period: float,
    design: PGCPGDesign = DEFAULT_DESIGN,
    settle_cycles: float = 3.0,
    measure_cycles: float = 6.0,
    dt: float = DT,
) -> tuple[np.ndarray, int]:
    """Run fixed networks A (B, 12, 12) at the time scale for ~`period`; return x and the window start."""
    batch = A.shape[0]
    n_steps = int(np.ceil((design.startup_cycles + settle_cycles + measure_cycles) * period / dt))
    scale = np.full((batch, n_steps), period / design.unit_period)
    phase = cycle_phase_of(np.full((batch, n_steps), period), dt)
    x = integrate(A, A, np.zeros((batch, n_steps)), scale, phase, design, dt=dt)
    return x, int(np.ceil((design.startup_cycles + settle_cycles) * period / dt))


def circular_difference(a: npt.ArrayLike, b: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """a − b wrapped into [−0.5, 0.5) cycles."""
    wrapped: npt.NDArray[np.float64] = (np.asarray(a) - np.asarray(b) + 0.5) % 1.0 - 0.5
    return wrapped


@dataclass(frozen=True)
class GaitCalibration:
    """Connection strengths found for one gait, and the gait they actually produce."""

    phase12: np.ndarray  # (12,) phase-layer entries (genome order)
    duty8: np.ndarray  # (8,) duty-pair entries (genome order)
    phase_skew: np.ndarray  # (4,) eq. 13 skews, δ_FL = 0
    duty_skew: np.ndarray  # (4,) eq. 6 skews
    achieved_phase: np.ndarray  # (4,)
    achieved_duty: np.ndarray  # (4,)
    error: float  # max |phase error| (cycles) or |duty error| over legs
    iterations: int


# Reachable without losing 1:1 locking with the default design (docs/cpg.md): duty targets are clipped
# into this range; each design carries its own (`PGCPGDesign.duty_range`).
DUTY_RANGE = DEFAULT_DESIGN.duty_range
DUTY_SKEW_RANGE = DEFAULT_DESIGN.duty_skew_range
MIN_ENTRY = 0.05  # every phase-layer inhibition stays at least this strong


def _networks(skews: np.ndarray, design: PGCPGDesign) -> np.ndarray:
    """(B, 8) skews [4 phase (eq. 13), 4 duty (eq. 6)] -> (B, 12, 12) connection matrices."""
    return connection_matrix(
        phase_entries(phase_matrix_from_skews(skews[:, :4], design)),
        duty_entries_from_skews(skews[:, 4:], design).reshape(-1, 8),
        design,
    )


def _gait_of(skews: np.ndarray, period: float, design: PGCPGDesign) -> GaitReadout:
    x, start = simulate_constant(_networks(skews, design), period, design)
    return read_gait(x, start)


def _residual(gait: GaitReadout, target_phase: np.ndarray, target_duty: np.ndarray) -> np.ndarray:
    return np.concatenate(
        [circular_difference(gait.phase[:, 1:], target_phase[None, 1:]), gait.duty - target_duty[None]],
        axis=1,
    )


def _feasible_step(u: np.ndarray, du: np.ndarray, design: PGCPGDesign) -> np.ndarray:
    """Shrink a step so every phase entry stays >= MIN_ENTRY and duty skews stay in range."""
    for _ in range(20):
        v: np.ndarray = u + du
        v[4:] = np.clip(v[4:], *design.duty_skew_range)
        if phase_entries(phase_matrix_from_skews(v[:4], design)).min() >= MIN_ENTRY:
            return v
        du = 0.5 * du
    return u


def calibrate_gait(
    phase: np.ndarray,
    duty: np.ndarray,
    period: float,
    design: PGCPGDesign = DEFAULT_DESIGN,
    tol: float = 2e-3,
    max_iter: int = 15,
) -> GaitCalibration:
    """Skews whose PG-CPG gait has touchdown phases `phase` (4, FL first, or 3: FR, HL, HR) and duty
    factors `duty` (4) at cycle period `period` (s). Returns the best point found (see `.error`).

    The phase skews are only defined up to a common constant (eq. 13); the minimum-norm Newton step
    keeps their mean at 0, and the returned `phase_skew` is shifted so δ_FL = 0.
    """
    phase = np.asarray(phase, dtype=np.float64)
    if phase.size == 3:
        phase = np.concatenate([[0.0], phase])
    target_duty = np.clip(np.asarray(duty, dtype=np.float64), *design.duty_range)
    # first guess: duty ≈ duty_guess[0] + duty_guess[1] δ at equal quarters (sweep in docs/cpg.md)
    intercept, slope = design.duty_guess
    u = np.r_[np.zeros(4), np.clip((target_duty - intercept) / slope, *design.duty_skew_range)]
    steps = np.r_[np.full(4, 0.02), np.full(4, 0.04)]
    best_u, best_err, best_gait = u, np.inf, None
    iterations = 0
    for _ in range(max_iter):
        iterations += 1
        gait = _gait_of(np.vstack([u, u + np.diag(steps)]), period, design)
        r = _residual(gait, phase, target_duty)
        if not gait.locked[0]:
            if best_gait is None:
                raise RuntimeError("PG-CPG does not lock at the first guess; check the design constants")
            u = 0.5 * (u + best_u)  # back off towards the best locked point
            continue
        err = float(np.max(np.abs(r[0])))
        if err < best_err:
            best_u, best_err = u, err
            best_gait = GaitReadout(gait.phase[:1], gait.duty[:1], gait.period[:1], gait.locked[:1])
        if err <= tol:
            break
        J = (r[1:] - r[0]).T / steps[None, :]
        J[:, ~gait.locked[1:]] = 0.0
        du = np.linalg.lstsq(J, -r[0], rcond=None)[0]
        u = _feasible_step(u, np.clip(du, -0.3, 0.3), design)
    assert best_gait is not None
    phase_skew = best_u[:4] - best_u[0]
    duty_skew = best_u[4:]
    return GaitCalibration(
        phase12=phase_entries(phase_matrix_from_skews(phase_skew, design)),
        duty8=duty_entries_from_skews(duty_skew, design).reshape(8),
        phase_skew=phase_skew,
        duty_skew=duty_skew,
        achieved_phase=best_gait.phase[0],
        achieved_duty=best_gait.duty[0],
        error=best_err,
        iterations=iterations,
    )


__all__ = [
    "DUTY_RANGE",
    "GaitCalibration",
    "GaitReadout",
    "calibrate_gait",
    "circular_difference",
    "read_gait",
    "simulate_constant",
]
