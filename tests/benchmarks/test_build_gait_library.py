"""The gait-library builder: rebuilt from the shipped library alone, it gives the shipped library back
(every gait re-evaluates to its stored objectives and is the cheapest of its bin among the candidates)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from catgait_core.gaits import LIBRARY_RESOURCE
from tests.benchmarks.loader import REPO, load

pytestmark = pytest.mark.timeout(600)


def test_rebuilding_from_the_shipped_library_reproduces_it(tmp_path: Path) -> None:
    shipped = REPO / "catgait_core" / "data" / "gaits" / LIBRARY_RESOURCE
    out = tmp_path / "library.json"
    assert load("scripts/build_gait_library.py").main(["--library", str(shipped), "--out", str(out),
                                                       "--workers", "1"]) == 0
    old = {g["name"]: g for g in json.loads(shipped.read_text())["gaits"]}
    new = {g["name"]: g for g in json.loads(out.read_text())["gaits"]}
    assert new.keys() == old.keys()
    for name, g in new.items():
        assert g["x"] == old[name]["x"] and g["speed"] == old[name]["speed"] and g["torque"] == old[name]["torque"]
        assert g["source"] == old[name]["source"]


def test_no_input_is_a_clear_error() -> None:
    with pytest.raises(SystemExit):
        load("scripts/build_gait_library.py").main(["--out", "/dev/null"])
