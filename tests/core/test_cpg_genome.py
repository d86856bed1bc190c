"""The 2407-parameter CPG + GRU genome: layout, bounds and codec."""

from __future__ import annotations

import json

import numpy as np
import pytest

from catgait_core.cpg import genome as cg
from catgait_core.problems.base import GenomeError


def random_genome(rng: np.random.Generator) -> np.ndarray:
    lower, upper = cg.bounds()
    return rng.uniform(lower, upper)


def test_layout_sizes() -> None:
    assert cg.N_GENES == 2407 and cg.N_CPG == 42 and cg.LAYOUT_VERSION == 1
    sizes = {name: s.stop - s.start for name, s in cg.SLICES.items()}
    assert sizes == {
        "gait1.phase": 12,
        "gait1.duty": 8,
        "gait2.phase": 12,
        "gait2.duty": 8,
        "v_transition": 1,
        "blend_rate": 1,
        "ptrnn": 2365,
    }
    starts = [s.start for s in cg.SLICES.values()]
    stops = [s.stop for s in cg.SLICES.values()]
    assert starts[0] == 0 and starts[1:] == stops[:-1]  # contiguous, no gaps or overlaps


def test_bounds_are_sane() -> None:
    lower, upper = cg.bounds()
    assert lower.shape == upper.shape == (2407,) and np.all(lower < upper)
    assert np.all(lower[:40] >= 0.0)  # Matsuoka connections are inhibitory
    assert np.all(upper[cg.SLICES["ptrnn"]] == 5.0)


def test_encode_decode_round_trip() -> None:
    x = random_genome(np.random.default_rng(0))
    g = cg.decode(x)
    assert g.gait2_duty.shape == (8,) and g.ptrnn.shape == (2365,)
    np.testing.assert_array_equal(cg.encode(g), x)
    params, weights = cg.decode_batch(np.vstack([x, x]))
    np.testing.assert_array_equal(params.phase2[1], g.gait2_phase)
    np.testing.assert_array_equal(weights[0], g.ptrnn)
    assert params.v_transition[0] == g.v_transition and params.batch == 2
    np.testing.assert_array_equal(g.cpg_params().duty1[0], g.gait1_duty)


def test_json_round_trip_is_bit_exact() -> None:
    x = random_genome(np.random.default_rng(1))
    text = json.dumps(cg.to_dict(x))
    np.testing.assert_array_equal(cg.from_dict(json.loads(text)), x)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ([1, 2], "JSON object"),
        ({"kind": "fixed-speed", "layout_version": 1, "x": []}, "not a cpg-gru"),
        ({"kind": "cpg-gru", "layout_version": 2, "x": []}, "layout_version"),
        ({"kind": "cpg-gru", "layout_version": 1, "x": "abc"}, "list of numbers"),
        ({"kind": "cpg-gru", "layout_version": 1, "x": [True] * 2407}, "list of numbers"),
        ({"kind": "cpg-gru", "layout_version": 1, "x": [0.0] * 43}, "2407 genes"),
    ],
)
def test_bad_files_raise_one_line_errors(data, message: str) -> None:
    with pytest.raises(GenomeError, match=message) as info:
        cg.from_dict(data)
    assert "\n" not in str(info.value)


def test_validate_names_the_offending_gene() -> None:
    x = random_genome(np.random.default_rng(2))
    cg.validate(x)
    x[cg.SLICES["v_transition"]] = 7.0
    with pytest.raises(GenomeError, match=r"gene 40 \(v_transition\)"):
        cg.validate(x)
    x[0] = np.nan
    with pytest.raises(GenomeError, match="finite"):
        cg.validate(x)
    with pytest.raises(GenomeError, match="decode_batch"):
        cg.decode(np.zeros((2, 2407)))


def test_period_model_travels_with_the_file() -> None:
    from catgait_core.cpg.pgcpg import PeriodModel

    x = random_genome(np.random.default_rng(3))
    model = PeriodModel(speeds=(1.15, 1.87), periods=(0.36, 0.26))
    data = json.loads(json.dumps(cg.to_dict(x, model)))
    assert cg.period_model_of(data) == model
    np.testing.assert_array_equal(cg.from_dict(data), x)
    assert cg.period_model_of(cg.to_dict(x)) is None
    with pytest.raises(GenomeError, match="period_model"):
        cg.period_model_of({**data, "period_model": {"speeds": [1.0]}})
