"""One gait cycle's reach violation for many genomes at once, bit for bit what the per-genome
`trajectory.reach_violation(p, p.cycle_period + 2e-3, 1e-3)` says of each of them.

The stride repair asks this ~6 times per offspring (a bisection over a motion factor), and per genome
the cost was mostly Python and numpy call overhead on arrays of a few hundred samples. Here the rows
of a population are stacked into (rows, samples) blocks, padded to the longest cycle of the block and
masked, so each numpy call covers many genomes.

Why it is the same number: every per-sample step is the same elementwise numpy operation on the same
operands in the same order (elementwise ufuncs are exact per element, whatever the array's shape);
the per-genome scalars that involve a transcendental (cos/sin of the body pitch, the forward
kinematics of the touchdown pose) are computed by the same scalar calls as the per-genome path, not
as arrays, so no libm-versus-SIMD difference can enter; reductions are maxima (exact) and the legs are
combined with Python's `max` semantics (a NaN leg is skipped). Rows whose cycle is not a finite,
moderate number of samples go through the per-genome function itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from catgait_core import genome, kinematics
from catgait_core.rover import LEG_NAMES, ROVER, RoverModel
from catgait_core.trajectory import aep_level_pose, reach_violation

DT = 1e-3
CYCLE_EXTRA_S = 2e-3  # one cycle plus two samples, as the repair has always sampled it
BLOCK_SAMPLES = 1 << 12  # rows x padded samples per block: its temporaries (32 kB each) stay in cache
MAX_SAMPLES = 1 << 17  # longer cycles (far outside the genome's bounds) take the per-genome path
COARSE = 8  # within_margin looks at every COARSE-th sample first

_I = {name: i for i, name in enumerate(genome.VAR_NAMES)}
_THETA = np.arange(12).reshape(3, 4).T  # [leg, joint] -> gene index, as genome.decode lays it out


@dataclass(frozen=True)
class Poses:
    """The factor-independent part of each row: cos/sin of the body pitch and the touchdown pose of
    every leg in the level hip frame. The stride repair scales only stride and stance motion, so the
    rows it tries for one offspring share that offspring's poses."""

    c: np.ndarray  # (rows,)
    s: np.ndarray
    x_aep: np.ndarray  # (rows, 4)
    z_aep: np.ndarray
    psi_aep: np.ndarray

    def take(self, idx: np.ndarray) -> Poses:
        return Poses(self.c[idx], self.s[idx], self.x_aep[idx], self.z_aep[idx], self.psi_aep[idx])


def poses(X: np.ndarray, model: RoverModel = ROVER) -> Poses:
    """Per row, the scalars `trajectory.leg_plans` computes from the touchdown angles and the pitch,
    by the very same scalar calls."""
    X = np.asarray(X, dtype=np.float64).reshape(-1, genome.N_VAR)
    n = len(X)
    c, s = np.empty(n), np.empty(n)
    xa, za, pa = np.empty((n, 4)), np.empty((n, 4)), np.empty((n, 4))
    for i, row in enumerate(X):
        pitch = float(row[_I["body_pitch"]])
        ci, si = np.cos(pitch), np.sin(pitch)
        c[i], s[i] = ci, si
        theta = row[_THETA]
        for k in range(4):
            xa[i, k], za[i, k], pa[i, k] = aep_level_pose(k, theta[k], pitch, ci, si, model)
    return Poses(c, s, xa, za, pa)


def _cubic_ctrl(p0: np.ndarray, v0: np.ndarray | float, p1: np.ndarray, v1: np.ndarray | float,
                duration: np.ndarray) -> list[np.ndarray]:
    """`trajectory._cubic_ctrl` per row (columns of shape (rows, 1)), the same arithmetic."""
    return [p0, p0 + v0 * duration / 3.0, p1 - v1 * duration / 3.0, p1]


def _bases(s: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The cubic and the quartic Bernstein terms `comb(m, k) * s**k * (1 - s)**(m - k)` exactly as
    `bezier_value` forms them (left to right, the same numpy powers). Numpy takes `x**0` as ones and
    `x**1` as a copy, so the factors `1 * s**0` and `(1 - s)**0` are exact ones and are left out; the
    powers both orders use (`(1 - s)**2`, `(1 - s)**3`, `s**2`, `s**3`: numpy's SIMD `pow`, most of
    the cost) are computed once for both, the same operations on the same operands."""
    one_s = 1.0 - s
    o2, o3, s2, s3 = one_s**2, one_s**3, s**2, s**3
    return [o3, 3 * s * o2, 3 * s2 * one_s, s3], [one_s**4, 4 * s * o3, 6 * s2 * o2, 4 * s3 * one_s, s**4]


def _mod1(a: np.ndarray) -> np.ndarray:
    """`np.mod(a, 1.0)` for finite a, cheaper: numpy's float remainder is fmod plus 1 when negative and
    +0.0 for a zero; fmod(a, 1) = a - trunc(a) exactly (the difference is representable)."""
    r = a - np.trunc(a)
    out: np.ndarray = np.where(r < 0.0, r + 1.0, r + 0.0)  # + 0.0: -0.0 -> +0.0 as copysign(0, 1)
    return out


def _curve(basis: list[np.ndarray], ctrl: list[np.ndarray]) -> np.ndarray:
    """`bezier_value`'s sum: 0 + term_0 * ctrl_0 + term_1 * ctrl_1 + ..., in that order (the first
    addition written `term_0 * ctrl_0 + 0.0`: IEEE addition commutes, and it turns -0.0 into +0.0 as
    the zeros did)."""
    value: np.ndarray = basis[0] * ctrl[0] + 0.0
    for term, point in zip(basis[1:], ctrl[1:], strict=True):
        value = value + term * point
    return value


def _either(mask: np.ndarray, a: list[np.ndarray], b: list[np.ndarray]) -> list[np.ndarray]:
    """Control points per sample: the stance curve's where `mask`, the swing curve's elsewhere."""
    return [np.where(mask, p, q) for p, q in zip(a, b, strict=True)]


def _col(a: np.ndarray) -> np.ndarray:
    """(rows,) -> a contiguous (rows, 1) column, broadcast against the samples."""
    return np.ascontiguousarray(a, dtype=np.float64)[:, None]


def _columns(width: int, which: str) -> np.ndarray:
    """Sample numbers below `width`: all, every COARSE-th (0, COARSE, ...) or the rest."""
    cols: np.ndarray = np.arange(width)
    if which == "coarse":
        cols = cols[::COARSE]
    elif which == "rest":
        cols = cols[cols % COARSE != 0]
    return cols


def _count(n: np.ndarray, which: str) -> np.ndarray:
    """How many of a row's n samples `_columns` picks."""
    coarse = -(-n // COARSE)
    return coarse if which == "coarse" else n - coarse if which == "rest" else n


def _block(X: np.ndarray, P: Poses, n: np.ndarray, which: str, model: RoverModel,
           cut: float = np.inf) -> np.ndarray:
    """Reach violation of rows X (all with at least one sample) over their samples `which`, padded to
    the longest row and masked (-inf for a row with none of them).

    A row whose legs so far already exceed `cut` is not computed further (its value is then only known
    to exceed `cut`: for callers that compare with it, as `within_margin` does)."""
    cols = _columns(int(n.max()), which)
    worst = np.full(len(X), -np.inf)
    if len(cols) == 0:
        return worst
    t = (cols * DT)[None, :]  # the same values as np.arange(n) * dt
    valid_all, P_all, X_all, live = cols[None, :] < n[:, None], P, X, np.arange(len(X))
    for k, leg in enumerate(LEG_NAMES):
        if k == 0 or (worst[live] > cut).any():  # the rows still open, and their columns
            live = live[~(worst[live] > cut)]
            if len(live) == 0:
                break
            X, P, valid = X_all[live], P_all.take(live), valid_all[live]
            stride, pitch, V = _col(X[:, _I["stride_length"]]), _col(X[:, _I["body_pitch"]]), _col(X[:, _I["speed"]])
            t_c = stride / V
            c, s = _col(P.c), _col(P.s)
        duty = _col(X[:, _I[f"duty_{leg}"]])
        phase = _col(X[:, _I[f"phase_{leg}"]]) if k else 0.0
        x_a, z_a, psi_a = _col(P.x_aep[:, k]), _col(P.z_aep[:, k]), _col(P.psi_aep[:, k])
        # trajectory.leg_plans
        x_p = x_a - V * duty * t_c
        z_p = z_a - _col(X[:, _I[f"z_net_{leg}"]])
        psi_p = psi_a + _col(X[:, _I[f"psi_net_{leg}"]])
        ts = duty * t_c
        tw = (1.0 - duty) * t_c
        # trajectory.leg_cartesian (rates=False)
        cyc = _mod1(t / t_c - phase) * t_c
        in_stance = cyc < ts
        # each sample's own phase parameter: s_st = clip(cyc / ts) in stance, s_sw = clip((cyc - ts) / tw)
        # in swing (one clip of the picked value is elementwise the pick of the two clips)
        s_par = np.clip(np.where(in_stance, cyc / ts, (cyc - ts) / tw), 0.0, 1.0)
        zmid = 0.5 * (z_p + z_a) + 8.0 * _col(X[:, _I[f"clearance_{leg}"]]) / 3.0
        pd_a, pd_p = _col(X[:, _I[f"psidot_aep_{leg}"]]), _col(X[:, _I[f"psidot_pep_{leg}"]])
        # x and psi are cubic in stance and in swing: one cubic per sample, at that sample's own
        # parameter and with its own phase's control points, is elementwise the very value
        # `np.where(stance, curve_st, curve_sw)` picks, at half the cost. The swing z is quartic in
        # s_sw: its basis at s_par is the basis at s_sw on every swing sample, the only ones whose z
        # comes from it
        cubic, quartic = _bases(s_par)
        x = _curve(cubic, _either(in_stance, _cubic_ctrl(x_a, -V, x_p, -V, ts), _cubic_ctrl(x_p, -V, x_a, -V, tw)))
        psi = _curve(cubic, _either(in_stance, _cubic_ctrl(psi_a, pd_a, psi_p, pd_p, ts),
                                    _cubic_ctrl(psi_p, pd_p, psi_a, pd_a, tw)))
        z = np.where(in_stance, _curve(cubic, _cubic_ctrl(z_a, 0.0, z_p, 0.0, ts)),
                     _curve(quartic, [z_p, z_p, zmid, z_a, z_a]))
        # trajectory.reach_violation: level -> body frame, then the knee cosine
        xb, zb = c * x + s * z, -s * x + c * z
        viol = kinematics.reach_violation(k, xb, zb, psi - pitch, model=model)
        leg_max = np.max(np.where(valid, viol, -np.inf), axis=1)
        so_far = worst[live]
        worst[live] = np.where(leg_max > so_far, leg_max, so_far)  # Python's max(worst, leg_max): NaN skipped
    return worst


def _samples(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Samples per row as the per-genome path counts them (round half to even, as Python's round),
    and which rows the batched blocks take (a finite, moderate count)."""
    stride, V = X[:, _I["stride_length"]], X[:, _I["speed"]]
    with np.errstate(all="ignore"):
        q = (stride / V + CYCLE_EXTRA_S) / DT
        sane = np.isfinite(q) & (q >= 0.0) & (q < MAX_SAMPLES)
    return np.where(sane, np.rint(np.where(sane, q, 0.0)), 0).astype(np.int64), sane


def _per_genome(x: np.ndarray, model: RoverModel) -> float:
    p = genome.decode(x)
    return reach_violation(p, p.cycle_period + CYCLE_EXTRA_S, DT, model)


def _blocks(rows: np.ndarray, n: np.ndarray, which: str) -> list[np.ndarray]:
    """`rows` sorted by length (little padding), cut into blocks of about BLOCK_SAMPLES samples."""
    rows = rows[np.argsort(n[rows], kind="stable")]
    width = np.maximum(_count(n[rows], which), 1)
    out, start = [], 0
    while start < len(rows):
        stop = start + 1
        while stop < len(rows) and (stop - start + 1) * width[stop] <= BLOCK_SAMPLES:
            stop += 1
        out.append(rows[start:stop])
        start = stop
    return out


def _run(X: np.ndarray, P: Poses, n: np.ndarray, rows: np.ndarray, which: str, model: RoverModel,
         cut: float = np.inf) -> np.ndarray:
    """`_block` over `rows` in blocks; the values in the order of `rows`."""
    out = np.empty(len(X))
    with np.errstate(all="ignore"):
        for idx in _blocks(rows, n, which):
            out[idx] = _block(X[idx], P.take(idx), n[idx], which, model, cut)
    picked: np.ndarray = out[rows]
    return picked


def cycle_reach(X: np.ndarray, P: Poses | None = None, model: RoverModel = ROVER) -> np.ndarray:
    """For every row x of X: `reach_violation(decode(x), decode(x).cycle_period + 2e-3, 1e-3)`.

    `P` are the rows' poses (`poses(X)`), passed in when the caller asks about many rows sharing them.
    """
    X = np.asarray(X, dtype=np.float64).reshape(-1, genome.N_VAR)
    out = np.empty(len(X))
    if len(X) == 0:
        return out
    P = poses(X, model) if P is None else P
    n, sane = _samples(X)
    for i in np.flatnonzero(~sane):  # the per-genome function decides (and raises as it would)
        out[i] = _per_genome(X[i], model)
    out[sane & (n == 0)] = -1.0  # as reach_violation says of an empty trial
    rows = np.flatnonzero(sane & (n > 0))
    out[rows] = _run(X, P, n, rows, "all", model)
    return out


def within_margin(X: np.ndarray, margin: float, P: Poses | None = None, model: RoverModel = ROVER) -> np.ndarray:
    """`cycle_reach(X, P) <= -margin` per row, with less work: a row one of whose samples already
    exceeds -margin is out, whatever its other samples, so every COARSE-th sample is looked at first
    and only the rows that pass it are checked at the other samples (the maximum of all is at most
    -margin exactly when the maxima of both parts are).

    Exact where every sample is finite (a leg with a NaN sample would be skipped by the maximum, so one
    sample could not decide): rows with finite genes of moderate size, positive stride and speed, duty
    factors strictly inside (0, 1) and a sane cycle; every other row goes through `cycle_reach` itself.
    """
    X = np.asarray(X, dtype=np.float64).reshape(-1, genome.N_VAR)
    if len(X) == 0:
        return np.zeros(0, dtype=bool)
    P = poses(X, model) if P is None else P
    n, sane = _samples(X)
    duty = X[:, [_I[f"duty_{leg}"] for leg in LEG_NAMES]]
    finite = np.isfinite(X).all(axis=1) & (np.abs(X) < 1e3).all(axis=1)
    ok_duty = ((duty > 0.0) & (duty < 1.0)).all(axis=1)
    forward = (X[:, _I["stride_length"]] > 0.0) & (X[:, _I["speed"]] > 0.0)  # a positive, finite cycle
    fast = sane & (n > 0) & finite & ok_duty & forward
    out = np.zeros(len(X), dtype=bool)
    slow = np.flatnonzero(~fast)
    if len(slow):
        out[slow] = cycle_reach(X[slow], P.take(slow), model) <= -margin
    rows = np.flatnonzero(fast)
    # a row is out as soon as one leg exceeds -margin: its other legs are not computed
    passed = rows[_run(X, P, n, rows, "coarse", model, -margin) <= -margin]
    out[passed] = _run(X, P, n, passed, "rest", model, -margin) <= -margin  # the coarse samples are already in
    return out
