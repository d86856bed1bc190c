"""What limits the fixed-speed gaits above 2 m/s: measurements behind docs/science.md §4.

    python benchmarks/fast_gaits.py gaits fastest v2.25 [--file docs/data/saturated_fast_gaits.json]
    python benchmarks/fast_gaits.py saturation job1.npz job2.npz ...
    python benchmarks/fast_gaits.py vary fastest --strides 0.30,0.33,0.36 --clearances 0.5,0.8,1.2

`gaits` re-runs library gaits (or the gaits of `--file`) under their stored settings and prints, per leg,
what the toe does in its planned swing (the highest point of each swing above the ground, the share of
swing samples in ground contact), where the hip motors saturate (planned swing or stance), the planned
and the measured stride frequency, and the body's mean speed over each half second from the start.
The rollout is the project's own (`Simulator._fresh_world` and the same motor commands, step by step);
reading link states does not change the dynamics: the torque objective computed from this trace is
printed beside `evaluate`'s (they agree to rounding for a gait that does not fall).

`saturation` reads NPZ exports of fixed-speed jobs (`catgait export N --format npz`) and, over every
distinct genome that walked (did not fall, did not drift, was reachable), relates the fraction of joint
samples at the force limit to the swing's peak toe acceleration. The swing's horizontal toe path is a
cubic from lift-off to touchdown with the ground speed matched at both ends, so in the frame of the
ground it covers one stride in T_sw = (1 - duty) stride / V and its acceleration peaks at both ends at
6 stride / T_sw^2 = 6 V^2 / ((1 - duty)^2 stride): quadratic in speed, inverse in stride.

`vary` evaluates copies of one gait (under the default rule but with saturation not counted against it,
so its share is printed for every copy): its stride changed alone (touchdown pose kept) and changed
with each stance re-centred (`gaits.restride`), at the same target speed; and its four swing
clearances scaled. A copy "walks" when it neither falls nor drifts.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from catgait_core import genome
from catgait_core.gaits import gait_library, restride
from catgait_core.problems.fixed_speed import FixedSpeedProblem, plan_from_trajectory
from catgait_core.quiet import pybullet as pb
from catgait_core.rover import LEG_NAMES, ROVER, TOE_LINKS
from catgait_core.trajectory import joint_trajectory

WARMUP_S = 1.0  # the first second is left out of the per-leg figures (start-up transient)


def swing_accel_scale(x: np.ndarray) -> float:
    """Mean over the legs of the cubic swing's peak toe acceleration 6 stride / T_sw^2 (m/s^2)."""
    p = genome.decode(x)
    t_sw = (1.0 - p.duty) * p.cycle_period
    return float(np.mean(6.0 * p.stride_length / t_sw**2))


def traced_rollout(problem: FixedSpeedProblem, x: np.ndarray) -> dict[str, Any]:
    """The problem's rollout of x, step by step, with toe heights, toe contacts, torques and body x."""
    p = genome.decode(x)
    traj = joint_trajectory(p, problem.seconds, problem.settings.dt)
    plan = plan_from_trajectory(p, traj)
    sim = problem.simulator
    s, c = sim.settings, sim.client
    plane, robot = sim._fresh_world(plan)
    joints = list(range(12))
    n = plan.q.shape[0]
    toe_z = np.zeros((n, 4))
    contact = np.zeros((n, 4), dtype=bool)
    tau = np.zeros((n, 12))
    body_x = np.zeros(n)
    for i in range(n):
        pb.setJointMotorControlArray(robot, joints, pb.POSITION_CONTROL, targetPositions=plan.q[i].tolist(),
                                     targetVelocities=plan.qd[i].tolist(), positionGains=[s.position_gain] * 12,
                                     velocityGains=[s.velocity_gain] * 12, forces=[s.force_limit] * 12,
                                     physicsClientId=c)
        pb.stepSimulation(physicsClientId=c)
        tau[i] = [st[3] for st in pb.getJointStates(robot, joints, physicsClientId=c)]
        body_x[i] = pb.getBasePositionAndOrientation(robot, physicsClientId=c)[0][0]
        for k, link in enumerate(TOE_LINKS):
            ls = pb.getLinkState(robot, link, physicsClientId=c)
            rot = np.array(pb.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
            centre = np.array(ls[4]) + rot @ np.array([0.0, 0.0, -ROVER.leg(k).lengths[2]])
            toe_z[i, k] = centre[2] - ROVER.toe_radius
        for cp in pb.getContactPoints(robot, plane, physicsClientId=c):
            if cp[3] in TOE_LINKS:
                contact[i, TOE_LINKS.index(cp[3])] = True
    return {"p": p, "stance": traj.stance, "toe_z": toe_z, "contact": contact, "tau": tau, "body_x": body_x}


def report_gait(name: str, x: np.ndarray, config: dict[str, Any]) -> None:
    problem = FixedSpeedProblem(**config)
    ev = problem.evaluate(x)
    r = traced_rollout(problem, x)
    p, stance = r["p"], r["stance"]
    t0 = int(round(WARMUP_S / problem.settings.dt))
    sat = np.abs(r["tau"]) >= 0.999 * problem.settings.force_limit
    m = ev.metrics
    print(f"== {name}: target {p.speed:.3f} m/s, stride {p.stride_length:.3f} m, cycle "
          f"{1000 * p.cycle_period:.0f} ms ({1 / p.cycle_period:.2f} Hz planned, {m['stride_frequency']:.2f} Hz "
          f"measured); speed {-ev.objectives[1]:.3f}, Γ_T {ev.objectives[0]:.1f}, saturated "
          f"{m['saturated_fraction']:.4f}, fell {m['fell']}; swing accel scale {swing_accel_scale(x):.0f} m/s^2")
    if not m["fell"]:
        traced = float(np.einsum("ij,ij->", r["tau"], r["tau"])) * problem.settings.dt / problem.seconds
        print(f"   Γ_T from this trace {traced:.6f} (evaluate: {ev.objectives[0]:.6f})")
        v = np.diff(r["body_x"], prepend=0.0) / problem.settings.dt
        v[0] = v[1]
        print("   body speed per 0.5 s from the start:", " ".join(f"{s:.2f}" for s in v.reshape(-1, 500).mean(1)))
    for k, leg in enumerate(LEG_NAMES):
        sw = ~stance[t0:, k]
        z = r["toe_z"][t0:, k]
        idx = np.flatnonzero(sw)
        swings = [g for g in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1) if len(g) > 5]
        top = np.median([z[g].max() for g in swings]) if swings else float("nan")
        hip = sat[t0:, 3 * k]
        con = r["contact"][t0:, k]
        print(f"   {leg}: swing {1000 * (1 - p.duty[k]) * p.cycle_period:.0f} ms, clearance "
              f"{1000 * p.clearance[k]:.0f} mm planned; toe top per swing (median) {1000 * top:.1f} mm; contact in "
              f"planned swing {con[sw].mean():.2f}, in planned stance {con[~sw].mean():.2f}; hip at the limit in "
              f"swing {hip[sw].mean():.3f}, in stance {hip[~sw].mean():.3f}")


def saturation(paths: list[Path]) -> None:
    accel, sat, speed, stride = [], [], [], []
    for path in paths:
        d = np.load(path, allow_pickle=False)
        msf = json.loads(str(d["job_json"]))["spec"]["problem_config"].get("max_saturated_fraction", 0.05)
        rows = d["X_row"]
        X, G, F = d["X"], d["G"][rows], d["F"][rows]
        _, first = np.unique(X, axis=0, return_index=True)
        for j in first:
            if np.all(G[j, :3] <= 0):
                accel.append(swing_accel_scale(X[j]))
                sat.append(G[j, 3] + msf)
                speed.append(-F[j, 1])
                stride.append(X[j, genome.VAR_NAMES.index("stride_length")])
    a, s, v, lam = map(np.asarray, (accel, sat, speed, stride))
    print(f"{len(a)} distinct walking genomes, {v.min():.2f}-{v.max():.2f} m/s, "
          f"stride {lam.min():.3f}-{lam.max():.3f} m")
    for label, other in (("swing accel scale", a), ("speed", v), ("stride", lam)):
        print(f"   correlation of the saturated fraction with {label}: {np.corrcoef(other, s)[0, 1]:+.3f}")
    slope, icept = np.polyfit(a, s, 1)
    print(f"   saturated fraction ~ {1000 * slope:.3f}e-3 x accel {icept:+.4f}: 5 % at "
          f"{(0.05 - icept) / slope:.0f} m/s^2 (range here {a.min():.0f}-{a.max():.0f})")


def vary(x: np.ndarray, strides: list[float], clearances: list[float]) -> None:
    problem = FixedSpeedProblem(max_saturated_fraction=1.0)
    i_stride = genome.VAR_NAMES.index("stride_length")
    i_clear = [genome.VAR_NAMES.index(f"clearance_{leg}") for leg in LEG_NAMES]
    copies: list[tuple[str, np.ndarray]] = [("unchanged", x)]
    for lam in strides:
        alone = x.copy()
        alone[i_stride] = lam
        copies += [(f"stride {lam:.3f} alone", alone), (f"stride {lam:.3f} re-centred", restride(x, lam))]
    for c in clearances:
        y = x.copy()
        y[i_clear] = x[i_clear] * c
        copies.append((f"clearance x{c:g}", y))
    walked: dict[str, list[float]] = {}
    for label, y in copies:
        ev = problem.evaluate(np.clip(y, problem.xl, problem.xu))
        m = ev.metrics
        if not m.get("simulated", True):
            print(f"   {label}: unreachable")
            continue
        walks = not m["fell"] and ev.constraints[1] <= 0
        kind = label.split(" ")[-1] if label.startswith("stride") else label.split(" ")[0]
        if walks:
            walked.setdefault(kind, []).append(m["saturated_fraction"])
        outcome = "walks" if walks else (f"fell at {m['fall_time']:.2f} s" if m["fell"] else "drifted")
        print(f"   {label}: speed {-ev.objectives[1]:.3f}, saturated {m['saturated_fraction']:.4f}, {outcome}")
    n = len(strides)
    for kind in ("alone", "re-centred"):
        print(f"   stride changed {kind}: {len(walked.get(kind, []))}/{n} copies walk")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("gaits", help="swing clearance, contacts, saturation and start-up speed of named gaits")
    g.add_argument("names", nargs="+")
    g.add_argument("--file", type=Path, help="a JSON file {\"gaits\": [...]} (default: the shipped library)")
    s = sub.add_parser("saturation", help="saturated fraction against the swing's peak acceleration")
    s.add_argument("exports", nargs="+", type=Path)
    v = sub.add_parser("vary", help="copies of one gait: stride alone / re-centred, clearances scaled")
    v.add_argument("name")
    v.add_argument("--file", type=Path)
    v.add_argument("--strides", default="", help="comma-separated strides (m)")
    v.add_argument("--clearances", default="", help="comma-separated factors on the four clearances")
    args = ap.parse_args()
    if args.cmd == "saturation":
        saturation(args.exports)
        return
    if args.file:
        entries = {e["name"]: e for e in json.loads(args.file.read_text())["gaits"]}
    else:
        entries = {e.name: e.to_dict() for e in gait_library()}
    if args.cmd == "vary":
        e = entries[args.name]
        print(f"== {args.name}")
        vary(np.asarray(e["x"], dtype=np.float64), [float(t) for t in args.strides.split(",") if t],
             [float(t) for t in args.clearances.split(",") if t])
        return
    for name in args.names:
        e = entries[name]
        report_gait(name, np.asarray(e["x"], dtype=np.float64), dict(e.get("problem_config") or {}))


if __name__ == "__main__":
    main()
