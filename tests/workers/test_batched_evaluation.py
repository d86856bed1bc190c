"""Evaluators hand a batching problem (cpg-gru: one controller run per batch) several genomes at once,
and every result is still the one that genome gets alone, bit for bit; a bad genome in a batch fails
alone."""

from __future__ import annotations

import numpy as np
import pytest

from catgait_core import make_problem
from catgait_core.cpg import anchors
from workers.base import EvalTask, ProblemSpec
from workers.local import ProcessPoolEvaluator, SerialEvaluator, batch_size_of, run_task, run_tasks

NAME = "init_refined_v0.25_v0.50.json"


@pytest.fixture(scope="module")
def spec_and_genomes() -> tuple[ProblemSpec, np.ndarray]:
    config = {**anchors.problem_config(NAME), "speed_start": 0.2, "speed_end": 0.3, "seconds": 0.4, "warmup": 0.2}
    p = make_problem("cpg-gru", **config)
    x = np.asarray(anchors.load(NAME)["x"], dtype=np.float64)
    rng = np.random.default_rng(5)
    X = np.clip(x + 0.001 * (p.xu - p.xl) * rng.standard_normal((5, p.n_var)), p.xl, p.xu)
    return ProblemSpec("cpg-gru", config), X


def _alone(spec: ProblemSpec, X: np.ndarray) -> list[dict]:
    return [run_task(spec, i, x).evaluation for i, x in enumerate(X)]


def test_cpg_gru_batches_and_fixed_speed_does_not() -> None:
    assert batch_size_of(ProblemSpec("cpg-gru", {})) > 1
    assert batch_size_of(ProblemSpec("fixed-speed", {})) == 1
    assert batch_size_of(ProblemSpec("no-such-problem", {})) == 1  # run_task reports the error per task


def test_a_batch_gives_each_genome_its_own_result(spec_and_genomes) -> None:  # type: ignore[no-untyped-def]
    spec, X = spec_and_genomes
    alone = _alone(spec, X)
    batched = list(run_tasks(spec, list(enumerate(X))))
    assert [r.index for r in batched] == list(range(len(X)))
    assert [r.evaluation for r in batched] == alone
    serial = sorted(SerialEvaluator().evaluate(spec, [EvalTask(i, x) for i, x in enumerate(X)]), key=lambda o: o.index)
    assert [o.evaluation.to_dict() for o in serial] == alone  # type: ignore[union-attr]
    pool = ProcessPoolEvaluator(processes=2)
    try:
        outcomes = sorted(pool.evaluate(spec, [EvalTask(i, x) for i, x in enumerate(X)]), key=lambda o: o.index)
    finally:
        pool.close()
    assert [o.evaluation.to_dict() for o in outcomes] == alone  # type: ignore[union-attr]
    assert all(o.attempts == 1 for o in outcomes)


def test_an_invalid_genome_in_a_batch_fails_alone(spec_and_genomes) -> None:  # type: ignore[no-untyped-def]
    spec, X = spec_and_genomes
    bad = X.copy()
    bad[2, 7] = np.nan
    results = list(run_tasks(spec, list(enumerate(bad))))
    assert results[2].evaluation is None and "not finite" in (results[2].error or "")
    ok = [r.evaluation for k, r in enumerate(results) if k != 2]
    assert ok == [e for k, e in enumerate(_alone(spec, X)) if k != 2]
