"""The 2407-parameter CPG + GRU genome (thesis §3.2.3): layout, bounds and codec.

Layout, version 1 (one flat float64 vector, this order):

    slice        size  content                                                          bounds
    gait1.phase    12  A1 phase layer: a_ij (neuron i inhibited by j), i != j, row-major     [0, 4]
    gait1.duty      8  A1 duty pairs, per leg FL, FR, HL, HR: (a_stance<-swing,            [0, 5]
                       a_swing<-stance)
    gait2.phase    12  A2 (faster gait), as gait1.phase                                    [0, 4]
    gait2.duty      8  A2, as gait1.duty                                                   [0, 5]
    v_transition    1  v_T of eq. 15, m/s                                                  [0.1, 3]
    blend_rate      1  s of eq. 16, 1/(m/s)                                                [1, 100]
    ptrnn        2365  PT-RNN weights in `ptrnn.PARAMETER_SHAPES` order (= state_dict)     [-5, 5]

42 + 2365 = 2407. Inhibitions are non-negative because Matsuoka connections are inhibitory by
construction (eq. 2 subtracts A y); the upper bounds are about twice what any calibrated gait uses.
The GRU bound ±5 is ~17x PyTorch's initial ±1/√12 and far beyond the saturation of tanh/sigmoid
inputs (a weight of 5 on a unit input already saturates a gate), so it cuts nothing useful while
keeping mutation in a finite box. Store genomes at full float64 precision (rounding a genome to 4
significant figures moved the torque objective by up to 30 % in a prototype).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from catgait_core.cpg.pgcpg import DEFAULT_DUTY_GENERATOR, CPGParams, PeriodModel, design_named
from catgait_core.cpg.ptrnn import N_PARAMETERS as N_PTRNN
from catgait_core.problems.base import GenomeError

LAYOUT_VERSION = 1
KIND = "cpg-gru"
GRU_BOUND = 5.0  # |PT-RNN weight| bound

_SIZES: tuple[tuple[str, int, float, float], ...] = (
    ("gait1.phase", 12, 0.0, 4.0),
    ("gait1.duty", 8, 0.0, 5.0),
    ("gait2.phase", 12, 0.0, 4.0),
    ("gait2.duty", 8, 0.0, 5.0),
    ("v_transition", 1, 0.1, 3.0),
    ("blend_rate", 1, 1.0, 100.0),
    ("ptrnn", N_PTRNN, -GRU_BOUND, GRU_BOUND),
)


def _slices() -> dict[str, slice]:
    out: dict[str, slice] = {}
    offset = 0
    for name, size, _, _ in _SIZES:
        out[name] = slice(offset, offset + size)
        offset += size
    return out


SLICES: dict[str, slice] = _slices()
N_CPG = SLICES["ptrnn"].start  # 42
N_GENES = SLICES["ptrnn"].stop  # 2407
N_PARAMS = N_GENES  # the thesis's name for it ("2407 parameters")


def bounds() -> tuple[np.ndarray, np.ndarray]:
    """Box bounds (lower, upper) of all 2407 genes."""
    lower = np.empty(N_GENES)
    upper = np.empty(N_GENES)
    for name, _, lo, hi in _SIZES:
        lower[SLICES[name]] = lo
        upper[SLICES[name]] = hi
    return lower, upper


@dataclass(frozen=True)
class CpgGruGenome:
    """One decoded genome: the 42 PG-CPG genes by name and the PT-RNN weight vector."""

    gait1_phase: np.ndarray  # (12,)
    gait1_duty: np.ndarray  # (8,)
    gait2_phase: np.ndarray  # (12,)
    gait2_duty: np.ndarray  # (8,)
    v_transition: float
    blend_rate: float
    ptrnn: np.ndarray  # (2365,)

    def cpg_params(self) -> CPGParams:
        """As a batch of one for `pgcpg.generate_pattern`."""
        return decode_batch(encode(self)[None])[0]


def encode(genome: CpgGruGenome) -> np.ndarray:
    """Flat float64 vector of `genome` in layout version 1."""
    x = np.empty(N_GENES)
    x[SLICES["gait1.phase"]] = genome.gait1_phase
    x[SLICES["gait1.duty"]] = genome.gait1_duty
    x[SLICES["gait2.phase"]] = genome.gait2_phase
    x[SLICES["gait2.duty"]] = genome.gait2_duty
    x[SLICES["v_transition"]] = genome.v_transition
    x[SLICES["blend_rate"]] = genome.blend_rate
    x[SLICES["ptrnn"]] = genome.ptrnn
    return x


def check_shape(x: np.ndarray) -> np.ndarray:
    """x as float64 of shape (..., 2407), or GenomeError with a one-line reason."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != N_GENES:
        raise GenomeError(f"a cpg-gru genome has {N_GENES} genes, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise GenomeError("a cpg-gru genome must be finite (found NaN or inf)")
    return arr


def validate(x: np.ndarray) -> np.ndarray:
    """`check_shape` plus the box bounds; returns the float64 vector."""
    arr = check_shape(x)
    lower, upper = bounds()
    rows = arr.reshape(-1, N_GENES)
    outside = (rows < lower) | (rows > upper)
    if np.any(outside):
        row, index = (int(i) for i in np.argwhere(outside)[0])
        name = next(n for n, s in SLICES.items() if s.start <= index < s.stop)
        raise GenomeError(
            f"gene {index} ({name}) = {rows[row, index]:g} is outside [{lower[index]:g}, {upper[index]:g}]"
        )
    return arr


def decode(x: np.ndarray) -> CpgGruGenome:
    """Inverse of `encode` for one (2407,) vector."""
    arr = check_shape(x)
    if arr.ndim != 1:
        raise GenomeError(f"decode takes one genome, got shape {arr.shape}; use decode_batch")
    return CpgGruGenome(
        gait1_phase=arr[SLICES["gait1.phase"]].copy(),
        gait1_duty=arr[SLICES["gait1.duty"]].copy(),
        gait2_phase=arr[SLICES["gait2.phase"]].copy(),
        gait2_duty=arr[SLICES["gait2.duty"]].copy(),
        v_transition=float(arr[SLICES["v_transition"]][0]),
        blend_rate=float(arr[SLICES["blend_rate"]][0]),
        ptrnn=arr[SLICES["ptrnn"]].copy(),
    )


def decode_batch(X: np.ndarray) -> tuple[CPGParams, np.ndarray]:
    """(B, 2407) genomes -> (CPGParams for the batch, PT-RNN weights (B, 2365))."""
    arr = check_shape(X)
    if arr.ndim != 2:
        raise GenomeError(f"decode_batch takes (B, {N_GENES}), got shape {arr.shape}")
    params = CPGParams(
        phase1=arr[:, SLICES["gait1.phase"]].copy(),
        duty1=arr[:, SLICES["gait1.duty"]].copy(),
        phase2=arr[:, SLICES["gait2.phase"]].copy(),
        duty2=arr[:, SLICES["gait2.duty"]].copy(),
        v_transition=arr[:, SLICES["v_transition"]][:, 0].copy(),
        blend_rate=arr[:, SLICES["blend_rate"]][:, 0].copy(),
    )
    return params, arr[:, SLICES["ptrnn"]].copy()


def to_dict(
    x: np.ndarray, period_model: PeriodModel | None = None, duty_generator: str = DEFAULT_DUTY_GENERATOR
) -> dict[str, Any]:
    """JSON-able genome file content; floats keep full precision (json writes repr round-trips).

    The period model (speed -> cycle period, configuration rather than genes) can travel with the
    genome so a file is evaluable on its own; see `period_model_of`. So does the duty generator the
    CPG genes were calibrated for (written only when it is not the default, so files written before it
    existed are unchanged; see `duty_generator_of`).
    """
    arr = check_shape(x)
    if arr.ndim != 1:
        raise GenomeError(f"to_dict takes one genome, got shape {arr.shape}")
    out: dict[str, Any] = {"kind": KIND, "layout_version": LAYOUT_VERSION, "x": [float(v) for v in arr]}
    if period_model is not None:
        out["period_model"] = {
            "speeds": [float(v) for v in period_model.speeds],
            "periods": [float(v) for v in period_model.periods],
        }
    if duty_generator != DEFAULT_DUTY_GENERATOR:
        design_named(duty_generator)
        out["duty_generator"] = duty_generator
    return out


def duty_generator_of(data: Mapping[str, Any]) -> str:
    """The duty generator a genome file's CPG genes were calibrated for (default when absent)."""
    name = data.get("duty_generator", DEFAULT_DUTY_GENERATOR) if isinstance(data, Mapping) else DEFAULT_DUTY_GENERATOR
    try:
        design_named(name)
    except ValueError as exc:
        raise GenomeError(f"bad duty_generator in genome file: {exc}") from None
    return str(name)


def problem_config_of(data: Mapping[str, Any]) -> dict[str, Any]:
    """The cpg-gru problem options a genome file carries: its period model and duty generator."""
    model = period_model_of(data)
    config: dict[str, Any] = {"duty_generator": duty_generator_of(data)}
    if model is not None:
        config["period_model"] = {"speeds": list(model.speeds), "periods": list(model.periods)}
    return config


def period_model_of(data: Mapping[str, Any]) -> PeriodModel | None:
    """The period model stored in a genome file by `to_dict`, or None; GenomeError if malformed."""
    spec = data.get("period_model") if isinstance(data, Mapping) else None
    if spec is None:
        return None
    try:
        speeds, periods = spec["speeds"], spec["periods"]
        return PeriodModel(speeds=(float(speeds[0]), float(speeds[1])), periods=(float(periods[0]), float(periods[1])))
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise GenomeError(f"bad period_model in genome file: {exc}") from None


def from_dict(data: Mapping[str, Any]) -> np.ndarray:
    """Inverse of `to_dict`; GenomeError names what is wrong with a bad file.

    The file layout matches `catgait evaluate --genome` ({"x": [...]}), plus "kind" and
    "layout_version" so a 2407-vector is never read with the wrong layout.
    """
    if not isinstance(data, Mapping):
        raise GenomeError("a cpg-gru genome file must hold a JSON object")
    if data.get("kind") != KIND:
        raise GenomeError(f"not a {KIND} genome (kind = {data.get('kind')!r})")
    if data.get("layout_version") != LAYOUT_VERSION:
        raise GenomeError(
            f"unsupported cpg-gru layout_version {data.get('layout_version')!r} (this code reads {LAYOUT_VERSION})"
        )
    genes = data.get("x")
    if not isinstance(genes, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in genes):
        raise GenomeError('"x" must be a list of numbers')
    return check_shape(np.asarray(genes, dtype=np.float64))
