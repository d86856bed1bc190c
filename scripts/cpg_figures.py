"""Reproduce the thesis's Fig. 4 and Fig. 5 (Matsuoka half-centre) and plot a PG-CPG pattern.

    .venv/bin/python scripts/cpg_figures.py [--out artifacts/figures] [--quick]

Writes fig4_matsuoka.png (4a single neuron, 4b–d half-centre settling to phase ratios 0.5 / 0.6 /
0.65 from random states), fig5_phase_ratio.png (phase ratio vs skew δ for τ = 0.24 and 1.00 with the
linear region marked), pgcpg_pattern.png (the 8 PG-CPG outputs and the gait they encode) and
cpg_figures.json with the measured numbers.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from catgait_core.cpg import matsuoka as mo
from catgait_core.cpg.calibration import calibrate_gait, read_gait
from catgait_core.cpg.pgcpg import LEGS, CPGParams, PeriodModel, generate_pattern

FIG4_SKEWS = {"b": 0.0, "c": 0.5, "d": 0.75}  # δ giving phase ratios 0.5, 0.6, 0.65 (Fig. 5a)
FIG4_WINDOWS = {"b": (0.0, 2.0), "c": (2.0, 4.0), "d": (2.0, 4.0)}  # s, the thesis's time axes


def linear_region(deltas: np.ndarray, ratios: np.ndarray, tol: float = 0.01) -> tuple[float, float, float]:
    """(slope, intercept, half-width): line fitted on |δ| <= 0.3, widened while within `tol`."""
    core = np.abs(deltas) <= 0.3 + 1e-9
    slope, intercept = np.polyfit(deltas[core], ratios[core], 1)
    off = np.abs(ratios - (slope * deltas + intercept))
    half = 0.0
    for d in np.sort(np.unique(np.abs(deltas))):
        inside = np.abs(deltas) <= d + 1e-9
        if np.all(off[inside] < tol):
            half = float(d)
        else:
            break
    return float(slope), float(intercept), half


def figure4(out: Path, seed: int) -> dict[str, float]:
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5))
    # (a) single neuron with a slow sinusoidal input: the output follows s/(1 + b) with a high-pass lead
    t = np.arange(0, 20.0, mo.DT)
    s = 1.0 + np.sin(2 * np.pi * t / 7.0)
    x = mo.simulate(np.zeros((1, 1, 1)), t.size, np.zeros((1, 1)), s=lambda k: s[k]).reshape(-1)
    ax = axes[0, 0]
    ax.plot(t, s, label="s(t)")
    ax.plot(t, np.maximum(x, 0.0), label="y(t)")
    ax.set(title="(a) Single neuron", xlabel="Time (s)")
    ax.legend(loc="center left")
    measured: dict[str, float] = {}
    rng = np.random.default_rng(seed)
    for ax, (panel, delta) in zip(axes.flat[1:], FIG4_SKEWS.items(), strict=True):
        x0, f0 = mo.random_initial_state(1, 2, rng)
        t0, t1 = FIG4_WINDOWS[panel]
        n = int(round(12.0 / mo.DT))
        trace = mo.simulate(mo.half_centre_matrix(delta), n, x0, f0)[:, 0]
        stats = mo.cycle_stats(trace, 0, skip=int(round(6.0 / mo.DT)))
        measured[f"fig4{panel}_phase_ratio"] = stats.phase_ratio
        measured[f"fig4{panel}_period_s"] = stats.period
        k0, k1 = int(round(t0 / mo.DT)), int(round(t1 / mo.DT))
        time = np.arange(k0, k1) * mo.DT
        ax.plot(time, np.maximum(trace[k0:k1, 0], 0.0), label="y1")
        ax.plot(time, np.maximum(trace[k0:k1, 1], 0.0), label="y2")
        ax.set(title=f"({panel}) δ = {delta:.2f}: phase ratio {stats.phase_ratio:.3f}", xlabel="Time (s)")
    fig.suptitle("Fig. 4 — Matsuoka oscillator (T = 0.025 s, τ = 0.24 s, b = 2.5, a0 = 1.5, s = 1)")
    fig.tight_layout()
    fig.savefig(out / "fig4_matsuoka.png", dpi=110)
    plt.close(fig)
    return measured


def figure5(out: Path, n_skews: int, seed: int) -> dict[str, float]:
    deltas = np.linspace(-1.0, 1.0, n_skews)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    measured: dict[str, float] = {}
    for ax, tau in zip(axes, (0.24, 1.00), strict=True):
        constants = replace(mo.DEFAULT_CONSTANTS, tau=tau)
        ratios, _ = mo.half_centre_sweep(deltas, constants, duration=30.0, settle=12.0, seed=seed)
        slope, intercept, half = linear_region(deltas, ratios)
        ax.plot(deltas, ratios, lw=1.6)
        ax.axvspan(-half, half, color="tab:green", alpha=0.12, label=f"linear region |δ| ≤ {half:.2f}")
        ax.plot(deltas, slope * deltas + intercept, "--", color="gray", lw=0.8, label=f"slope {slope:.3f}")
        ax.set(title=f"({'a' if tau < 0.5 else 'b'}) τ = {tau:.2f}", xlabel="Skew", ylabel="Phase Ratio")
        ax.set(xlim=(-1, 1), ylim=(0, 1.0))
        ax.grid(alpha=0.5)
        ax.legend(loc="upper left", fontsize=8)
        key = f"tau_{tau:.2f}"
        measured[f"fig5_{key}_slope"] = slope
        measured[f"fig5_{key}_linear_half_width"] = half
        measured[f"fig5_{key}_ratio_at_-1"] = float(ratios[0])
        measured[f"fig5_{key}_ratio_at_+1"] = float(ratios[-1])
    fig.suptitle("Fig. 5 — phase ratio vs skew δ (a12 = 1.5 − δ, a21 = 1.5 + δ)")
    fig.tight_layout()
    fig.savefig(out / "fig5_phase_ratio.png", dpi=110)
    plt.close(fig)
    return measured


def pattern_figure(out: Path) -> dict[str, float]:
    """A lateral-sequence walk (β = 0.8) blended into a faster gait over a 1 -> 2 m/s ramp."""
    slow = calibrate_gait(np.array([0.5, 0.75, 0.25]), np.full(4, 0.8), period=0.36)
    fast = calibrate_gait(np.array([0.45, 0.70, 0.20]), np.array([0.70, 0.70, 0.72, 0.72]), period=0.26)
    params = CPGParams(
        phase1=slow.phase12[None],
        duty1=slow.duty8[None],
        phase2=fast.phase12[None],
        duty2=fast.duty8[None],
        v_transition=np.array([1.5]),
        blend_rate=np.array([20.0]),
    )
    model = PeriodModel(speeds=(1.15, 1.87), periods=(0.36, 0.26))
    speed = np.linspace(1.0, 2.0, 8000)
    trace = generate_pattern(params, speed, model)
    time = np.arange(speed.size) * mo.DT
    fig, axes = plt.subplots(3, 1, figsize=(11, 7.5), sharex=True, gridspec_kw={"height_ratios": [3, 1.2, 1]})
    for leg, name in enumerate(LEGS):
        offset = 1.2 * (3 - leg)
        axes[0].plot(time, 0.35 * trace.pattern[0, :, 2 * leg] + offset, lw=0.8, color="tab:orange")
        axes[0].plot(time, 0.35 * trace.pattern[0, :, 2 * leg + 1] + offset, lw=0.8, color="tab:blue")
        axes[0].text(-0.25, offset + 0.2, name)
        stance = trace.x[0, :, 5 + 2 * leg] > trace.x[0, :, 4 + 2 * leg]
        axes[1].fill_between(time, 3 - leg, 3 - leg + 0.8, where=stance, color="k", step="mid", lw=0)
    axes[0].set(title="PG-CPG pattern x(t): duty-generator states (orange swing, blue stance)", yticks=[])
    axes[1].set(title="stance (black) per leg, top to bottom FL, FR, HL, HR", yticks=[])
    axes[2].plot(time, speed, label="v(t)")
    axes[2].plot(time, trace.meta["sigma"][0] + 1.0, label="1 + σ(v − v_T)")
    axes[2].set(xlabel="Time (s)")
    axes[2].legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "pgcpg_pattern.png", dpi=110)
    plt.close(fig)
    gait = read_gait(trace.x, 6500)
    return {
        "pattern_fast_end_duty_FL": float(gait.duty[0, 0]),
        "pattern_fast_end_phase_HR": float(gait.phase[0, 3]),
        "calibration_error_slow": slow.error,
        "calibration_error_fast": fast.error,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("artifacts/figures"))
    parser.add_argument("--quick", action="store_true", help="coarse δ grid, skip the PG-CPG figure")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    summary = figure4(args.out, args.seed)
    summary |= figure5(args.out, 21 if args.quick else 201, args.seed)
    if not args.quick:
        summary |= pattern_figure(args.out)
    (args.out / "cpg_figures.json").write_text(json.dumps(summary, indent=2) + "\n")
    for key, value in summary.items():
        print(f"{key:40s} {value:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
