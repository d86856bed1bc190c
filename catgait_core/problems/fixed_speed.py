"""The fixed-speed gait problem (thesis §3.1): 43 variables, objectives Gamma_T and Gamma_S.

Objectives (minimised): torque = (1/T) sum_t ||tau||^2 dt over the 12 joints (eq. 11) and
speed = -(1/T) integral of body x-velocity = -distance / T (eq. 12).
Constraints (feasible when <= 0, pymoo's convention):
  fall           > 0 when the body fell (fraction of the trial lost), else its worst normalised margin
  lateral_drift  max |y| of the body minus the allowed drift (max_lateral_drift + drift_per_metre * distance:
                 a heading error costs a fast gait more metres of drift than a slow one in the same trial)
  reachability   max over the trial of |cos(knee)| - 1 from the IK (> 0: some target unreachable)
  torque_limit   fraction of joint samples pinned at the motor limit minus the tolerated fraction
  joint_speed    peak joint speed minus the limit (only when `joint_speed_limit` is configured)
An unreachable trajectory is not simulated: it returns finite objectives and its violations.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from catgait_core import cycle_reach, genome
from catgait_core.gaits import gait_library, restride, speed_ladder
from catgait_core.metrics import rollout_metrics
from catgait_core.problems.base import Evaluation
from catgait_core.problems.simulated import RolloutProblem, fall_constraint, limit_constraints, sim_settings
from catgait_core.reference import reference_genome
from catgait_core.rollout import RolloutPlan, RolloutTrace
from catgait_core.rover import ROVER
from catgait_core.trajectory import JointTrajectory, joint_trajectory, reach_violation

SEED_SOURCES = ("reference", "ladder", "library")
PUSH_KEEPS = ("stride", "cadence")  # what a speed push keeps: the stride (the cycle quickens) or the cadence
UNREACHABLE_TORQUE = 1e6  # objective value for a genome whose trajectory is not simulated
REPAIR_BISECTIONS = 10  # resolution of the repair's motion factor: 2**-10
# the repair aims this far inside the workspace (in |cos(knee)|): one cycle sampled at 1 ms decides, and
# later cycles are sampled at other phases, so a genome repaired onto the boundary fails by a hair
REPAIR_MARGIN = 0.02
_I_STRIDE = genome.VAR_NAMES.index("stride_length")
_MOTION = np.array([genome.VAR_NAMES.index(f"{stem}_{leg}") for stem in ("psidot_aep", "psidot_pep", "psi_net", "z_net")
                    for leg in ("FL", "FR", "HL", "HR")])


def _scaled_motion(x: np.ndarray, factor: float, xl: np.ndarray) -> np.ndarray:
    """x with its stride excess over the lower bound and its stance motion scaled by `factor`."""
    y = x.copy()
    y[_I_STRIDE] = xl[_I_STRIDE] + factor * (x[_I_STRIDE] - xl[_I_STRIDE])
    y[_MOTION] = factor * x[_MOTION]
    return y


def _cycle_reach(x: np.ndarray) -> float:
    """Reach violation of one gait cycle (the trajectory is periodic, so one cycle decides); the
    per-genome definition of what `cycle_reach.cycle_reach` computes for many rows."""
    p = genome.decode(x)
    return reach_violation(p, p.cycle_period + cycle_reach.CYCLE_EXTRA_S, cycle_reach.DT)


def _scaled_rows(X: np.ndarray, factor: np.ndarray, xl: np.ndarray) -> np.ndarray:
    """`_scaled_motion` of every row by its own factor: the same elementwise arithmetic."""
    Y = X.copy()
    Y[:, _I_STRIDE] = xl[_I_STRIDE] + factor * (X[:, _I_STRIDE] - xl[_I_STRIDE])
    Y[:, _MOTION] = factor[:, None] * X[:, _MOTION]
    return Y


def repair_motion(X: np.ndarray, xl: np.ndarray) -> np.ndarray:
    """The stride repair of every row of X (see `FixedSpeedProblem.repair`), all rows at once.

    Row by row it is: keep a row whose one cycle is reachable with the margin; leave a row that is not
    reachable even at motion factor 0; otherwise bisect the factor in [0, 1] REPAIR_BISECTIONS times.
    Here every bisection step asks the batched reach check for all rows still bisecting, which gives
    each row exactly the decisions, hence exactly the factor, of the row-by-row loop
    (`tests/core/test_repair_batched.py` holds that loop and compares bit for bit).
    """
    X = np.array(X, dtype=np.float64, copy=True).reshape(-1, genome.N_VAR)
    P = cycle_reach.poses(X)
    # the reach is never NaN (a NaN leg is skipped), so `r > -margin` is `not (r <= -margin)`
    cand = np.flatnonzero(~cycle_reach.within_margin(X, REPAIR_MARGIN, P))
    if len(cand) == 0:
        return X
    fix = cand[cycle_reach.within_margin(_scaled_rows(X[cand], np.zeros(len(cand)), xl), REPAIR_MARGIN,
                                         P.take(cand))]
    if len(fix) == 0:
        return X
    Xf, Pf = X[fix], P.take(fix)
    ok, bad = np.zeros(len(fix)), np.ones(len(fix))
    for _ in range(REPAIR_BISECTIONS):
        mid = 0.5 * (ok + bad)
        good = cycle_reach.within_margin(_scaled_rows(Xf, mid, xl), REPAIR_MARGIN, Pf)
        ok, bad = np.where(good, mid, ok), np.where(good, bad, mid)
    X[fix] = _scaled_rows(Xf, ok, xl)
    return X


def plan_from_trajectory(p: genome.GaitParams, traj: JointTrajectory) -> RolloutPlan:
    """Initial state: the t=0 pose, stance toes on the ground, body velocity (V, ydot_i, 0)."""
    pitch = p.body_pitch
    c, s = np.cos(pitch), np.sin(pitch)
    heights = []
    stance0 = traj.stance[0] if traj.stance[0].any() else np.ones(4, dtype=bool)
    for k in np.flatnonzero(stance0):
        hx, _, hz = ROVER.hip_position(int(k))
        hip_z_world = s * hx + c * hz  # body pitched nose-up by `pitch`
        heights.append(ROVER.toe_radius - hip_z_world - traj.toe_level[0, k, 1])
    height = float(max(heights))
    # nose-up pitch is a rotation about -y: quaternion (0, -sin(p/2), 0, cos(p/2))
    orientation = (0.0, float(-np.sin(pitch / 2)), 0.0, float(np.cos(pitch / 2)))
    return RolloutPlan(
        q=traj.q, qd=traj.qd, base_position=(0.0, 0.0, height), base_orientation=orientation,
        base_velocity=(p.speed, p.lateral_velocity, 0.0),
    )


def _explicit_seeds(seeds: object) -> list[list[float]]:
    """A job's own seed genomes (e.g. another job's front, to continue from it), checked and kept as
    plain floats so they are recorded in the job's configuration and the job stays reproducible."""
    try:
        X = np.array(seeds, dtype=np.float64)
    except (TypeError, ValueError):
        X = np.empty(0)
    if X.ndim != 2 or X.shape[1] != genome.N_VAR or len(X) == 0 or not np.all(np.isfinite(X)):
        raise ValueError(
            f"seeds given as genomes must be a non-empty list of lists of {genome.N_VAR} finite numbers"
        )
    return [[float(v) for v in row] for row in X]


class FixedSpeedProblem(RolloutProblem):
    """One genome -> one PyBullet rollout of `seconds`, in a fresh world on a kept client."""

    name = "fixed-speed"
    objective_names = ("torque", "speed")

    def __init__(
        self,
        seconds: float = 5.0,
        lateral_sequence: bool = True,
        max_lateral_drift: float = 0.10,
        drift_per_metre: float = 0.05,
        max_saturated_fraction: float = 0.05,
        joint_speed_limit: float | None = None,
        repair_stride: bool = True,
        speed_min: float | None = None,
        speed_max: float | None = None,
        seeds: str | list[list[float]] = "reference",
        speed_push: float = 0.0,
        speed_push_step: float = 0.10,
        speed_push_keep: str = "stride",
        stride_push: float = 0.0,
        stride_push_step: float = 0.05,
        sim: dict[str, Any] | None = None,
        **extra: Any,
    ) -> None:
        if extra:
            raise ValueError(f"unknown fixed-speed option(s): {', '.join(sorted(extra))}")
        if not (isinstance(seconds, (int, float)) and np.isfinite(seconds) and seconds > 0):
            raise ValueError(f"seconds must be a positive number, got {seconds!r}")
        if isinstance(seeds, str):
            if seeds not in SEED_SOURCES:
                raise ValueError(f"seeds must be one of {', '.join(SEED_SOURCES)} or a list of genomes, got {seeds!r}")
        else:
            seeds = _explicit_seeds(seeds)
        for key, fraction in (("speed_push", speed_push), ("speed_push_step", speed_push_step),
                              ("stride_push", stride_push), ("stride_push_step", stride_push_step)):
            if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not 0.0 <= fraction <= 1.0:
                raise ValueError(f"{key} must be a number in [0, 1], got {fraction!r}")
        if speed_push_keep not in PUSH_KEEPS:
            raise ValueError(f"speed_push_keep must be one of {', '.join(PUSH_KEEPS)}, got {speed_push_keep!r}")
        self.settings = sim_settings(sim)
        xl, xu = genome.bounds(lateral_sequence)
        i_speed = genome.VAR_NAMES.index("speed")
        for key, bound in (("speed_min", speed_min), ("speed_max", speed_max)):
            if bound is not None and not (
                isinstance(bound, (int, float)) and not isinstance(bound, bool)
                and xl[i_speed] <= bound <= xu[i_speed]
            ):
                raise ValueError(f"{key} must be a number in [{xl[i_speed]}, {xu[i_speed]}] m/s, got {bound!r}")
        if speed_min is not None:
            xl[i_speed] = float(speed_min)
        if speed_max is not None:
            xu[i_speed] = float(speed_max)
        if xl[i_speed] > xu[i_speed]:
            raise ValueError(f"speed_min ({speed_min}) must not exceed speed_max ({speed_max})")
        super().__init__(
            seconds=float(seconds), lateral_sequence=bool(lateral_sequence),
            max_lateral_drift=float(max_lateral_drift), drift_per_metre=float(drift_per_metre),
            max_saturated_fraction=float(max_saturated_fraction),
            joint_speed_limit=joint_speed_limit, repair_stride=bool(repair_stride),
            speed_min=None if speed_min is None else float(speed_min),
            speed_max=None if speed_max is None else float(speed_max),
            seeds=seeds, sim=self.settings.to_dict(),
            # recorded only when used, so the description of every job stored before it existed is unchanged
            **({"speed_push": float(speed_push), "speed_push_step": float(speed_push_step)} if speed_push else {}),
            **({"speed_push_keep": speed_push_keep} if speed_push and speed_push_keep != "stride" else {}),
            **({"stride_push": float(stride_push), "stride_push_step": float(stride_push_step)} if stride_push else {}),
        )
        self.seconds = float(seconds)
        self.xl, self.xu = xl, xu
        self.var_names = genome.VAR_NAMES
        names = ["fall", "lateral_drift", "reachability", "torque_limit"]
        if joint_speed_limit is not None:
            names.append("joint_speed")
        self.constraint_names = tuple(names)

    def seed_genomes(self) -> np.ndarray:
        """Seeds for generation 1 (`seeds`): the reference walk, the speed ladder, the gait library or
        the job's own list of genomes; only those whose speed lies in the job's speed window (the two
        nearest, moved into it, when none does)."""
        source = self.config["seeds"]
        if not isinstance(source, str):
            X = np.array(source, dtype=np.float64).reshape(-1, self.n_var)
        elif source == "reference":
            X = reference_genome()[None, :]
        elif source == "ladder":
            X = np.vstack([reference_genome()[None, :], speed_ladder()])
        else:
            X = np.vstack([g.x for g in gait_library()] or [reference_genome()])
        i_speed = self.var_names.index("speed")
        inside = (X[:, i_speed] >= self.xl[i_speed]) & (X[:, i_speed] <= self.xu[i_speed])
        if inside.any():
            X = X[inside]
        else:  # nearest seeds, moved into the window
            gap = np.minimum(np.abs(X[:, i_speed] - self.xl[i_speed]), np.abs(X[:, i_speed] - self.xu[i_speed]))
            X = X[np.argsort(gap, kind="stable")[:2]]
            X[:, i_speed] = np.clip(X[:, i_speed], self.xl[i_speed], self.xu[i_speed])
        return X

    def vary(self, X: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The speed push, then the stride push, of the offspring (each off by default; off, it draws
        nothing from the generator, so jobs without it are as before)."""
        X = np.array(X, dtype=np.float64, copy=True).reshape(-1, self.n_var)
        X = self._speed_push(X, rng)
        return self._stride_push(X, rng)

    def _stride_push(self, X: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Stride push: lengthen the stride of a `stride_push` fraction of the offspring by up to
        `stride_push_step` (relative) at the same target speed, each stance re-centred (`gaits.restride`).
        At a given speed the swing's peak acceleration, which saturates the hips of the fast gaits,
        falls as 1/stride (docs/science.md)."""
        push = float(self.config.get("stride_push", 0.0))
        if push <= 0.0 or len(X) == 0:
            return X
        chosen = rng.random(len(X)) < push
        factor = 1.0 + float(self.config["stride_push_step"]) * rng.random(len(X))
        i_stride = self.var_names.index("stride_length")
        for row in np.flatnonzero(chosen):
            X[row] = restride(X[row], min(X[row, i_stride] * factor[row], self.xu[i_stride]))
        return X

    def _speed_push(self, X: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Speed push: raise the target speed of a `speed_push` fraction of the offspring by up to
        `speed_push_step` (relative), stride kept, so the cycle quickens.

        The torque objective pulls a front towards slow gaits and a fast gait's neighbours mostly fall,
        so the fast end of a front grows slowly; pinned searches one speed window above the last one
        grew it (docs/science.md). The push does the same inside one job: the front's fastest members
        win most tournaments (rank 0, infinite crowding), and some of their children try a little faster.

        With `speed_push_keep` "cadence" the stride grows with the speed instead (each stance re-centred
        under its hip, `gaits.restride`): quickening the cycle raises the swing's peak acceleration, which
        is what saturates the hips above 2.2 m/s, as speed squared; a longer stride at the same cadence
        raises it only in proportion to speed (docs/science.md).
        """
        push = float(self.config.get("speed_push", 0.0))
        if push <= 0.0 or len(X) == 0:
            return X
        step = float(self.config.get("speed_push_step", 0.10))
        chosen = rng.random(len(X)) < push
        factor = 1.0 + step * rng.random(len(X))
        i_speed = self.var_names.index("speed")
        new_speed = np.minimum(X[chosen, i_speed] * factor[chosen], self.xu[i_speed])
        if self.config.get("speed_push_keep", "stride") == "cadence":
            i_stride = self.var_names.index("stride_length")
            for row, v in zip(np.flatnonzero(chosen), new_speed, strict=True):
                stride = min(X[row, i_stride] * v / X[row, i_speed], self.xu[i_stride])
                X[row] = restride(X[row], stride, v)
        else:
            X[chosen, i_speed] = new_speed
        return X

    def _evaluate(self, x: np.ndarray) -> Evaluation:
        return self.rollout(x)[0]

    def repair(self, X: np.ndarray) -> np.ndarray:
        """Shrink the leg motion of genomes whose trajectory leaves the legs' workspace.

        Most uniform samples of the box are unreachable, stride length above all (docs/science.md).
        An unreachable offspring keeps its touchdown pose, gait and speed; its stride excess over the
        lower bound, hip rise, foot rotation and foot rates are scaled by the largest factor in [0, 1]
        that keeps one gait cycle reachable (bisection). At factor 0 the toe barely moves from its
        touchdown pose, which forward kinematics makes reachable, so most genomes can be repaired.
        """
        X = np.array(X, dtype=np.float64, copy=True).reshape(-1, self.n_var)
        if not self.config["repair_stride"]:
            return X
        return repair_motion(X, self.xl)

    def rollout(self, x: np.ndarray, *, record: bool = False, render_every: int = 0,
                seconds: float | None = None) -> tuple[Evaluation, RolloutTrace | None]:
        """Evaluate a (validated) genome; also return the trace (None if not simulated)."""
        seconds = self.seconds if seconds is None else float(seconds)
        p = genome.decode(x)
        traj = joint_trajectory(p, seconds, self.settings.dt)
        reach = traj.reach_violation
        speed_limit = self.config["joint_speed_limit"]
        if reach > 0:  # not simulated: finite objectives, every violation stated
            g = [1.0, 0.0, reach, 0.0] + ([0.0] if speed_limit is not None else [])
            return Evaluation(
                objectives=np.array([UNREACHABLE_TORQUE, 0.0]), constraints=np.array(g),
                metrics={"simulated": False, "reach_violation": reach, "target_speed": p.speed},
            ), None
        trace = self.simulator.run(plan_from_trajectory(p, traj), record=record, render_every=render_every)
        t_actual = trace.steps * trace.dt
        torque = trace.torque_sq_sum * trace.dt / t_actual
        distance = float(trace.end_position[0] - trace.start_position[0])
        speed_obj = -distance / seconds
        g = [
            fall_constraint(trace, seconds),
            trace.max_abs_y - self.config["max_lateral_drift"] - self.config["drift_per_metre"] * max(distance, 0.0),
            reach,
            *limit_constraints(
                trace, max_saturated_fraction=self.config["max_saturated_fraction"], joint_speed_limit=speed_limit
            ),
        ]
        metrics = rollout_metrics(trace, seconds)
        metrics.update(simulated=True, reach_violation=reach, target_speed=p.speed)
        return Evaluation(objectives=np.array([torque, speed_obj]), constraints=np.array(g), metrics=metrics), trace
