"""Chain pinned fixed-speed searches above 2.3 m/s through `catgait serve`, each continuing from the last.

Each stage is an ordinary job (`catgait submit`, pop 32 x 30 generations, 5 s trials, SBX 0.9 / PM 1.0),
seeded with genomes picked from every earlier stage's export (and from the exports given to start
from): the 6 fastest feasible, the 6 fastest that walked (did not fall, did not drift, reachable;
maybe saturated) and the 4 least saturated walkers at 2.3 m/s or more. Its target-speed window
starts at the fastest feasible speed found so far (at least 2.35 m/s) and ends at 2.9 m/s. Every
stage runs the speed push (0.2); `--config` adds problem options to every stage (e.g. the stride push).
The seeds of stage k are written to NAME_k.json beside the exports, so each job can be resubmitted
by hand with the same `--config seeds=...`.

    python scripts/fast_chain.py NAME --seed 301 --stages 12 --server http://127.0.0.1:8000 \\
        --config speed_push_keep='"cadence"' --config stride_push=0.3 --config stride_push_step=0.08 \\
        job1.npz job2.npz ...
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

RULE = 0.05  # the default saturation rule: seeds are judged by it whatever their job used
VMIN_SEED = 2.3  # least saturated walkers are picked from this speed up
WINDOW_MIN, WINDOW_MAX = 2.35, 2.9


def _rows(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Kept genomes of one export with their objectives and constraints (saturation by the default rule)."""
    d = np.load(path, allow_pickle=False)
    msf = json.loads(str(d["job_json"]))["spec"]["problem_config"].get("max_saturated_fraction", RULE)
    rows = d["X_row"]
    G = d["G"][rows].copy()
    G[:, 3] += msf - RULE
    return d["X"], d["F"][rows], G


def pick_seeds(exports: list[Path]) -> np.ndarray:
    """The next stage's seeds: fastest feasible (6), fastest walking (6), least saturated fast walkers (4)."""
    parts = [_rows(p) for p in exports]
    X = np.vstack([p[0] for p in parts])
    F = np.vstack([p[1] for p in parts])
    G = np.vstack([p[2] for p in parts])
    _, first = np.unique(X, axis=0, return_index=True)
    X, F, G = X[first], F[first], G[first]
    speed = -F[:, 1]
    feasible = (G <= 0).all(axis=1)
    walks = (G[:, :3] <= 0).all(axis=1)
    pick: list[int] = []

    def add(order: np.ndarray, n: int) -> None:
        for j in order:
            if n == 0:
                return
            if int(j) not in pick:
                pick.append(int(j))
                n -= 1

    add(np.flatnonzero(feasible)[np.argsort(-speed[feasible])], 6)
    add(np.flatnonzero(walks)[np.argsort(-speed[walks])], 6)
    fast = np.flatnonzero(walks & (speed >= VMIN_SEED))
    add(fast[np.argsort(G[fast, 3])], 4)
    return X[pick]


def fastest_feasible(exports: list[Path]) -> float:
    best = 0.0
    for path in exports:
        d = np.load(path, allow_pickle=False)
        msf = json.loads(str(d["job_json"]))["spec"]["problem_config"].get("max_saturated_fraction", RULE)
        G = d["G"].copy()
        G[:, 3] += msf - RULE
        ok = (G <= 0).all(axis=1)
        if ok.any():
            best = max(best, float(-d["F"][ok, 1].min()))
    return best


def _cli(*args: str) -> str:
    out = subprocess.run([sys.executable, "-m", "service.cli", *args], capture_output=True, text=True,
                         env=os.environ.copy(), check=True)
    return out.stdout


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("name")
    ap.add_argument("exports", nargs="+", type=Path, help="NPZ exports of the jobs to continue from")
    ap.add_argument("--seed", type=int, required=True, help="RNG seed of stage 0 (stage k: seed + k)")
    ap.add_argument("--stages", type=int, default=12)
    ap.add_argument("--config", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--server", default=os.environ.get("CATGAIT_SERVER", "http://127.0.0.1:8000"))
    args = ap.parse_args(argv)
    exports = list(args.exports)
    for k in range(args.stages):
        seeds = pick_seeds(exports)
        seed_file = exports[-1].parent / f"{args.name}_{k}.json"
        seed_file.write_text(json.dumps(seeds.tolist()))
        lo = round(max(WINDOW_MIN, fastest_feasible(exports)), 3)
        config = [f"seeds={seed_file.read_text()}", f"speed_min={lo}", f"speed_max={WINDOW_MAX}", "speed_push=0.2",
                  *args.config]
        job = _cli("submit", "--server", args.server, "--problem", "fixed-speed", "--pop", "32", "--generations", "30",
                   "--seconds", "5", "--seed-reference", "--seed-spread", "0.01", "--crossover-prob", "0.9",
                   "--mutation-prob", "1.0", "--keep-every", "1", "--seed", str(args.seed + k),
                   *[a for kv in config for a in ("--config", kv)], "--name", f"{args.name}/{k}").split()[-1]
        print(f"{time.strftime('%H:%M:%S')} stage {k}: job {job}, window [{lo}, {WINDOW_MAX}], seed {args.seed + k}",
              flush=True)
        while not any(s in _cli("status", job, "--server", args.server) for s in ("completed", "failed", "cancelled")):
            time.sleep(15)
        out = exports[-1].parent / f"job{job}.npz"
        _cli("export", job, "--format", "npz", "--server", args.server, "--out", str(out))
        exports.append(out)
        print(f"   fastest feasible so far {fastest_feasible(exports):.3f} m/s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
