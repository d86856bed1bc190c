"""`catgait report`: thesis-style figures of a job's final population.

A cpg-gru job gets the thesis's Fig. 16 instead (`fig16.png`, `fig16.json`: target and achieved speed
for the initialised genome and the best optimised member side by side; `service.cli.cpg_report`).
For a fixed-speed job:

Fig. 12: time spent in stance and swing per cycle against attained speed, absolute (s) and as a
fraction of the cycle; Fig. 13: stride length against attained speed; `front.png`: the torque
objective against speed over the thesis's digitised Fig. 10c (eq. 11 and per joint, docs/science.md
§3). Each feasible survivor of the latest committed generation is one point, from the metrics its
rollout stored (realised duty factors from toe contacts, stride frequency, mean speed), so nothing is
re-simulated. Also writes the points
as CSV. Asks the server (`--server`, like every client command); `--db` reads an existing database
directly instead and never creates one.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from catgait_core.rover import LEG_NAMES
from catgait_core.thesis import figure_points
from service.cli import CLIError


def register(sub: argparse._SubParsersAction) -> None:
    from service.cli.client_commands import DEFAULT_SERVER

    p = sub.add_parser("report", help="thesis Fig. 12/13 plots (phase durations, stride length vs speed) of a job; "
                       "Fig. 16 (speed tracking, initialised vs best) of a cpg-gru job")
    p.add_argument("job", type=int, metavar="ID")
    p.add_argument("--server", default=os.environ.get("CATGAIT_SERVER", DEFAULT_SERVER),
                   help=f"API base URL (default $CATGAIT_SERVER or {DEFAULT_SERVER})")
    p.add_argument("--db", default=None, help="read an existing database directly instead of asking a server "
                   "(never creates one)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="directory for phases.png, stride.png, front.png, points.csv (cpg-gru: fig16.png, fig16.json)")
    p.set_defaults(func=cmd_report)


def _point(gen: int, index: int, cv: float, m: dict[str, Any], torque: float) -> dict[str, Any] | None:
    """Speed, torque, stride and phase durations of one member; None if infeasible or no stride was seen."""
    freq = m.get("stride_frequency")
    if cv > 0 or not isinstance(freq, (int, float)) or not math.isfinite(freq) or freq <= 0:
        return None  # infeasible, or too short a trial to see a stride
    period = 1.0 / freq
    row = {"gen": gen, "index": index, "speed": m["mean_speed"], "torque": torque,
           "stride_length": m["stride_length"], "period": period}
    for leg in LEG_NAMES:
        duty = m[f"duty_{leg}"]
        row[f"stance_{leg}"], row[f"swing_{leg}"], row[f"duty_{leg}"] = duty * period, (1 - duty) * period, duty
    return row


def points_from_server(server: str, job_id: int) -> list[dict[str, Any]]:
    """The report's points through the REST API (the job and its latest generation's members)."""
    from service.cli.client_commands import ApiClient

    with ApiClient(server, os.environ.get("CATGAIT_API_TOKEN") or None) as client:
        job = client.get(f"/api/jobs/{job_id}")
        if job["problem"] == "cpg-gru":
            if job["generation"] < 1:
                raise CLIError(f"job {job_id} has no committed generation yet ({job['status']})")
            raise _CpgJob(job)
        if job["problem"] != "fixed-speed":
            raise CLIError(f"job {job_id} is a {job['problem']!r} job; the report is for fixed-speed jobs")
        if job["generation"] < 1:
            raise CLIError(f"job {job_id} has no committed generation yet ({job['status']})")
        members = client.get(f"/api/jobs/{job_id}/generations/{job['generation']}/members")["members"]
    rows = [_point(m["generation"], m["index"], m["cv"], m["metrics"] or {}, float(m["objectives"][0]))
            for m in members]
    return sorted((r for r in rows if r is not None), key=lambda r: r["speed"])


class _CpgJob(Exception):
    """Raised by the fixed-speed readers when the job turns out to be a cpg-gru job (Fig. 16 instead)."""

    def __init__(self, job: dict[str, Any] | None = None) -> None:
        super().__init__("cpg-gru job")
        self.job = job


def job_points(db_url: str, job_id: int) -> list[dict[str, Any]]:
    """One row per feasible survivor of the job's latest generation: speed, stride, phase durations."""
    from service.cli.job_db import existing_db
    from service.storage import reads
    from service.storage import repository as repo
    from service.storage.engine import get_engine, session_factory

    try:
        with session_factory(get_engine(existing_db(db_url)))() as s:
            problem = reads.get_job(s, job_id=job_id).job_spec.problem
            if problem == "cpg-gru":
                raise _CpgJob()
            if problem != "fixed-speed":
                raise CLIError(f"job {job_id} is a {problem!r} job; the report is for fixed-speed jobs")
            pop = reads.get_population(s, job_id=job_id)
            members = [reads.get_individual(s, job_id=job_id, gen=int(g), index=int(i)) for g, i in pop.origin]
    except repo.JobNotFound as exc:
        raise CLIError(str(exc).strip("'\"")) from None
    except LookupError as exc:  # no committed generation yet
        raise CLIError(f"job {job_id} has no committed generation yet ({exc})") from None
    except (CLIError, _CpgJob):
        raise
    except Exception as exc:  # noqa: BLE001 - a bad URL or an unmigrated database: one line
        raise CLIError(f"cannot read job {job_id}: {type(exc).__name__}: {str(exc).splitlines()[0]}") from None
    cvs = pop.CV.reshape(-1)
    rows = [_point(ind.gen, ind.index, float(cv), ind.metrics or {}, float(ind.f[0]))
            for cv, ind in zip(cvs, members, strict=True)]
    return sorted((r for r in rows if r is not None), key=lambda r: r["speed"])


def _mkdir(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CLIError(f"cannot create {out}: {exc.strerror or exc}") from None


def _cpg_report(args: argparse.Namespace, job: dict[str, Any] | None) -> int:
    from service.cli import cpg_report

    out = Path(args.out)
    if job is None:
        runs = cpg_report.runs_from_db(args.db, args.job)
    else:
        runs = cpg_report.runs_from_server(args.server, args.job, job)
    _mkdir(out)
    trace = runs[0]["target"]
    title = (f"job {args.job}: Fig. 16, speed tracking {trace[0]:.2f} → {trace[-1]:.2f} m/s, "
             "initialised and best optimised")
    path = cpg_report.plot_fig16(runs, out, title)
    for line in cpg_report.summary(runs):
        print(f"job {args.job}: {line}")
    print(f"wrote {path}")
    print(f"wrote {out / 'fig16.json'}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    out = Path(args.out)
    try:
        rows = job_points(args.db, args.job) if args.db else points_from_server(args.server, args.job)
    except _CpgJob as cpg:
        return _cpg_report(args, cpg.job)
    if not rows:
        raise CLIError(f"job {args.job}: no feasible member with a measurable stride in its latest generation")
    _mkdir(out)
    with open(out / "points.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    _plot(rows, out, args.job)
    from service.cli.front_figure import plot_front

    plot_front(np.array([r["torque"] for r in rows]), np.array([r["speed"] for r in rows]), out,
               f"job {args.job}: feasible front beside the thesis's Fig. 10c")
    print(f"job {args.job}: {len(rows)} feasible gait(s), {rows[0]['speed']:.3f}–{rows[-1]['speed']:.3f} m/s")
    for name in ("phases.png", "stride.png", "front.png", "points.csv"):
        print(f"wrote {out / name}")
    return 0


def _plot(rows: list[dict[str, Any]], out: Path, job_id: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    v = [r["speed"] for r in rows]
    fig, (abs_ax, rel_ax) = plt.subplots(1, 2, figsize=(11, 4))
    for k, leg in enumerate(LEG_NAMES):
        abs_ax.plot(v, [r[f"stance_{leg}"] for r in rows], "o", color=f"C{k}", label=f"{leg} stance")
        abs_ax.plot(v, [r[f"swing_{leg}"] for r in rows], "x", color=f"C{k}", label=f"{leg} swing")
        rel_ax.plot(v, [r[f"duty_{leg}"] for r in rows], "o", color=f"C{k}", label=f"{leg} stance")
        rel_ax.plot(v, [1 - r[f"duty_{leg}"] for r in rows], "x", color=f"C{k}", label=f"{leg} swing")
    abs_ax.set(xlabel="attained speed (m/s)", ylabel="duration per cycle (s)", title="(a) absolute duration")
    duty = figure_points("fig12d")
    rel_ax.plot(duty[:, 0], duty[:, 1], "s", color="0.6", ms=4, label="thesis Fig. 12d stance")
    rel_ax.set(xlabel="attained speed (m/s)", ylabel="fraction of the cycle (-)", title="(b) relative fraction")
    rel_ax.legend(fontsize=7, ncol=2)
    fig.suptitle(f"job {job_id}: time in each phase vs speed (thesis Fig. 12)")
    fig.tight_layout()
    fig.savefig(out / "phases.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    stride = figure_points("fig13")
    ax.plot(stride[:, 0], stride[:, 1], "s", color="0.6", ms=4, label="thesis Fig. 13")
    ax.plot(v, [r["stride_length"] for r in rows], "o", color="C0", label=f"job {job_id} (feasible)")
    ax.legend(fontsize=8)
    ax.set(xlabel="attained speed (m/s)", ylabel="stride length (m)", title=f"job {job_id}: stride length vs speed "
           "(thesis Fig. 13)")
    fig.tight_layout()
    fig.savefig(out / "stride.png", dpi=110)
    plt.close(fig)
