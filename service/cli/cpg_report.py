"""`catgait report` for a cpg-gru job: the thesis's Fig. 16 for the initialised and the best optimised member.

The initialised genome is the job's seed: generation 1, member 0 of a job submitted with
`seed_with_reference` and an `init_genome` (what `catgait init-cpg` writes). The best optimised member
is the feasible member of the latest generation with the lowest speed-tracking error (if none is
feasible, the lowest error of all, marked infeasible). Both are drawn from the speed traces their
rollouts stored (`speed_trace`, target and achieved every 0.1 s), so nothing is re-simulated.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from service.cli import CLIError


def runs_from_db(db_url: str, job_id: int) -> list[dict[str, Any]]:
    """[initialised, best optimised] from a database (`service.api.views.fig16`, what the dashboard draws)."""
    from service.api.views.fig16 import Fig16Unavailable, fig16_runs
    from service.cli.job_db import existing_db
    from service.storage import repository as repo
    from service.storage.engine import get_engine, session_factory

    try:
        with session_factory(get_engine(existing_db(db_url)))() as s:
            return fig16_runs(s, job_id=job_id)[1]
    except (repo.JobNotFound, Fig16Unavailable) as exc:
        raise CLIError(str(exc).strip("'\"")) from None


def runs_from_server(server: str, job_id: int, job: dict[str, Any]) -> list[dict[str, Any]]:
    """[initialised, best optimised] through the REST API (GET /api/jobs/{id}/fig16)."""
    from service.cli.client_commands import ApiClient

    with ApiClient(server, os.environ.get("CATGAIT_API_TOKEN") or None) as client:
        runs: list[dict[str, Any]] = client.get(f"/api/jobs/{job_id}/fig16")["runs"]
    return runs


def speed_panel(ax: Any, r: dict[str, Any], label: str) -> None:
    """One Fig. 16 panel: target and achieved body speed of one speed trace, its fall marked."""
    import numpy as np

    t = np.arange(len(r["target"])) * r["dt"]
    ax.plot(t, r["target"], "k--", lw=1.2, label="target v(t)")
    ax.plot(t, r["achieved"], lw=1.4, label="achieved (0.25 s average)")
    if r["fall_time"] is not None:
        ax.axvline(r["fall_time"], color="tab:red", lw=0.8, label=f"fall at {r['fall_speed']:.2f} m/s")
    ax.set(xlabel="time (s)", ylabel="body speed (m/s)",
           title=f"{label}: RMS error {r['speed_error']:.3f} m/s, Γ_T {r['torque']:.1f}")
    ax.grid(alpha=0.4)
    ax.legend(fontsize=8)


def stance_bars(gait: dict[str, Any]) -> dict[str, list[tuple[float, float]]]:
    """Per leg, its stance over one stride as [start, end) intervals in cycles (FL touches down at 0),
    split where it wraps past the stride's end; empty for a leg whose duty or phase is unknown."""
    bars: dict[str, list[tuple[float, float]]] = {}
    for leg in gait["legs"]:
        duty, phase = gait["duty"].get(leg), gait["phase"].get(leg)
        if duty is None or phase is None:
            bars[leg] = []
            continue
        start, end = phase % 1.0, phase % 1.0 + min(max(duty, 0.0), 1.0)
        bars[leg] = [(start, min(end, 1.0))] + ([(0.0, end - 1.0)] if end > 1.0 else [])
    return bars


def gait_panel(ax: Any, r: dict[str, Any]) -> None:
    """The realised gait of one run: each leg's stance over one stride (thesis Fig. 3 style)."""
    gait = r["gait"]
    legs = gait["legs"]
    for row, leg in enumerate(legs):
        for a, b in stance_bars(gait)[leg]:
            ax.barh(len(legs) - 1 - row, b - a, left=a, height=0.6, color="0.35")
    f = gait["stride_frequency"]
    ax.set(xlim=(0, 1), ylim=(-0.5, len(legs) - 0.5), yticks=range(len(legs)), yticklabels=legs[::-1],
           xlabel="stride (cycles after FL touchdown)",
           title="realised gait after the 1 s warm-up: stance per leg"
                 + (f", stride {1 / f:.2f} s" if f else ", no stride detected"))
    ax.title.set_fontsize(9)
    ax.grid(axis="x", alpha=0.4)


def plot_fig16(runs: list[dict[str, Any]], out: Path, title: str) -> Path:
    """Write fig16.png (per run, side by side: the speed panel over the gait panel) and fig16.json."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(runs), figsize=(6.5 * len(runs), 6.4), squeeze=False,
                             gridspec_kw={"height_ratios": [2.4, 1]})
    for col, r in enumerate(runs):
        speed_panel(axes[0, col], r, f"{r['label']} (gen {r['generation']} #{r['index']})")
        axes[0, col].title.set_fontsize(9)
        gait_panel(axes[1, col], r)
    top = max(max(r["target"] + r["achieved"]) for r in runs)
    bottom = min(min(r["target"] + r["achieved"]) for r in runs)
    for ax in axes[0]:  # one speed scale for both, as sharey did, without sharing the gait rows
        ax.set_ylim(min(0.0, bottom) - 0.05, top + 0.05)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(out) / "fig16.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    (Path(out) / "fig16.json").write_text(json.dumps(runs, indent=1) + "\n")
    return path


def summary(runs: list[dict[str, Any]]) -> list[str]:
    lines = []
    for r in runs:
        fall = "no fall" if r["fall_time"] is None else f"fell at {r['fall_time']:.2f} s (v = {r['fall_speed']:.3f})"
        lines.append(f"{r['label']} (generation {r['generation']}, member {r['index']}): {fall}, "
                     f"RMS speed error {r['speed_error']:.3f} m/s, Γ_T {r['torque']:.1f}")
    return lines
