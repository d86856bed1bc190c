"""Matsuoka oscillator and half-centre (thesis eqs. 2–6, Fig. 4 and Fig. 5)."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from catgait_core.cpg import matsuoka as mo


def test_single_neuron_settles_to_s_over_one_plus_b() -> None:
    # eq. 2–4 with A = 0: the steady state is x = f = y = s / (1 + b)
    x = mo.simulate(np.zeros((1, 1, 1)), 5000, np.zeros((1, 1)))
    assert x[-1, 0, 0] == pytest.approx(1.0 / (1.0 + mo.DEFAULT_CONSTANTS.b), abs=1e-6)


def test_half_centre_matrix_is_eq6() -> None:
    A = mo.half_centre_matrix(np.array([0.0, 0.3]))
    assert A.shape == (2, 2, 2)
    np.testing.assert_allclose(A[1], [[0.0, 1.2], [1.8, 0.0]])
    assert np.all(np.diagonal(A, axis1=1, axis2=2) == 0.0)  # eq. 5


def test_fig4_phase_ratios_from_random_states() -> None:
    """Fig. 4b–d: 0.5, 0.6 and 0.65, whatever the random start (the oscillator self-stabilises)."""
    deltas = np.repeat([0.0, 0.5, 0.75], 3)
    x0, f0 = mo.random_initial_state(deltas.size, 2, np.random.default_rng(7))
    trace = mo.simulate(mo.half_centre_matrix(deltas), 12000, x0, f0)
    ratios = np.array([mo.phase_ratio(trace[:, j], 0, skip=6000) for j in range(deltas.size)])
    np.testing.assert_allclose(ratios, np.repeat([0.50, 0.60, 0.65], 3), atol=0.006)
    # Fig. 4d: the dominant neuron no longer resets to 0 (the linear relation starts to collapse)
    y = np.maximum(trace[6000:], 0.0)
    assert y[:, 6, 0].min() > 0.05 and y[:, 0, 0].min() == 0.0


def test_phase_ratio_grows_monotonically_and_linearly_with_skew() -> None:
    deltas = np.linspace(-0.6, 0.6, 13)
    for tau in (0.24, 1.00):
        ratios, periods = mo.half_centre_sweep(deltas, replace(mo.DEFAULT_CONSTANTS, tau=tau), 16.0, 8.0)
        assert np.all(np.diff(ratios) > 0.0), (tau, ratios)
        slope, intercept = np.polyfit(deltas, ratios, 1)
        assert intercept == pytest.approx(0.5, abs=0.003)
        assert np.max(np.abs(ratios - (slope * deltas + intercept))) < 0.012
        assert 0.15 < slope < 0.35
        # "while maintaining an approximately constant oscillation period" (§2.2)
        assert np.ptp(periods) / periods.mean() < 0.06


def test_oscillation_collapses_at_full_skew_for_small_tau() -> None:
    # Fig. 5a ends at 0 and 1: one neuron wins permanently
    ratios, periods = mo.half_centre_sweep(np.array([-1.0, 1.0]), duration=12.0, settle=6.0)
    np.testing.assert_array_equal(ratios, [0.0, 1.0])
    assert np.all(np.isnan(periods))


def test_period_is_proportional_to_T_at_fixed_ratio() -> None:
    periods = []
    for scale in (1.0, 2.0):
        c = replace(mo.DEFAULT_CONSTANTS, T=0.025 * scale, tau=0.24 * scale)
        trace = mo.simulate(mo.half_centre_matrix(0.2), 16000, np.array([[0.3, 0.0]]), constants=c)
        periods.append(mo.oscillation_period(trace[:, 0], 0, skip=8000))
    assert periods[1] / periods[0] == pytest.approx(2.0, rel=0.01)


def test_figure_script_writes_plots(tmp_path) -> None:
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "scripts" / "cpg_figures.py"
    spec = importlib.util.spec_from_file_location("cpg_figures", path)
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    assert module.main(["--out", str(tmp_path), "--quick"]) == 0
    for name in ("fig4_matsuoka.png", "fig5_phase_ratio.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    summary = json.loads((tmp_path / "cpg_figures.json").read_text())
    assert summary["fig4c_phase_ratio"] == pytest.approx(0.6, abs=0.01)
    assert summary["fig5_tau_0.24_linear_half_width"] >= 0.5
