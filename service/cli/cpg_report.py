"""`catgait report` for a cpg-gru job: the thesis's Fig. 16 for the initialised and the best optimised member.

The initialised genome is the job's seed: generation 1, member 0 of a job submitted with
`seed_with_reference` and an `init_genome` (what `catgait init-cpg` writes). The best optimised member
is the feasible member of the latest generation with the lowest speed-tracking error (if none is
feasible, the lowest error of all, marked infeasible). Both are drawn from the speed traces their
rollouts stored (`speed_trace`, target and achieved every 0.1 s), so nothing is re-simulated.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from service.cli import CLIError

SEED = (1, 0)  # (generation, index) of the seeded initialised genome


def _run(
    label: str, gen: int, index: int, objectives: list[float], cv: float, metrics: dict[str, Any]
) -> dict[str, Any]:
    trace = metrics.get("speed_trace")
    if not isinstance(trace, dict) or "achieved" not in trace:
        raise CLIError(f"{label} (generation {gen}, member {index}) has no stored speed trace")
    return {"label": label, "generation": gen, "index": index, "torque": float(objectives[0]),
            "speed_error": float(objectives[1]), "feasible": bool(cv <= 0), "fall_time": metrics.get("fall_time"),
            "fall_speed": metrics.get("fall_speed"), "dt": float(trace["dt"]),
            "target": list(trace["target"]), "achieved": list(trace["achieved"])}


def _best(members: list[tuple[int, int, list[float], float, dict[str, Any]]]) -> dict[str, Any]:
    """Lowest speed error among the feasible members, else among all (then marked infeasible)."""
    feasible = [m for m in members if m[3] <= 0]
    gen, index, f, cv, metrics = min(feasible or members, key=lambda m: (m[2][1], m[0], m[1]))
    return _run("best optimised" if cv <= 0 else "best optimised (infeasible)", gen, index, f, cv, metrics)


def _check_seeded(job_id: int, spec: dict[str, Any]) -> None:
    config = spec.get("problem_config") or spec.get("config") or {}
    if not spec.get("seed_with_reference") or config.get("init_genome") is None:
        raise CLIError(f"job {job_id}: Fig. 16 needs a cpg-gru job seeded with an initialised genome "
                       "(seed_with_reference and problem_config.init_genome, from `catgait init-cpg`)")


def runs_from_db(db_url: str, job_id: int) -> list[dict[str, Any]]:
    """[initialised, best optimised] from a database."""
    from service.cli.job_db import existing_db
    from service.storage import reads
    from service.storage import repository as repo
    from service.storage.engine import get_engine, session_factory

    try:
        with session_factory(get_engine(existing_db(db_url)))() as s:
            spec = reads.get_job(s, job_id=job_id).job_spec
            _check_seeded(job_id, spec.model_dump())
            seed = reads.get_individual(s, job_id=job_id, gen=SEED[0], index=SEED[1])
            pop = reads.get_population(s, job_id=job_id)
            cvs = pop.CV.reshape(-1)
            members = []
            for (g, i), cv in zip(pop.origin, cvs, strict=True):
                ind = reads.get_individual(s, job_id=job_id, gen=int(g), index=int(i))
                members.append((ind.gen, ind.index, [float(v) for v in ind.f], float(cv), ind.metrics or {}))
    except repo.JobNotFound as exc:
        raise CLIError(str(exc).strip("'\"")) from None
    except LookupError as exc:
        raise CLIError(f"job {job_id} has no committed generation yet ({exc})") from None
    seed_cv = max([0.0, *(float(v) for v in seed.g)]) if seed.g is not None else math.inf
    return [_run("initialised", seed.gen, seed.index, [float(v) for v in seed.f], seed_cv, seed.metrics or {}),
            _best(members)]


def runs_from_server(server: str, job_id: int, job: dict[str, Any]) -> list[dict[str, Any]]:
    """[initialised, best optimised] through the REST API."""
    from service.cli.client_commands import ApiClient

    _check_seeded(job_id, job.get("spec") or job)
    with ApiClient(server, os.environ.get("CATGAIT_API_TOKEN") or None) as client:
        seed = client.get(f"/api/jobs/{job_id}/individuals/{SEED[0]}/{SEED[1]}")
        members = client.get(f"/api/jobs/{job_id}/generations/{job['generation']}/members")["members"]
    f = list((seed["objectives"] or {}).values())
    initial = _run("initialised", SEED[0], SEED[1], f, 0.0 if seed["feasible"] else 1.0, seed["metrics"] or {})
    rows = [(m["generation"], m["index"], [float(v) for v in m["objectives"]], float(m["cv"]), m["metrics"] or {})
            for m in members]
    return [initial, _best(rows)]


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


def plot_fig16(runs: list[dict[str, Any]], out: Path, title: str) -> Path:
    """Write fig16.png (one panel per run, side by side) and fig16.json (the traces)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(runs), figsize=(6.5 * len(runs), 4.2), squeeze=False, sharey=True)
    for ax, r in zip(axes[0], runs, strict=True):
        speed_panel(ax, r, f"{r['label']} (gen {r['generation']} #{r['index']})")
        ax.title.set_fontsize(9)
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
