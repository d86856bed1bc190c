"""Jobs in every state a job can be in, written through the real storage layer (repository calls, as
the runner makes them) into a real database, so API and dashboard tests can look at each state
without waiting for rollouts: pending, running with no feasible member yet, paused, failed,
cancelled, completed, and completed with pruned generations.

The populations are synthetic (seeded random numbers in the fixed-speed problem's shapes); every
storage invariant the runner keeps holds (offspring before results, one commit per generation,
lease-fenced writes, retention pruning by `commit_generation`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.jobs.spec import validate_job
from service.jobs.state import AlgorithmState
from service.storage import generations as gen_store
from service.storage import reads
from service.storage import repository as repo

OWNER = "state-builder"
N_VAR, N_OBJ, N_CON = 43, 2, 4
POP = 8


@dataclass(frozen=True)
class StateJobs:
    pending: int
    running_infeasible: int
    paused: int
    failed: int
    cancelled: int
    completed: int
    pruned: int

    def items(self) -> list[tuple[str, int]]:
        return list(vars(self).items())


def _spec(seed: int, generations: int, keep_every_k: int = 50) -> dict:
    return {"problem": "fixed-speed", "pop_size": POP, "generations": generations, "seed": seed,
            "trial_seconds": 3.0, "keep_every_k": keep_every_k}


def _population(sessions, job_id: int, gen: int, rng: np.random.Generator, feasible: bool) -> None:  # type: ignore[no-untyped-def]
    """Store offspring and results of `gen` and commit it, exactly in the runner's order."""
    job = None
    with sessions() as s:
        job = reads.get_job(s, job_id=job_id)
        xl = np.asarray(job.problem_description["xl"])
        xu = np.asarray(job.problem_description["xu"])
        spec = job.job_spec
        keep = gen == 1 or gen % spec.keep_every_k == 0
        n = spec.pop_size
        X = xl + (xu - xl) * rng.random((n, N_VAR))
        gen_store.store_offspring(s, job_id=job_id, owner=OWNER, gen=gen, x=X, keep_genomes=keep)
        gen_store.mark_dispatched(s, job_id=job_id, gen=gen, indices=range(n))
        F = np.column_stack([5 + 20 * rng.random(n), -0.3 * rng.random(n)])  # (torque, -speed), as the problem
        G = -rng.random((n, N_CON)) if feasible else rng.random((n, N_CON)) + 0.1
        for i in range(n):
            metrics = {"simulated": feasible, "mean_speed": float(-F[i, 1]), "fell": not feasible,
                       "stride_frequency": 1.0, "stride_length": float(-F[i, 1]),
                       **{f"duty_{leg}": 0.8 for leg in ("FL", "FR", "HL", "HR")}}
            gen_store.store_evaluation(s, job_id=job_id, gen=gen, index=i, f=F[i], g=G[i], metrics=metrics,
                                  duration_s=0.5, worker=f"host:{1000 + i % 2}")
        CV = np.clip(G, 0, None).sum(axis=1, keepdims=True)
        if feasible:
            order = np.argsort(F[:, 1])
            rank = np.empty(n, dtype=np.int64)
            rank[order] = np.arange(n) % 3  # a few members per front
            crowding = np.where(rank == 0, np.inf, rng.random(n))
        else:
            rank = np.full(n, -1, dtype=np.int64)  # pymoo does not rank infeasible survivors
            crowding = np.full(n, np.nan)
        state = AlgorithmState(
            gen=gen, X=X, F=F, G=G, CV=CV, rank=rank, crowding=crowding,
            origin=np.column_stack([np.full(n, gen), np.arange(n)]).astype(np.int64),
            rng_state=np.random.default_rng(gen).bit_generator.state, n_iter=gen, n_eval=n * gen,
        )
        gen_store.commit_generation(s, job_id=job_id, owner=OWNER, state=state, wall_s=1.0 + gen, eval_s=0.9 + gen)


def completed_job(sessions, spec: dict, name: str | None, generations: int, seed: int = 5) -> int:  # type: ignore[no-untyped-def]
    """A completed job with `spec` (its populations synthetic, as in build_states)."""
    rng = np.random.default_rng(seed)
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(spec), name=name).id
    _claim(sessions, job_id)
    for gen in range(1, generations + 1):
        _population(sessions, job_id, gen, rng, feasible=True)
    with sessions() as s:
        repo.release_job(s, job_id=job_id, owner=OWNER, status="completed")
    return job_id


def _claim(sessions, job_id: int) -> None:  # type: ignore[no-untyped-def]
    with sessions() as s:
        assert repo.claim_job(s, owner=OWNER, lease_seconds=3600, job_id=job_id) is not None


def build_states(sessions) -> StateJobs:  # type: ignore[no-untyped-def]
    """One job per state; returns their ids."""
    rng = np.random.default_rng(11)
    ids: dict[str, int] = {}
    with sessions() as s:
        ids["pending"] = repo.create_job(s, job=validate_job(_spec(1, 5)), name="state: pending").id
    with sessions() as s:
        ids["running_infeasible"] = repo.create_job(
            s, job=validate_job(_spec(2, 5)), name="state: running, none feasible"
        ).id
    _claim(sessions, ids["running_infeasible"])
    for gen in (1, 2):
        _population(sessions, ids["running_infeasible"], gen, rng, feasible=False)
    for name, status in (("paused", "paused"), ("failed", "failed"), ("cancelled", "cancelled"),
                         ("completed", "completed")):
        with sessions() as s:
            ids[name] = repo.create_job(s, job=validate_job(_spec(3, 3 if name == "completed" else 5)),
                                        name=f"state: {name}").id
        _claim(sessions, ids[name])
        gens = 3 if name == "completed" else 2
        for gen in range(1, gens + 1):
            _population(sessions, ids[name], gen, rng, feasible=True)
        with sessions() as s:
            if status in ("paused", "cancelled"):
                repo.set_status(s, job_id=ids[name], action="pause" if status == "paused" else "cancel")
                repo.release_job(s, job_id=ids[name], owner=OWNER)
            elif status == "failed":
                repo.release_job(s, job_id=ids[name], owner=OWNER, status="failed",
                                 error="RuntimeError: the evaluator broke\nTraceback (most recent call last): ...")
            else:
                repo.release_job(s, job_id=ids[name], owner=OWNER, status="completed")
    with sessions() as s:
        ids["pruned"] = repo.create_job(
            s, job=validate_job(_spec(4, 6, keep_every_k=4)), name="state: pruned generations"
        ).id
    _claim(sessions, ids["pruned"])
    for gen in range(1, 7):
        _population(sessions, ids["pruned"], gen, rng, feasible=True)
    with sessions() as s:
        repo.release_job(s, job_id=ids["pruned"], owner=OWNER, status="completed")
    return StateJobs(**ids)
