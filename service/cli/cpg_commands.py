"""`catgait init-cpg`: a 2407-gene CPG+GRU genome initialised from two fixed-speed gaits (thesis §3.2.2)."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from service.cli import CLIError

FROM_JOB_HELP = (
    "pick the two gaits from a completed fixed-speed job, read directly from its database (--db, not "
    "through the REST API): the two different feasible members of its last committed population whose "
    "achieved speed (minus the 'speed' objective, i.e. distance / trial time) is closest to V1 and V2"
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "init-cpg",
        help="initialise a 2407-parameter CPG+GRU genome from two fixed-speed gaits (eq. 17 fit)",
        description="Calibrate the PG-CPG to two fixed-speed gaits and fit the PT-RNN to their joint "
        "trajectories; writes a cpg-gru genome file (with its period model) for `catgait evaluate "
        "--genome` or a cpg-gru job's problem_config (init_genome, period_model).",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--from-job", type=int, metavar="ID", help=FROM_JOB_HELP)
    src.add_argument("--genomes", nargs=2, metavar=("A.json", "B.json"),
                     help='two fixed-speed genome files ({"variables": {...}} or {"x": [43 numbers]})')
    p.add_argument("--speeds", nargs=2, type=float, default=[1.15, 1.87], metavar=("V1", "V2"),
                   help="target speeds (m/s) of the two gaits picked with --from-job (default 1.15 1.87)")
    p.add_argument("--db", help="database URL for --from-job (default: CATGAIT_DB_URL or sqlite:///catgait.sqlite)")
    p.add_argument("--seconds-budget", type=float, default=60.0, metavar="S",
                   help="CPU-second cap for the whole initialisation (default 60)")
    p.add_argument("--epochs", type=int, default=1000, help="maximum fit epochs, the reproducible limit (default 1000)")
    p.add_argument("--trial-seconds", type=float, default=8.0,
                   help="length T of the fitted trajectories (eq. 17; default 8 s, the variable-speed trial)")
    p.add_argument("--stance-weight", type=float, default=1.0, metavar="W",
                   help="weight of a leg's joint errors while it is in stance (default 1; docs/cpg.md §7)")
    p.add_argument("--between", type=float, nargs="*", default=[], metavar="F",
                   help="also fit the two gaits interpolated at these fractions (0 < F < 1), each at its speed")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the fit (the PT-RNN's starting weights; default 0); the outcome of a walk "
                        "depends on which error the fit leaves, so a few seeds are worth trying")
    p.add_argument("--refine", type=int, default=0, metavar="N",
                   help="then search the 12 output offsets for N generations of 4 candidates, each scored by real "
                        "8 s rollouts at the two speeds and midway (12 rollouts a generation; default 0: none)")
    p.add_argument("--ramp", type=float, nargs=2, metavar=("V0", "V1"),
                   help="also fit along the V0 -> V1 m/s ramp over the trial: the blend of the two gaits' "
                        "trajectories at the pattern's phase (docs/cpg.md §7.5); refinement then checks that ramp "
                        "and the slow gait")
    p.add_argument("--refine-drift-weight", type=float, default=0.0, metavar="W",
                   help="with --ramp and --refine: add W per limit's worth of sideways drift beyond the cpg-gru limit "
                        "to the ramp's score (default 0: off)")
    p.add_argument("--refine-seed", type=int, default=0,
                   help="seed of the refinement's own search (its candidate offsets; default 0)")
    p.add_argument("--refine-torque-weight", type=float, default=0.0, metavar="W",
                   help="with --refine: also hold each anchor's torque objective (Γ_T) near its source gait's own "
                        "fixed-speed rollout over the trial: add W x max(0, |ln(Γ_T / source's)| - ln(1 + TOL)) per "
                        "anchor to the score (default 0: off; docs/cpg.md §7.6)")
    p.add_argument("--refine-torque-tolerance", type=float, default=0.2, metavar="TOL",
                   help="with --refine-torque-weight: the relative Γ_T difference that costs nothing (default 0.2)")
    p.add_argument("--blend-rate", type=float, default=20.0, metavar="S",
                   help="s of eq. 16, the steepness of the gait blend around v_T, per m/s (default 20)")
    p.add_argument("--duty-generator", choices=("narrow", "wide"), default="narrow",
                   help="PG-CPG duty generator: narrow (duty 0.62-0.90, the default) or wide (0.40-0.85, which "
                        "holds fast gaits' duty factors); written into the genome file")
    p.add_argument("--out", required=True, metavar="FILE", help="where to write the cpg-gru genome (JSON)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.set_defaults(func=cmd_init_cpg)


def _fixed_speed_file(path: str) -> np.ndarray:
    from service.cli.core_commands import load_genome_file

    kind, x = load_genome_file(path)
    if kind != "fixed-speed":
        raise CLIError(f"{path} is a {kind} genome; init-cpg needs two fixed-speed (43-value) genomes")
    return x


def pick_from_job(db_url: str | None, job_id: int, speeds: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """The two feasible final-population genomes of a completed fixed-speed job nearest the two speeds.

    The whole population, not only rank 0: with constraint domination a short job's first front can
    be a single feasible point, and a speed-spread pick needs two."""
    from service.settings import Settings
    from service.storage import reads
    from service.storage import repository as repo
    from service.storage.engine import get_engine, session_factory

    settings = Settings(**({"db_url": db_url} if db_url else {}))
    try:
        sessions = session_factory(get_engine(settings.db_url))
        with sessions() as s:
            job = reads.get_job(s, job_id=job_id)
            problem = job.job_spec.problem
            if problem != "fixed-speed":
                raise CLIError(f"job {job_id} is a {problem!r} job; --from-job needs a fixed-speed job")
            if job.status != "completed":
                raise CLIError(f"job {job_id} is {job.status}, not completed")
            front = reads.get_population(s, job_id=job_id)
    except repo.JobNotFound as exc:
        raise CLIError(str(exc)) from None
    except CLIError:
        raise
    except Exception as exc:  # noqa: BLE001 - a bad URL or an unmigrated database: one line
        raise CLIError(f"cannot read job {job_id}: {type(exc).__name__}: {str(exc).splitlines()[0]}") from None
    if front.X is None:
        raise CLIError(f"job {job_id}: the genomes of generation {front.gen} were not retained")
    feasible = np.flatnonzero(front.CV <= 0)
    if feasible.size < 2:
        raise CLIError(
            f"job {job_id}: {feasible.size} feasible member(s) in generation {front.gen}; init-cpg needs two"
        )
    achieved = -front.F[feasible, 1]  # fixed-speed's 'speed' objective is -distance / T
    first = int(np.argmin(np.abs(achieved - speeds[0])))
    rest = np.delete(np.arange(feasible.size), first)
    second = int(rest[np.argmin(np.abs(achieved[rest] - speeds[1]))])
    return front.X[feasible[first]], front.X[feasible[second]]


def cmd_init_cpg(args: argparse.Namespace) -> int:
    from catgait_core.cpg import genome as cg
    from catgait_core.cpg.init import InitConfig, initialise

    for name, value in (("--seconds-budget", args.seconds_budget), ("--trial-seconds", args.trial_seconds)):
        if not (math.isfinite(value) and value > 0):
            raise CLIError(f"{name} must be a positive number, got {value}")
    if args.epochs < 1:
        raise CLIError(f"--epochs must be at least 1, got {args.epochs}")
    if not (math.isfinite(args.stance_weight) and args.stance_weight > 0):
        raise CLIError(f"--stance-weight must be a positive number, got {args.stance_weight}")
    if not all(math.isfinite(f) and 0 < f < 1 for f in args.between):
        raise CLIError(f"--between takes fractions strictly between 0 and 1, got {args.between}")
    if not (math.isfinite(args.blend_rate) and 1 <= args.blend_rate <= 100):
        raise CLIError(f"--blend-rate must be within the genome's bounds [1, 100], got {args.blend_rate}")
    if args.ramp is not None and not all(math.isfinite(v) and v > 0 for v in args.ramp):
        raise CLIError(f"--ramp must be two positive speeds, got {args.ramp}")
    if args.ramp is not None and args.stance_weight != 1.0:
        raise CLIError("--ramp cannot be combined with --stance-weight")
    if not (math.isfinite(args.refine_drift_weight) and args.refine_drift_weight >= 0):
        raise CLIError(f"--refine-drift-weight must be a number >= 0, got {args.refine_drift_weight}")
    for name, value in (("--refine-torque-weight", args.refine_torque_weight),
                        ("--refine-torque-tolerance", args.refine_torque_tolerance)):
        if not (math.isfinite(value) and value >= 0):
            raise CLIError(f"{name} must be a number >= 0, got {value}")
    if args.refine < 0:
        raise CLIError(f"--refine must be 0 or more generations, got {args.refine}")
    if not all(math.isfinite(v) and v > 0 for v in args.speeds):
        raise CLIError(f"--speeds must be two positive numbers, got {args.speeds}")
    out = Path(args.out)
    if not out.parent.is_dir():
        raise CLIError(f"--out: directory {out.parent} does not exist")
    if args.genomes is not None:
        a, b = (_fixed_speed_file(p) for p in args.genomes)
    else:
        a, b = pick_from_job(args.db, args.from_job, (args.speeds[0], args.speeds[1]))
    config = InitConfig(seconds=args.trial_seconds, time_budget=args.seconds_budget, max_epochs=args.epochs,
                        stance_weight=args.stance_weight, between=tuple(args.between),
                        refine_generations=args.refine, seed=args.seed, duty_generator=args.duty_generator,
                        blend_rate=args.blend_rate, refine_drift_weight=args.refine_drift_weight,
                        refine_seed=args.refine_seed, refine_torque_weight=args.refine_torque_weight,
                        refine_torque_tolerance=args.refine_torque_tolerance,
                        ramp=None if args.ramp is None else (args.ramp[0], args.ramp[1]))
    started_wall, started_cpu = time.monotonic(), time.process_time()
    try:
        result = initialise(a, b, config)
    except ValueError as exc:  # e.g. two gaits of the same speed
        raise CLIError(str(exc).splitlines()[0]) from None
    wall, cpu = time.monotonic() - started_wall, time.process_time() - started_cpu
    try:
        out.write_text(json.dumps(cg.to_dict(result.genome, result.period_model, args.duty_generator)) + "\n")
    except OSError as exc:
        raise CLIError(f"cannot write {out}: {exc.strerror or exc}") from None
    summary = {
        "out": str(out),
        "loss": result.loss,
        "epochs": len(result.history),
        "fit_cpu_s": result.fit_seconds,
        "cpu_s": cpu,
        "wall_s": wall,
        "speeds": list(result.period_model.speeds),
        "periods": list(result.period_model.periods),
    }
    ref = result.refinement
    if ref is not None:
        summary["refine"] = {"rollouts": ref.rollouts, "score_start": ref.start_score, "score": ref.score,
                             "offsets_deg": [math.degrees(v) for v in ref.offsets],
                             "checks": ref.history[-1]["rows"]}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"wrote {out}")
        print(f"  loss (eq. 17)  {result.loss:.6g} rad^2 after {len(result.history)} epoch(s)")
        print(f"  time           {cpu:.1f} CPU-s ({result.fit_seconds:.1f} fitting), {wall:.1f} s wall")
        print(f"  anchor speeds  {summary['speeds'][0]:.4g}, {summary['speeds'][1]:.4g} m/s; "
              f"periods {summary['periods'][0]:.4g}, {summary['periods'][1]:.4g} s")
        if ref is not None:
            print(f"  refined        12 output offsets over {ref.rollouts} rollouts: walk score "
                  f"{ref.start_score:.3f} -> {ref.score:.3f} (largest offset "
                  f"{max(abs(math.degrees(v)) for v in ref.offsets):.2f} deg)")
            for row in ref.history[-1]["rows"]:
                fall = "walks" if row["fall_time"] is None else f"falls at {row['fall_time']:.2f} s"
                target = f" (source {row['torque_target']:.4g})" if "torque_target" in row else ""
                print(f"    at {row['speed']:.4g} m/s: {fall}, mean speed {row['mean_speed']:.4g} m/s, "
                      f"Γ_T {row['torque']:.4g}{target}")
    return 0
