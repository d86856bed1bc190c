"""Per-individual analysis for people: gait diagram, torques over a cycle, speed trace, replay frames.

All of it comes from re-running the individual's rollout with recording on (rollouts are
deterministic, so this reproduces exactly what the optimiser saw). The figures mirror the thesis:
footfalls with realised duty factors and phase offsets (Fig. 3), the joint torques of one leg over
one cycle after lift-off (Fig. 11) and body speed against the target (Fig. 16).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from catgait_core.metrics import debounce
from catgait_core.problems.base import Evaluation
from catgait_core.rollout import RolloutTrace
from catgait_core.rover import JOINT_NAMES, LEG_NAMES


def contact_intervals(trace: RolloutTrace, debounce_s: float = 0.03) -> dict[str, list[tuple[float, float]]]:
    """Stance intervals [t_start, t_end) of every toe, from debounced contacts."""
    dt_s = trace.dt * trace.sample_every
    out: dict[str, list[tuple[float, float]]] = {}
    for k, leg in enumerate(LEG_NAMES):
        c = debounce(trace.contacts[:, k], max(1, int(round(debounce_s / dt_s)))).astype(np.int8)
        edges = np.diff(np.concatenate([[0], c, [0]]))
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        out[leg] = [(round(float(a * dt_s), 4), round(float(b * dt_s), 4)) for a, b in zip(starts, ends, strict=True)]
    return out


def speed_trace(trace: RolloutTrace, window_s: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Body forward speed over time (moving-average of the x derivative over `window_s`)."""
    dt_s = trace.dt * trace.sample_every
    x = trace.base_x
    if x.size < 3:
        return np.zeros(0), np.zeros(0)
    v = np.gradient(x, dt_s)
    w = min(max(1, int(round(window_s / dt_s))), v.size)
    # moving average over valid samples only: edge-padding keeps the ends from dipping towards zero
    padded = np.pad(v, (w // 2, w - 1 - w // 2), mode="edge")
    v_smooth = np.convolve(padded, np.ones(w) / w, mode="valid")
    return np.arange(x.size) * dt_s, v_smooth


def torque_cycle(trace: RolloutTrace, leg: int, period: float, warmup_s: float = 1.0) -> dict[str, Any]:
    """Torques of the three joints of `leg` over one cycle starting at a lift-off (PEP), as Fig. 11."""
    assert trace.torques is not None, "record the rollout to get torques"
    dt_s = trace.dt * trace.sample_every
    c = debounce(trace.contacts[:, leg], max(1, int(round(0.03 / dt_s)))).astype(np.int8)
    liftoffs = (np.flatnonzero(np.diff(c) == -1) + 1) * trace.sample_every  # in physics steps
    n_cycle = int(round(period / trace.dt)) if np.isfinite(period) and period > 0 else 0
    after = [s for s in liftoffs if s * trace.dt >= warmup_s and s + n_cycle <= trace.torques.shape[0]]
    start = int(after[0]) if after else 0
    n_cycle = n_cycle or trace.torques.shape[0]
    seg = trace.torques[start : start + n_cycle, 3 * leg : 3 * leg + 3]
    step = max(1, seg.shape[0] // 400)  # at most ~400 points per curve
    return {
        "leg": LEG_NAMES[leg],
        "t_after_pep": (np.arange(0, seg.shape[0], step) * trace.dt).round(4).tolist(),
        "joints": {JOINT_NAMES[3 * leg + j]: seg[::step, j].round(5).tolist() for j in range(3)},
    }


def individual_report(evaluation: Evaluation, trace: RolloutTrace | None, target_speed: Any) -> dict[str, Any]:
    """JSON-able plots data for one individual. `target_speed` is a float or an array per sample."""
    report: dict[str, Any] = {"evaluation": evaluation.to_dict(), "simulated": trace is not None}
    if trace is None:
        return report
    t, v = speed_trace(trace)
    step = max(1, t.size // 500)
    target = np.broadcast_to(np.asarray(target_speed, dtype=float), t.shape) if t.size else np.zeros(0)
    report["speed"] = {"t": t[::step].round(4).tolist(), "v": v[::step].round(5).tolist(),
                       "target": target[::step].round(5).tolist()}
    report["footfalls"] = contact_intervals(trace)
    stride_frequency = evaluation.metrics.get("stride_frequency")
    period = 1.0 / stride_frequency if stride_frequency else np.nan
    report["torque_cycles"] = [torque_cycle(trace, k, period) for k in range(4)]
    report["duration"] = trace.steps * trace.dt
    return report
