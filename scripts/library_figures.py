"""Draw the shipped gait library beside the thesis: its front (Fig. 10c), its realised duty factor
(Fig. 12d) and its stride length (Fig. 13), from the metrics each gait was stored with.

    python scripts/library_figures.py --out docs/figures

writes library_front.png and library_trends.png. The measured stride (mean speed / stride frequency
from the toe contacts) is drawn beside the planned one (the genome's), so the figure shows where the
gait slips or its contacts do not follow the plan (docs/science.md). `--table` prints the library's
table of docs/science.md §6 instead (speed, Γ_T, Γ_T / 12, the thesis's Fig. 10c at that speed,
realised duty, measured and planned stride).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from catgait_core import genome
from catgait_core.gaits import gait_library
from catgait_core.thesis import fig10c_points, fig10c_torque_at, figure, figure_points
from service.cli.front_figure import plot_front


def plot_trends(out: Path) -> Path:
    """library_trends.png: realised duty and stride against speed, the thesis's points underneath."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gaits = gait_library()
    speed = np.array([g.speed for g in gaits])
    duty = np.array([g.metrics["duty_mean"] for g in gaits])
    stride = np.array([g.metrics["stride_length"] for g in gaits])
    planned = np.array([g.x[genome.VAR_NAMES.index("stride_length")] for g in gaits])
    fig, (dax, sax) = plt.subplots(1, 2, figsize=(11, 4.2))
    t = figure_points("fig12d")
    dax.plot(t[:, 0], t[:, 1], "s", color="0.6", ms=5, label="thesis Fig. 12d (stance fraction)")
    dax.plot(speed, duty, "o", color="C0", ms=6, label="library: realised duty (toe contacts)")
    dax.set(xlabel="mean speed (m/s)", ylabel="fraction of the cycle in stance", ylim=(0.2, 0.9))
    t = figure_points("fig13")
    sax.plot(t[:, 0], t[:, 1], "s", color="0.6", ms=5, label="thesis Fig. 13")
    sax.plot(speed, stride, "o", color="C0", ms=6, label="library: measured stride")
    sax.plot(speed, planned, "x", color="C1", ms=7, label="library: planned stride (genome)")
    sax.set(xlabel="mean speed (m/s)", ylabel="stride length (m)")
    for ax in (dax, sax):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for g, v, d in zip(gaits, speed, duty, strict=True):
        dax.annotate(g.name, (v, d), fontsize=6, xytext=(3, 3), textcoords="offset points")
    fig.suptitle("the gait library against the thesis's Fig. 12d and Fig. 13")
    fig.text(0.01, 0.01, "thesis points: " + figure("fig13")["source"][:150], fontsize=6, color="0.4")
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    path = out / "library_trends.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def table() -> str:
    """The library as a markdown table: what each gait stored, beside the thesis's Fig. 10c."""
    i_stride = genome.VAR_NAMES.index("stride_length")
    fastest_point = fig10c_points()[-1]
    rows = ["| name | speed m/s | Γ_T | Γ_T / 12 | thesis Fig. 10c | realised duty | measured stride m (planned) |",
            "|---|---|---|---|---|---|---|"]
    for g in gait_library():
        thesis = fig10c_torque_at(g.speed)
        ref = f"{thesis:.2f}" if thesis is not None else f"{fastest_point[1]:.2f} (its fastest point)"
        rows.append(f"| {g.name} | {g.speed:.3f} | {g.torque:.1f} | {g.torque / 12:.2f} | {ref} | "
                    f"{g.metrics['duty_mean']:.2f} | {g.metrics['stride_length']:.3f} ({g.x[i_stride]:.3f}) |")
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("docs/figures"))
    ap.add_argument("--table", action="store_true", help="print the library's table and draw nothing")
    args = ap.parse_args()
    if args.table:
        print(table())
        return
    args.out.mkdir(parents=True, exist_ok=True)
    gaits = gait_library()
    front = plot_front(np.array([g.torque for g in gaits]), np.array([g.speed for g in gaits]), args.out,
                       "the gait library beside the thesis's Fig. 10c", label="gait library")
    library_front = front.with_name("library_front.png")
    front.replace(library_front)
    print(f"wrote {library_front}")
    print(f"wrote {plot_trends(args.out)}")


if __name__ == "__main__":
    main()
