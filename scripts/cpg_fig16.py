"""Thesis Fig. 16: achieved body speed against the target speed over a ramp, for one or two genomes.

    .venv/bin/python scripts/cpg_fig16.py [GENOME.json ...] [--profile 0.3:0.5:8] [--out DIR]

Without a genome file it uses the shipped initialised genome (`catgait_core.cpg.anchors`) on a ramp
across its anchors (0.3 -> 0.5 m/s over 8 s). Each genome file is an `init-cpg` output (its period
model is used); two files are drawn side by side (e.g. initialised and optimised). Writes
fig16_speed.png and fig16_speed.json (the traces and fall times).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from catgait_core import make_problem
from catgait_core.cpg import anchors
from catgait_core.cpg import genome as cg
from service.cli.cpg_report import speed_panel


def speed_trace(x: np.ndarray, config: dict, start: float, end: float, seconds: float) -> dict:
    """One rollout on the ramp; `config` is the genome file's problem options (period model, duty generator)."""
    problem = make_problem("cpg-gru", speed_start=start, speed_end=end, seconds=seconds, **config)
    ev = problem.evaluate(x)
    trace = ev.metrics["speed_trace"]
    return {"dt": trace["dt"], "target": trace["target"], "achieved": trace["achieved"],
            "fall_time": ev.metrics["fall_time"], "fall_speed": ev.metrics["fall_speed"],
            "speed_error": float(ev.objectives[1]), "torque": float(ev.objectives[0])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("genomes", nargs="*", help="cpg-gru genome files (at most two)")
    ap.add_argument("--profile", default="0.3:0.5:8", help="V0:V1:SECONDS (default 0.3:0.5:8)")
    ap.add_argument("--out", default="artifacts/figures")
    args = ap.parse_args()
    if len(args.genomes) > 2:
        ap.error("at most two genome files")
    start, end, seconds = (float(v) for v in args.profile.split(":"))
    runs = []
    if args.genomes:
        for path in args.genomes:
            data = json.loads(Path(path).read_text())
            runs.append((Path(path).stem, cg.from_dict(data), cg.problem_config_of(data)))
    else:
        x, pm = anchors.initialised()
        runs.append(("initialised (shipped)", x, {"period_model": pm}))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(runs), figsize=(6.5 * len(runs), 4.2), squeeze=False)
    results = {}
    for ax, (label, x, pm) in zip(axes[0], runs, strict=True):
        r = speed_trace(x, pm, start, end, seconds)
        results[label] = r
        speed_panel(ax, r, label)
    fig.suptitle(f"Fig. 16 — speed tracking, {start:g} → {end:g} m/s over {seconds:g} s", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "fig16_speed.png", dpi=110)
    (out / "fig16_speed.json").write_text(json.dumps(results, indent=1) + "\n")
    for label, r in results.items():
        fall = "no fall" if r["fall_time"] is None else f"fell at {r['fall_time']:.2f} s (v = {r['fall_speed']:.3f})"
        print(f"{label}: {fall}, RMS speed error {r['speed_error']:.3f} m/s")


if __name__ == "__main__":
    main()
