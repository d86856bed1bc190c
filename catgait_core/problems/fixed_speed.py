"""The fixed-speed gait problem (thesis §3.1): 43 variables, objectives Gamma_T and Gamma_S.

Objectives (minimised): torque = (1/T) sum_t ||tau||^2 dt over the 12 joints (eq. 11) and
speed = -(1/T) integral of body x-velocity = -distance / T (eq. 12).
Constraints (feasible when <= 0, pymoo's convention):
  fall           > 0 when the body fell (fraction of the trial lost), else its worst normalised margin
  lateral_drift  max |y| of the body minus the allowed drift
  reachability   max over the trial of |cos(knee)| - 1 from the IK (> 0: some target unreachable)
  torque_limit   fraction of joint samples pinned at the motor limit minus the tolerated fraction
  joint_speed    peak joint speed minus the limit (only when `joint_speed_limit` is configured)
An unreachable trajectory is not simulated: it returns finite objectives and its violations.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from catgait_core import genome
from catgait_core.metrics import rollout_metrics
from catgait_core.problems.base import Evaluation
from catgait_core.problems.simulated import SimulatedProblem, sim_settings
from catgait_core.reference import reference_genome
from catgait_core.rollout import RolloutPlan, RolloutTrace
from catgait_core.rover import ROVER
from catgait_core.trajectory import JointTrajectory, joint_trajectory

UNREACHABLE_TORQUE = 1e6  # objective value for a genome whose trajectory is not simulated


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


class FixedSpeedProblem(SimulatedProblem):
    """One genome -> one PyBullet rollout of `seconds`, in a fresh world on a kept client."""

    name = "fixed-speed"
    objective_names = ("torque", "speed")

    def __init__(
        self,
        seconds: float = 5.0,
        lateral_sequence: bool = True,
        max_lateral_drift: float = 0.10,
        max_saturated_fraction: float = 0.05,
        joint_speed_limit: float | None = None,
        sim: dict[str, Any] | None = None,
        **extra: Any,
    ) -> None:
        if extra:
            raise ValueError(f"unknown fixed-speed option(s): {', '.join(sorted(extra))}")
        if not (isinstance(seconds, (int, float)) and np.isfinite(seconds) and seconds > 0):
            raise ValueError(f"seconds must be a positive number, got {seconds!r}")
        self.settings = sim_settings(sim)
        super().__init__(
            seconds=float(seconds), lateral_sequence=bool(lateral_sequence),
            max_lateral_drift=float(max_lateral_drift), max_saturated_fraction=float(max_saturated_fraction),
            joint_speed_limit=joint_speed_limit, sim=self.settings.to_dict(),
        )
        self.seconds = float(seconds)
        self.xl, self.xu = genome.bounds(lateral_sequence)
        self.var_names = genome.VAR_NAMES
        names = ["fall", "lateral_drift", "reachability", "torque_limit"]
        if joint_speed_limit is not None:
            names.append("joint_speed")
        self.constraint_names = tuple(names)

    def seed_genomes(self) -> np.ndarray:
        return reference_genome()[None, :]

    def _evaluate(self, x: np.ndarray) -> Evaluation:
        return self.rollout(x)[0]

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
        fall = (seconds - t_actual) / seconds if trace.fall_time is not None else min(trace.fall_margin, 0.0)
        if trace.fall_time is not None:
            fall = max(fall, 1e-6)
        g = [
            fall,
            trace.max_abs_y - self.config["max_lateral_drift"],
            reach,
            trace.saturated_fraction - self.config["max_saturated_fraction"],
        ]
        if speed_limit is not None:
            g.append(trace.peak_joint_speed - float(speed_limit))
        metrics = rollout_metrics(trace, seconds)
        metrics.update(simulated=True, reach_violation=reach, target_speed=p.speed)
        return Evaluation(objectives=np.array([torque, speed_obj]), constraints=np.array(g), metrics=metrics), trace
