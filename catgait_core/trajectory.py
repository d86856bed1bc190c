"""Bezier gait trajectories (thesis eq. 1, Table 3, Fig. 2): genome -> 12 joint targets at every 1 ms step.

Per leg the toe position (x, z) and the absolute foot-link angle psi are planned in the leg's *level*
hip frame (origin at the hip, x forward, z up, not pitched), then turned into the body frame (pitched
by the body pitch psi_B) and solved by inverse kinematics. Within one gait cycle T_c = lambda / V leg k
touches down (AEP) at phase phi_k; stance lasts beta_k T_c and swing the rest.

- Stance: cubic Bezier curves; x from x_A to x_A - V beta T_c with x' = -V at both ends (toe still on the
  ground), z by -z_net (the hip rises z_net) with zero end rates, psi by +psi_net with end rates psidot_AEP,
  psidot_PEP.
- Swing: back to the AEP pose, C1-continuous with stance at both ends: cubic x and psi with the stance
  end rates, quartic z whose middle control point puts the mid-swing toe f_c above the stance chord.
Everything is evaluated in closed form on whole time arrays (no Python loop over steps).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb
from typing import cast

import numpy as np

from catgait_core import kinematics
from catgait_core.genome import GaitParams
from catgait_core.rover import ROVER, RoverModel


def bezier_value(ctrl: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Bezier curve of order m = len(ctrl)-1 at s in [0, 1] (eq. 1)."""
    ctrl = np.asarray(ctrl, dtype=np.float64)
    m = ctrl.shape[0] - 1
    value = np.zeros(np.broadcast(s, ctrl[0]).shape)
    one_s = 1.0 - s
    for k in range(m + 1):
        value = value + comb(m, k) * s**k * one_s ** (m - k) * ctrl[k]
    return value


def bezier(ctrl: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bezier curve of order m = len(ctrl)-1 at s in [0, 1], and its derivative d/ds (eq. 1)."""
    ctrl = np.asarray(ctrl, dtype=np.float64)
    m = ctrl.shape[0] - 1
    value = bezier_value(ctrl, s)
    deriv = np.zeros_like(value)
    one_s = 1.0 - s
    for k in range(m):
        deriv = deriv + m * comb(m - 1, k) * s**k * one_s ** (m - 1 - k) * (ctrl[k + 1] - ctrl[k])
    return value, deriv


def _cubic_ctrl(p0: float, v0: float, p1: float, v1: float, duration: float) -> np.ndarray:
    """Control points of a cubic with end values p0, p1 and end time-derivatives v0, v1."""
    return np.array([p0, p0 + v0 * duration / 3.0, p1 - v1 * duration / 3.0, p1])


@dataclass(frozen=True)
class LegPlan:
    """Level-frame stance/swing boundary data of one leg."""

    x_aep: float
    z_aep: float
    psi_aep: float
    x_pep: float
    z_pep: float
    psi_pep: float
    stance_time: float
    swing_time: float


def aep_level_pose(
    leg: int, theta: np.ndarray, pitch: float, c: float, s: float, model: RoverModel = ROVER
) -> tuple[float, float, float]:
    """Touchdown toe (x, z) and foot angle of leg `leg` in its level hip frame, from its touchdown
    angles and the body pitch (c, s = cos, sin of it). Shared with the batched reach check, which
    must compute these exactly so."""
    th1, th2, th3 = theta
    xb, zb, psib = kinematics.forward(leg, th1, th2, th3, model=model)
    x_a, z_a = c * xb - s * zb, s * xb + c * zb  # body -> level frame (rotate by +psi_B)
    return float(x_a), float(z_a), float(psib) + pitch


def leg_plans(p: GaitParams, model: RoverModel = ROVER) -> list[LegPlan]:
    plans = []
    c, s = np.cos(p.body_pitch), np.sin(p.body_pitch)
    for k in range(4):
        x_a, z_a, psi_a = aep_level_pose(k, p.theta_aep[k], p.body_pitch, c, s, model)
        t_c = p.cycle_period
        plans.append(
            LegPlan(
                x_aep=x_a, z_aep=z_a, psi_aep=psi_a,
                x_pep=x_a - p.speed * p.duty[k] * t_c,
                z_pep=z_a - p.z_net[k],
                psi_pep=psi_a + p.psi_net[k],
                stance_time=p.duty[k] * t_c,
                swing_time=(1.0 - p.duty[k]) * t_c,
            )
        )
    return plans


def leg_cartesian(
    p: GaitParams, leg: int, t: np.ndarray, plan: LegPlan | None = None, rates: bool = True
) -> dict[str, np.ndarray]:
    """Level-frame toe x, z, foot angle psi and (with `rates`) their time derivatives for leg `leg`
    at times t. The values are the same arithmetic with or without rates."""
    plan = plan or leg_plans(p)[leg]
    t = np.asarray(t, dtype=np.float64)
    t_c = p.cycle_period
    cyc = np.mod(t / t_c - p.phase[leg], 1.0) * t_c  # time since the last touchdown
    in_stance = cyc < plan.stance_time
    s_st = np.clip(cyc / plan.stance_time, 0.0, 1.0)
    s_sw = np.clip((cyc - plan.stance_time) / plan.swing_time, 0.0, 1.0)
    V = p.speed
    ts, tw = plan.stance_time, plan.swing_time
    zmid = 0.5 * (plan.z_pep + plan.z_aep) + 8.0 * p.clearance[leg] / 3.0
    curves = {
        "x": (_cubic_ctrl(plan.x_aep, -V, plan.x_pep, -V, ts), _cubic_ctrl(plan.x_pep, -V, plan.x_aep, -V, tw)),
        "z": (
            _cubic_ctrl(plan.z_aep, 0.0, plan.z_pep, 0.0, ts),
            np.array([plan.z_pep, plan.z_pep, zmid, plan.z_aep, plan.z_aep]),
        ),
        "psi": (
            _cubic_ctrl(plan.psi_aep, p.psidot_aep[leg], plan.psi_pep, p.psidot_pep[leg], ts),
            _cubic_ctrl(plan.psi_pep, p.psidot_pep[leg], plan.psi_aep, p.psidot_aep[leg], tw),
        ),
    }
    out: dict[str, np.ndarray] = {"stance": in_stance}
    for name, (ctrl_st, ctrl_sw) in curves.items():
        if not rates:
            out[name] = np.where(in_stance, bezier_value(ctrl_st, s_st), bezier_value(ctrl_sw, s_sw))
            continue
        v_st, d_st = bezier(ctrl_st, s_st)
        v_sw, d_sw = bezier(ctrl_sw, s_sw)
        out[name] = np.where(in_stance, v_st, v_sw)
        out[f"{name}_dot"] = np.where(in_stance, d_st / ts, d_sw / tw)
    return out


@dataclass(frozen=True)
class JointTrajectory:
    """Joint targets for a whole trial, sampled every dt."""

    dt: float
    q: np.ndarray  # (n, 12) URDF joint angles [rad]
    qd: np.ndarray  # (n, 12) joint velocity targets [rad/s]
    stance: np.ndarray  # (n, 4) planned stance
    toe_level: np.ndarray  # (n, 4, 2) planned toe (x, z) in the level hip frames
    reach_violation: float  # max over the trial of |cos(theta2)| - 1 (> 0: unreachable somewhere)


def reach_violation(p: GaitParams, seconds: float, dt: float = 1e-3, model: RoverModel = ROVER) -> float:
    """`joint_trajectory(p, seconds, dt).reach_violation` without the joint targets and rates: the same
    arithmetic on the same samples, so the same number, at about half the cost (the stride repair
    asks it ~10 times per unreachable offspring, on the coordinator)."""
    n = int(round(seconds / dt))
    if n == 0:
        return -1.0  # as joint_trajectory says of an empty trial
    t = np.arange(n) * dt
    c, s = np.cos(p.body_pitch), np.sin(p.body_pitch)
    worst = -np.inf
    for k, plan in enumerate(leg_plans(p, model)):
        cart = leg_cartesian(p, k, t, plan, rates=False)
        xl, zl = cart["x"], cart["z"]
        xb, zb = c * xl + s * zl, -s * xl + c * zl
        viol = kinematics.reach_violation(k, xb, zb, cart["psi"] - p.body_pitch, model=model)
        worst = max(worst, float(np.max(viol)))
    return worst


def joint_trajectory(p: GaitParams, seconds: float, dt: float = 1e-3, model: RoverModel = ROVER) -> JointTrajectory:
    """Sample the gait's joint targets at t = 0, dt, ..., for `seconds` (vectorised)."""
    n = int(round(seconds / dt))
    t = np.arange(n) * dt
    q = np.empty((n, 12))
    stance = np.empty((n, 4), dtype=bool)
    toe = np.empty((n, 4, 2))
    c, s = np.cos(p.body_pitch), np.sin(p.body_pitch)
    worst = -np.inf
    for k, plan in enumerate(leg_plans(p, model)):
        cart = leg_cartesian(p, k, t, plan)
        xl, zl = cart["x"], cart["z"]
        xb, zb = c * xl + s * zl, -s * xl + c * zl  # level -> body frame (rotate by -psi_B)
        th1, th2, th3, viol = kinematics.inverse(k, xb, zb, cart["psi"] - p.body_pitch, model=model)
        q[:, 3 * k : 3 * k + 3] = kinematics.to_joint_angles(th1, th2, th3)
        stance[:, k] = cart["stance"]
        toe[:, k, 0], toe[:, k, 1] = xl, zl
        worst = max(worst, float(np.max(viol)) if n else -1.0)
    # np.gradient is typed array | tuple of arrays; along one axis it returns one array
    qd = cast(np.ndarray, np.gradient(q, dt, axis=0)) if n > 1 else np.zeros_like(q)
    return JointTrajectory(dt=dt, q=q, qd=qd, stance=stance, toe_level=toe, reach_violation=worst)
