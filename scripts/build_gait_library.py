"""Build the shipped gait library from the NPZ exports of fixed-speed jobs (`catgait export --format npz`).

For each speed bin (centres 0.25, 0.50, ... m/s, half-width 0.125 m/s) the feasible members of every
committed generation and of the Pareto archive whose genome was kept are ranked by torque, and the
cheapest that is still feasible when re-evaluated under the library's settings (the fixed-speed
defaults: 5 s trial, default simulation settings — what `catgait evaluate --genome` uses) enters the
library. Re-evaluation is what makes the library trustworthy: a gait found with shorter trials or in a
noisy neighbourhood must walk the full trial. The fastest feasible gait found enters as `fastest`
when no bin's gait is as fast: it is the speed record and the seed the next pinned search climbs from.

    python scripts/build_gait_library.py job1.npz job2.npz ... --out catgait_core/data/gaits/library.json
    python scripts/build_gait_library.py --library catgait_core/data/gaits/library.json job7.npz --out new.json
    python scripts/build_gait_library.py --library old.json job1.npz --note job1.npz="seeded with v2.00" --out new.json

`--note EXPORT=TEXT` appends TEXT to the source line of the gaits taken from that export (what the job's
seeds were, why it was run), so a gait's provenance says more than the job's spec can. `--min-duty
2.00=0.40` admits to bin 2.00 only genomes planning a duty factor of at least 0.40 on every leg: the
range of the wide CPG duty generator, since v1.25 / v2.00 anchor the CPG initialisation (docs/cpg.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from catgait_core import genome
from catgait_core.problems.fixed_speed import FixedSpeedProblem

BIN_WIDTH = 0.25
TRIES_PER_BIN = 6  # cheapest candidates re-evaluated per bin before giving up on it

_PROBLEM: FixedSpeedProblem | None = None


def _evaluate(x: np.ndarray) -> dict:
    global _PROBLEM
    if _PROBLEM is None:
        _PROBLEM = FixedSpeedProblem()
    ev = _PROBLEM.evaluate(x)
    return {"feasible": ev.feasible, "torque": float(ev.objectives[0]), "speed": float(-ev.objectives[1]),
            "constraints": [float(v) for v in ev.constraints], "metrics": ev.metrics}


def _entry(name: str, x: np.ndarray, res: dict, source: str) -> dict:
    """One library entry: the genome, what it measured under the library's settings, where it came from."""
    m = res["metrics"]
    duty = [m.get(f"duty_{leg}") for leg in ("FL", "FR", "HL", "HR")]
    m["duty_mean"] = float(np.mean(duty)) if all(d is not None for d in duty) else None
    return {"name": name, "speed": res["speed"], "torque": res["torque"], "x": [float(v) for v in x],
            "problem_config": FixedSpeedProblem().config, "source": source, "constraints": res["constraints"],
            "metrics": m}


def _summary(config: dict) -> dict:
    """The job's problem config for a gait's source line, with a list of seed genomes as its count."""
    seeds = config.get("seeds")
    return {**config, "seeds": f"{len(seeds)} genomes"} if isinstance(seeds, list) else dict(config)


def candidates(path: Path) -> tuple[np.ndarray, np.ndarray, str]:
    """Feasible genomes of one export (rows with a kept genome, and the archive), with (torque, speed)."""
    data = np.load(path, allow_pickle=False)
    job = json.loads(str(data["job_json"]))
    feasible = (data["G"] <= 0).all(axis=1)
    rows = data["X_row"]
    keep = feasible[rows]
    X = [data["X"][keep]]
    F = [data["F"][rows[keep]]]
    if len(data["archive_X"]):
        a_ok = (data["archive_G"] <= 0).all(axis=1)
        X.append(data["archive_X"][a_ok])
        F.append(data["archive_F"][a_ok])
    spec = job["spec"]
    source = (f"job {job['id']} ({job.get('name') or 'unnamed'}): pop {spec['pop_size']}, seed {spec['seed']}, "
              f"{job['generations_done']} generations, pc {spec['crossover_prob']}, pm {spec['mutation_prob']}, "
              f"config {json.dumps(_summary(spec['problem_config']))}")
    return np.vstack(X), np.vstack(F), source


def library_candidates(path: Path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The gaits of an existing library file as candidates, each keeping its own source, so a new
    build adds to a library instead of needing every job export it was ever built from."""
    gaits = json.loads(path.read_text())["gaits"]
    X = np.array([g["x"] for g in gaits], dtype=np.float64).reshape(-1, 43)
    F = np.array([[g["torque"], -g["speed"]] for g in gaits], dtype=np.float64).reshape(-1, 2)
    return X, F, [g["source"] for g in gaits]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("exports", nargs="*", type=Path)
    ap.add_argument("--library", type=Path, action="append", default=[],
                    help="an existing library file whose gaits are candidates too (repeatable)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--max-speed", type=float, default=3.5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--note", action="append", default=[], metavar="EXPORT=TEXT",
                    help="append TEXT to the source of gaits taken from EXPORT (matched by file name; repeatable)")
    ap.add_argument("--min-duty", action="append", default=[], metavar="BIN=DUTY",
                    help="bin BIN (its centre, e.g. 2.00) takes only genomes planning duty >= DUTY on every leg")
    args = ap.parse_args(argv)
    min_duty = {round(float(b), 2): float(d) for b, d in (m.split("=", 1) for m in args.min_duty)}
    notes = dict(n.split("=", 1) for n in args.note)
    unknown = set(notes) - {p.name for p in args.exports}
    if unknown:
        ap.error(f"--note for an export not given: {sorted(unknown)}")
    if not args.exports and not args.library:
        ap.error("give job exports, --library files, or both")
    pool_X, pool_F, pool_src = [], [], []
    for lib in args.library:
        X, F, sources = library_candidates(lib)
        pool_X.append(X)
        pool_F.append(F)
        pool_src += sources
    for path in args.exports:
        X, F, src = candidates(path)
        if path.name in notes:
            src = f"{src}; {notes[path.name]}"
        pool_X.append(X)
        pool_F.append(F)
        pool_src += [src] * len(X)
    X, F = np.vstack(pool_X), np.vstack(pool_F)
    _, first = np.unique(X, axis=0, return_index=True)  # the same genome appears in many generations
    first = np.sort(first)
    X, F, src = X[first], F[first], [pool_src[i] for i in first]
    speed = -F[:, 1]
    print(f"{len(X)} distinct feasible genomes, speeds {speed.min():.2f}-{speed.max():.2f} m/s", file=sys.stderr)
    gaits = []
    centres = np.arange(BIN_WIDTH, args.max_speed + 1e-9, BIN_WIDTH)
    with ProcessPoolExecutor(args.workers) as pool:
        for c in centres:
            idx = np.flatnonzero(np.abs(speed - c) <= BIN_WIDTH / 2)
            if round(float(c), 2) in min_duty:
                idx = np.array([i for i in idx if min(genome.decode(X[i]).duty) >= min_duty[round(float(c), 2)]],
                               dtype=int)
            idx = idx[np.argsort(F[idx, 0], kind="stable")][:TRIES_PER_BIN]
            if not len(idx):
                continue
            for i, res in zip(idx, pool.map(_evaluate, X[idx]), strict=True):
                if res["feasible"] and abs(res["speed"] - c) <= BIN_WIDTH / 2:
                    gaits.append(_entry(f"v{c:.2f}", X[i], res, src[i]))
                    print(f"bin {c:.2f}: {res['speed']:.3f} m/s, torque {res['torque']:.2f}", file=sys.stderr)
                    break
            else:
                print(f"bin {c:.2f}: no candidate stayed feasible over the full trial", file=sys.stderr)
        # the fastest gait found, whatever its cost: the speed record, and the seed to climb from
        named = {g["name"] for g in gaits}
        order = np.argsort(F[:, 1], kind="stable")[:TRIES_PER_BIN]
        for i, res in zip(order, pool.map(_evaluate, X[order]), strict=True):
            if res["feasible"] and res["speed"] > max((g["speed"] for g in gaits), default=0.0):
                name = "fastest" if "fastest" not in named else f"fastest-{res['speed']:.2f}"
                gaits.append(_entry(name, X[i], res, src[i]))
                print(f"fastest: {res['speed']:.3f} m/s, torque {res['torque']:.2f}", file=sys.stderr)
                break
    from catgait_core.problems.base import jsonable

    args.out.write_text(json.dumps(jsonable({"gaits": gaits}), indent=1) + "\n")
    print(f"{len(gaits)} gaits -> {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
