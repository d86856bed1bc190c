"""`catgait replay`: render one genome's rollout to an animated GIF and the individual page's plots.

The same rollout the optimiser ran (deterministic), recorded: a TinyRenderer replay (replay.gif), the
gait diagram (gait.png, thesis Fig. 3 style), the joint torques of each leg over one cycle after
lift-off (torques.png, Fig. 11), body speed against the target (speed.png, Fig. 16), and the numbers
behind them (report.json).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from catgait_core.problems.base import jsonable
from service.cli import CLIError
from service.cli.core_commands import add_genome_options, problem_and_genome


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="render a genome's rollout to a GIF and plots (PNG) in a directory")
    add_genome_options(p, genome="a genome file as `catgait evaluate` takes it",
                       seconds="trial length of a fixed-speed genome (default 5)",
                       profile="speed profile of a CPG+GRU genome")
    p.add_argument("--out", required=True, metavar="DIR", help="directory for replay.gif, *.png, report.json")
    p.add_argument("--no-gif", action="store_true", help="plots only (rendering is the slow part)")
    p.set_defaults(func=cmd_replay)


def cmd_replay(args: argparse.Namespace) -> int:
    from catgait_core.analysis import individual_report

    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CLIError(f"cannot create {out}: {exc.strerror or exc}") from None
    problem, x = problem_and_genome(args)
    seconds = float(problem.config["seconds"])
    render_every = 0
    if not args.no_gif:
        from catgait_core.replay import replay_render_every

        render_every = replay_render_every(seconds, problem.settings.dt)
    print(f"simulating {seconds:g} s of {problem.name}" + ("" if args.no_gif else " and rendering frames") + " ...")
    evaluation, trace = problem.rollout(x, record=True, render_every=render_every)
    if trace is None:
        raise CLIError("this genome was not simulated (its trajectory is unreachable): nothing to replay")
    report = individual_report(evaluation, trace, evaluation.metrics.get("target_speed", float("nan")))
    written = [_write_json(out / "report.json", report)]
    written += _plots(report, out)
    if not args.no_gif:
        from catgait_core.replay import frames_to_gif

        gif = frames_to_gif(trace.frames, frame_ms=render_every * problem.settings.dt * 1000.0)
        (out / "replay.gif").write_bytes(gif)
        written.append(out / "replay.gif")
    status = f"fell at {trace.fall_time:.2f} s" if trace.fall_time is not None else "no fall"
    print(f"objectives: {dict(zip(problem.objective_names, evaluation.objectives.round(6).tolist(), strict=True))}"
          f"; {status}")
    for path in written:
        print(f"wrote {path}")
    return 0


def _write_json(path: Path, data: dict[str, Any]) -> Path:
    path.write_text(json.dumps(jsonable(data), allow_nan=False))
    return path


def _plots(report: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    legs = list(report["footfalls"])
    fig, ax = plt.subplots(figsize=(8, 2.6))
    for row, leg in enumerate(legs):
        spans = [(a, b - a) for a, b in report["footfalls"][leg]]
        ax.broken_barh(spans, (len(legs) - row - 0.4, 0.8), color=f"C{row}")
    ax.set_yticks([len(legs) - r for r in range(len(legs))], legs)
    ax.set_xlabel("time (s)")
    ax.set_title("stance phases (gait diagram)")
    paths.append(_save(fig, out / "gait.png"))

    fig, axes = plt.subplots(1, len(report["torque_cycles"]), figsize=(12, 3), sharey=True)
    for ax, cycle in zip(np.atleast_1d(axes), report["torque_cycles"], strict=True):
        for name, values in cycle["joints"].items():
            ax.plot(cycle["t_after_pep"], values, label=name.split("_")[1])
        ax.set_title(f"{cycle['leg']} joint torques over one cycle")
        ax.set_xlabel("time after PEP (s)")
    np.atleast_1d(axes)[0].set_ylabel("torque (N m)")
    np.atleast_1d(axes)[0].legend()
    paths.append(_save(fig, out / "torques.png"))

    fig, ax = plt.subplots(figsize=(8, 3))
    speed = report["speed"]
    ax.plot(speed["t"], speed["v"], label="achieved")
    ax.plot(speed["t"], speed["target"], "--", label="target")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("forward body speed (m/s)")
    ax.legend()
    paths.append(_save(fig, out / "speed.png"))
    return paths


def _save(fig, path: Path) -> Path:  # type: ignore[no-untyped-def]
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path
