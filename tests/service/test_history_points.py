"""The convergence point each commit stores (`generations.history_point`) is the point the history
would score from the generation's F and CV, and the history serves it with the very bytes it
served when it scored every point itself: on jobs whose hypervolume reference is the problem's own
(zdt1) or the first feasible generation's (cpg-gru), with generations before any feasible one, all
feasible ones, infeasible ones after the reference was chosen, members beyond the reference, a
non-finite objective, a generation without a stored point, and retention-pruned genomes. Also the
migration that backfills old rows."""

from __future__ import annotations

import math
import uuid
from typing import Any

import numpy as np
from sqlalchemy import inspect, select, text, update
from sqlalchemy.orm import Session

from service.api.views import history_out, hv_reference
from service.jobs import convergence
from service.jobs.spec import validate_job
from service.jobs.state import AlgorithmState
from service.storage import generations as gen_store
from service.storage import reads
from service.storage import repository as repo
from service.storage.engine import create_db_engine, dispose_engines, get_engine, session_factory
from service.storage.migrate import downgrade, upgrade
from service.storage.models import GenerationRow

OWNER = "history-points-test"
N = 12
# per generation: how many members are feasible (CV <= 0); None: all of them
FEASIBLE = {1: 0, 2: 0, 3: 5, 4: None, 5: 0, 6: 7, 7: None, 8: 1, 9: None}
NOT_FINITE_GEN = 8  # its one feasible member's objective is inf: stored and served as scored


def _state(gen: int, n_var: int, n_constr: int) -> AlgorithmState:
    rng = np.random.default_rng(100 + gen)
    F = rng.random((N, 2)) * np.array([1.0, 10.0]) / (1 + gen / 4)
    F[0] = [5.0, 50.0]  # beyond any reference: counted in the statistics, not in the hypervolume
    F[1] = F[2]  # a duplicate
    n_feasible = FEASIBLE.get(gen)
    CV = np.zeros(N) if n_feasible is None else np.r_[np.zeros(n_feasible), rng.random(N - n_feasible) + 0.1]
    CV = CV[rng.permutation(N)]
    if gen == NOT_FINITE_GEN:
        F[np.flatnonzero(CV <= 0)[0]] = [np.inf, 1.0]
    return AlgorithmState(
        gen=gen, X=rng.random((N, n_var)), F=F, G=np.zeros((N, n_constr)), CV=CV.reshape(-1, 1),
        rank=np.arange(N, dtype=np.int64) % 3, crowding=np.r_[np.inf, rng.random(N - 1)],
        origin=np.column_stack([np.full(N, gen), np.arange(N)]).astype(np.int64),
        rng_state=rng.bit_generator.state, n_iter=gen + 1, n_eval=N * gen,
    )


def _job(s: Session, problem: str, generations: int) -> int:
    """A job committed through the storage layer as the runner commits, genomes kept every 3rd generation."""
    config = {"n_var": 3} if problem == "zdt1" else {}
    job = validate_job({"problem": problem, "pop_size": N, "generations": 20, "seed": 1, "problem_config": config})
    job_id = repo.create_job(s, job=job).id
    assert repo.claim_job(s, owner=OWNER, lease_seconds=600, job_id=job_id) is not None
    for gen in range(1, generations + 1):
        _commit(s, job_id, gen)
    return job_id


def _commit(s: Session, job_id: int, gen: int) -> None:
    d = reads.get_job(s, job_id=job_id).description
    state = _state(gen, d.n_var, d.n_constr)
    gen_store.store_offspring(s, job_id=job_id, owner=OWNER, gen=gen, x=state.X, keep_genomes=gen % 3 == 1)
    gen_store.commit_generation(s, job_id=job_id, owner=OWNER, state=state)


def _points(s: Session, job_id: int) -> dict[int, Any]:
    """The decoded points, by generation (None where none is stored)."""
    return {p.gen: p.point for p in reads.history_points(s, job_id=job_id)}


def _stored_bytes(s: Session, job_id: int) -> dict[int, bytes | None]:
    g = GenerationRow
    rows = s.execute(select(g.gen, g.history_point).where(g.job_id == job_id).order_by(g.gen)).all()
    return {gen: None if b is None else bytes(b) for gen, b in rows}


def _bodies(s: Session, job_id: int) -> list[str]:
    """The history's JSON bodies as a new server process serves them (fresh caches)."""
    out = []
    for since, max_points in ((1, None), (1, 4), (5, None), (4, 2)):
        ns = f"test-{uuid.uuid4().hex}"
        out.append(history_out(s, job_id, ns, since=since, max_points=max_points).model_dump_json())
    return out


def _scored_at_read(s: Session, job_id: int) -> list[str]:
    """The bodies with every stored point removed: the history scores each one from F and CV, the way
    it served every point before points were stored."""
    s.execute(update(GenerationRow).where(GenerationRow.job_id == job_id).values(history_point=None))
    try:
        return _bodies(s, job_id)
    finally:
        s.rollback()


def test_stored_points_are_the_scored_points_and_serve_the_same_bytes(sessions) -> None:  # type: ignore[no-untyped-def]
    with sessions() as s:
        for problem in ("cpg-gru", "zdt1"):
            job_id = _job(s, problem, len(FEASIBLE))
            job = reads.get_job(s, job_id=job_id)
            ref = hv_reference(s, job, f"ref-{uuid.uuid4().hex}")
            assert ref is not None
            points = _points(s, job_id)
            rows = {r.gen: r for r in reads.history(s, job_id=job_id)}
            assert set(points) == set(rows) == set(FEASIBLE)
            for gen, point in points.items():
                CV = rows[gen].CV.reshape(-1)
                F = rows[gen].F.reshape(len(CV), -1)
                assert point["n_feasible"] == int(np.sum(CV <= 0))
                assert point["objectives"] == convergence.objective_stats(F, CV)[1]
                assert convergence.stored_hypervolume(point, ref) == (True, convergence.hypervolume(F, CV, ref))
                if problem == "cpg-gru" and gen < 3:  # before the first feasible generation: no reference yet
                    assert point["hv_reference"] is None and point["hypervolume"] is None
            if problem == "cpg-gru":
                assert math.isinf(points[NOT_FINITE_GEN]["objectives"][0]["best"])
                # chosen by generation 3 and carried on to the last
                assert points[NOT_FINITE_GEN + 1]["hv_reference"] == {"ideal": ref.ideal.tolist(),
                                                                      "reference": ref.reference.tolist()}
                # a generation committed without a point (older code): the next commit finds the
                # reference from the first feasible generation instead
                s.execute(update(GenerationRow).where(GenerationRow.job_id == job_id, GenerationRow.gen == 9)
                          .values(history_point=None))
                s.commit()
                _commit(s, job_id, 10)
                assert _points(s, job_id)[10]["hv_reference"] == points[NOT_FINITE_GEN + 1]["hv_reference"]
                assert _points(s, job_id)[9] is None
            history = history_out(s, job_id, f"kept-{uuid.uuid4().hex}")
            kept = [p.genomes_retained for p in history.generations]
            assert any(kept) and not all(kept)
            assert {p.n_feasible for p in history.generations} >= {0, N}
            assert any(0 < (p.hypervolume or 0) for p in history.generations)
            assert _bodies(s, job_id) == _scored_at_read(s, job_id)


def test_old_generations_get_their_points_from_the_migration(blank_db_url: str) -> None:
    """A 0006 database (no `history_point`; made by downgrading one holding both jobs) gets, on upgrade,
    the very points the commits stored, the same history bodies, and its jobs go on."""
    upgrade(blank_db_url)
    sessions = session_factory(get_engine(blank_db_url))
    with sessions() as s:
        jobs = [_job(s, problem, len(FEASIBLE) - 1) for problem in ("cpg-gru", "zdt1")]
        stored = {j: _stored_bytes(s, j) for j in jobs}
        bodies = {j: _bodies(s, j) for j in jobs}
    dispose_engines()
    downgrade(blank_db_url, "0006")
    engine = create_db_engine(blank_db_url)
    with engine.connect() as conn:
        assert "history_point" not in {c["name"] for c in inspect(conn).get_columns("generations")}
        assert conn.execute(text("SELECT count(*) FROM generations")).scalar_one() == 2 * (len(FEASIBLE) - 1)
    engine.dispose()
    upgrade(blank_db_url)
    engine = create_db_engine(blank_db_url)
    with engine.connect() as conn:
        names = [c["name"] for c in inspect(conn).get_columns("generations")]
    engine.dispose()
    if blank_db_url.startswith("sqlite"):  # among the scalars: reading it walks no blob
        assert names.index("history_point") < names.index("pop_f") and names[-2:] == ["offspring_x", "pop_x"]
    sessions = session_factory(get_engine(blank_db_url))
    with sessions() as s:
        for j in jobs:
            assert _stored_bytes(s, j) == stored[j]
            assert _bodies(s, j) == bodies[j]
            last = len(FEASIBLE)
            _commit(s, j, last)
            assert _points(s, j)[last] is not None
            assert _bodies(s, j) == _scored_at_read(s, j)
