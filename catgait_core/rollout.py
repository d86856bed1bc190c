"""PyBullet rollout of joint-target sequences on the rover: 1 kHz, PGS solver, explicit PD control.

Determinism: under PGS, `restoreState` does not reproduce a fresh world bit for bit, so each
rollout starts from a *fresh world*: resetSimulation, re-apply every engine parameter (resetSimulation
falls back to the SI solver), reload plane and robot. The client itself is kept between rollouts.

Control: PyBullet's motor PD (POSITION_CONTROL with target positions *and* velocities, one common
gain set, force limit F). It is solved implicitly inside the constraint solver, which keeps it stable
on the leg links' tiny inertias at 1 kHz (an explicit numpy PD needs Kd*dt/I < 2, and the ankle's
I ~ 2e-4 kg m^2 leaves no useful damping; it fell in every setting tried). The torque the objective
integrates is the applied motor torque read back at every step. The gain set and the limits are
`SimSettings`, frozen per job and stored with it (torques are only comparable under identical settings).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from catgait_core.quiet import pybullet as pb
from catgait_core.quiet import quiet_stdout
from catgait_core.rover import GRAVITY, ROVER, TOE_LINKS, RoverModel, urdf


@dataclass(frozen=True)
class SimSettings:
    """Physics and control settings; one common PD gain set for all 12 joints (thesis §3.1)."""

    dt: float = 1e-3  # s (1 kHz)
    solver_iterations: int = 50
    # Chosen on measurements (docs/science.md): 10 N m is the torque the thesis's fast gaits use (its
    # Fig. 11: front hip 7-12 N m at 2.55 m/s); at 3 N m no gait above ~1 m/s can swing its legs in
    # time. A softer position gain (0.05) rings less at touchdown and lets hand-scaled walks run at
    # 2 m/s where 0.3 tips them over.
    position_gain: float = 0.05  # PyBullet motor positionGain (Kp of its implicit PD)
    velocity_gain: float = 1.0  # PyBullet motor velocityGain (Kd); above 1 overshoots
    force_limit: float = 10.0  # Nm: motor torque limit; 1.5 Nm and below cannot carry the body
    ground_friction: float = 1.0
    toe_friction: float = 1.0
    # fall limits
    min_height_ratio: float = 0.5  # body height below this fraction of its start height = fall
    max_tilt: float = 0.6  # rad: |roll| or |pitch| beyond this = fall
    sample_every: int = 2  # steps between samples of body pose and toe contacts (2 ms)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class RolloutPlan:
    """Everything a rollout needs: initial state and the joint targets for every step."""

    q: np.ndarray  # (n, 12) joint position targets
    qd: np.ndarray  # (n, 12) joint velocity targets
    base_position: tuple[float, float, float]
    base_orientation: tuple[float, float, float, float]  # quaternion xyzw
    base_velocity: tuple[float, float, float]


@dataclass
class RolloutTrace:
    """What happened, step by step (only what the objectives and metrics need, unless record=True)."""

    steps: int  # steps actually simulated (< planned if it fell)
    planned_steps: int
    dt: float
    torque_sq_sum: float  # sum over steps of ||tau||^2
    power_abs_sum: float  # sum over steps of sum_j |tau_j qd_j|
    peak_torque: float  # max |applied torque|
    saturated_fraction: float  # fraction of (step, joint) samples where the force limit clipped
    peak_joint_speed: float
    start_position: np.ndarray
    end_position: np.ndarray
    max_abs_y: float
    fall_time: float | None
    fall_reason: str | None
    fall_margin: float  # max over time of normalised fall measures (< 0: never close to falling)
    contacts: np.ndarray  # (samples, 4) bool toe contacts, one sample every `sample_every` steps
    base_x: np.ndarray  # (samples,) body x (for speed traces)
    sample_every: int
    torques: np.ndarray | None = None  # (steps, 12) when recorded
    joint_q: np.ndarray | None = None
    frames: list[np.ndarray] = field(default_factory=list)


class Simulator:
    """One PyBullet DIRECT client that runs many rollouts, each in a fresh world."""

    def __init__(self, settings: SimSettings | None = None, model: RoverModel = ROVER) -> None:
        self.settings = settings or SimSettings()
        self.model = model
        self.client = pb.connect(pb.DIRECT)
        self._urdf_path = _urdf_file(model)

    def close(self) -> None:
        if self.client is not None and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = None

    def __del__(self) -> None:  # pragma: no cover - best effort
        with contextlib.suppress(Exception):  # at interpreter exit pybullet may be half torn down
            self.close()

    def _fresh_world(self, plan: RolloutPlan) -> tuple[int, int]:
        c, s = self.client, self.settings
        with quiet_stdout():  # the solver switch prints to fd 1
            pb.resetSimulation(physicsClientId=c)
            pb.setPhysicsEngineParameter(
                fixedTimeStep=s.dt,
                numSolverIterations=s.solver_iterations,
                numSubSteps=0,
                constraintSolverType=pb.CONSTRAINT_SOLVER_LCP_PGS,
                deterministicOverlappingPairs=1,
                physicsClientId=c,
            )
        pb.setGravity(0, 0, -GRAVITY, physicsClientId=c)
        plane_shape = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
        plane = pb.createMultiBody(0, plane_shape, physicsClientId=c)
        pb.changeDynamics(plane, -1, lateralFriction=s.ground_friction, restitution=0.0, physicsClientId=c)
        robot = pb.loadURDF(
            self._urdf_path, plan.base_position, plan.base_orientation, useFixedBase=False, physicsClientId=c
        )
        for link in TOE_LINKS:
            pb.changeDynamics(robot, link, lateralFriction=s.toe_friction, restitution=0.0, physicsClientId=c)
        for j in range(12):
            pb.resetJointState(robot, j, float(plan.q[0, j]), float(plan.qd[0, j]), physicsClientId=c)
        pb.resetBaseVelocity(robot, plan.base_velocity, (0.0, 0.0, 0.0), physicsClientId=c)
        return plane, robot

    def run(self, plan: RolloutPlan, *, record: bool = False, render_every: int = 0) -> RolloutTrace:
        """Simulate the plan; stops early at a fall. Same plan -> bit-identical trace."""
        s, c = self.settings, self.client
        plane, robot = self._fresh_world(plan)
        n = plan.q.shape[0]
        joints = list(range(12))
        flim = s.force_limit
        sat_level = 0.999 * flim
        q_rows = plan.q.tolist()
        qd_rows = plan.qd.tolist()
        kp_list, kd_list, f_list = [s.position_gain] * 12, [s.velocity_gain] * 12, [flim] * 12
        get_states = pb.getJointStates
        set_motors = pb.setJointMotorControlArray
        step = pb.stepSimulation
        get_base = pb.getBasePositionAndOrientation
        get_contacts = pb.getContactPoints
        POSITION = pb.POSITION_CONTROL
        toe_col = {link: i for i, link in enumerate(TOE_LINKS)}

        start = np.array(plan.base_position)
        min_h = s.min_height_ratio * plan.base_position[2]
        sin_tilt = float(np.sin(s.max_tilt))
        n_samples = (n - 1) // s.sample_every + 1
        contacts = np.zeros((n_samples, 4), dtype=bool)
        base_x = np.zeros(n_samples)
        frames: list[np.ndarray] = []
        max_y = 0.0
        fall_margin = -np.inf
        fall_time = None
        fall_reason = None
        pos = plan.base_position
        steps = 0
        every = s.sample_every
        raw: list[Any] = []  # joint states per step; unpacked after the loop (cheaper than per-step numpy)
        record_state = raw.append
        for i in range(n):
            set_motors(robot, joints, POSITION, targetPositions=q_rows[i], targetVelocities=qd_rows[i],
                       positionGains=kp_list, velocityGains=kd_list, forces=f_list, physicsClientId=c)
            step(physicsClientId=c)
            steps = i + 1
            record_state(get_states(robot, joints, physicsClientId=c))
            if i % every:
                continue
            pos, orn = get_base(robot, physicsClientId=c)
            base_x[i // every] = pos[0]
            body_hit = False
            for cp in get_contacts(robot, plane, physicsClientId=c):
                col = toe_col.get(cp[3])
                if col is not None:
                    contacts[i // every, col] = True
                elif cp[3] == -1:
                    body_hit = True
            y = abs(pos[1])
            if y > max_y:
                max_y = y
            # roll and pitch from the quaternion without a call: body z-axis tilt components
            qx, qy, qz, qw = orn
            sin_roll = 2.0 * (qw * qx + qy * qz)
            sin_pitch = 2.0 * (qw * qy - qz * qx)
            tilt = max(abs(sin_roll), abs(sin_pitch))
            margin = max((min_h - pos[2]) / min_h, (tilt - sin_tilt) / sin_tilt)
            if margin > fall_margin:
                fall_margin = margin
            if render_every and i % render_every == 0:
                frames.append(self._render(robot, pos))
            if margin > 0 or body_hit:
                fall_time = steps * s.dt
                fall_reason = "body touched the ground" if body_hit else (
                    "body too low" if pos[2] < min_h else "body tilted over")
                break
        torques = _field(raw, 3, steps)
        speeds = _field(raw, 1, steps)
        joint_q = _field(raw, 0, steps) if record else None
        n_samples = (steps - 1) // every + 1
        contacts = contacts[:n_samples]
        base_x = base_x[:n_samples]
        tau, qd = torques, speeds
        return RolloutTrace(
            steps=steps, planned_steps=n, dt=s.dt,
            torque_sq_sum=float(np.einsum("ij,ij->", tau, tau)),
            power_abs_sum=float(np.abs(tau * qd).sum()),
            peak_torque=float(np.abs(tau).max()) if steps else 0.0,
            saturated_fraction=float(np.count_nonzero(np.abs(tau) >= sat_level)) / max(1, 12 * steps),
            peak_joint_speed=float(np.abs(qd).max()) if steps else 0.0,
            start_position=start, end_position=np.array(pos), max_abs_y=max_y,
            fall_time=fall_time, fall_reason=fall_reason, fall_margin=float(fall_margin),
            contacts=contacts, base_x=base_x, sample_every=every,
            torques=tau if record else None, joint_q=joint_q, frames=frames,
        )

    def _render(self, robot: int, target: Sequence[float], width: int = 320, height: int = 240) -> np.ndarray:
        """One RGB frame from PyBullet's TinyRenderer (works in DIRECT mode)."""
        c = self.client
        view = pb.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=[target[0], target[1], 0.15], distance=0.9, yaw=60, pitch=-20, roll=0,
            upAxisIndex=2, physicsClientId=c)
        proj = pb.computeProjectionMatrixFOV(fov=50, aspect=width / height, nearVal=0.05, farVal=10,
                                             physicsClientId=c)
        _, _, rgba, _, _ = pb.getCameraImage(width, height, view, proj, renderer=pb.ER_TINY_RENDERER,
                                             physicsClientId=c)
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()


def _field(raw: list[Any], k: int, steps: int) -> np.ndarray:
    """Field k of every joint state of every step, as a (steps, 12) array (one pass, no temporaries)."""
    return np.fromiter((st[k] for row in raw for st in row), dtype=np.float64, count=12 * steps).reshape(steps, 12)


def _urdf_file(model: RoverModel) -> str:
    """Write the generated URDF once per content into the temp dir (PyBullet loads from files)."""
    text = urdf(model)
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    path = os.path.join(tempfile.gettempdir(), f"catgait_rover_{digest}.urdf")
    if not os.path.exists(path):
        tmp = f"{path}.{os.getpid()}.tmp"
        with open(tmp, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    return path
