"""The CPG+GRU anchors shipped with the package (`catgait_core/data/cpg_anchors/`).

Two fixed-speed gaits (the reference walk at 0.3 m/s and a 0.5 m/s variant, λ 0.4 m, β 0.7; both
feasible 8 s walks under the default simulation settings) and the 2407-gene genome initialised from
them (`init_0.30_0.50.json`, its `init_config` says how), the best feasible member NSGA-II found
from it on the 0.3 -> 0.5 m/s ramp (`optimised_ramp_0.30_0.50.json`, docs/cpg.md §5.1), and a genome
initialised and refined from the library gaits v0.25 / v0.50 (`init_refined_v0.25_v0.50.json`, §7.4)
with the best member NSGA-II found from it on the 0.2 -> 0.45 m/s ramp (`optimised_ramp_0.20_0.45.json`,
§5.1), and a genome initialised from the fast library gaits v1.25 / v2.00 with the wide duty generator,
a fit along the 1 -> 2 m/s ramp and the refinement on that ramp (`init_refined_v1.25_v2.00.json`,
§7.5) with the best member NSGA-II found from it on that ramp (`optimised_ramp_1.00_2.00.json`,
§7.5), and a genome initialised from the library gaits v1.25 / v1.50 (wide duty generator) whose
refinement also held each anchor's torque objective near its source gait's (`init_refined_v1.25_v1.50.json`,
§7.6: it walks both anchors' constant speeds like its sources, speed and Γ_T, and midway). They let
tests and users check the initialised controller without the minutes-long fit; docs/cpg.md §7 has
what it does and does not do.
"""

from __future__ import annotations

import json
from importlib import resources
from typing import Any

import numpy as np

PACKAGE = "catgait_core.data.cpg_anchors"
SLOW, FAST, INITIALISED = "walk_0.30.json", "walk_0.50.json", "init_0.30_0.50.json"
# the best feasible member of a 24 × 12 cpg-gru job seeded with INITIALISED on the 0.3 -> 0.5 m/s ramp
OPTIMISED_RAMP = "optimised_ramp_0.30_0.50.json"
# initialised from the gait library's two most error-tolerant gaits, with the rollout refinement of its
# output offsets (`catgait init-cpg --genomes v0.25 v0.50 --epochs 2000 --between 0.5 --seed 1 --refine 10`)
LIBRARY_PAIR = ("v0.25", "v0.50")
REFINED = "init_refined_v0.25_v0.50.json"
# the best feasible member of a 24 × 12 cpg-gru job seeded with REFINED on the 0.2 -> 0.45 m/s ramp
OPTIMISED_REFINED_RAMP = "optimised_ramp_0.20_0.45.json"
# the thesis's experiment: initialised from the fast library pair for the 1 -> 2 m/s ramp (`catgait init-cpg
# --genomes v1.25 v2.00 --epochs 2000 --duty-generator wide --ramp 1 2 --blend-rate 8 --refine 10`)
FAST_PAIR = ("v1.25", "v2.00")
FAST_REFINED = "init_refined_v1.25_v2.00.json"
# the best feasible member of a 24 × 12 cpg-gru job seeded with FAST_REFINED on the 1 -> 2 m/s ramp
# (RMS speed error 0.116 m/s: inside the 0.15 m/s goal)
OPTIMISED_FAST_RAMP = "optimised_ramp_1.00_2.00.json"
# initialised from v1.25 / v1.50 with the refinement scoring each anchor's Γ_T against its source's
# (`catgait init-cpg --genomes v1.25 v1.50 --epochs 2000 --between 0.5 --duty-generator wide --refine 15
# --refine-seed 1 --refine-torque-weight 3`)
TORQUE_PAIR = ("v1.25", "v1.50")
TORQUE_REFINED = "init_refined_v1.25_v1.50.json"
# its two sources as `catgait gaits v1.25 / v1.50` gave them when it was made (the library has been
# regenerated since, and v1.50 changed): the genome's reference, kept with it
TORQUE_SOURCES = ("source_v1.25.json", "source_v1.50.json")


def load(name: str) -> dict[str, Any]:
    """One shipped file as its JSON object."""
    data: dict[str, Any] = json.loads(resources.files(PACKAGE).joinpath(name).read_text())
    return data


def anchor_gaits() -> tuple[np.ndarray, np.ndarray]:
    """The two fixed-speed 43-vectors, slower first."""
    slow, fast = (np.asarray(load(n)["x"], dtype=np.float64) for n in (SLOW, FAST))
    return slow, fast


def torque_sources() -> tuple[np.ndarray, np.ndarray]:
    """The torque-held genome's two source gaits (43-vectors), slower first."""
    slow, fast = (np.asarray(load(n)["x"], dtype=np.float64) for n in TORQUE_SOURCES)
    return slow, fast


def problem_config(name: str) -> dict[str, Any]:
    """The cpg-gru options a shipped genome file carries (period model, duty generator)."""
    from catgait_core.cpg import genome as cg

    return cg.problem_config_of(load(name))


def initialised(name: str = INITIALISED) -> tuple[np.ndarray, dict[str, list[float]]]:
    """A shipped 2407-gene genome (default: the initialised one) and its period model."""
    data = load(name)
    return np.asarray(data["x"], dtype=np.float64), data["period_model"]
