"""On-demand analysis of one individual: plots data and a rendered replay, computed once and cached.

An individual's rollout is a pure function of (problem, config, genome), so re-running it with
recording on reproduces exactly what the optimiser evaluated. That makes the results cacheable
forever under a content key (sha256 of problem, config and the genome's float64 bytes): an
in-process LRU bounded in bytes, plus an optional on-disk cache that survives restarts and is
shared by every server pointed at the same directory. Content keys (not job ids) keep a disk cache
valid when databases are recreated and ids reused.

Rollouts hold a PyBullet client each; reports and replays get one problem instance per lock, so a
slow replay (≈ 50 ms per rendered frame) does not hold up the plots of another individual.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from catgait_core.analysis import individual_report
from catgait_core.problems.base import jsonable
from catgait_core.problems.registry import make_problem
from catgait_core.problems.simulated import RolloutProblem
from catgait_core.replay import frames_to_gif, replay_render_every
from catgait_core.rover import LEG_NAMES

CACHE_VERSION = 1  # bump when the report layout or the replay rendering changes


class NoRollout(Exception):
    """The problem has no simulated rollout (e.g. ZDT): there is nothing to plot or replay."""


@dataclass(frozen=True)
class Subject:
    """What identifies one analysis: the problem as the job built it and the genome."""

    problem: str
    config: dict[str, Any]
    x: np.ndarray
    stored_f: np.ndarray | None = None

    def key(self, kind: str) -> str:
        blob = json.dumps({"v": CACHE_VERSION, "kind": kind, "problem": self.problem, "config": self.config},
                          sort_keys=True, default=str).encode()
        return hashlib.sha256(blob + np.ascontiguousarray(self.x, dtype="<f8").tobytes()).hexdigest()


class ByteLRU:
    """A thread-safe LRU of bytes values bounded by their total size."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self._data: OrderedDict[str, bytes] = OrderedDict()
        self._size = 0
        self._lock = threading.Lock()

    def get(self, key: str) -> bytes | None:
        with self._lock:
            value = self._data.get(key)
            if value is not None:
                self._data.move_to_end(key)
            return value

    def put(self, key: str, value: bytes) -> None:
        with self._lock:
            old = self._data.pop(key, None)
            if old is not None:
                self._size -= len(old)
            if len(value) > self.max_bytes:
                return
            self._data[key] = value
            self._size += len(value)
            while self._size > self.max_bytes:
                _, dropped = self._data.popitem(last=False)
                self._size -= len(dropped)

    def __len__(self) -> int:
        return len(self._data)


class AnalysisCache:
    """Computes and caches individual reports (JSON bytes) and replays (animated GIF bytes)."""

    def __init__(self, cache_dir: str | os.PathLike[str] | None = None, max_bytes: int = 256 * 2**20) -> None:
        self.cache_dir = Path(cache_dir) if cache_dir else None
        self.memory = ByteLRU(max_bytes)
        self._locks = {"report": threading.Lock(), "replay": threading.Lock()}
        self._problems: dict[str, OrderedDict[str, RolloutProblem]] = {"report": OrderedDict(), "replay": OrderedDict()}
        self.computed = {"report": 0, "replay": 0}  # rollouts actually run (for tests and /metrics)

    # ------------------------------------------------------------------ public

    def report(self, subject: Subject) -> tuple[bytes, str]:
        """JSON plots data (footfalls, torque cycles, speed vs target, realised gait, reproducibility)
        and where it came from: `memory`, `disk` or `computed`."""
        return self._cached("report", subject, self._compute_report)

    def replay(self, subject: Subject) -> tuple[bytes, str]:
        """An animated GIF of the rollout rendered by TinyRenderer, played at real time; and its source."""
        return self._cached("replay", subject, self._compute_replay)

    def peek(self, kind: str, subject: Subject) -> bytes | None:
        """The in-memory result if there is one (never computes, never blocks on a rollout)."""
        return self.memory.get(subject.key(kind))

    # ------------------------------------------------------------------ caching

    def _cached(
        self, kind: str, subject: Subject, compute: Callable[[RolloutProblem, Subject], bytes]
    ) -> tuple[bytes, str]:
        key = subject.key(kind)
        hit = self.memory.get(key)
        if hit is not None:
            return hit, "memory"
        with self._locks[kind]:  # one rollout of this kind at a time; a waiter finds the result cached
            hit = self.memory.get(key)
            if hit is not None:
                return hit, "memory"
            hit = self._disk_get(key, kind)
            if hit is not None:
                self.memory.put(key, hit)
                return hit, "disk"
            value = compute(self._problem(kind, subject), subject)
            self.computed[kind] += 1
            self.memory.put(key, value)
            self._disk_put(key, kind, value)
        return value, "computed"

    def _path(self, key: str, kind: str) -> Path | None:
        if self.cache_dir is None:
            return None
        return self.cache_dir / kind / key[:2] / f"{key}.{'json' if kind == 'report' else 'gif'}"

    def _disk_get(self, key: str, kind: str) -> bytes | None:
        path = self._path(key, kind)
        try:
            return path.read_bytes() if path is not None else None
        except OSError:
            return None

    def _disk_put(self, key: str, kind: str, value: bytes) -> None:
        path = self._path(key, kind)
        if path is None:
            return
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".tmp{os.getpid()}.{threading.get_ident()}")
            tmp.write_bytes(value)
            os.replace(tmp, path)  # atomic: readers see the whole file or none
        except OSError:
            pass  # the disk cache is an optimisation; a full or read-only disk must not fail a request

    def _problem(self, kind: str, subject: Subject) -> RolloutProblem:
        """A built problem per (kind, problem config); a few are kept, each with its PyBullet client."""
        cache = self._problems[kind]
        pkey = json.dumps([subject.problem, subject.config], sort_keys=True, default=str)
        problem = cache.get(pkey)
        if problem is None:
            built = make_problem(subject.problem, **subject.config)
            if not isinstance(built, RolloutProblem):
                raise NoRollout(f"problem {subject.problem!r} has no simulated rollout to analyse")
            cache[pkey] = problem = built
            while len(cache) > 4:
                cache.popitem(last=False)
        cache.move_to_end(pkey)
        return problem

    # ------------------------------------------------------------------ computations

    @staticmethod
    def _compute_report(problem: RolloutProblem, subject: Subject) -> bytes:
        x = problem.check_genome(subject.x)
        evaluation, trace = problem.rollout(x, record=True)
        target = evaluation.metrics.get("target_speed", float("nan"))
        report = individual_report(evaluation, trace, target)
        report["gait"] = realised_gait(evaluation.metrics, problem.var_names, x)
        report["objective_names"] = list(problem.objective_names)
        report["constraint_names"] = list(problem.constraint_names)
        if subject.stored_f is not None:
            # bit-identical re-run: the plots show exactly what the optimiser evaluated
            report["reproduced"] = bool(np.array_equal(subject.stored_f, evaluation.objectives))
        return json.dumps(jsonable(report), separators=(",", ":")).encode()

    @staticmethod
    def _compute_replay(problem: RolloutProblem, subject: Subject) -> bytes:
        x = problem.check_genome(subject.x)
        every = replay_render_every(problem.seconds, problem.settings.dt)
        _, trace = problem.rollout(x, record=False, render_every=every)
        if trace is None or not trace.frames:
            raise NoRollout("this genome was not simulated (its trajectory is unreachable): nothing to replay")
        return frames_to_gif(trace.frames, frame_ms=every * trace.dt * 1000.0)


def realised_gait(metrics: dict[str, Any], var_names: tuple[str, ...], x: np.ndarray) -> dict[str, Any]:
    """Planned (genome) against realised (contacts) duty factors and phase offsets, per leg."""
    planned = dict(zip(var_names, (float(v) for v in x), strict=True))
    out: dict[str, Any] = {"legs": list(LEG_NAMES), "duty": {}, "phase": {}}
    for leg in LEG_NAMES:
        out["duty"][leg] = {"planned": planned.get(f"duty_{leg}"), "realised": metrics.get(f"duty_{leg}")}
        phase = 0.0 if leg == LEG_NAMES[0] else planned.get(f"phase_{leg}")
        realised = 0.0 if leg == LEG_NAMES[0] else metrics.get(f"phase_{leg}")
        out["phase"][leg] = {"planned": phase, "realised": realised}
    f = metrics.get("stride_frequency")
    out["stride_frequency"] = f
    out["period"] = 1.0 / f if isinstance(f, (int, float)) and math.isfinite(f) and f > 0 else None
    return out


