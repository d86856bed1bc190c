"""Retention: every generation's objectives stay; whole-population genomes stay for the current
population and every K-th generation only, so storage per generation is bounded; the genomes of every
generation's first front and of the Pareto archive always stay (every point of a past front opens)."""

from __future__ import annotations

import numpy as np
from sqlalchemy import select

from service.jobs.spec import validate_job
from service.runner.runner import JobRunner
from service.storage import reads
from service.storage import repository as repo
from service.storage.arrays import unpack
from service.storage.models import GenerationRow
from tests.service.helpers import reference_run
from workers.local import SerialEvaluator

K = 5
GENS = 23
POP = 10
N_VAR = 8


def test_retention_policy_holds(sessions) -> None:  # type: ignore[no-untyped-def]
    spec = {
        "problem": "zdt2",
        "pop_size": POP,
        "generations": GENS,
        "seed": 3,
        "keep_every_k": K,
        "archive_size": 6,
        "problem_config": {"n_var": N_VAR},
    }
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(spec)).id
    JobRunner(sessions=sessions, evaluator=SerialEvaluator(), lease_seconds=10, heartbeat_seconds=1).run_forever(
        job_id=job_id
    )
    keyframes = {1, *range(K, GENS + 1, K)}
    with sessions() as s:
        rows = s.scalars(select(GenerationRow).where(GenerationRow.job_id == job_id).order_by(GenerationRow.gen)).all()
        assert len(rows) == GENS
        assert {r.gen for r in rows if r.pop_x is not None} == keyframes | {GENS}
        assert {r.gen for r in rows if r.offspring_x is not None} == keyframes
        assert all(r.pop_f is not None and r.pop_rank is not None and r.pop_cv is not None for r in rows)
        stats = reads.storage_stats(s, job_id=job_id)
        arch = reads.archive(s, job_id=job_id)
        hist = reads.history(s, job_id=job_id)
        last = reads.get_population(s, job_id=job_id)
        front = reads.pareto_front(s, job_id=job_id)
        # an individual from a pruned generation that is still in the archive keeps its genome
        pruned_member = next((tuple(k) for k in arch.keys if k[0] not in keyframes), None)
        ind = (
            reads.get_individual(s, job_id=job_id, gen=pruned_member[0], index=pruned_member[1])
            if pruned_member
            else None
        )
        lost = reads.get_individual(s, job_id=job_id, gen=2, index=0)
        progress = reads.job_progress(s, job_id=job_id)
        exported = reads.export_arrays(s, job_id=job_id)
        ref = reference_run(spec)
        distinct_front: set[tuple[int, int]] = set()
        for h, r in zip(hist, ref, strict=True):  # every first-front member of every generation
            on_front = np.flatnonzero(r.rank == 0)
            assert len(on_front) and np.array_equal(h.rank, r.rank)
            for k in on_front:
                g, i = (int(v) for v in r.origin[k])
                distinct_front.add((g, i))
                got = reads.get_individual(s, job_id=job_id, gen=g, index=i)
                assert got.x is not None and got.x.tobytes() == r.X[k].tobytes(), (h.gen, g, i)
            kept = reads.front_genomes(s, job_id=job_id, keys=r.origin[on_front])
            assert len(kept) == len(on_front)
    assert stats["archive"] <= 6 and len(arch.keys) == stats["archive"] > 0
    assert np.all(arch.F[:, 0] >= 0)
    # bounded: genome bytes = keyframe populations + keyframe offspring + archive; not GENS x POP x N_VAR
    genome = POP * N_VAR * 8
    assert stats["genome_bytes"] <= (2 * len(keyframes) + 1) * (genome + 64)
    # first-front genomes: one row per distinct evaluation that was ever on a first front, no more
    assert stats["front_genomes"] == len(distinct_front) < GENS * POP
    assert stats["front_genome_bytes"] <= len(distinct_front) * (N_VAR * 8 + 64)
    assert stats["archive_bytes"] <= 6 * (N_VAR * 8 + 2 * 8 + 3 * 64)
    assert stats["evaluations"] == GENS * POP
    assert [h.gen for h in hist] == list(range(1, GENS + 1))
    assert all(h.F.tobytes() == r.F.tobytes() for h, r in zip(hist, ref, strict=True))
    assert last.X is not None and last.X.tobytes() == ref[-1].X.tobytes()
    assert np.all(front.rank == 0) and len(front.F) >= 1
    assert ind is not None, "expected an archive member from a pruned generation"
    assert ind.x is not None and ind.f is not None
    assert lost.f is not None and lost.status == "done"  # objectives of pruned generations stay
    assert progress.generations_done == GENS and progress.pending_generation is None
    assert progress.evals_per_s and progress.evals_per_s > 0
    assert exported["history_F"].shape == (GENS * POP, 2) and exported["final_X"].shape == (POP, N_VAR)
    assert unpack(rows[0].pop_x).shape == (POP, N_VAR)
