"""A speed climb as a chain of ordinary fixed-speed jobs (the plan is `catgait_core.climb`).

Each stage is a normal job, stored, resumable and bit-identical like any other; the climb adds only
how a stage's spec follows from the results before it. A `StageRunner` is the one seam: it runs (or
finds, when a restarted climb asks again) the job of one stage and returns its final population.
`catgait climb` runs stages through the REST API; the front benchmark runs them in-process.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from catgait_core.climb import Stage, StageOutcome, fastest_feasible, stage_seeds, window_after
from service.jobs.spec import validate_job

#: Speed push of the pinned stages (a fifth of the offspring try a target speed up to 10 % higher).
PINNED_PUSH = 0.2


class StageRunner(Protocol):
    """Runs one stage's job to its end (or finds the finished one by name) and returns its final population."""

    def run_stage(self, *, name: str, spec: dict[str, Any]) -> StageOutcome: ...


@dataclass(frozen=True)
class StageRecord:
    """A finished stage: its job's name and spec, the window it searched, what it found."""

    name: str
    spec: dict[str, Any]
    window: tuple[float | None, float | None]
    outcome: StageOutcome

    @property
    def fastest_feasible(self) -> float:
        return fastest_feasible([self.outcome])


def stage_spec(*, base: dict[str, Any], stage: Stage, index: int, window: tuple[float | None, float | None],
               seeds: list[list[float]], push: float) -> dict[str, Any]:
    """The job spec of stage `index`: the base spec, the stage's size, its window and seeds, seed + index.

    The open first stage (no window) runs without the push: it is the front's slow end."""
    config = dict(base.get("problem_config", {}))
    config["seeds"] = seeds
    pinned = window != (None, None)
    for key, bound in (("speed_min", window[0]), ("speed_max", window[1])):
        if bound is not None:
            config[key] = bound
    if pinned and push > 0:
        config["speed_push"] = push
    spec = {**base, "problem": "fixed-speed", "pop_size": stage.pop, "generations": stage.generations,
            "seed": int(base.get("seed", 1)) + index, "seed_with_reference": True, "problem_config": config}
    validate_job(spec)  # a bad base spec fails here, before any job is submitted
    return spec


def run_climb(*, stages: list[Stage], runner: StageRunner, base: dict[str, Any], name: str,
              carriers: int | None = None, push: float = PINNED_PUSH,
              progress: Callable[[StageRecord], None] | None = None) -> list[StageRecord]:
    """Run the stages in order, each planned from the outcomes of those before it.

    Stage jobs are named `{name}/{k}`; the plan is a pure function of earlier outcomes, so a climb
    restarted after a crash asks for the same jobs and its runner finds the finished ones."""
    records: list[StageRecord] = []
    for index, stage in enumerate(stages):
        outcomes = [r.outcome for r in records]
        window = window_after(stage, outcomes)
        k = carriers if carriers is not None else max(2, stage.pop // 3)
        spec = stage_spec(base=base, stage=stage, index=index, window=window,
                          seeds=stage_seeds(outcomes, window, k, stage.pop), push=push)
        stage_name = f"{name}/{index}"
        record = StageRecord(name=stage_name, spec=spec, window=window,
                             outcome=runner.run_stage(name=stage_name, spec=spec))
        records.append(record)
        if progress is not None:
            progress(record)
    return records
