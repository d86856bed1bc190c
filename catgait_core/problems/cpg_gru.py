"""The variable-speed CPG + GRU problem (thesis §3.2.3, Fig. 16): 2407 genes, Γ_T and speed tracking.

A genome is the PG-CPG (42 genes) and PT-RNN (2365 weights) of `catgait_core.cpg.genome`. The trial
follows a speed profile v(t), linear from `speed_start` to `speed_end` over `seconds` (default
1 -> 2 m/s over 8 s, the thesis's). The controller is open loop, so the joint targets of the whole
trial are computed before the physics, and for a batch of genomes at once (`evaluate_batch`); a
genome's targets are bit-identical whatever its batch-mates, so batched and single evaluation agree.

Objectives (minimised):
  torque       (1/T) Σ ||τ||² dt over the simulated steps (eq. 11, as fixed-speed)
  speed_error  RMS over the planned trial of (body speed − v(t)), body speed = x-velocity averaged
               over `speed_window` s; after a fall the body counts as standing still
Constraints (feasible when <= 0): fall (fraction of the trial lost, else the worst normalised margin),
lateral_drift, torque_limit, and joint_speed when `joint_speed_limit` is set. Metrics include the
achieved speed trace (Fig. 16) and the fall time.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from catgait_core import kinematics
from catgait_core.cpg import genome as cg
from catgait_core.cpg.pgcpg import DEFAULT_DUTY_GENERATOR, PeriodModel, design_named, generate_pattern
from catgait_core.cpg.ptrnn import batched_forward
from catgait_core.metrics import rollout_metrics
from catgait_core.problems.base import Evaluation, GenomeError
from catgait_core.problems.simulated import RolloutProblem, fall_constraint, limit_constraints, sim_settings
from catgait_core.rollout import RolloutPlan, RolloutTrace
from catgait_core.rover import ROVER

# Used when a job gives no period model: the thesis's anchor speeds with stride lengths 0.40 / 0.49 m
# (our assumption; a job initialised from fixed-speed optima carries their own, see docs/cpg.md).
DEFAULT_PERIOD_MODEL = {"speeds": [1.15, 1.87], "periods": [0.35, 0.26]}
TRACE_EVERY_S = 0.1  # resolution of the speed trace stored in the metrics


@dataclass(frozen=True)
class SpeedProfile:
    start: float  # m/s
    end: float  # m/s
    seconds: float

    def sample(self, dt: float) -> np.ndarray:
        n = int(round(self.seconds / dt))
        return self.start + (self.end - self.start) * np.arange(n) / max(n - 1, 1)


def _positive(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
        raise ValueError(f"{what} must be a positive number, got {value!r}")
    return float(value)


def _non_negative(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
        raise ValueError(f"{what} must be a number >= 0, got {value!r}")
    return float(value)


def initial_plan(q: np.ndarray, qd: np.ndarray, speed: float) -> RolloutPlan:
    """Start in the first target pose, level, the lowest toe on the ground, moving at v(0)."""
    toe_z = []
    for k in range(4):
        th1, th2, th3 = q[0, 3 * k] - kinematics.THETA1_OFFSET, q[0, 3 * k + 1], q[0, 3 * k + 2]
        _, z, _ = kinematics.forward(k, th1, th2, th3)
        toe_z.append(ROVER.hip_position(k)[2] + float(z))
    height = ROVER.toe_radius - min(toe_z)
    return RolloutPlan(
        q=q,
        qd=qd,
        base_position=(0.0, 0.0, height),
        base_orientation=(0.0, 0.0, 0.0, 1.0),
        base_velocity=(float(speed), 0.0, 0.0),
    )


def velocity_targets(q: np.ndarray, dt: float, window_s: float) -> np.ndarray:
    """Joint velocity targets: d q / dt averaged over `window_s` (centred, edge-padded).

    The PT-RNN's targets carry millisecond-scale ripple and a jump in the first steps (its hidden state
    starts at rest); a raw finite difference turns those into velocity targets of 100+ rad/s, which the
    PD turns into saturated torques. Averaging over ~10 ms removes them and leaves a stride's motion.
    """
    qd = np.gradient(q, dt, axis=0)
    w = min(max(1, int(round(window_s / dt))), q.shape[0])
    padded = np.pad(qd, ((w // 2, w - 1 - w // 2), (0, 0)), mode="edge")
    kernel = np.ones(w) / w
    return np.stack([np.convolve(padded[:, j], kernel, mode="valid") for j in range(q.shape[1])], axis=1)


def body_speed(trace: RolloutTrace, window_s: float) -> np.ndarray:
    """Forward body speed at each pose sample, moving-averaged over `window_s` (edge-padded)."""
    dt_s = trace.dt * trace.sample_every
    if trace.base_x.size < 3:
        return np.zeros(trace.base_x.size)
    v = np.gradient(trace.base_x, dt_s)
    w = min(max(1, int(round(window_s / dt_s))), v.size)
    padded = np.pad(v, (w // 2, w - 1 - w // 2), mode="edge")
    return np.convolve(padded, np.ones(w) / w, mode="valid")


class CpgGruProblem(RolloutProblem):
    """One 2407-gene genome -> its open-loop joint targets for v(t) -> one PyBullet rollout."""

    name = "cpg-gru"
    objective_names = ("torque", "speed_error")
    # a controller run for 16 genomes costs ≈ 1.3× one genome's (1.68 against 1.26 CPU-s, medians of
    # 3, 1 s warm-up + 8 s trial; docs/cpg.md §8); 16 keeps a batch's
    # joint targets (≈ 0.9 MB per genome for a 1 s warm-up + 8 s trial) small
    batch_size = 16

    def __init__(
        self,
        speed_start: float = 1.0,
        speed_end: float = 2.0,
        seconds: float = 8.0,
        period_model: dict[str, Any] | None = None,
        init_genome: list[float] | None = None,
        seed_count: int = 1,
        seed_spread: float = 0.002,
        speed_window: float = 0.25,
        velocity_window: float = 0.011,
        warmup: float = 1.0,
        max_lateral_drift: float = 0.25,
        max_saturated_fraction: float = 0.05,
        joint_speed_limit: float | None = None,
        sim: dict[str, Any] | None = None,
        duty_generator: str = DEFAULT_DUTY_GENERATOR,
        **extra: Any,
    ) -> None:
        if extra:
            raise ValueError(f"unknown cpg-gru option(s): {', '.join(sorted(extra))}")
        self.profile = SpeedProfile(
            _positive(speed_start, "speed_start"), _positive(speed_end, "speed_end"), _positive(seconds, "seconds")
        )
        pm = dict(DEFAULT_PERIOD_MODEL if period_model is None else period_model)
        try:
            self.period_model = PeriodModel(
                speeds=tuple(float(v) for v in pm["speeds"]),  # type: ignore[arg-type]
                periods=tuple(float(v) for v in pm["periods"]),  # type: ignore[arg-type]
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"period_model must be {{'speeds': [v1, v2], 'periods': [P1, P2]}}: {exc}") from None
        if init_genome is not None:
            try:
                init = cg.validate(np.asarray(init_genome, dtype=np.float64))
            except (GenomeError, ValueError, TypeError) as exc:
                raise ValueError(f"init_genome: {exc}") from None
        if isinstance(seed_count, bool) or not isinstance(seed_count, int) or seed_count < 1:
            raise ValueError(f"seed_count must be a positive whole number, got {seed_count!r}")
        self.settings = sim_settings(sim)
        self.design = design_named(duty_generator)  # the PG-CPG constants the genome was calibrated for
        self.seconds = self.profile.seconds
        super().__init__(
            speed_start=self.profile.start,
            speed_end=self.profile.end,
            seconds=self.profile.seconds,
            period_model={"speeds": list(self.period_model.speeds), "periods": list(self.period_model.periods)},
            init_genome=None if init_genome is None else [float(v) for v in init],
            seed_count=seed_count,
            seed_spread=float(seed_spread),
            speed_window=_positive(speed_window, "speed_window"),
            velocity_window=_positive(velocity_window, "velocity_window"),
            warmup=_non_negative(warmup, "warmup"),
            max_lateral_drift=float(max_lateral_drift),
            max_saturated_fraction=float(max_saturated_fraction),
            joint_speed_limit=joint_speed_limit,
            sim=self.settings.to_dict(),
            duty_generator=str(duty_generator),
        )
        self.xl, self.xu = cg.bounds()
        self.var_names = tuple(
            f"{name}[{i - s.start}]" for name, s in cg.SLICES.items() for i in range(s.start, s.stop)
        )
        names = ["fall", "lateral_drift", "torque_limit"]
        if joint_speed_limit is not None:
            names.append("joint_speed")
        self.constraint_names = tuple(names)

    def seed_genomes(self) -> np.ndarray:
        """The initialised genome, then `seed_count − 1` copies perturbed by `seed_spread` × bound width
        (Gaussian, fixed seed, clipped to the bounds): "a population initialised around it"."""
        init = self.config["init_genome"]
        if init is None:
            return np.empty((0, self.n_var))
        x0 = np.asarray(init, dtype=np.float64)
        rng = np.random.default_rng(20_407)
        noise = rng.standard_normal((self.config["seed_count"] - 1, self.n_var)) * (self.xu - self.xl)
        return np.vstack([x0, np.clip(x0 + self.config["seed_spread"] * noise, self.xl, self.xu)])

    def speed_profile(self) -> np.ndarray:
        return self.profile.sample(self.settings.dt)

    def joint_targets(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint targets (B, n, 12) for a batch of validated genomes, and which ones have a rhythm.

        The controller first runs `warmup` s at v(0) with the rover not yet in the world, so the trial
        starts from a settled PG-CPG and PT-RNN instead of hidden states at rest (whose first targets
        are off by up to 0.25 rad and move at 100 rad/s; docs/cpg.md).
        """
        params, weights = cg.decode_batch(np.atleast_2d(X))
        profile = self.speed_profile()
        warm = int(round(self.config["warmup"] / self.settings.dt))
        speeds = np.concatenate([np.full(warm, profile[0]), profile])
        trace = generate_pattern(params, speeds, self.period_model, self.design, dt=self.settings.dt)
        q = batched_forward(weights, trace.pattern).double().numpy()
        return q[:, warm:], trace.meta["rhythmic"]

    def _evaluate(self, x: np.ndarray) -> Evaluation:
        return self.evaluate_batch(x[None])[0]

    def evaluate_many(self, X: Sequence[Any]) -> Iterator[Evaluation]:
        """Controllers computed together (one PG-CPG and PT-RNN run for a batch of 16 costs ≈ 1.3× one
        genome's: the time is in the 9000 sequential steps, not in the batch width), then one rollout
        each, yielded as it finishes."""
        checked = np.stack([self.check_genome(x) for x in X])
        q, rhythmic = self.joint_targets(checked)
        for b in range(checked.shape[0]):
            yield self.rollout_targets(q[b], bool(rhythmic[b]))[0]

    def evaluate_batch(self, X: Any) -> list[Evaluation]:
        """Evaluate many genomes: controllers computed together, then one rollout each."""
        return list(self.evaluate_many(list(np.atleast_2d(np.asarray(X, dtype=np.float64)))))

    def rollout(self, x: np.ndarray, *, record: bool = False, render_every: int = 0) -> tuple[Evaluation, RolloutTrace]:
        q, rhythmic = self.joint_targets(self.check_genome(x)[None])
        return self.rollout_targets(q[0], bool(rhythmic[0]), record=record, render_every=render_every)

    def rollout_targets(
        self, q: np.ndarray, rhythmic: bool = True, *, record: bool = False, render_every: int = 0
    ) -> tuple[Evaluation, RolloutTrace]:
        """Simulate one genome's joint targets q (n, 12) and score it."""
        dt = self.settings.dt
        target = self.speed_profile()
        qd = velocity_targets(q, dt, self.config["velocity_window"])
        trace = self.simulator.run(initial_plan(q, qd, float(target[0])), record=record, render_every=render_every)
        seconds = self.profile.seconds
        t_actual = trace.steps * dt
        torque = trace.torque_sq_sum * dt / t_actual
        speed = np.zeros(target.size)
        measured = body_speed(trace, self.config["speed_window"])
        samples = np.minimum(np.arange(trace.steps) // trace.sample_every, measured.size - 1)
        speed[: trace.steps] = measured[samples] if measured.size else 0.0
        speed_error = float(np.sqrt(np.mean((speed - target) ** 2)))
        fell = trace.fall_time is not None
        g = [
            fall_constraint(trace, seconds),
            trace.max_abs_y - self.config["max_lateral_drift"],
            *limit_constraints(
                trace,
                max_saturated_fraction=self.config["max_saturated_fraction"],
                joint_speed_limit=self.config["joint_speed_limit"],
            ),
        ]
        every = max(1, int(round(TRACE_EVERY_S / dt)))
        metrics = rollout_metrics(trace, seconds)
        metrics.update(
            simulated=True,
            rhythmic=rhythmic,
            speed_error=speed_error,
            speed_trace={"dt": every * dt, "target": target[::every].tolist(), "achieved": speed[::every].tolist()},
            fall_speed=float(target[min(trace.steps, target.size) - 1]) if fell else None,
        )
        return Evaluation(objectives=np.array([torque, speed_error]), constraints=np.array(g), metrics=metrics), trace
