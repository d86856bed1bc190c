"""Rollout-in-the-loop refinement of an initialised genome's joint offsets (docs/cpg.md §7.4).

The eq. 17 fit scores joint angles, but whether the rover walks is decided in the simulator, and an
open-loop gait is on a knife edge: a constant offset of half a degree per joint doubles Γ_T and tips
some walks over (`scripts/cpg_robustness.py`). So after the fit, the PT-RNN's 12 output biases (one
constant offset per joint target, the last 12 genes) are searched with a seeded (1 + λ) evolution
strategy whose fitness is the real cpg-gru rollout at each check speed; optionally (`gain_sigma`) each
joint's output row is scaled too (its amplitude about the offset). Everything else stays as fitted.
Deterministic: the candidates come from a generator seeded by `RefineConfig.seed`, the rollouts are
bit-reproducible, and the number of rollouts is fixed by the configuration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from catgait_core.cpg import genome as cg

N_OFFSETS = 12  # Linear(25 -> 12).bias: the last 12 genes of the genome
N_DENSE = 25  # Linear(25 -> 12).weight: the 300 genes before them, one row of 25 per joint


@dataclass(frozen=True)
class RefineConfig:
    iterations: int = 6  # ES generations; each costs `candidates` x len(speeds) rollouts
    candidates: int = 4  # λ
    sigma_deg: float = 1.0  # initial step per offset, degrees
    grow: float = 1.5  # step factor after a generation that improved (1/5-rule flavour: keep moving)
    shrink: float = 0.7  # step factor after one that did not
    seconds: float = 8.0  # trial length at each check speed
    seed: int = 0
    # also scale each joint's output row (its amplitude about the offset) by 1 + gain_sigma x N(0, 1)
    # per candidate (0: offsets only)
    gain_sigma: float = 0.0
    # on a ramp check, add this × (lateral drift beyond the cpg-gru limit) / limit to the score (0: off),
    # so the search can trade tracking for a feasible walk (docs/cpg.md §7.5)
    drift_weight: float = 0.0
    # per check (same order as the speeds), the Γ_T (objectives[0]) to hold, or None for none; with
    # torque_weight > 0 a check's Γ_T costs torque_weight × max(0, |ln(Γ_T / target)| − ln(1 +
    # torque_tolerance)), so the search can trade a little speed for a walk that pushes no harder than
    # its source gait (docs/cpg.md §7.6). Empty / 0: off, the score is as before.
    torque_targets: tuple[float | None, ...] = ()
    torque_weight: float = 0.0
    torque_tolerance: float = 0.2


@dataclass
class RefineResult:
    genome: np.ndarray
    score: float
    start_score: float
    offsets: np.ndarray  # (12,) rad added to the fitted output biases
    rollouts: int
    # per generation: the parent's score and per-speed rows after it, and the step for the next one
    history: list[dict[str, Any]] = field(default_factory=list)


def walk_score(rows: list[dict[str, Any]], drift_weight: float = 0.0, torque_weight: float = 0.0,
               torque_tolerance: float = 0.2) -> float:
    """Lower is better: 10 per fraction of a trial not walked, plus the relative mean-speed error (on a
    ramp: the RMS tracking error over the mean target speed), plus 0.1 ln Γ_T (scale-free across
    speeds), summed over the checks; with `drift_weight`, a ramp's sideways drift beyond its limit costs
    drift_weight per limit's worth; with `torque_weight`, a row's Γ_T further than a factor 1 +
    `torque_tolerance` from its `torque_target` costs torque_weight per unit of |ln ratio| beyond it."""
    total = 0.0
    for r in rows:
        walked = (r["fall_time"] if r["fall_time"] is not None else r["seconds"]) / r["seconds"]
        if "tracking_error" in r:
            speed_error = r["tracking_error"] / r["speed"]
        else:
            speed_error = abs(r["mean_speed"] / r["speed"] - 1.0)
        total += 10.0 * (1.0 - walked) + speed_error + 0.1 * math.log(max(r["torque"], 1e-9))
        if drift_weight > 0 and "drift_limit" in r:
            total += drift_weight * max(0.0, r["lateral_drift"] - r["drift_limit"]) / r["drift_limit"]
        if torque_weight > 0 and r.get("torque_target") is not None:
            ratio = abs(math.log(max(r["torque"], 1e-9) / r["torque_target"]))
            total += torque_weight * max(0.0, ratio - math.log(1.0 + torque_tolerance))
    return total


def _score(rows: list[dict[str, Any]], config: RefineConfig) -> float:
    return walk_score(rows, config.drift_weight, config.torque_weight, config.torque_tolerance)


Check = float | tuple[float, float]  # a constant speed, or a ramp (start, end) over the trial


def _rows(X: np.ndarray, problems: list[tuple[Check, Any]], seconds: float,
          torque_targets: tuple[float | None, ...] = ()) -> list[list[dict[str, Any]]]:
    """Per genome of X, one row per check (one batched controller call per check); a check with a
    torque target carries it in its row."""
    out: list[list[dict[str, Any]]] = [[] for _ in range(X.shape[0])]
    for c, (v, problem) in enumerate(problems):
        target = torque_targets[c] if c < len(torque_targets) else None
        for k, ev in enumerate(problem.evaluate_batch(X)):
            row = {"speed": v, "seconds": seconds, "fall_time": ev.metrics["fall_time"],
                   "mean_speed": float(ev.metrics["mean_speed"]), "torque": float(ev.objectives[0])}
            if isinstance(v, tuple):
                row.update(speed=0.5 * (v[0] + v[1]), ramp=list(v), tracking_error=float(ev.objectives[1]),
                           lateral_drift=float(ev.metrics["lateral_drift"]),
                           drift_limit=float(problem.config["max_lateral_drift"]))
            if target is not None:
                row["torque_target"] = float(target)
            out[k].append(row)
    return out


def refine_offsets(
    genome: np.ndarray, period_model: dict[str, Any], speeds: list[Check], config: RefineConfig = RefineConfig(),
    sim: dict[str, Any] | None = None, duty_generator: str = "narrow",
) -> RefineResult:
    """The genome with its 12 output offsets moved to where its walks at `speeds` (constant speeds, or
    (start, end) ramps) score best (`walk_score`); the fitted genome itself is the starting parent and is
    kept if nothing beats it."""
    from catgait_core import make_problem

    if len(config.torque_targets) not in (0, len(speeds)):
        raise ValueError(f"torque_targets has {len(config.torque_targets)} entries for {len(speeds)} checks")

    def ends(v: Check) -> tuple[float, float]:
        return (v[0], v[1]) if isinstance(v, tuple) else (v, v)

    problems = [(v, make_problem("cpg-gru", speed_start=ends(v)[0], speed_end=ends(v)[1], seconds=config.seconds,
                                 period_model=period_model, duty_generator=duty_generator,
                                 **({"sim": sim} if sim else {}))) for v in speeds]
    rng = np.random.default_rng(config.seed)
    parent = np.asarray(genome, dtype=np.float64).copy()
    (rows,) = _rows(parent[None], problems, config.seconds, config.torque_targets)
    best = _score(rows, config)
    start = best
    sigma = math.radians(config.sigma_deg)
    history: list[dict[str, Any]] = [{"generation": 0, "score": best, "sigma": sigma, "rows": rows}]
    rollouts = len(speeds)
    lo, hi = cg.bounds()
    for generation in range(1, config.iterations + 1):
        X = np.repeat(parent[None], config.candidates, axis=0)
        X[:, -N_OFFSETS:] += sigma * rng.standard_normal((config.candidates, N_OFFSETS))
        if config.gain_sigma > 0:
            out_rows = slice(X.shape[1] - N_OFFSETS * (N_DENSE + 1), X.shape[1] - N_OFFSETS)
            # the gain step follows the offset step's adaptation
            step = (sigma / math.radians(config.sigma_deg)) * config.gain_sigma
            scale = 1.0 + step * rng.standard_normal((config.candidates, N_OFFSETS))
            w = X[:, out_rows].reshape(-1, N_OFFSETS, N_DENSE) * scale[:, :, None]
            X[:, out_rows] = w.reshape(config.candidates, -1)
        X = np.clip(X, lo, hi)
        candidates = _rows(X, problems, config.seconds, config.torque_targets)
        scored = [(_score(r, config), k, r) for k, r in enumerate(candidates)]
        rollouts += config.candidates * len(speeds)
        score, k, candidate_rows = min(scored, key=lambda s: (s[0], s[1]))
        if score < best:
            best, parent, rows = score, X[k].copy(), candidate_rows
            sigma *= config.grow
        else:
            sigma *= config.shrink
        history.append({"generation": generation, "score": best, "sigma": sigma, "rows": rows})
    offsets = parent[-N_OFFSETS:] - np.asarray(genome, dtype=np.float64)[-N_OFFSETS:]
    return RefineResult(parent, best, start, offsets, rollouts, history)


__all__ = ["N_OFFSETS", "RefineConfig", "RefineResult", "refine_offsets", "walk_score"]
