"""Matsuoka oscillator networks (thesis §2.2, eqs. 2–6), integrated in batch with numpy.

    T dx/dt + x = s − A y − b ⊙ f        (2)   per-neuron fatigue b_i f_i (the thesis writes bᵀf
    τ df/dt + f = y                      (3)   but calls b "an n-dimensional vector ... for each
    y = max(x, 0)                        (4)   neuron": a scalar bᵀf would couple every neuron to
    a_ii = 0                             (5)   every fatigue, so we read it as Matsuoka's b_i f_i)

Integration is explicit Euler at dt = 1 ms: the controller runs at the simulator's 1 kHz (thesis §3.2),
so the discrete map *is* the model, and every calibration in this package uses the same map.
Everything is vectorised over a leading batch axis of independent networks.

The default constants reproduce the thesis's Fig. 4 and Fig. 5 (see docs/cpg.md): with T = 0.025 s,
τ = 0.24 s, b = 2.5, a0 = 1.5 and s = 1 the half-centre settles to phase ratios 0.50 / 0.60 / 0.65 at
δ = 0 / 0.5 / 0.75 with output amplitudes 0.51 / 0.53 / 0.38, as in Fig. 4b–d, and the δ sweep has the
shape of Fig. 5 for τ = 0.24 and τ = 1.00.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

DT = 1e-3  # s, the controller and simulator step (1 kHz)


@dataclass(frozen=True)
class MatsuokaConstants:
    """Neuron constants shared by a network (the thesis's Fig. 4/5 values, reconstructed)."""

    T: float = 0.025  # s, rise time constant of x
    tau: float = 0.24  # s, fatigue time constant
    b: float = 2.5  # fatigue strength
    a0: float = 1.5  # nominal mutual inhibition (eq. 6)
    s: float = 1.0  # steady tonic input


DEFAULT_CONSTANTS = MatsuokaConstants()


def euler_step(
    x: np.ndarray,
    f: np.ndarray,
    A: np.ndarray,
    s: np.ndarray | float,
    T: np.ndarray | float,
    tau: np.ndarray | float,
    b: np.ndarray | float,
    dt: float = DT,
) -> tuple[np.ndarray, np.ndarray]:
    """One explicit-Euler step of eqs. 2–4 for a batch: x, f (B, n); A (B, n, n) or (n, n).

    T, tau, b, s broadcast against (B, n), so time constants may differ per network and per neuron.
    """
    y = np.maximum(x, 0.0)
    inhibition = np.matmul(A, y[..., None])[..., 0]
    x_new = x + (dt / T) * (s - x - inhibition - b * f)
    f_new = f + (dt / tau) * (y - f)
    return x_new, f_new


def simulate(
    A: np.ndarray,
    n_steps: int,
    x0: np.ndarray,
    f0: np.ndarray | None = None,
    constants: MatsuokaConstants = DEFAULT_CONSTANTS,
    s: float | np.ndarray | Callable[[int], np.ndarray | float] | None = None,
    dt: float = DT,
) -> np.ndarray:
    """Integrate a batch of fixed-A networks; return the state trace x of shape (n_steps, B, n).

    `s` is a constant, an array broadcasting to (B, n), or a callable step -> input (for start-up
    signals). The trace holds x after each step; outputs are `np.maximum(trace, 0)` (eq. 4).
    """
    A = np.asarray(A, dtype=np.float64)
    x = np.array(x0, dtype=np.float64)
    f = np.zeros_like(x) if f0 is None else np.array(f0, dtype=np.float64)
    if x.ndim != 2 or A.shape[-1] != x.shape[1] or A.shape[-2] != x.shape[1]:
        raise ValueError(f"shapes do not match: A {A.shape}, x0 {x.shape} (want (B, n, n), (B, n))")
    trace = np.empty((n_steps, *x.shape))
    s_value = constants.s if s is None else s
    for k in range(n_steps):
        s_k = s_value(k) if callable(s_value) else s_value
        x, f = euler_step(x, f, A, s_k, constants.T, constants.tau, constants.b, dt)
        trace[k] = x
    return trace


def half_centre_matrix(delta: np.ndarray | float, a0: float = DEFAULT_CONSTANTS.a0) -> np.ndarray:
    """Connection matrices of skewed half-centre oscillators, eq. 6: a12 = a0 − δ, a21 = a0 + δ.

    Positive δ weakens neuron 2's inhibition of neuron 1 and strengthens the reverse, so neuron 1
    (index 0) is in phase for longer: its phase ratio grows with δ. Returns (B, 2, 2).
    """
    delta = np.atleast_1d(np.asarray(delta, dtype=np.float64))
    A = np.zeros((delta.size, 2, 2))
    A[:, 0, 1] = a0 - delta
    A[:, 1, 0] = a0 + delta
    return A


def random_initial_state(
    batch: int, n: int, rng: np.random.Generator, scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Random (x0, f0) in [0, scale): the 'random initial conditions' of Fig. 4b–d."""
    return rng.uniform(0.0, scale, (batch, n)), rng.uniform(0.0, scale, (batch, n))


def in_phase_onsets(active: np.ndarray) -> np.ndarray:
    """Indices k where a boolean series switches from False (at k − 1) to True (at k)."""
    active = np.asarray(active, dtype=bool)
    return np.flatnonzero(~active[:-1] & active[1:]) + 1


def leading_mask(x: np.ndarray, neuron: int) -> npt.NDArray[np.bool_]:
    """True where `neuron` is in phase: its state exceeds every other neuron's (§2.2).

    x has shape (n_steps, n). We compare states x rather than outputs y because several outputs
    sit at exactly 0 at once; the states are distinct, and x_i > x_j wherever y_i > y_j.
    """
    others = np.delete(x, neuron, axis=-1)
    leading: npt.NDArray[np.bool_] = x[..., neuron] > others.max(axis=-1)
    return leading


@dataclass(frozen=True)
class CycleStats:
    """Phase ratio and period of one neuron measured over whole cycles of a trace."""

    phase_ratio: float  # fraction of a cycle the neuron is in phase (nan if it does not cycle)
    period: float  # s, mean onset-to-onset time (nan if fewer than two whole cycles)
    n_cycles: int


def cycle_stats(x: np.ndarray, neuron: int = 0, skip: int = 0, dt: float = DT) -> CycleStats:
    """Measure phase ratio γ and period of `neuron` in a single-network trace x (n_steps, n).

    Only whole cycles (from one in-phase onset to a later one) after `skip` steps count, so the
    result does not depend on where the trace stops. A neuron that is always (never) in phase has
    γ = 1 (0) and period nan: the oscillation has collapsed, as at the ends of Fig. 5a.
    """
    active = leading_mask(np.asarray(x)[skip:], neuron)
    onsets = in_phase_onsets(active)
    if onsets.size < 3:
        return CycleStats(float(active.mean()), float("nan"), 0)
    whole = active[onsets[0] : onsets[-1]]
    n_cycles = onsets.size - 1
    return CycleStats(float(whole.mean()), float((onsets[-1] - onsets[0]) * dt / n_cycles), n_cycles)


def phase_ratio(x: np.ndarray, neuron: int = 0, skip: int = 0) -> float:
    """Fraction of a cycle `neuron` is in phase, over whole cycles of x (n_steps, n)."""
    return cycle_stats(x, neuron, skip).phase_ratio


def oscillation_period(x: np.ndarray, neuron: int = 0, skip: int = 0, dt: float = DT) -> float:
    """Mean cycle period (s) of `neuron`'s in-phase onsets in x (n_steps, n)."""
    return cycle_stats(x, neuron, skip, dt).period


def half_centre_sweep(
    deltas: np.ndarray,
    constants: MatsuokaConstants = DEFAULT_CONSTANTS,
    duration: float = 20.0,
    settle: float = 10.0,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Phase ratio and period of neuron 1 of a half-centre for each skew δ (Fig. 5), in one batch."""
    deltas = np.asarray(deltas, dtype=np.float64)
    x0, f0 = random_initial_state(deltas.size, 2, np.random.default_rng(seed))
    trace = simulate(half_centre_matrix(deltas, constants.a0), int(round(duration / DT)), x0, f0, constants)
    skip = int(round(settle / DT))
    stats = [cycle_stats(trace[:, j], 0, skip) for j in range(deltas.size)]
    return np.array([c.phase_ratio for c in stats]), np.array([c.period for c in stats])
