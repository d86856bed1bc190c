"""The shipped CPG+GRU anchors: two feasible fixed-speed gaits and the genome initialised from them.

What the first initialised controller does under the default settings (docs/cpg.md §7): it walks the
slow anchor's 8 s at that anchor's speed. Known not to hold for it, so not asserted: the fast anchor and
the speed midway (it falls), Γ_T within 25 % of the source (it is ≈ 4 times the source's), and, on the
pinned floating-point profile (catgait_core/numerics.py), a feasible slow walk (it drifts sideways). The
genome refined with its anchors' torque held (§7.6) meets all of it: both anchors and midway for 8 s,
speed within 10 % and Γ_T within 25 % of its sources'.
"""

from __future__ import annotations

import numpy as np
import pytest

from catgait_core import genome as fixed_genome
from catgait_core import make_problem
from catgait_core.cpg import anchors
from catgait_core.cpg import genome as cg
from catgait_core.cpg.init import InitConfig, cpg_genes, fixed_speed_gait
from catgait_core.gaits import library_gait

pytestmark = pytest.mark.timeout(300)
SECONDS = 8.0


@pytest.fixture(scope="module")
def sources() -> list[dict]:
    """Each anchor as the fixed-speed problem evaluates it over the CPG trial length."""
    problem = make_problem("fixed-speed", seconds=SECONDS)
    out = []
    for x in anchors.anchor_gaits():
        ev = problem.evaluate(x)
        out.append({"x": x, "speed": -ev.objectives[1], "torque": ev.objectives[0], "feasible": ev.feasible})
    return out


def test_anchors_are_feasible_fixed_speed_walks(sources) -> None:
    assert [s["feasible"] for s in sources] == [True, True]
    speeds = [fixed_genome.decode(s["x"]).speed for s in sources]
    assert speeds == [0.3, 0.5]
    for s, v in zip(sources, speeds, strict=True):
        assert s["speed"] == pytest.approx(v, rel=0.02)


def test_shipped_genome_is_the_anchors_calibration() -> None:
    """Its 42 PG-CPG genes are what the initialisation computes from the shipped gaits, and its period
    model their speeds and cycle periods."""
    x, period_model = anchors.initialised()
    cg.validate(x)
    slow, fast = (fixed_speed_gait(g, 1.0) for g in anchors.anchor_gaits())
    genes, _ = cpg_genes(slow, fast, InitConfig())
    np.testing.assert_array_equal(x[: cg.N_CPG], genes)
    assert period_model == {"speeds": [slow.speed, fast.speed], "periods": [slow.period, fast.period]}
    assert anchors.load(anchors.INITIALISED)["init_config"]["anchors"] == [anchors.SLOW, anchors.FAST]


def test_initialised_genome_walks_the_slow_anchor(sources) -> None:
    x, period_model = anchors.initialised()
    v = fixed_genome.decode(sources[0]["x"]).speed
    problem = make_problem("cpg-gru", speed_start=v, speed_end=v, seconds=SECONDS, period_model=period_model)
    ev = problem.evaluate(x)
    assert not ev.metrics["fell"] and ev.metrics["duration"] == pytest.approx(SECONDS)
    # measured −6.7 %; not asserted because not true on the pinned floating-point profile: feasibility
    # (it drifts 0.385 m sideways against the 0.25 m limit; docs/cpg.md §7)
    assert ev.metrics["mean_speed"] == pytest.approx(sources[0]["speed"], rel=0.10)


def test_optimised_genome_walks_the_ramp_the_initialised_one_falls_on() -> None:
    """The shipped optimised member (a seeded cpg-gru job on the 0.3 -> 0.5 m/s ramp, docs/cpg.md §5.1)
    walks the whole ramp, feasibly, tracking it far better than the genome it started from."""
    x, period_model = anchors.initialised(anchors.OPTIMISED_RAMP)
    assert period_model == anchors.initialised()[1]  # the same anchors' period model as the seed
    problem = make_problem("cpg-gru", speed_start=0.3, speed_end=0.5, seconds=SECONDS, period_model=period_model)
    ev = problem.evaluate(x)
    assert ev.feasible and not ev.metrics["fell"]
    assert ev.objectives[1] < 0.15  # RMS speed error, measured 0.133 m/s (the initialised genome: 0.323, falls)


def test_optimised_refined_genome_tracks_the_ramp_its_seed_falls_on() -> None:
    """The shipped best member of a cpg-gru job seeded with the refined genome on the 0.2 -> 0.45 m/s
    ramp (docs/cpg.md §5.1) walks the whole ramp, feasibly, inside the 0.15 m/s RMS goal."""
    x, period_model = anchors.initialised(anchors.OPTIMISED_REFINED_RAMP)
    assert period_model == anchors.initialised(anchors.REFINED)[1]
    problem = make_problem("cpg-gru", speed_start=0.2, speed_end=0.45, seconds=SECONDS, period_model=period_model)
    ev = problem.evaluate(x)
    assert ev.feasible and not ev.metrics["fell"]
    assert ev.objectives[1] < 0.15  # RMS speed error, measured 0.063 m/s (the refined seed: 0.154, falls at 7.22 s)


@pytest.fixture(scope="module")
def library_pair() -> list[dict]:
    """The refined genome's two library gaits and the 43-vector midway, as fixed-speed walks over 8 s."""
    problem = make_problem("fixed-speed", seconds=SECONDS)
    slow, fast = (library_gait(name).x for name in anchors.LIBRARY_PAIR)
    out = []
    for x in (slow, 0.5 * (slow + fast), fast):
        ev = problem.evaluate(x)
        out.append({"x": x, "v": fixed_genome.decode(x).speed, "speed": -ev.objectives[1], "torque": ev.objectives[0]})
    return out


def test_refined_genome_is_the_library_pairs_calibration(library_pair) -> None:
    x, period_model = anchors.initialised(anchors.REFINED)
    slow, fast = (fixed_speed_gait(library_pair[k]["x"], 1.0) for k in (0, 2))
    genes, _ = cpg_genes(slow, fast, InitConfig())
    np.testing.assert_array_equal(x[: cg.N_CPG], genes)
    assert period_model == {"speeds": [slow.speed, fast.speed], "periods": [slow.period, fast.period]}


@pytest.mark.parametrize("at", [0, 1, 2], ids=["slow anchor", "midway", "fast anchor"])
def test_refined_genome_walks_both_anchors_and_midway(library_pair, at: int) -> None:
    """8 s without a fall at the constant speed, mean speed within 10 % of the source's (measured with the
    MKL-free controller, fit seed 1: −2 %, −3 %, −4 %). Not asserted because not true yet
    (docs/cpg.md §7.4): Γ_T within 25 % of the source's (it is ≈ 4–6 times the source's)."""
    x, period_model = anchors.initialised(anchors.REFINED)
    src = library_pair[at]
    problem = make_problem("cpg-gru", speed_start=src["v"], speed_end=src["v"], seconds=SECONDS,
                           period_model=period_model)
    ev = problem.evaluate(x)
    assert not ev.metrics["fell"] and ev.metrics["duration"] == pytest.approx(SECONDS)
    assert ev.metrics["mean_speed"] == pytest.approx(src["speed"], rel=0.10)


def test_fast_genome_is_the_fast_pairs_wide_calibration() -> None:
    """The genome initialised for the thesis's 1 -> 2 m/s ramp (docs/cpg.md §7.5): its CPG genes are the
    library gaits v1.25 / v2.00 calibrated for the wide duty generator, and its file says so."""
    data = anchors.load(anchors.FAST_REFINED)
    config = anchors.problem_config(anchors.FAST_REFINED)
    assert config["duty_generator"] == "wide"
    slow, fast = (fixed_speed_gait(library_gait(name).x, 1.0) for name in anchors.FAST_PAIR)
    genes, _ = cpg_genes(slow, fast, InitConfig(duty_generator="wide", blend_rate=8.0))
    np.testing.assert_array_equal(cg.from_dict(data)[: cg.N_CPG], genes)
    assert config["period_model"] == {"speeds": [slow.speed, fast.speed], "periods": [slow.period, fast.period]}


def test_fast_genome_walks_the_whole_thesis_ramp_untrained() -> None:
    """The thesis's experiment (its Fig. 16: the untrained model fell at about 1.5 m/s): the initialised
    genome walks the whole 1 -> 2 m/s ramp over 8 s without a fall (measured with the MKL-free
    controller: RMS speed error 0.370 m/s, body up to 1.54 m/s over the last 2 s). Not asserted because
    not true: feasibility (it drifts 3.39 m sideways against the 0.25 m limit), tracking within 0.2 m/s
    RMS and a body above 1.75 m/s near the end (docs/cpg.md §7.5)."""
    x = cg.from_dict(anchors.load(anchors.FAST_REFINED))
    problem = make_problem("cpg-gru", speed_start=1.0, speed_end=2.0, seconds=SECONDS,
                           **anchors.problem_config(anchors.FAST_REFINED))
    ev = problem.evaluate(x)
    assert not ev.metrics["fell"] and ev.metrics["duration"] == pytest.approx(SECONDS)
    assert ev.objectives[1] < 0.5  # RMS speed error over the ramp
    achieved = np.asarray(ev.metrics["speed_trace"]["achieved"])
    assert achieved[-20:].max() > 1.4  # it is still walking faster than the ramp's start, not merely standing up


def test_optimised_fast_genome_walks_the_thesis_ramp_inside_the_goal() -> None:
    """The best feasible member of a 24 × 12 cpg-gru job seeded with the fast genome (docs/cpg.md §7.5;
    seed spread 0.0001): the thesis's goal its own model missed, the whole 1 -> 2 m/s ramp without a
    fall, feasibly, RMS speed error <= 0.15 m/s (measured 0.116 m/s, drift 0.147 m; the seed 0.370 m/s)."""
    x = cg.from_dict(anchors.load(anchors.OPTIMISED_FAST_RAMP))
    config = anchors.problem_config(anchors.OPTIMISED_FAST_RAMP)
    assert config == anchors.problem_config(anchors.FAST_REFINED)
    ev = make_problem("cpg-gru", speed_start=1.0, speed_end=2.0, seconds=SECONDS, **config).evaluate(x)
    assert not ev.metrics["fell"] and ev.metrics["duration"] == pytest.approx(SECONDS)
    assert ev.feasible and ev.objectives[1] <= 0.15


@pytest.fixture(scope="module")
def torque_sources() -> list[dict]:
    """The torque-held genome's two source gaits (library v1.25 / v1.50 as shipped with it) as
    fixed-speed walks over 8 s: the acceptance's reference, each source's own speed and Γ_T."""
    problem = make_problem("fixed-speed", seconds=SECONDS)
    out = []
    for x in anchors.torque_sources():
        ev = problem.evaluate(x)
        out.append({"x": x, "v": fixed_genome.decode(x).speed, "speed": -ev.objectives[1], "torque": ev.objectives[0]})
    return out


def test_torque_genome_is_the_pairs_wide_calibration(torque_sources) -> None:
    """Its CPG genes are the library pair calibrated for the wide duty generator, and its file says so."""
    data = anchors.load(anchors.TORQUE_REFINED)
    config = anchors.problem_config(anchors.TORQUE_REFINED)
    assert config["duty_generator"] == "wide"
    slow, fast = (fixed_speed_gait(s["x"], 1.0) for s in torque_sources)
    genes, _ = cpg_genes(slow, fast, InitConfig(duty_generator="wide"))
    np.testing.assert_array_equal(cg.from_dict(data)[: cg.N_CPG], genes)
    assert config["period_model"] == {"speeds": [slow.speed, fast.speed], "periods": [slow.period, fast.period]}
    assert data["init_config"]["refine_torque_weight"] > 0


def _torque_walk(v: float):  # type: ignore[no-untyped-def]
    x = cg.from_dict(anchors.load(anchors.TORQUE_REFINED))
    problem = make_problem("cpg-gru", speed_start=v, speed_end=v, seconds=SECONDS,
                           **anchors.problem_config(anchors.TORQUE_REFINED))
    return problem.evaluate(x)


@pytest.mark.parametrize("at", [0, 1], ids=["slow anchor", "fast anchor"])
def test_torque_genome_walks_each_anchor_like_its_source(torque_sources, at: int) -> None:
    """The whole acceptance at each anchor's constant speed: 8 s without a fall, mean speed within 10 %
    and Γ_T (objectives[0]) within 25 % of the source gait's own fixed-speed walk (docs/cpg.md §7.6).
    Not asserted because not true: feasibility (these fast walks drift sideways beyond the limit, as
    the sources themselves do over 8 s)."""
    src = torque_sources[at]
    ev = _torque_walk(src["v"])
    assert not ev.metrics["fell"] and ev.metrics["duration"] == pytest.approx(SECONDS)
    assert ev.metrics["mean_speed"] == pytest.approx(src["speed"], rel=0.10)
    assert ev.objectives[0] == pytest.approx(src["torque"], rel=0.25)


def test_torque_genome_walks_midway(torque_sources) -> None:
    """At the constant speed halfway between the anchors it walks the 8 s too."""
    ev = _torque_walk(0.5 * (torque_sources[0]["v"] + torque_sources[1]["v"]))
    assert not ev.metrics["fell"] and ev.metrics["duration"] == pytest.approx(SECONDS)
