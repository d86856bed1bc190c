"""Pattern Generating CPG (thesis §3.2.1, Fig. 8, eqs. 13–16): speed profile v(t) -> pattern x(t).

Twelve Matsuoka neurons (eqs. 2–4) in two layers, vectorised over a batch of genomes:

- neurons 0..3, the phase generator: one neuron per leg (FL, FR, HL, HR), fully connected. Exactly one
  is in phase at a time; leg k's touchdown phase is when its neuron becomes in phase (§3.2.1).
- neurons 4 + 2k (swing) and 5 + 2k (stance), the duty generator: a half-centre pair per leg whose
  skew (eq. 6) sets the duty factor. A fixed "pattern connection" inhibits the stance neuron of leg k
  by the phase neuron of the leg before k in the ordering, which couples the two layers.
- the pattern x(t) is the state x of the 8 duty-generator neurons (the thesis's symbol, eq. 2),
  ordered (swing FL, stance FL, swing FR, stance FR, swing HL, stance HL, swing HR, stance HR). Not
  y = max(x, 0): y is flat 0 whenever a neuron is inhibited, and the PT-RNN fits 3.6x worse on it
  (docs/cpg.md).

Speed: all time constants are multiplied by one time scale c(t) (the period is proportional to T at a
fixed τ/T, §2.2), chosen so the cycle period follows `PeriodModel.period(v(t))`. Gait blend: A(t) =
(1 − σ_s(v − v_T)) A1 + σ_s(v − v_T) A2 (eqs. 14–16). Start-up: for the first three cycles the tonic
input of the phase neurons is a square wave that is 1 in each leg's nominal quarter of the cycle and
0 elsewhere, which selects the leg ordering (§3.2.1). The design constants we had to choose are in
`PGCPGDesign` and docs/cpg.md; `calibration.py` maps gaits to connection strengths and back.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from catgait_core.cpg.matsuoka import DT
from catgait_core.rover import LEG_NAMES

LEGS: tuple[str, ...] = LEG_NAMES  # one neuron per leg, in the rover's leg order
N_PHASE = 4
N_NEURONS = 12
# Lateral-sequence walk: touchdown order FL 0, HR 0.25, FR 0.5, HL 0.75 (the diagonal sequence rolled
# this narrow rover over).
LATERAL_SEQUENCE: tuple[int, ...] = (0, 3, 1, 2)
LATERAL_SEQUENCE_PHASES: tuple[float, ...] = (0.0, 0.5, 0.75, 0.25)  # per leg FL, FR, HL, HR
OFF_DIAGONAL: tuple[tuple[int, int], ...] = tuple((i, j) for i in range(4) for j in range(4) if i != j)


def swing_index(leg: int) -> int:
    return N_PHASE + 2 * leg


def stance_index(leg: int) -> int:
    return N_PHASE + 2 * leg + 1


@dataclass(frozen=True)
class PGCPGDesign:
    """Fixed constants of the PG-CPG: everything the thesis leaves open and the genome does not hold.

    Values were chosen by sweeps (docs/cpg.md): a stable lateral-sequence rotation whose quarter
    durations follow the eq. 13 skews over 0.1–0.4 of a cycle, and duty pairs that lock 1:1 to the
    phase layer over duty factors ≈ 0.6–0.94.
    """

    phase_T: float = 0.025  # s, at time scale 1 (Fig. 4/5 constants)
    phase_tau: float = 0.24
    phase_b: float = 2.5
    a_successor: float = 1.0  # A0: inhibition of a phase neuron by the one just before it in order
    a_other: float = 2.5  # A0: every other phase-layer inhibition
    duty_T: float = 0.030  # s, duty pairs 20 % slower than the phase neurons, same τ/T = 4.8
    duty_tau: float = 0.144
    b_swing: float = 6.0  # strong fatigue keeps swing bursts short (duty factors up to ~0.9)
    b_stance: float = 2.5
    a_pair: float = 2.0  # duty pair: a_stance<-swing = a_pair - δ, a_swing<-stance = a_pair + δ
    pattern_weight: float = 0.6  # stance_k inhibited by the phase neuron of the previous leg (§3.2.1)
    swing_weight: float = 3.0  # swing_k inhibited by leg k's own phase neuron (our addition)
    order: tuple[int, ...] = LATERAL_SEQUENCE
    startup_phases: tuple[float, ...] = LATERAL_SEQUENCE_PHASES
    startup_cycles: float = 3.0
    unit_period: float = 0.28  # s, approx. period at time scale 1 (only a first guess; see below)
    # calibration (`calibration.calibrate_gait`): duty targets are clipped into `duty_range`, duty skews
    # kept in `duty_skew_range`, and the first guess is duty ≈ duty_guess[0] + duty_guess[1] δ
    duty_range: tuple[float, float] = (0.62, 0.90)
    duty_skew_range: tuple[float, float] = (-0.6, 1.95)
    duty_guess: tuple[float, float] = (0.705, 0.09)

    def previous_leg(self, leg: int) -> int:
        position = self.order.index(leg)
        return self.order[(position - 1) % len(self.order)]

    def neuron_T(self) -> npt.NDArray[np.float64]:
        out: npt.NDArray[np.float64] = np.r_[np.full(N_PHASE, self.phase_T), np.full(8, self.duty_T)]
        return out

    def neuron_tau(self) -> npt.NDArray[np.float64]:
        out: npt.NDArray[np.float64] = np.r_[np.full(N_PHASE, self.phase_tau), np.full(8, self.duty_tau)]
        return out

    def neuron_b(self) -> npt.NDArray[np.float64]:
        out: npt.NDArray[np.float64] = np.r_[np.full(N_PHASE, self.phase_b), np.tile([self.b_swing, self.b_stance], 4)]
        return out


DEFAULT_DESIGN = PGCPGDesign()
# The duty generator with a symmetric fatigue pair (b_swing = b_stance = 2.5, the Fig. 5 value): with the
# pattern connections it locks 1:1 from duty ≈ 0.37 to 0.86 at equal quarters (docs/cpg.md §2), which
# holds the fast gaits' duty factors (0.44–0.60) that the default's short swing bursts cannot. A genome
# says which generator it was calibrated for (`duty_generator`); the default stays the one every genome
# before it was calibrated with, so those evaluate bit-identically.
WIDE_DUTY_DESIGN = PGCPGDesign(
    b_swing=2.5, duty_range=(0.40, 0.85), duty_skew_range=(-1.9, 1.9), duty_guess=(0.62, 0.125)
)
DUTY_GENERATORS: dict[str, PGCPGDesign] = {"narrow": DEFAULT_DESIGN, "wide": WIDE_DUTY_DESIGN}
DEFAULT_DUTY_GENERATOR = "narrow"


def design_named(duty_generator: str) -> PGCPGDesign:
    """The PG-CPG design of a duty generator name ("narrow", the default, or "wide"); ValueError else."""
    try:
        return DUTY_GENERATORS[duty_generator]
    except (KeyError, TypeError):
        raise ValueError(
            f"duty_generator must be one of {', '.join(sorted(DUTY_GENERATORS))}, got {duty_generator!r}"
        ) from None


@dataclass(frozen=True)
class PeriodModel:
    """Cycle period for a commanded speed, from the stride lengths of two anchor gaits.

    Stride length λ is interpolated linearly in v between the anchors and held constant outside them
    (the thesis's Fig. 13 shows λ saturating with speed); the period is λ(v) / v. At an anchor speed
    the period is exactly that gait's λ/V, which the PT-RNN initialisation needs.
    """

    speeds: tuple[float, float]
    periods: tuple[float, float]
    min_speed: float = 0.05  # m/s, floor so a standing start does not ask for an infinite period

    def __post_init__(self) -> None:
        if not (0 < self.speeds[0] < self.speeds[1]) or min(self.periods) <= 0:
            raise ValueError(f"need 0 < v1 < v2 and positive periods, got {self.speeds}, {self.periods}")

    def stride(self, speed: np.ndarray | float) -> np.ndarray:
        v1, v2 = self.speeds
        lam1, lam2 = v1 * self.periods[0], v2 * self.periods[1]
        return np.interp(np.asarray(speed, dtype=np.float64), [v1, v2], [lam1, lam2])

    def period(self, speed: np.ndarray | float) -> np.ndarray:
        v = np.maximum(np.asarray(speed, dtype=np.float64), self.min_speed)
        return self.stride(v) / v


def phase_matrix_from_skews(delta: npt.ArrayLike, design: PGCPGDesign = DEFAULT_DESIGN) -> npt.NDArray[np.float64]:
    """Phase-layer connections A = A0 + [δ_i − δ_j] (eq. 13); δ (..., 4) -> A (..., 4, 4).

    A larger δ_i makes leg i's neuron more inhibited by, and less inhibiting to, the others, so its
    in-phase quarter shortens. Adding a constant to all δ changes nothing (3 effective degrees of
    freedom = 3 phase offsets). A0 inhibits a neuron less from its predecessor in the ordering, which
    makes the chosen ordering robust to the skews (a uniform A0 drifts into other patterns).
    """
    delta = np.asarray(delta, dtype=np.float64)
    A0 = np.full((4, 4), design.a_other)
    for leg in range(4):
        A0[leg, design.previous_leg(leg)] = design.a_successor
    A: npt.NDArray[np.float64] = A0 + delta[..., :, None] - delta[..., None, :]
    A[..., range(4), range(4)] = 0.0
    return A


def phase_entries(A_phase: np.ndarray) -> np.ndarray:
    """The 12 off-diagonal entries of (..., 4, 4) phase matrices, row-major (genome order)."""
    rows, cols = zip(*OFF_DIAGONAL, strict=True)
    return np.asarray(A_phase)[..., list(rows), list(cols)]


def phase_matrix(entries: np.ndarray) -> np.ndarray:
    """Inverse of `phase_entries`: (..., 12) -> (..., 4, 4) with a zero diagonal (eq. 5)."""
    entries = np.asarray(entries, dtype=np.float64)
    A = np.zeros((*entries.shape[:-1], 4, 4))
    rows, cols = zip(*OFF_DIAGONAL, strict=True)
    A[..., list(rows), list(cols)] = entries
    return A


def duty_entries_from_skews(delta: np.ndarray, design: PGCPGDesign = DEFAULT_DESIGN) -> np.ndarray:
    """Duty-pair connections from skews (eq. 6 form): δ (..., 4) -> (..., 4, 2).

    Entry [k, 0] = a_stance<-swing = a_pair − δ_k, entry [k, 1] = a_swing<-stance = a_pair + δ_k; a
    larger δ_k lengthens stance, i.e. raises the duty factor.
    """
    delta = np.asarray(delta, dtype=np.float64)
    return np.stack([design.a_pair - delta, design.a_pair + delta], axis=-1)


def connection_matrix(phase12: np.ndarray, duty8: np.ndarray, design: PGCPGDesign = DEFAULT_DESIGN) -> np.ndarray:
    """Full (..., 12, 12) A from 12 phase entries and 8 duty entries, plus the pattern connections."""
    phase12 = np.asarray(phase12, dtype=np.float64)
    duty = np.asarray(duty8, dtype=np.float64).reshape(*phase12.shape[:-1], 4, 2)
    A = np.zeros((*phase12.shape[:-1], N_NEURONS, N_NEURONS))
    A[..., :N_PHASE, :N_PHASE] = phase_matrix(phase12)
    for leg in range(4):
        w, s = swing_index(leg), stance_index(leg)
        A[..., s, w] = duty[..., leg, 0]
        A[..., w, s] = duty[..., leg, 1]
        A[..., s, design.previous_leg(leg)] = design.pattern_weight
        A[..., w, leg] = design.swing_weight
    return A


def blend_weight(speed: npt.ArrayLike, v_transition: npt.ArrayLike, rate: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """σ_s(v − v_T) of eq. 16 (a logistic; written with tanh so it never overflows)."""
    z = np.asarray(rate) * (np.asarray(speed) - np.asarray(v_transition))
    sigma: npt.NDArray[np.float64] = 0.5 * (1.0 + np.tanh(0.5 * z))
    return sigma


def startup_input(cycle_phase: np.ndarray, design: PGCPGDesign = DEFAULT_DESIGN) -> np.ndarray:
    """Tonic input s of the phase neurons for a batch at one step: cycle_phase (B,) -> (B, 4).

    During the first `startup_cycles` cycles, 1 inside each leg's nominal quarter-cycle window and 0
    outside it (a square wave); afterwards s = 1 (steady state, §3.2.1).
    """
    offsets = np.asarray(design.startup_phases)
    inside = np.mod(cycle_phase[:, None] - offsets[None, :], 1.0) < 0.25
    square = np.where(inside, 1.0, 0.0)
    return np.where(cycle_phase[:, None] < design.startup_cycles, square, 1.0)


@dataclass
class PGCPGTrace:
    """States of every neuron over a trial: x (B, n_steps, 12), and the time scale c (B, n_steps)."""

    x: np.ndarray
    time_scale: np.ndarray
    dt: float = DT
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def pattern(self) -> np.ndarray:
        """The PT-RNN input x(t): states of the 8 duty-generator neurons, (B, n_steps, 8)."""
        return self.x[..., N_PHASE:]

    @property
    def outputs(self) -> npt.NDArray[np.float64]:
        """Neuron outputs y = max(x, 0) of all 12 neurons (eq. 4), (B, n_steps, 12)."""
        y: npt.NDArray[np.float64] = np.maximum(self.x, 0.0)
        return y


def integrate(
    A1: np.ndarray,
    A2: np.ndarray,
    sigma: np.ndarray,
    time_scale: np.ndarray,
    cycle_phase: np.ndarray,
    design: PGCPGDesign = DEFAULT_DESIGN,
    n_neurons: int = N_NEURONS,
    dt: float = DT,
) -> np.ndarray:
    """Euler-integrate the blended network (eqs. 14–15) from rest; return x (B, n_steps, n_neurons).

    A1, A2 (B, n, n); sigma, time_scale, cycle_phase (B, n_steps). `n_neurons` = 4 runs the phase
    layer alone (it does not depend on layer 2), which is how periods are measured cheaply.
    """
    batch, n_steps = sigma.shape
    T0 = design.neuron_T()[:n_neurons]
    tau0 = design.neuron_tau()[:n_neurons]
    b = design.neuron_b()[:n_neurons]
    x = np.zeros((batch, n_neurons))
    f = np.zeros((batch, n_neurons))
    s = np.ones((batch, n_neurons))
    blended = bool(np.any(sigma != sigma[:, :1]))
    # A(t) y = A1 y + σ(t) (A2 − A1) y (eq. 15): two small products instead of re-blending A each step
    A = A1 if blended else A1 + sigma[:, 0, None, None] * (A2 - A1)
    dA = A2 - A1
    out = np.empty((batch, n_steps, n_neurons))
    startup_steps = int(np.max(np.sum(cycle_phase < design.startup_cycles, axis=1)))
    for k in range(n_steps):
        if k <= startup_steps:
            s[:, :N_PHASE] = startup_input(cycle_phase[:, k], design)
        c = time_scale[:, k, None]
        y = np.maximum(x, 0.0)[..., None]
        inhibition = np.matmul(A, y)[..., 0]
        if blended:
            inhibition += sigma[:, k, None] * np.matmul(dA, y)[..., 0]
        y = y[..., 0]
        x, f = x + (dt / (c * T0)) * (s - x - inhibition - b * f), f + (dt / (c * tau0)) * (y - f)
        out[:, k] = x
    return out


@dataclass(frozen=True)
class CPGParams:
    """The 42 PG-CPG genes of a batch: two gaits (12 phase + 8 duty entries each), v_T and rate."""

    phase1: np.ndarray  # (B, 12) slower gait, phase-layer A entries (row-major off-diagonal)
    duty1: np.ndarray  # (B, 8) slower gait, per leg (a_stance<-swing, a_swing<-stance)
    phase2: np.ndarray  # (B, 12) faster gait
    duty2: np.ndarray  # (B, 8)
    v_transition: np.ndarray  # (B,) m/s, v_T of eq. 15
    blend_rate: np.ndarray  # (B,) 1/(m/s), s of eq. 16

    @property
    def batch(self) -> int:
        return int(np.asarray(self.v_transition).shape[0])

    def matrices(self, design: PGCPGDesign = DEFAULT_DESIGN) -> tuple[np.ndarray, np.ndarray]:
        """Full 12 x 12 connection matrices (A1, A2), each (B, 12, 12)."""
        return (
            connection_matrix(self.phase1, self.duty1, design),
            connection_matrix(self.phase2, self.duty2, design),
        )


def cycle_phase_of(period: np.ndarray, dt: float = DT) -> np.ndarray:
    """Cycles elapsed at the start of each step, ∫ dt / P(t): drives the start-up square wave."""
    increments = dt / period
    return np.cumsum(increments, axis=-1) - increments


def mean_onset_period(margin: np.ndarray, dt: float = DT) -> float:
    """Mean period (s) between upward zero crossings of `margin` (n_steps,), nan if < 3 crossings.

    Crossing times are interpolated linearly between steps, so a few cycles give sub-step accuracy.
    """
    up = np.flatnonzero((margin[:-1] <= 0.0) & (margin[1:] > 0.0))
    if up.size < 3:
        return float("nan")
    times = up + margin[up] / (margin[up] - margin[up + 1])
    return float((times[-1] - times[0]) * dt / (times.size - 1))


def unit_periods(
    A_phase: np.ndarray,
    target_period: np.ndarray,
    design: PGCPGDesign = DEFAULT_DESIGN,
    settle_cycles: float = 3.0,
    measure_cycles: float = 5.0,
    dt: float = DT,
) -> np.ndarray:
    """Period per unit time scale of each phase layer (B, 4, 4), measured near `target_period` (B,).

    Measured at the time scale that gives roughly the target period, so the explicit-Euler error
    (about ±1 % between time scales 0.5 and 4) is the one the real run will have. nan = no rhythm.
    """
    target_period = np.asarray(target_period, dtype=np.float64)
    scale = target_period / design.unit_period
    cycles = design.startup_cycles + settle_cycles + measure_cycles
    n_steps = int(np.ceil(cycles * target_period.max() / dt))
    batch = A_phase.shape[0]
    time_scale = np.repeat(scale[:, None], n_steps, axis=1)
    phase = cycle_phase_of(np.repeat(target_period[:, None], n_steps, axis=1), dt)
    sigma = np.zeros((batch, n_steps))
    x = integrate(A_phase, A_phase, sigma, time_scale, phase, design, n_neurons=N_PHASE, dt=dt)
    margin = x[..., 0] - np.max(x[..., 1:], axis=-1)  # > 0 while FL's neuron is in phase
    out = np.full(batch, np.nan)
    for j in range(batch):
        start = int(np.ceil((design.startup_cycles + settle_cycles) * target_period[j] / dt))
        stop = int(np.ceil(cycles * target_period[j] / dt))
        out[j] = mean_onset_period(margin[j, start:stop], dt) / scale[j]
    return out


def generate_pattern(
    params: CPGParams,
    speed: np.ndarray,
    period_model: PeriodModel,
    design: PGCPGDesign = DEFAULT_DESIGN,
    match_period: bool = True,
    dt: float = DT,
) -> PGCPGTrace:
    """Run the PG-CPG of every genome in `params` for a speed profile sampled every `dt`.

    speed: (n_steps,) shared or (B, n_steps). With `match_period`, each genome's rhythm is measured
    once at both anchor speeds of `period_model` (a short phase-layer-only run) and the time scale
    is corrected so the realised period equals `period_model.period(v)` at the anchors exactly and
    follows it in between (linear in σ). A genome with no rhythm keeps the nominal time scale and is
    flagged in `trace.meta["rhythmic"]`.
    """
    batch = params.batch
    speed = np.broadcast_to(np.asarray(speed, dtype=np.float64), (batch, np.shape(speed)[-1]))
    v_t = np.asarray(params.v_transition, dtype=np.float64)[:, None]
    rate = np.asarray(params.blend_rate, dtype=np.float64)[:, None]
    # row by row: a transcendental ufunc rounds its SIMD body and scalar tail differently, so one
    # call over the whole batch would make a genome's σ depend on its position in the batch
    sigma = np.stack([blend_weight(speed[j], v_t[j], rate[j]) for j in range(batch)])
    target_period = period_model.period(speed)
    A1, A2 = params.matrices(design)
    rhythmic = np.ones(batch, dtype=bool)
    unit_period = np.full_like(sigma, design.unit_period)
    if match_period:
        anchor_sigma = [
            np.array([blend_weight(v, v_t[j, 0], rate[j, 0]) for j in range(batch)]) for v in period_model.speeds
        ]
        anchor_A = np.concatenate([A1 + s[:, None, None] * (A2 - A1) for s in anchor_sigma])
        anchor_P = np.concatenate([np.full(batch, p) for p in period_model.periods])
        measured = unit_periods(anchor_A[:, :N_PHASE, :N_PHASE], anchor_P, design, dt=dt)
        p1, p2 = measured[:batch], measured[batch:]
        rhythmic = np.isfinite(p1) & np.isfinite(p2)
        p1 = np.where(rhythmic, p1, design.unit_period)
        p2 = np.where(rhythmic, p2, design.unit_period)
        s1, s2 = anchor_sigma
        span = s2 - s1
        safe = np.abs(span) > 1e-9
        w = np.where(safe[:, None], (sigma - s1[:, None]) / np.where(safe, span, 1.0)[:, None], 0.5)
        unit_period = p1[:, None] + w * (p2 - p1)[:, None]
        unit_period = np.maximum(unit_period, 0.1 * design.unit_period)
    time_scale = target_period / unit_period
    phase = cycle_phase_of(target_period, dt)
    x = integrate(A1, A2, sigma, time_scale, phase, design, dt=dt)
    return PGCPGTrace(x=x, time_scale=time_scale, dt=dt, meta={"rhythmic": rhythmic, "sigma": sigma})
