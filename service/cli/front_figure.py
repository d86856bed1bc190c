"""The job's feasible front beside the thesis's Fig. 10c, in the thesis's axes (torque vs speed).

Two panels: Γ_T as the thesis's eq. 11 defines it (sum over the 12 joints), and Γ_T / 12, the per-joint
mean, which is the scale on which the thesis's Fig. 10c agrees with its own Fig. 11 torque traces
(docs/science.md). The digitised thesis points come with their source (catgait_core.thesis).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from catgait_core.thesis import N_JOINTS, fig10c, fig10c_points


def plot_front(torque: np.ndarray, speed: np.ndarray, out: Path, title: str,
               label: str = "this job (feasible)") -> Path:
    """Write `front.png`: the feasible (speed, torque) points over the thesis's Fig. 10c points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    thesis = fig10c_points()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, scale, label in ((axes[0], 1.0, "Γ_T (eq. 11: sum over 12 joints)"),
                             (axes[1], 1.0 / N_JOINTS, "Γ_T / 12 (per-joint mean)")):
        ax.plot(thesis[:, 0], thesis[:, 1], "o", color="0.6", ms=5, label="thesis Fig. 10c")
        ax.plot(speed, torque * scale, "o", color="C0", ms=5, label=label)
        ax.set(xlabel="mean speed (m/s)", ylabel=label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_yscale("log")
    fig.suptitle(title)
    fig.text(0.01, 0.01, "thesis points: " + fig10c()["source"][:150], fontsize=6, color="0.4")
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    path = Path(out) / "front.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
