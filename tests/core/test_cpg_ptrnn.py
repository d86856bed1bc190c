"""PT-RNN (thesis Fig. 9): parameter count and the batched evaluator against torch.nn.GRU."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from catgait_core.cpg import ptrnn
from catgait_core.cpg.ptrnn import N_PARAMETERS, PTRNN, WeightInit, batched_forward


def test_exactly_2365_parameters_with_two_bias_gru() -> None:
    model = PTRNN()
    assert ptrnn.count_parameters(model) == N_PARAMETERS == 2365
    # 8 -> GRU(12): 3*12*(8+12) + 2*3*12 = 792; GRU(12): 936; 12*25+25 = 325; 25*12+12 = 312
    sizes = {name: p.numel() for name, p in model.named_parameters()}
    assert sum(v for k, v in sizes.items() if k.startswith("gru1")) == 792
    assert sum(v for k, v in sizes.items() if k.startswith("gru2")) == 936
    assert [(k, tuple(v.shape)) for k, v in model.state_dict().items()] == list(ptrnn.PARAMETER_SHAPES)


def test_flat_weights_round_trip() -> None:
    flat = WeightInit(seed=5).sample()
    assert flat.shape == (N_PARAMETERS,) and flat.dtype == np.float64
    model = PTRNN().double()
    model.set_flat(flat)
    np.testing.assert_array_equal(model.get_flat(), flat)
    assert np.abs(flat).max() <= 1 / np.sqrt(12) + 1e-12  # PyTorch's default init range
    np.testing.assert_array_equal(WeightInit(seed=5).sample(), flat)  # reproducible


@pytest.fixture(scope="module")
def weights_and_patterns():
    rng = np.random.default_rng(0)
    base = WeightInit(seed=1).sample()
    weights = base + 0.4 * rng.standard_normal((5, N_PARAMETERS))
    patterns = rng.uniform(0.0, 0.6, (5, 600, 8))
    return weights, patterns


@pytest.mark.parametrize(("dtype", "tol"), [(torch.float64, 1e-12), (torch.float32, 1e-5)])
def test_batched_forward_equals_torch_gru(weights_and_patterns, dtype, tol) -> None:
    """Against nn.GRU + nn.Linear in the same dtype, relative to max(1, |θ|). float64 agrees to 1e-12;
    float32 to rounding, which these deliberately large random weights amplify to ~1e-6 over long
    steps (with PyTorch-initialised weights the float32 gap is < 1e-7)."""
    weights, patterns = weights_and_patterns
    out = batched_forward(weights, patterns, dtype=dtype)
    assert out.shape == (5, 600, 12) and out.dtype == dtype
    for g in range(weights.shape[0]):
        model = PTRNN().to(dtype)
        model.set_flat(weights[g])
        with torch.no_grad():
            reference = model(torch.as_tensor(patterns[g : g + 1], dtype=dtype))[0]
        scale = torch.clamp(torch.abs(reference), min=1.0)
        assert torch.max(torch.abs(out[g] - reference) / scale).item() < tol


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_result_does_not_depend_on_batch_mates(weights_and_patterns, dtype) -> None:
    weights, patterns = weights_and_patterns
    full = batched_forward(weights, patterns, dtype=dtype)
    for g in range(weights.shape[0]):
        assert torch.equal(batched_forward(weights[g : g + 1], patterns[g : g + 1], dtype=dtype)[0], full[g])
    assert torch.equal(batched_forward(weights[1:4], patterns[1:4], dtype=dtype), full[1:4])


def test_shared_pattern_and_thread_setting_restored(weights_and_patterns) -> None:
    weights, patterns = weights_and_patterns
    before = torch.get_num_threads()
    shared = batched_forward(weights[:2], patterns[0])
    assert torch.get_num_threads() == before
    assert torch.equal(shared[0], batched_forward(weights[:1], patterns[:1])[0])


def test_bad_shapes_are_rejected(weights_and_patterns) -> None:
    weights, patterns = weights_and_patterns
    with pytest.raises(ValueError, match="2365"):
        batched_forward(weights[:, :100], patterns)
    with pytest.raises(ValueError, match="does not match"):
        batched_forward(weights[:2], patterns[:3])
