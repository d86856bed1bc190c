"""Initialise a CPG + GRU genome from two fixed-speed gaits and reproduce the thesis's Fig. 14 and 15.

    .venv/bin/python scripts/cpg_init_figures.py [--genomes A.json B.json] [--epochs 1000] [--budget 60] [--out DIR]

Without --genomes it uses the reference walk (0.3 m/s, β = 0.8) and a faster variant of it (0.5 m/s,
λ = 0.4 m, β = 0.7). A genome file holds the 43 fixed-speed values as {"x": [...]} or
{"variables": {name: value}} (the `catgait evaluate` formats), or as a bare list. Writes
fig14_init_loss.png (ℓθ vs epoch), fig15_trajectories.png (fixed-speed vs reproduced joint angles),
cpg_gru_init.json (the 2407-gene genome with its period model) and init_summary.json.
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

from catgait_core import genome as fixed_genome
from catgait_core.cpg import genome as cg
from catgait_core.cpg.init import InitConfig, InitResult, initialise
from catgait_core.reference import reference_params

JOINTS = ("hip", "knee", "ankle")
THESIS_GA_LOSS = 0.5  # Fig. 14: ≈ 0.5 after 10 000 GA generations (≈ 10 min)


def load_fixed_genome(path: Path) -> np.ndarray:
    data = json.loads(path.read_text())
    if isinstance(data, dict) and "variables" in data:
        return fixed_genome.from_mapping(data["variables"])
    if isinstance(data, dict):
        data = data.get("x")
    x = np.asarray(data, dtype=np.float64)
    if x.shape != (fixed_genome.N_VAR,):
        raise ValueError(f"{path}: a fixed-speed genome has {fixed_genome.N_VAR} values, got shape {x.shape}")
    return x


def default_genomes() -> tuple[np.ndarray, np.ndarray]:
    slow = reference_params()
    fast = replace(slow, speed=0.5, stride_length=0.4, duty=np.full(4, 0.7))
    return fixed_genome.encode(slow), fixed_genome.encode(fast)


def figure14(result: InitResult, out: Path) -> None:
    cpu, epoch, loss = (np.array(v) for v in zip(*result.history, strict=True))
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(epoch, loss, lw=1.2, label="Adam + truncated BPTT (this work)")
    ax.axhline(THESIS_GA_LOSS, ls="--", color="gray", lw=0.8, label="thesis GA after 10 000 generations")
    ax.axhline(0.05, ls=":", color="tab:green", lw=0.8, label="goal 0.05")
    ax.set(xlabel="epoch (one update over both whole trials)", ylabel="loss ℓθ", yscale="log")
    top = ax.secondary_xaxis("top", functions=(lambda e: np.interp(e, epoch, cpu), lambda s: np.interp(s, cpu, epoch)))
    top.set_xlabel("CPU seconds (one core)")
    ax.set_title(f"Fig. 14 — PT-RNN initialisation: final ℓθ = {result.loss:.3f}", fontsize=10)
    ax.grid(alpha=0.4, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fig14_init_loss.png", dpi=110)
    plt.close(fig)


def figure15(result: InitResult, out: Path) -> None:
    assert result.reproduced is not None
    fig, axes = plt.subplots(3, 4, figsize=(14, 7.5), sharex="col")
    for col, (gait_index, leg) in enumerate([(0, 0), (0, 2), (1, 0), (1, 2)]):
        gait = result.gaits[gait_index]
        steps = int(round(4 * gait.period / 1e-3))  # the last four cycles of the trial
        time = np.arange(gait.joints.shape[0])[-steps:] * 1e-3
        for row in range(3):
            j = 3 * leg + row
            ax = axes[row, col]
            ax.plot(time, gait.joints[-steps:, j], lw=1.4, label="optimised θ*")
            ax.plot(time, result.reproduced[gait_index, -steps:, j], lw=1.0, ls="--", label="PT-RNN θ")
            if col == 0:
                ax.set_ylabel(f"{JOINTS[row]} q (rad)")
            if row == 0:
                ax.set_title(f"{gait.speed:.2f} m/s, {'FL' if leg == 0 else 'HL'}", fontsize=10)
            if row == 2:
                ax.set_xlabel("Time (s)")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Fig. 15 — fixed-speed joint trajectories and their PT-RNN reproduction (end of the 8 s trial)")
    fig.tight_layout()
    fig.savefig(out / "fig15_trajectories.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--genomes", nargs=2, type=Path, metavar=("A.json", "B.json"))
    parser.add_argument("--budget", type=float, default=60.0, help="CPU-second cap for the whole initialisation")
    parser.add_argument("--epochs", type=int, default=InitConfig.max_epochs, help="epochs (the deterministic limit)")
    parser.add_argument("--seconds", type=float, default=8.0, help="trial length T of eq. 17")
    parser.add_argument("--out", type=Path, default=Path("artifacts/figures"))
    args = parser.parse_args(argv)
    genomes = tuple(load_fixed_genome(p) for p in args.genomes) if args.genomes else default_genomes()
    result = initialise(*genomes, InitConfig(seconds=args.seconds, time_budget=args.budget, max_epochs=args.epochs))
    args.out.mkdir(parents=True, exist_ok=True)
    figure14(result, args.out)
    figure15(result, args.out)
    (args.out / "cpg_gru_init.json").write_text(json.dumps(cg.to_dict(result.genome, result.period_model)) + "\n")
    summary = {
        "loss": result.loss,
        "fit_cpu_seconds": result.fit_seconds,
        "epochs": len(result.history),
        "speeds": list(result.period_model.speeds),
        "periods": list(result.period_model.periods),
        "calibration_errors": [c.error for c in result.calibrations],
    }
    (args.out / "init_summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
