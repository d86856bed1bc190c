"""How far a fixed-budget fixed-speed search gets: catgait's configurations beside plain pymoo.

Every configuration gets the same budget of rollouts (population x generations, same trial length,
same simulation settings, same worker count) and is scored on what it found: every feasible
evaluation it stored (catgait: the final population and its Pareto archive; pymoo: every evaluated
individual, so pymoo is not penalised for forgetting). Printed per configuration:

- the maximum feasible mean speed, the number of feasible members of the final population,
- the hypervolume of the feasible front (torque in [0, 12 F_max^2], speed in [-3.5, 0] m/s: the
  service's fixed-speed reference point), and
- Γ_T of the front at 0.5 / 1.0 / 1.5 / 2.0 m/s (the cheapest feasible gait at least that fast),
  beside the thesis's Fig. 10c value there and ours divided by 12 joints (see docs/science.md: the
  thesis's Fig. 10c matches its own Fig. 11 torques only as a per-joint mean).

Configurations:
- `catgait`: the service's runner (SQLite, process-pool workers), seeded with the reference walk and
  its speed ladder (`seeds=ladder`: scaled copies of the reference, one per 0.25 m/s), gen 1 filled
  with noisy copies (`seed_spread` 0.02), repaired offspring, SBX 0.9 / PM 1.0;
- `catgait-push`: the same plus the speed push (`speed_push` 0.25: a quarter of the offspring try a
  target speed up to 10 % above their own); docs/science.md has what it did at two budgets;
- `catgait-reference`: `catgait` with the reference walk as the only seed;
- `catgait-thesis`: the reference seed only, with the thesis's operators (pc 0.3, pm 0.1);
- `catgait-climb`: the speed climb (`catgait climb`): an open job, then jobs pinned to faster and faster
  speed windows, each seeded with the speed ladder and the fastest gaits that walked before it;
  stages from `--climb-stages` (their total is its budget, printed), scored on every stage's final
  population and archive; the "feasible" column counts its union front;
- `pymoo`: plain pymoo NSGA-II with its defaults, no seeds, no repair, same problem, evaluated by a
  multiprocessing pool of the same size.

    python benchmarks/front.py          # catgait-climb and pymoo, 6 000 rollouts of 4 s each (pop 60 x 100)
    python benchmarks/front.py --pop 60 --generations 40 --configs catgait,catgait-push,pymoo   # 2 400 each
    python benchmarks/front.py --pop 20 --generations 5 --seconds 2 --configs catgait,pymoo   # a quick look
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from catgait_core.climb import DEFAULT_STAGES, StageOutcome, parse_stages, union_front
from catgait_core.problems.fixed_speed import FixedSpeedProblem
from catgait_core.thesis import N_JOINTS, fig10c_torque_at
from service.jobs.spec import validate_job

SPEEDS = (0.5, 1.0, 1.5, 2.0)
CONSTRAINTS = FixedSpeedProblem().constraint_names
#: The climb's default stages: 5 904 rollouts, within the default budget of 6 000 (pop 60 x 100).
CLIMB_STAGES = DEFAULT_STAGES
CONFIGS: dict[str, dict[str, Any]] = {
    "catgait": {"seeds": "ladder", "seed_spread": 0.02, "crossover_prob": 0.9, "mutation_prob": 1.0},
    "catgait-push": {"seeds": "ladder", "seed_spread": 0.02, "crossover_prob": 0.9, "mutation_prob": 1.0,
                     "problem_config": {"speed_push": 0.25}},
    "catgait-reference": {"seeds": "reference", "seed_spread": 0.02, "crossover_prob": 0.9, "mutation_prob": 1.0},
    "catgait-thesis": {"seeds": "reference", "seed_spread": 0.0, "crossover_prob": 0.3, "mutation_prob": 0.1},
}


def _spec(name: str, pop: int, generations: int, seconds: float, seed: int) -> dict[str, Any]:
    cfg = CONFIGS[name]
    return {"problem": "fixed-speed", "pop_size": pop, "generations": generations, "seed": seed,
            "trial_seconds": seconds, "seed_with_reference": True, "seed_spread": cfg["seed_spread"],
            "crossover_prob": cfg["crossover_prob"], "mutation_prob": cfg["mutation_prob"],
            "problem_config": {"seeds": cfg["seeds"], **cfg.get("problem_config", {})}, "keep_every_k": 1}


class InProcessStages:
    """Runs jobs through the service's own runner and storage (one SQLite file, process-pool workers).

    It is also the climb's `StageRunner`: a stage is one job."""

    def __init__(self, url: str, workers: int) -> None:
        from service.storage.engine import get_engine, session_factory
        from service.storage.migrate import upgrade

        upgrade(url)
        self.sessions = session_factory(get_engine(url))
        self.workers = workers
        self.kept_F: list[np.ndarray] = []  # final population and archive of every job run
        self.kept_G: list[np.ndarray] = []
        self.n_feasible = 0

    def run_job(self, *, name: str, spec: dict[str, Any]) -> Any:
        """Run one job to its end; returns its final population (an AlgorithmState), keeps its archive."""
        from service.runner.runner import JobRunner
        from service.storage import reads
        from service.storage import repository as repo
        from workers.local import ProcessPoolEvaluator

        with self.sessions() as s:
            job_id = repo.create_job(s, job=validate_job(spec), name=name).id
        evaluator = ProcessPoolEvaluator(processes=self.workers)
        try:
            JobRunner(sessions=self.sessions, evaluator=evaluator, poll_seconds=0.05).run_forever(job_id=job_id)
        finally:
            evaluator.close()
        with self.sessions() as s:
            final = reads.load_latest_generation(s, job_id=job_id)
            _, aF, aG = reads.load_archive_objectives(s, job_id=job_id)
        assert final is not None
        self.kept_F += [final.F, aF.reshape(-1, final.F.shape[1])]
        self.kept_G += [final.G, aG.reshape(len(aF), final.G.shape[1])]
        self.n_feasible = int((final.CV.ravel() <= 0).sum())
        return final

    def run_stage(self, *, name: str, spec: dict[str, Any]) -> StageOutcome:
        final = self.run_job(name=name, spec=spec)
        return StageOutcome.from_population(final.X, final.F, final.G, CONSTRAINTS)

    def feasible_F(self) -> np.ndarray:
        """The feasible (F) of every final population and archive kept so far."""
        F, G = np.vstack(self.kept_F), np.vstack(self.kept_G)
        return F[(G <= 0).all(axis=1)]


def run_catgait(name: str, pop: int, generations: int, seconds: float, workers: int, seed: int) -> dict[str, Any]:
    """One job through the service's own runner and storage; returns the feasible (F) it kept."""
    spec = _spec(name, pop, generations, seconds, seed)
    with tempfile.TemporaryDirectory() as tmp:
        jobs = InProcessStages(f"sqlite:///{Path(tmp) / 'front.sqlite'}", workers)
        t0 = time.perf_counter()
        jobs.run_job(name=name, spec=spec)
        wall = time.perf_counter() - t0
        F = jobs.feasible_F()
    return {"F": F, "n_feasible": jobs.n_feasible, "wall": wall, "spec": spec, "rollouts": pop * generations}


def run_climb(stages_text: str, seconds: float, workers: int, seed: int) -> dict[str, Any]:
    """The speed climb (`catgait climb`): stage jobs through the same runner, from the reference walk's
    speed ladder only; scored on every stage's final population and archive."""
    from service.jobs.climb import run_climb as climb

    stages = parse_stages(stages_text)
    base = _spec("catgait", 4, 1, seconds, seed)
    with tempfile.TemporaryDirectory() as tmp:
        jobs = InProcessStages(f"sqlite:///{Path(tmp) / 'climb.sqlite'}", workers)
        t0 = time.perf_counter()

        def report(r: Any) -> None:
            print(f"  climb stage {r.name}: window {r.window}, fastest feasible {r.fastest_feasible:.3f} m/s "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)

        records = climb(stages=stages, runner=jobs, base=base, name="climb", progress=report)
        wall = time.perf_counter() - t0
        F = jobs.feasible_F()
    n_feasible = len(union_front([r.outcome for r in records])[1])
    return {"F": F, "n_feasible": n_feasible, "wall": wall, "rollouts": sum(s.rollouts for s in stages),
            "stages": [{"name": r.name, "window": r.window, "fastest_feasible": r.fastest_feasible}
                       for r in records]}


_PROBLEM: FixedSpeedProblem | None = None


def _evaluate(args: tuple[float, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    global _PROBLEM
    seconds, x = args
    if _PROBLEM is None or _PROBLEM.seconds != seconds:
        _PROBLEM = FixedSpeedProblem(seconds=seconds)
    ev = _PROBLEM.evaluate(x)
    return ev.objectives, ev.constraints


def run_pymoo(pop: int, generations: int, seconds: float, workers: int, seed: int) -> dict[str, Any]:
    """Plain pymoo NSGA-II (its defaults), unseeded, a multiprocessing pool evaluating the same problem."""
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.problem import Problem
    from pymoo.optimize import minimize

    shape = FixedSpeedProblem(seconds=seconds)
    seen_F: list[np.ndarray] = []
    seen_G: list[np.ndarray] = []

    class _Pooled(Problem):
        def __init__(self, pool: ProcessPoolExecutor) -> None:
            super().__init__(n_var=shape.n_var, n_obj=shape.n_obj, n_ieq_constr=shape.n_constr,
                             xl=shape.xl, xu=shape.xu)
            self.pool = pool

        def _evaluate(self, X: np.ndarray, out: dict[str, Any], *args: Any, **kwargs: Any) -> None:
            res = list(self.pool.map(_evaluate, [(seconds, x) for x in X]))
            out["F"] = np.array([r[0] for r in res])
            out["G"] = np.array([r[1] for r in res])
            seen_F.append(out["F"])
            seen_G.append(out["G"])

    t0 = time.perf_counter()
    with ProcessPoolExecutor(workers) as pool:
        res = minimize(_Pooled(pool), NSGA2(pop_size=pop), ("n_gen", generations), seed=seed, verbose=False)
    wall = time.perf_counter() - t0
    F, G = np.vstack(seen_F), np.vstack(seen_G)
    pop_G = res.pop.get("G")
    return {"F": F[(G <= 0).all(axis=1)], "n_feasible": int((pop_G <= 0).all(axis=1).sum()), "wall": wall,
            "rollouts": pop * generations}


def score(F: np.ndarray, force_limit: float) -> dict[str, Any]:
    """Max speed, hypervolume and Γ_T at the benchmark speeds of a set of feasible (torque, -speed)."""
    from pymoo.indicators.hv import HV

    out: dict[str, Any] = {"max_speed": float(-F[:, 1].min()) if len(F) else float("nan"),
                           "min_speed": float(-F[:, 1].max()) if len(F) else float("nan")}
    ideal, ref = np.array([0.0, -3.5]), np.array([N_JOINTS * force_limit**2, 0.0])
    inside = F[(F < ref).all(axis=1)] if len(F) else F
    out["hv"] = float(HV(ref_point=np.ones(2))((inside - ideal) / (ref - ideal))) if len(inside) else 0.0
    for v in SPEEDS:
        fast = F[-F[:, 1] >= v] if len(F) else F
        out[f"torque@{v}"] = float(fast[:, 0].min()) if len(fast) else None
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pop", type=int, default=60)
    ap.add_argument("--generations", type=int, default=100)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--configs", default="catgait-climb,pymoo",
                    help="comma-separated: catgait-climb, catgait, catgait-push, catgait-reference, catgait-thesis, "
                    "pymoo")
    ap.add_argument("--climb-stages", default=CLIMB_STAGES,
                    help="stages of catgait-climb (see `catgait climb --help`); its own budget, printed")
    ap.add_argument("--json", type=Path, help="also write the results here")
    args = ap.parse_args()
    force_limit = FixedSpeedProblem().settings.force_limit
    budget = args.pop * args.generations
    print(f"budget per configuration: {budget} rollouts of {args.seconds:g} s (pop {args.pop} x {args.generations} "
          f"generations), {args.workers} workers, force limit {force_limit:g} N m", flush=True)
    results = {}
    for name in args.configs.split(","):
        if name == "pymoo":
            r = run_pymoo(args.pop, args.generations, args.seconds, args.workers, args.seed)
        elif name == "catgait-climb":
            r = run_climb(args.climb_stages, args.seconds, args.workers, args.seed)
        elif name in CONFIGS:
            r = run_catgait(name, args.pop, args.generations, args.seconds, args.workers, args.seed)
        else:
            known = ", ".join([*CONFIGS, "catgait-climb", "pymoo"])
            raise SystemExit(f"unknown configuration {name!r}; known: {known}")
        s = score(r["F"], force_limit)
        results[name] = {**s, "n_feasible": r["n_feasible"], "wall_s": r["wall"], "rollouts": r["rollouts"],
                         **({"stages": r["stages"]} if "stages" in r else {})}
        print(f"{name}: {r['rollouts']} rollouts, done in {r['wall']:.0f} s", flush=True)
    head = f"{'configuration':<18} {'min m/s':>7} {'max m/s':>7} {'HV':>7} {'feasible':>8} " + " ".join(
        f"{'Γ_T@' + str(v):>9}" for v in SPEEDS)
    print(head)
    for name, r in results.items():
        cells = " ".join(f"{r[f'torque@{v}']:>9.2f}" if r[f"torque@{v}"] is not None else f"{'—':>9}"
                         for v in SPEEDS)
        print(f"{name:<18} {r['min_speed']:>7.3f} {r['max_speed']:>7.3f} {r['hv']:>7.4f} {r['n_feasible']:>8d} {cells}")
    thesis = " ".join(f"{fig10c_torque_at(v):>9.2f}" for v in SPEEDS)
    print(f"{'thesis Fig. 10c':<18} {0.2:>7.3f} {2.55:>7.3f} {'':>7} {'':>8} {thesis}")
    for name, r in results.items():
        cells = " ".join(f"{r[f'torque@{v}'] / N_JOINTS:>9.2f}" if r[f"torque@{v}"] is not None else f"{'—':>9}"
                         for v in SPEEDS)
        print(f"{name + ' /12':<18} {'':>7} {'':>7} {'':>7} {'':>8} {cells}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
