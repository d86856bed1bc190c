"""The shipped gait library: spread over the speed range, every gait feasible and reproducible bit for bit."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from catgait_core import genome
from catgait_core.gaits import gait_library, library_gait
from catgait_core.problems.fixed_speed import FixedSpeedProblem
from tests.service.helpers import catgait_cmd

LIBRARY = gait_library()


def test_library_spans_the_speed_range_in_quarter_steps() -> None:
    speeds = [g.speed for g in LIBRARY]
    assert min(speeds) <= 0.375 and max(speeds) >= 1.875
    assert len({g.name for g in LIBRARY}) == len(LIBRARY)
    gaps = np.diff(sorted(speeds))
    assert np.all(gaps <= 0.5), f"a gap wider than two speed bins: {sorted(speeds)}"


@pytest.mark.parametrize("gait", LIBRARY, ids=[g.name for g in LIBRARY])
def test_every_gait_re_evaluates_feasible_to_its_stored_objectives(gait) -> None:  # type: ignore[no-untyped-def]
    problem = FixedSpeedProblem(**{k: v for k, v in gait.problem_config.items()})
    assert problem.config == FixedSpeedProblem().config  # shipped under the defaults `catgait evaluate` uses
    ev = problem.evaluate(gait.x)
    assert ev.feasible
    assert float(ev.objectives[0]) == gait.torque and float(-ev.objectives[1]) == gait.speed
    assert np.all(gait.x >= problem.xl) and np.all(gait.x <= problem.xu) and gait.x.shape == (genome.N_VAR,)


def test_gaits_json_entries_re_evaluate_with_catgait_evaluate(tmp_path) -> None:  # type: ignore[no-untyped-def]
    out = subprocess.run(catgait_cmd("gaits", "--json"), capture_output=True, text=True, timeout=120, check=True)
    entries = json.loads(out.stdout)
    assert [e["name"] for e in entries] == [g.name for g in LIBRARY]
    assert all({"name", "speed", "torque", "x"} <= set(e) and len(e["x"]) == genome.N_VAR for e in entries)
    fastest = entries[-1]
    path = tmp_path / "fast.json"
    path.write_text(json.dumps({"x": fastest["x"]}))
    res = subprocess.run(catgait_cmd("evaluate", "--genome", str(path), "--json"), capture_output=True, text=True,
                         timeout=300, check=True)
    ev = json.loads(res.stdout)
    assert ev["feasible"] and ev["objectives"] == {"torque": fastest["torque"], "speed": -fastest["speed"]}
    table = subprocess.run(catgait_cmd("gaits"), capture_output=True, text=True, timeout=120, check=True).stdout
    assert fastest["name"] in table and "speed" in table


def test_unknown_gait_name_is_a_clean_error() -> None:
    res = subprocess.run(catgait_cmd("gaits", "no-such-gait"), capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "no gait 'no-such-gait'" in res.stderr and "Traceback" not in res.stderr
    with pytest.raises(KeyError):
        library_gait("no-such-gait")
