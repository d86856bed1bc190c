"""The cluster-scale benchmark's machinery at toy size, on a real local Ray and a real PostgreSQL:
the simulated workers are separate workers, the job completes through the real runner, and its
populations are exactly those of an in-memory NSGA-II run evaluating the same measured records."""

from __future__ import annotations

import re
import shutil
import tempfile
from collections.abc import Iterator

import numpy as np
import pytest
from sqlalchemy import select

from catgait_core.problems.registry import make_problem
from service.jobs.spec import validate_job
from service.runner.algorithm import Nsga2Driver
from service.runner.steady import replay
from service.storage import reads
from service.storage.arrays import rng_state_from_json, unpack
from service.storage.engine import get_engine, session_factory
from service.storage.models import EvaluationRow, GenerationRow
from tests.benchmarks.loader import load
from workers.cluster import connect_ray
from workers.simulated import load_records, pick

pytestmark = [pytest.mark.postgres, pytest.mark.timeout(240)]



def _module():  # type: ignore[no-untyped-def]
    return load("benchmarks/cluster_scale.py")


@pytest.fixture(scope="module")
def ray_local() -> Iterator[None]:
    tmp = tempfile.mkdtemp(prefix="cs_", dir="/tmp")
    conn = connect_ray(None, 2, tmp)
    try:
        yield
    finally:
        conn.close()
        shutil.rmtree(tmp, ignore_errors=True)


def _in_memory(spec_data: dict, records: list[dict]) -> list:  # type: ignore[type-arg]
    """NSGA-II with no database, no Ray: each genome gets its record by `pick`."""
    spec = validate_job(spec_data).spec
    driver = Nsga2Driver(spec, make_problem(spec.problem, **spec.problem_kwargs()))
    states = []
    for _ in range(spec.generations):
        X = driver.ask()
        recs = [pick(records, x) for x in X]
        driver.tell(np.array([r["objectives"] for r in recs]), np.array([r["constraints"] for r in recs]))
        states.append(driver.capture())
    return states


@pytest.mark.parametrize("node_dispatch", [False, True], ids=["per-slot", "node"])
def test_toy_cluster_run_is_the_in_memory_run(pg_db_url: str, ray_local: None, node_dispatch: bool) -> None:
    cs = _module()
    r = cs.run_scale(pg_db_url, workers=6, pop=8, genes=43, generations=3, time_scale=0.02, hosts=2, seed=5,
                     node_dispatch=node_dispatch)
    assert r.mode == "generational" + ("+node" if node_dispatch else "")
    assert re.fullmatch(
        r"mode=generational(\+node)? workers=6 pop=8 genes=43 generations=3 busy=[0-9.]+ coord_frac=[0-9.]+ "
        r"results_per_s=[0-9.]+ bytes_per_gen=[0-9]+ coord_frac_rows=[0-9.]+ stall=[0-9.]+",
        r.line(),
    ), r.line()
    assert 0.0 < r.busy <= 1.0 and 0.0 < r.coord_frac < 1.0 and r.bytes_per_gen > 0
    # the workers' record of their rollouts: a barrier per generation leaves gaps no rollout fills
    assert 0.0 < r.stall < 1.0 and 0.0 < r.stall_after_gen1 < 1.0
    # ... and the hosts' record of the work they held: the barrier starves workers too
    assert 0.0 < r.starved_after_gen1 < 1.0 and r.lead_s > 0.0 and r.tail_s > 0.0
    records = load_records(cs.DATA / "rollouts_fixed-speed.json", cs.PHASES["late"])
    ref = _in_memory(cs.job_spec("fixed-speed", 8, 3, 5), records)
    assert r.n_results == ref[-1].n_eval
    sessions = session_factory(get_engine(pg_db_url))
    with sessions() as s:
        rows = s.execute(
            select(GenerationRow.gen, GenerationRow.pop_f)
            .where(GenerationRow.job_id == r.job_id)
            .order_by(GenerationRow.gen)
        ).all()
        assert [g for g, _ in rows] == [st.gen for st in ref]
        for (_, pop_f), st in zip(rows, ref, strict=True):  # every generation, not only the last
            assert unpack(pop_f).tobytes() == st.F.tobytes()
        final = reads.load_latest_generation(s, job_id=r.job_id)
        assert final is not None
        assert final.X.tobytes() == ref[-1].X.tobytes() and final.F.tobytes() == ref[-1].F.tobytes()
        workers_gen1 = set(
            s.scalars(select(EvaluationRow.worker).where(EvaluationRow.job_id == r.job_id, EvaluationRow.gen == 1))
        )
    # 8 evaluations on 6 idle simulated workers: the least-loaded dispatch used every one of them; with
    # node dispatch a result names its node (a slot host), and both of the 2 got their share
    assert len(workers_gen1) == (2 if node_dispatch else 6), workers_gen1


def test_chunked_simulated_run_is_the_in_memory_run(pg_db_url: str, ray_local: None) -> None:
    """12 evaluations on 2 simulated workers with up to 3 per actor call (the slot host's
    `evaluate_many`): the same populations, generation by generation."""
    cs = _module()
    r = cs.run_scale(pg_db_url, workers=2, pop=12, genes=43, generations=3, time_scale=0.01, hosts=1, seed=6,
                     chunk=3)
    records = load_records(cs.DATA / "rollouts_fixed-speed.json", cs.PHASES["late"])
    ref = _in_memory(cs.job_spec("fixed-speed", 12, 3, 6), records)
    sessions = session_factory(get_engine(pg_db_url))
    with sessions() as s:
        rows = s.execute(select(GenerationRow.pop_x, GenerationRow.pop_f).where(GenerationRow.job_id == r.job_id)
                         .order_by(GenerationRow.gen)).all()
        assert len(rows) == 3
        for (pop_x, pop_f), st in zip(rows, ref, strict=True):
            assert unpack(pop_f).tobytes() == st.F.tobytes()
            if pop_x is not None:
                assert unpack(pop_x).tobytes() == st.X.tobytes()


def test_ask_ahead_simulated_run_is_its_replay(pg_db_url: str, ray_local: None) -> None:
    """`--batch 4 --ask-ahead` over node dispatch: every step's survivors are the in-memory replay of
    the application order the steps recorded (arrival order is Ray's), with the lagged ask."""
    cs = _module()
    r = cs.run_scale(pg_db_url, workers=6, pop=8, genes=43, generations=3, time_scale=0.02, hosts=2, seed=5,
                     batch=4, node_dispatch=True, ask_ahead=1)
    assert r.mode == "steady/4+ahead+node"
    records = load_records(cs.DATA / "rollouts_fixed-speed.json", cs.PHASES["late"])
    spec = validate_job(cs.job_spec("fixed-speed", 8, 3, 5, batch=4, ask_ahead=1)).spec
    assert spec.ask_ahead == 1 and spec.steady_batch == 4
    problem = make_problem(spec.problem, **spec.problem_kwargs())

    def evaluate(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rec = pick(records, x)
        return np.asarray(rec["objectives"]), np.asarray(rec["constraints"])

    sessions = session_factory(get_engine(pg_db_url))
    with sessions() as s:
        rows = s.execute(select(GenerationRow.gen, GenerationRow.pop_f, GenerationRow.rng_state)
                         .where(GenerationRow.job_id == r.job_id).order_by(GenerationRow.gen)).all()
    applied = [rng_state_from_json(rs)["steady"]["applied"] for _, _, rs in rows[1:]]
    ref = replay(spec, problem, evaluate, applied)
    assert [g for g, _, _ in rows] == [st.gen for st in ref] == list(range(1, spec.generations + 1))
    for (_, pop_f, _), st in zip(rows, ref, strict=True):
        assert unpack(pop_f).tobytes() == st.F.tobytes()


def test_bad_options_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    cs = _module()
    assert cs.main(["--genes", "44"]) == 2
    assert cs.main(["--workers", "0"]) == 2
    assert cs.main(["--chunk", "0"]) == 2
    assert cs.main(["--node-dispatch", "--chunk", "2"]) == 2
    assert cs.main(["--node-dispatch", "--linger", "-1"]) == 2
    assert cs.main(["--problem-config", "{not json"]) == 2
    assert cs.main(["--ask-ahead"]) == 2  # steady-state only
    assert "must" in capsys.readouterr().err


def test_stall_is_the_time_no_rollout_runs() -> None:
    cs = _module()
    spans = [(1.0, 3.0), (2.0, 4.0), (6.0, 7.0), (6.5, 6.8), (9.0, 12.0)]
    # [0, 10]: rollouts cover 1-4, 6-7, 9-10 -> 5 of 10 s, the rest every worker waited
    assert cs.stall_fraction(spans, 0.0, 10.0) == 0.5
    assert cs.stall_fraction(spans, 1.0, 4.0) == 0.0
    assert cs.stall_fraction([], 0.0, 2.0) == 1.0


def test_starved_is_the_worker_time_no_work_was_sent_for() -> None:
    cs = _module()
    # two workers; work arrives: 1 task at 0 (runs 0-2), 2 tasks at 1 (run 1-3 and 2-4)
    arrivals = [(0.0, 1), (1.0, 2)]
    spans = [(0.0, 2.0), (1.0, 3.0), (2.0, 4.0)]
    # held: 1 on [0,1) (one worker lacks work), 3 on [1,2), 2 on [2,3), 1 on [3,4), 0 after
    assert cs.starved_fraction(arrivals, spans, 2, 0.0, 4.0) == (1.0 + 1.0) / 8.0
    assert cs.starved_fraction(arrivals, spans, 2, 1.0, 3.0) == 0.0
    assert cs.starved_fraction(arrivals, spans, 2, 0.0, 6.0) == (1.0 + 1.0 + 2.0 * 2.0) / 12.0
    assert cs.starved_fraction([], [], 4, 0.0, 1.0) == 1.0


def test_busy_of_a_window_counts_the_rollout_time_inside_it() -> None:
    cs = _module()
    spans = [(0.0, 2.0), (1.0, 3.0), (2.0, 4.0)]
    assert cs.busy_fraction(spans, 2, 0.0, 4.0) == 6.0 / 8.0
    assert cs.busy_fraction(spans, 2, 1.0, 3.0) == 4.0 / 4.0  # both workers busy throughout
    assert cs.busy_fraction(spans, 3, 3.0, 5.0) == 1.0 / 6.0
    assert cs.busy_fraction(spans, 2, 2.0, 2.0) != cs.busy_fraction(spans, 2, 2.0, 2.0)  # empty window: NaN
