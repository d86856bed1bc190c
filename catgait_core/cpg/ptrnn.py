"""Pattern Transforming RNN (thesis §3.2.2, Fig. 9, eqs. 7–10): pattern x(t) (8) -> joint targets θ(t) (12).

    8 -> GRU(12) -> GRU(12) -> Linear(12 -> 25) -> tanh -> Linear(25 -> 12)

PyTorch's GRU with its two bias vectors is eqs. 7–10, which gives the thesis's 2365 parameters:
792 + 936 (GRUs) + 325 + 312 (linear layers). The thesis does not say whether the two linear layers
have an activation between them; without one they would collapse to a single 12 x 12 map, so we put a
tanh on the 25 hidden units (docs/cpg.md). Outputs are joint angles in rad, leg-major (FL, FR, HL, HR)
and hip, knee, ankle within a leg.

`PTRNN` is the reference module (used for gradient fitting); `batched_forward` evaluates many genomes,
each with its own weights, over a whole sequence: the GRU recurrences are written out with one
batched product and sum per step over genomes, the input projections done for many steps at once,
and no BLAS call anywhere, so a genome's joint targets are the same bits on every x86-64 CPU.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

N_INPUT = 8
N_HIDDEN = 12
N_DENSE = 25
N_OUTPUT = 12

# (name, shape) in the order of `PTRNN.state_dict()`, which is the genome's GRU layout.
PARAMETER_SHAPES: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("gru1.weight_ih_l0", (3 * N_HIDDEN, N_INPUT)),
    ("gru1.weight_hh_l0", (3 * N_HIDDEN, N_HIDDEN)),
    ("gru1.bias_ih_l0", (3 * N_HIDDEN,)),
    ("gru1.bias_hh_l0", (3 * N_HIDDEN,)),
    ("gru2.weight_ih_l0", (3 * N_HIDDEN, N_HIDDEN)),
    ("gru2.weight_hh_l0", (3 * N_HIDDEN, N_HIDDEN)),
    ("gru2.bias_ih_l0", (3 * N_HIDDEN,)),
    ("gru2.bias_hh_l0", (3 * N_HIDDEN,)),
    ("dense.weight", (N_DENSE, N_HIDDEN)),
    ("dense.bias", (N_DENSE,)),
    ("out.weight", (N_OUTPUT, N_DENSE)),
    ("out.bias", (N_OUTPUT,)),
)
N_PARAMETERS = sum(int(np.prod(shape)) for _, shape in PARAMETER_SHAPES)  # 2365


class PTRNN(nn.Module):
    """Reference PT-RNN; `forward` takes (B, L, 8) patterns and returns (B, L, 12) joint angles."""

    def __init__(self) -> None:
        super().__init__()
        self.gru1 = nn.GRU(N_INPUT, N_HIDDEN, batch_first=True)
        self.gru2 = nn.GRU(N_HIDDEN, N_HIDDEN, batch_first=True)
        self.dense = nn.Linear(N_HIDDEN, N_DENSE)
        self.out = nn.Linear(N_DENSE, N_OUTPUT)

    def forward(self, pattern: torch.Tensor) -> torch.Tensor:
        h1, _ = self.gru1(pattern)
        h2, _ = self.gru2(h1)
        angles: torch.Tensor = self.out(torch.tanh(self.dense(h2)))
        return angles

    def get_flat(self) -> np.ndarray:
        """All weights as one float64 vector in `PARAMETER_SHAPES` order."""
        state = self.state_dict()
        return np.concatenate([state[name].detach().double().reshape(-1).numpy() for name, _ in PARAMETER_SHAPES])

    def set_flat(self, flat: np.ndarray) -> None:
        """Load weights from a vector in `PARAMETER_SHAPES` order (inverse of `get_flat`)."""
        tensors = unflatten(torch.as_tensor(np.asarray(flat, dtype=np.float64)[None]))
        dtype = self.dense.weight.dtype
        self.load_state_dict({name: t[0].to(dtype) for name, t in tensors.items()})


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def unflatten(flat: torch.Tensor) -> dict[str, torch.Tensor]:
    """(G, 2365) weight vectors -> named (G, *shape) views."""
    if flat.ndim != 2 or flat.shape[1] != N_PARAMETERS:
        raise ValueError(f"expected (G, {N_PARAMETERS}) weights, got {tuple(flat.shape)}")
    out: dict[str, torch.Tensor] = {}
    offset = 0
    for name, shape in PARAMETER_SHAPES:
        size = int(np.prod(shape))
        out[name] = flat[:, offset : offset + size].reshape(flat.shape[0], *shape)
        offset += size
    return out


# Padded sizes for the batched evaluator. Elementwise kernels take a SIMD path on whole multiples of
# two vectors and a scalar path on the remainder, which round differently; padding the hidden units to
# 16, the dense units to 32 and the genome count to a multiple of 4 puts every genome's numbers through
# the same path whatever the batch, so a genome's result does not depend on its batch-mates.
H_PAD = 16
DENSE_PAD = 32
GENOME_MULTIPLE = 4
TIME_CHUNK = 1024  # steps whose input projections are computed together (bounds memory)


def _pad_gates(w: torch.Tensor, cols: int | None = None) -> torch.Tensor:
    """(G, 3H, C) gate-stacked rows -> (G, 3 H_PAD, cols) with gate g's rows at g * H_PAD."""
    G, _, C = w.shape
    out = w.new_zeros(G, 3 * H_PAD, C if cols is None else cols)
    for gate in range(3):
        out[:, gate * H_PAD : gate * H_PAD + N_HIDDEN, :C] = w[:, gate * N_HIDDEN : (gate + 1) * N_HIDDEN]
    return out


def ordered_affine(bias: torch.Tensor, x: torch.Tensor, w_t: torch.Tensor, n_used: int) -> torch.Tensor:
    """bias + x @ w_t for batched (G, L, K) x and (G, K, N) w_t, summed over k = 0 … n_used − 1 in
    that order by elementwise torch kernels (the columns from n_used on must be 0).

    Not `baddbmm`: a matmul goes to MKL, whose kernels (and so the last bits) depend on the CPU's
    vendor and generation even in its conditional-reproducibility modes, and an open-loop gait turns
    one ulp into a fall. Elementwise multiplies and adds are correctly rounded on every CPU, and
    ATen's own vector code is the same wherever its capability is pinned. For the same reason tanh
    is computed as 2 σ(2a) − 1: torch.tanh is MKL's vector math on x86, torch.sigmoid is ATen's own.
    """
    acc = bias.expand(x.shape[0], x.shape[1], w_t.shape[2]).clone()
    for k in range(n_used):
        acc.addcmul_(x[:, :, k, None], w_t[:, None, k, :])
    return acc


def _gru_sequence(
    inputs: torch.Tensor,
    w_ih: torch.Tensor,
    w_hh: torch.Tensor,
    b_ih: torch.Tensor,
    b_hh: torch.Tensor,
    n_used: int,
) -> torch.Tensor:
    """One GRU layer over a whole sequence for G genomes: inputs (G, L, I) -> states (G, L, H_PAD).

    Same equations and gate order as torch.nn.GRU (r, z, n; n = tanh(W_in x + b_in + r (W_hn h + b_hn)),
    h' = n + z (h − n)); padded units stay exactly 0. Per step: a product and a sum over the hidden
    units give [W_hr h + W_ir x + b_r, W_hz h + W_iz x + b_z, W_hn h + b_hn] for all genomes, then
    three fused elementwise ops; the input projections (over the first `n_used` inputs) are computed
    for a chunk of steps at once. No BLAS call: see `ordered_affine`.
    """
    G, L, _ = inputs.shape
    w_ih_p = _pad_gates(w_ih)  # (G, 48, I)
    w_hh_p = _pad_gates(w_hh, H_PAD).transpose(1, 2).contiguous()  # (G, H_PAD, 48)
    b_ih_p = _pad_gates(b_ih[..., None])[..., 0]
    b_hh_p = _pad_gates(b_hh[..., None])[..., 0]
    rz = slice(0, 2 * H_PAD)
    new = slice(2 * H_PAD, 3 * H_PAD)
    # additive term of the per-step matmul: input part for r, z (with both biases), b_hn for n
    base_bias = b_ih_p.clone()
    base_bias[:, rz] += b_hh_p[:, rz]
    base_bias[:, new] = b_hh_p[:, new]
    w_in_rz = w_ih_p.clone()
    w_in_rz[:, new] = 0.0
    h = inputs.new_zeros(G, H_PAD)
    out = inputs.new_empty(L, G, H_PAD)
    gates = inputs.new_empty(G, 3 * H_PAD)
    r_z = inputs.new_empty(G, 2 * H_PAD)
    n = inputs.new_empty(G, H_PAD)
    # the n gate's pre-activation a is carried doubled (×2 is exact) for tanh a = 2 σ(2a) − 1
    w_hh_p[:, :, new] *= 2.0
    base_bias[:, new] *= 2.0
    w_ih_p[:, new] *= 2.0
    b_ih_p[:, new] *= 2.0
    minus_one = inputs.new_full((G, H_PAD), -1.0)
    two = inputs.new_full((G, H_PAD), 2.0)
    w_hh_rows = w_hh_p[:, :N_HIDDEN]  # padded units are 0 and contribute nothing
    w_rz_t = w_in_rz.transpose(1, 2)
    w_new_t = w_ih_p[:, new].transpose(1, 2)
    product = inputs.new_empty(G, N_HIDDEN, 3 * H_PAD)
    for start in range(0, L, TIME_CHUNK):
        chunk = inputs[:, start : start + TIME_CHUNK]
        add = ordered_affine(base_bias[:, None, :], chunk, w_rz_t, n_used)
        add = add.transpose(0, 1).contiguous()  # (C, G, 48), time-major
        gi_new = ordered_affine(b_ih_p[:, None, new], chunk, w_new_t, n_used)
        gi_new = gi_new.transpose(0, 1).contiguous()  # (C, G, H_PAD)
        for t in range(add.shape[0]):
            torch.mul(h[:, :N_HIDDEN, None], w_hh_rows, out=product)
            torch.sum(product, dim=1, out=gates).add_(add[t])  # (G, 48)
            torch.sigmoid(gates[:, rz], out=r_z)
            torch.addcmul(gi_new[t], r_z[:, :H_PAD], gates[:, new], out=n).sigmoid_()  # σ(2a)
            torch.addcmul(minus_one, n, two, out=n)  # tanh a = 2 σ(2a) − 1
            h = torch.lerp(n, h, r_z[:, H_PAD:], out=out[start + t])
    return out.transpose(0, 1)


def _pad_columns(w: torch.Tensor, cols: int) -> torch.Tensor:
    out = w.new_zeros(*w.shape[:-1], cols)
    out[..., : w.shape[-1]] = w
    return out


def batched_forward(
    weights: np.ndarray | torch.Tensor,
    pattern: np.ndarray | torch.Tensor,
    dtype: torch.dtype = torch.float32,
    num_threads: int | None = 1,
) -> torch.Tensor:
    """Joint targets for G genomes with their own weights: weights (G, 2365), pattern (G, L, 8) or
    (L, 8) shared -> (G, L, 12), computed in `dtype`.

    A genome's result is bit-identical whatever other genomes share the batch, on a given machine
    and with `num_threads` = 1 (the default; None keeps torch's current setting).
    """
    threads = torch_threads(num_threads) if num_threads else contextlib.nullcontext()
    with torch.no_grad(), threads:
        w = torch.as_tensor(weights).to(dtype)
        x = torch.as_tensor(pattern).to(dtype)
        if w.ndim != 2 or w.shape[1] != N_PARAMETERS:
            raise ValueError(f"expected (G, {N_PARAMETERS}) weights, got {tuple(w.shape)}")
        if x.ndim == 2:
            x = x.expand(w.shape[0], *x.shape)
        if x.ndim != 3 or x.shape[0] != w.shape[0] or x.shape[2] != N_INPUT:
            raise ValueError(f"pattern {tuple(x.shape)} does not match weights {tuple(w.shape)}")
        G = w.shape[0]
        padded = -(-G // GENOME_MULTIPLE) * GENOME_MULTIPLE
        if padded != G:
            w = torch.cat([w, w.new_zeros(padded - G, N_PARAMETERS)])
            x = torch.cat([x, x.new_zeros(padded - G, *x.shape[1:])])
        p = unflatten(w)
        h1 = _gru_sequence(
            x, p["gru1.weight_ih_l0"], p["gru1.weight_hh_l0"], p["gru1.bias_ih_l0"], p["gru1.bias_hh_l0"], N_INPUT
        )
        h2 = _gru_sequence(
            h1,
            _pad_columns(p["gru2.weight_ih_l0"], H_PAD),
            p["gru2.weight_hh_l0"],
            p["gru2.bias_ih_l0"],
            p["gru2.bias_hh_l0"],
            N_HIDDEN,
        )
        dense_w = w.new_zeros(padded, DENSE_PAD, H_PAD)
        dense_w[:, :N_DENSE, :N_HIDDEN] = p["dense.weight"]
        dense_b = w.new_zeros(padded, 1, DENSE_PAD)
        dense_b[:, 0, :N_DENSE] = p["dense.bias"]
        hidden = ordered_affine(2.0 * dense_b, h2, 2.0 * dense_w.transpose(1, 2), N_HIDDEN)
        hidden.sigmoid_().mul_(2.0).sub_(1.0)  # tanh, without MKL (see `ordered_affine`)
        out_w = _pad_columns(p["out.weight"], DENSE_PAD)
        return ordered_affine(p["out.bias"][:, None, :], hidden, out_w.transpose(1, 2), N_DENSE)[:G]


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run a block with `n` intra-op torch threads and restore the previous setting afterwards.

    Workers run one rollout per core, so the GRU must not spread over cores; this does it without
    touching global state at import time.
    """
    previous = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


@dataclass(frozen=True)
class WeightInit:
    """PyTorch's default GRU/Linear initialisation, reproducible from a seed (for fresh genomes)."""

    seed: int = 0

    def sample(self) -> np.ndarray:
        generator_state = torch.random.get_rng_state()
        try:
            torch.manual_seed(self.seed)
            return PTRNN().double().get_flat()
        finally:
            torch.random.set_rng_state(generator_state)
