"""Initialisation of the CPG + GRU genome from two fixed-speed gaits (thesis §3.2.2, eq. 17, Fig. 14).

1. The slower gait sets A1, the faster A2: their phase offsets and duty factors go through the
   calibrated skew map (`calibration.calibrate_gait`); v_T is midway between the two speeds.
2. The PG-CPG of that genome runs at each gait's constant speed; its pattern is the PT-RNN input.
3. The PT-RNN is fitted by gradient descent (Adam, truncated back-propagation through time) on

       ℓθ = (1/T) ∫ ‖θ1*(t) − θ1(t)‖² + ‖θ2*(t) − θ2(t)‖² dt                      (17)

   where θk*(t) are the gaits' joint trajectories (`trajectory.joint_trajectory`, URDF angles) over
   the trial. The thesis did this with a GA (10 000 evaluations, ≈ 10 min, ℓθ ≈ 0.5); gradients
   through the GRU do it in seconds. The reported loss is re-evaluated on the full trial through
   `ptrnn.batched_forward`, the path the variable-speed problem uses.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import cast

import numpy as np
import torch

from catgait_core import genome as fixed_genome
from catgait_core.cpg import genome as cg
from catgait_core.cpg.calibration import GaitCalibration, calibrate_gait
from catgait_core.cpg.matsuoka import DT
from catgait_core.cpg.pgcpg import DEFAULT_DUTY_GENERATOR, CPGParams, PeriodModel, design_named, generate_pattern
from catgait_core.cpg.ptrnn import PTRNN, batched_forward, torch_threads
from catgait_core.cpg.ramp import ramp_speeds, ramp_targets
from catgait_core.cpg.refine import RefineConfig, RefineResult, refine_offsets
from catgait_core.trajectory import joint_trajectory


@dataclass(frozen=True)
class InitConfig:
    seconds: float = 8.0  # trial length T of eq. 17 (the thesis's variable-speed trial is 8 s)
    warmup: float = 1.0  # s the controller runs before the trial (cpg-gru `warmup`); fitted as well
    align_phase: bool = True  # shift θ*(t) so its touchdowns fall on the pattern's (docs/cpg.md)
    blend_rate: float = 20.0  # s of eq. 16, 1/(m/s)
    time_budget: float = 60.0  # CPU-second cap for the whole initialisation (one torch thread = one core)
    max_epochs: int = 1000  # the deterministic limit: ≈ 50 CPU-s on the 2-core VM (docs/cpg.md)
    target_loss: float = 0.0  # stop early once the epoch loss is below this
    chunk_steps: int = 50  # segment length of the parallel truncated BPTT (sweep: 25 worse, 100 slower)
    learning_rate: float = 3e-2  # Adam, cosine-decayed to 5 % over the budget
    seed: int = 0
    velocity_weight: float = 1e-3  # s²: weight of the joint-velocity error in the fitted loss (docs/cpg.md §7)
    # weight of a leg's joints while its target is in stance (swing: 1); the stance legs close chains
    # through the ground, so their errors are what makes the PD fight itself (docs/cpg.md §7)
    stance_weight: float = 1.0
    # fitted gaits between the anchors: the two 43-vectors interpolated at these fractions, each at its
    # own constant speed, so the PT-RNN also sees the blended patterns it meets between the anchors
    between: tuple[float, ...] = ()
    # after the fit: generations of the rollout-in-the-loop search of the 12 output offsets
    # (`refine.refine_offsets`) at the two anchors' speeds and midway; 0 = none. Costs
    # refine_candidates x 3 rollouts per generation, which `time_budget` does not cap.
    refine_generations: int = 0
    refine_candidates: int = 4
    refine_seed: int = 0  # the search's own seed (`seed` is the fit's)
    refine_drift_weight: float = 0.0  # `RefineConfig.drift_weight` (ramp checks only)
    # `RefineConfig.torque_weight` / `torque_tolerance`: with a weight > 0 each anchor's constant-speed
    # check also scores its Γ_T against its source gait's own fixed-speed rollout over `seconds`
    # (`source_torques`; midway and ramp checks have no target). 0: off (docs/cpg.md §7.6)
    refine_torque_weight: float = 0.0
    refine_torque_tolerance: float = 0.2
    # PG-CPG duty generator the gaits are calibrated for ("wide" holds the fast gaits' duty factors,
    # docs/cpg.md §2); the genome must be evaluated with the same (cpg-gru `duty_generator`)
    duty_generator: str = DEFAULT_DUTY_GENERATOR
    # also fit along a speed ramp (start, end) m/s over `seconds`: the pattern the controller meets there
    # against the σ-blend of the two anchors' trajectories at the pattern's phase (`ramp.ramp_targets`);
    # with refinement, the ramp and the slow anchor are then the walks checked (docs/cpg.md §7.5)
    ramp: tuple[float, float] | None = None


@dataclass(frozen=True)
class FixedSpeedGait:
    """What the initialisation needs from a fixed-speed optimum."""

    speed: float  # m/s
    period: float  # s, stride / speed
    phase: np.ndarray  # (4,) touchdown phases, FL = 0
    duty: np.ndarray  # (4,)
    joints: np.ndarray  # (n, 12) θ*(t + time_shift), URDF joint angles
    time_shift: float = 0.0  # s: joints[i] is the gait's pose at i dt + time_shift
    stance: np.ndarray | None = None  # (n, 4) planned stance of each leg at the same samples


def fixed_speed_gait(genome43: np.ndarray, seconds: float, lag: float = 0.0) -> FixedSpeedGait:
    """The gait's joint trajectory over `seconds`, delayed by `lag` cycles (θ*(t − lag T_c)).

    Periodic, so the delay is taken as an advance of (1 − lag) cycles of a trajectory one cycle longer.
    """
    p = fixed_genome.decode(np.asarray(genome43, dtype=np.float64))
    n = int(round(seconds / DT))
    start = int(round(np.mod(-lag, 1.0) * p.cycle_period / DT))
    trajectory = joint_trajectory(p, (n + start + 1) * DT)
    return FixedSpeedGait(
        p.speed,
        p.cycle_period,
        np.asarray(p.phase),
        np.asarray(p.duty),
        trajectory.q[start : start + n],
        start * DT,
        trajectory.stance[start : start + n],
    )


def pattern_lag(pattern: np.ndarray, gait: FixedSpeedGait, settle: float) -> float:
    """How far (cycles, in [0, 1)) the pattern's touchdowns lag the gait's, circular mean over all legs.

    The gait's touchdowns are where its `joints` put them (its `time_shift` included), so the lag of a
    pattern behind the gait aligned to it is 0.

    The PG-CPG's stance onsets come ≈ 0.28 cycles after the touchdown times of the gait it was
    calibrated to (the network's own phase origin; measured); unaligned, the PT-RNN would have to
    predict each touchdown that far ahead of its input.
    """
    start = int(round(settle / DT))
    angles = []
    for leg in range(4):
        stance = pattern[start:, 2 * leg + 1] > pattern[start:, 2 * leg]
        onsets = (np.flatnonzero(~stance[:-1] & stance[1:]) + 1 + start) * DT
        angles.append(2 * np.pi * ((onsets + gait.time_shift) / gait.period - gait.phase[leg]))
    mean = np.exp(1j * np.concatenate(angles)).mean()
    return float(np.mod(np.angle(mean) / (2 * np.pi), 1.0)) if abs(mean) > 0.5 else 0.0


def trajectory_loss(theta: np.ndarray, target: np.ndarray) -> float:
    """ℓθ of eq. 17 for (K, n, 12) arrays: sum over gaits and joints, mean over time."""
    return float(np.mean(np.sum((np.asarray(theta) - np.asarray(target)) ** 2, axis=(0, 2))))


@dataclass
class InitResult:
    genome: np.ndarray  # (2407,)
    period_model: PeriodModel
    gaits: tuple[FixedSpeedGait, FixedSpeedGait]
    calibrations: tuple[GaitCalibration, GaitCalibration]
    loss: float  # ℓθ of the returned genome over the trial after the warm-up (batched evaluator, float32)
    history: list[tuple[float, int, float]] = field(default_factory=list)  # (CPU s, epoch, ℓθ)
    patterns: np.ndarray | None = None  # (2, n, 8)
    reproduced: np.ndarray | None = None  # (2, n, 12)
    fit_seconds: float = 0.0  # CPU seconds
    warmup_steps: int = 0  # patterns, targets and reproduced start this many steps before the trial
    refinement: RefineResult | None = None  # the rollout search after the fit, if configured


def cpg_genes(
    slow: FixedSpeedGait, fast: FixedSpeedGait, config: InitConfig
) -> tuple[np.ndarray, tuple[GaitCalibration, GaitCalibration]]:
    """The 42 PG-CPG genes: A1/A2 from the calibrated skew map, v_T midway, the configured rate."""
    design = design_named(config.duty_generator)
    cal1 = calibrate_gait(slow.phase, slow.duty, slow.period, design)
    cal2 = calibrate_gait(fast.phase, fast.duty, fast.period, design)
    genes = np.concatenate(
        [cal1.phase12, cal1.duty8, cal2.phase12, cal2.duty8, [0.5 * (slow.speed + fast.speed)], [config.blend_rate]]
    )
    return genes, (cal1, cal2)


def _fold_output_scaling(model: PTRNN, mean: torch.Tensor, std: torch.Tensor) -> None:
    """Make the last layer produce mean + std * (its current output): exact, done in place."""
    with torch.no_grad():
        model.out.weight.mul_(std[:, None])
        model.out.bias.mul_(std).add_(mean)


def fit_ptrnn(
    patterns: np.ndarray, targets: np.ndarray, config: InitConfig, sample_weight: np.ndarray | None = None
) -> tuple[PTRNN, list[tuple[float, int, float]], float]:
    """Adam on eq. 17 over the whole trial; returns (model, history, seconds).

    The trial of each gait is cut into segments of `chunk_steps` that are trained side by side as one
    batch (one update per epoch covers both whole trials). A segment starts from the hidden state
    the previous segment ended with in the epoch before (segment 0 from rest, as in the real run):
    truncated back-propagation whose boundary states converge along with the weights, so an update
    costs one short batched sequence instead of 8000 sequential steps. The learning rate decays on a
    cosine over `max_epochs`. The result is reproducible (one thread, seeded) as long as the epoch
    limit, not the CPU-time cap, ends the fit. `sample_weight` (K, n, 12) weights each joint sample
    in the fitted loss (the reported eq. 17 loss stays unweighted).
    """
    K, n_steps, _ = patterns.shape
    seg = config.chunk_steps
    n_seg = -(-n_steps // seg)
    pad = n_seg * seg - n_steps
    x = torch.as_tensor(np.pad(patterns, ((0, 0), (0, pad), (0, 0)), mode="edge"), dtype=torch.float32)
    y = torch.as_tensor(np.pad(targets, ((0, 0), (0, pad), (0, 0)), mode="edge"), dtype=torch.float32)
    weight = torch.ones(K, n_seg * seg, 1)
    weight[:, n_steps:] = 0.0  # padding does not count
    fit_weight = weight.expand(K, n_seg * seg, targets.shape[2]).clone()
    if sample_weight is not None:
        fit_weight[:, :n_steps] = torch.as_tensor(sample_weight, dtype=torch.float32)
    x, y, weight, fit_weight = (t.reshape(K * n_seg, seg, -1) for t in (x, y, weight, fit_weight))
    dy = y[:, 1:] - y[:, :-1]
    with torch.random.fork_rng():  # a seeded initialisation without touching the caller's RNG
        torch.manual_seed(config.seed)
        model = PTRNN()
    # conditioning: train on standardised inputs and start the output at each joint's mean and
    # spread; both are affine maps folded exactly into the first and last layers at the end
    x_mean, x_std = x.mean(dim=(0, 1)), x.std(dim=(0, 1)).clamp(min=1e-3)
    x = (x - x_mean) / x_std
    _fold_output_scaling(model, y.mean(dim=(0, 1)), y.std(dim=(0, 1)))
    optimiser = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    h1 = torch.zeros(1, K * n_seg, 12)
    h2 = torch.zeros(1, K * n_seg, 12)
    first = torch.arange(K * n_seg) % n_seg == 0
    history: list[tuple[float, int, float]] = []
    start = time.process_time()  # CPU time: a busy machine must not shrink the budget
    for epoch in range(1, config.max_epochs + 1):
        out1, end1 = model.gru1(x, h1)
        out2, end2 = model.gru2(out1, h2)
        theta = model.out(torch.tanh(model.dense(out2)))
        squared = (theta - y) ** 2
        position_loss = (squared * weight).sum() / n_steps  # eq. 17
        loss = position_loss if sample_weight is None else (squared * fit_weight).sum() / n_steps
        if config.velocity_weight > 0:  # the PD's velocity targets are this output's derivative
            dv = (theta[:, 1:] - theta[:, :-1] - dy) / DT
            loss = loss + config.velocity_weight * ((dv**2) * fit_weight[:, 1:]).sum() / n_steps
        optimiser.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimiser.step()
        with torch.no_grad():
            _clamp_to_genome_bounds(model, x_mean, x_std)
            # next epoch: each segment starts where its predecessor ended; the first from rest
            h1 = torch.roll(end1.detach(), 1, dims=1)
            h2 = torch.roll(end2.detach(), 1, dims=1)
            h1[:, first] = 0.0
            h2[:, first] = 0.0
        elapsed = time.process_time() - start
        history.append((elapsed, epoch, float(position_loss.detach())))
        if history[-1][2] <= config.target_loss or elapsed >= config.time_budget:
            break
        # schedule position: the epoch count, unless the CPU-time cap comes first (then load-dependent)
        fraction = min(1.0, max(epoch / config.max_epochs, elapsed / config.time_budget))
        for group in optimiser.param_groups:
            group["lr"] = config.learning_rate * (0.05 + 0.95 * 0.5 * (1.0 + np.cos(np.pi * fraction)))
    _fold_input_scaling(model, x_mean, x_std)
    return model, history, time.process_time() - start


def _clamp_to_genome_bounds(model: PTRNN, mean: torch.Tensor, std: torch.Tensor) -> None:
    """Project onto the genome box, measured on the weights *after* folding the input scaling."""
    bound = cg.GRU_BOUND
    w = cast(torch.Tensor, model.gru1.weight_ih_l0)  # acts on (x − mean) / std; folded: w / std, b − (w / std) mean
    w.copy_(torch.maximum(torch.minimum(w, bound * std[None, :]), -bound * std[None, :]))
    shift = (w / std[None, :]) @ mean
    b = cast(torch.Tensor, model.gru1.bias_ih_l0)
    b.copy_(torch.maximum(torch.minimum(b, shift + bound), shift - bound))
    for name, p in model.named_parameters():
        if name not in ("gru1.weight_ih_l0", "gru1.bias_ih_l0"):
            p.clamp_(-bound, bound)


def _fold_input_scaling(model: PTRNN, mean: torch.Tensor, std: torch.Tensor) -> None:
    """A model trained on (x − mean) / std becomes one that takes x: W' = W / std, b' = b − W' mean."""
    with torch.no_grad():
        w = cast(torch.Tensor, model.gru1.weight_ih_l0)  # nn.Module attributes are typed Tensor | Module
        w.div_(std[None, :])
        cast(torch.Tensor, model.gru1.bias_ih_l0).sub_(w @ mean)


def source_torques(genomes43: list[np.ndarray], seconds: float) -> list[float]:
    """Γ_T (objectives[0]) of each fixed-speed gait's own rollout over `seconds` (the fixed-speed
    problem's defaults): the reference an initialised genome's walk at that gait's speed is held to."""
    from catgait_core import make_problem

    problem = make_problem("fixed-speed", seconds=seconds)
    return [float(problem.evaluate(np.asarray(g, dtype=np.float64)).objectives[0]) for g in genomes43]


def initialise(genome_a: np.ndarray, genome_b: np.ndarray, config: InitConfig = InitConfig()) -> InitResult:
    """A 2407-gene genome reproducing two fixed-speed gaits (43-vectors) at their speeds.

    `config.time_budget` covers everything: calibration and patterns first, the rest is for the fit.
    """
    started = time.process_time()
    horizon = config.warmup + config.seconds  # the controller runs the warm-up and the trial
    pairs = sorted(((fixed_speed_gait(g, horizon), g) for g in (genome_a, genome_b)), key=lambda pg: pg[0].speed)
    (slow, slow43), (fast, fast43) = pairs
    if not fast.speed > slow.speed:
        raise ValueError(f"the two gaits need different speeds, got {slow.speed} and {fast.speed} m/s")
    genes, calibrations = cpg_genes(slow, fast, config)
    model = PeriodModel(speeds=(slow.speed, fast.speed), periods=(slow.period, fast.period))
    n_steps = slow.joints.shape[0]
    params = cg.decode_batch(np.concatenate([genes, np.zeros(cg.N_GENES - cg.N_CPG)])[None])[0]
    # every fitted gait: the anchors, then any interpolated between them (43-vectors blended linearly)
    sources = [slow43, fast43] + [(1.0 - f) * slow43 + f * fast43 for f in config.between]
    gaits = [slow, fast] + [fixed_speed_gait(g, horizon) for g in sources[2:]]
    K = len(gaits)
    many = CPGParams(*(np.repeat(np.asarray(a), K, axis=0) for a in vars(params).values()))
    speeds = np.stack([np.full(n_steps, g.speed) for g in gaits])
    patterns = generate_pattern(many, speeds, model, design_named(config.duty_generator)).pattern
    if config.align_phase:  # settle: the square-wave start-up lasts three cycles
        gaits = [
            fixed_speed_gait(g43, horizon, pattern_lag(patterns[k], gait, min(horizon / 2, 4 * gait.period)))
            for k, (gait, g43) in enumerate(zip(gaits, sources, strict=True))
        ]
    slow, fast = gaits[0], gaits[1]
    targets = np.stack([g.joints for g in gaits])
    if config.ramp is not None:
        if config.stance_weight != 1.0:
            raise ValueError("a ramp fit has no planned stance to weight; use stance_weight 1")
        ramp_v = ramp_speeds(config.ramp[0], config.ramp[1], config.seconds, config.warmup)
        ramp_trace = generate_pattern(params, ramp_v[None], model, design_named(config.duty_generator))
        settle = int(np.ceil(3.0 * float(model.period(config.ramp[0])) / DT))  # the square-wave start-up
        ramp_q = ramp_targets(slow43, fast43, ramp_trace.pattern[0], ramp_trace.meta["sigma"][0], settle)
        patterns = np.concatenate([patterns, ramp_trace.pattern])
        targets = np.concatenate([targets, ramp_q[None]])
    weight = None
    if config.stance_weight != 1.0:
        stance = np.stack([cast(np.ndarray, g.stance) for g in gaits])  # (K, n, 4)
        weight = np.where(np.repeat(stance, 3, axis=2), config.stance_weight, 1.0)
    remaining = max(1.0, config.time_budget - (time.process_time() - started))
    with torch_threads(1):
        net, history, seconds = fit_ptrnn(patterns, targets, replace(config, time_budget=remaining), weight)
    weights = np.clip(net.double().get_flat(), -cg.GRU_BOUND, cg.GRU_BOUND)
    genome = np.concatenate([genes, weights])
    refinement = None
    if config.refine_generations > 0:
        mid = float(fixed_genome.decode(0.5 * (slow43 + fast43)).speed)
        pm = {"speeds": list(model.speeds), "periods": list(model.periods)}
        checks: list[float | tuple[float, float]] = [slow.speed, mid, fast.speed]
        if config.ramp is not None:
            checks = [slow.speed, (config.ramp[0], config.ramp[1])]
        torque_targets: tuple[float | None, ...] = ()
        if config.refine_torque_weight > 0:
            slow_t, fast_t = source_torques([slow43, fast43], config.seconds)
            torque_targets = (slow_t, None) if config.ramp is not None else (slow_t, None, fast_t)
        refinement = refine_offsets(
            genome, pm, checks,
            RefineConfig(iterations=config.refine_generations, candidates=config.refine_candidates,
                         seconds=config.seconds, seed=config.refine_seed, drift_weight=config.refine_drift_weight,
                         torque_targets=torque_targets, torque_weight=config.refine_torque_weight,
                         torque_tolerance=config.refine_torque_tolerance),
            duty_generator=config.duty_generator,
        )
        genome = refinement.genome
        weights = genome[cg.N_CPG:]
    patterns, targets = patterns[:2], targets[:2]  # what is reported: the two anchors
    reproduced = batched_forward(np.repeat(weights[None], 2, axis=0), patterns).double().numpy()
    trial = int(round(config.warmup / DT))
    return InitResult(
        genome=genome,
        period_model=model,
        gaits=(slow, fast),
        calibrations=calibrations,
        loss=trajectory_loss(reproduced[:, trial:], targets[:, trial:]),
        history=history,
        patterns=patterns,
        reproduced=reproduced,
        fit_seconds=seconds,
        warmup_steps=trial,
        refinement=refinement,
    )


__all__ = ["DT", "FixedSpeedGait", "InitConfig", "InitResult", "fixed_speed_gait", "initialise", "source_torques",
           "trajectory_loss"]
