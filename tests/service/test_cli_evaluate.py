"""`catgait evaluate`: JSON output, and every bad-input class rejected with one line and exit 2."""

import json
import subprocess
import sys

import pytest

from catgait_core import genome
from catgait_core.reference import reference_genome


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "service.cli", *args], capture_output=True, text=True, timeout=120)


def test_evaluate_reference_json():
    r = run_cli("evaluate", "--reference", "--seconds", "1", "--json")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert set(data) >= {"objectives", "constraints", "feasible", "metrics"}
    assert set(data["objectives"]) == {"torque", "speed"}
    assert data["feasible"] is True and data["objectives"]["speed"] < -0.25
    assert set(data["constraints"]) == {"fall", "lateral_drift", "reachability", "torque_limit"}


def test_evaluate_genome_files_by_name_and_by_vector(tmp_path):
    x = reference_genome()
    by_name = tmp_path / "named.json"
    by_name.write_text(json.dumps({"variables": genome.to_mapping(x)}))
    by_vec = tmp_path / "vec.json"
    by_vec.write_text(json.dumps({"x": x.tolist()}))
    outs = [
        json.loads(run_cli("evaluate", "--genome", str(f), "--seconds", "0.5", "--json").stdout)
        for f in (by_name, by_vec)
    ]
    assert outs[0]["objectives"] == outs[1]["objectives"]


def test_a_gait_file_is_evaluated_under_its_own_settings(tmp_path):
    """`catgait gaits NAME` writes the settings with the gait: evaluate uses them (--seconds still wins)."""
    x = reference_genome().tolist()
    plain, strict = tmp_path / "plain.json", tmp_path / "strict.json"
    plain.write_text(json.dumps({"x": x, "problem_config": {"seconds": 0.5}}))
    strict.write_text(json.dumps({"x": x, "problem_config": {"seconds": 0.5, "max_lateral_drift": 1e-6,
                                                             "drift_per_metre": 0.0}}))
    outs = [json.loads(run_cli("evaluate", "--genome", str(f), "--json").stdout) for f in (plain, strict)]
    assert outs[0]["metrics"]["duration"] == 0.5 and outs[0]["feasible"] is True
    assert outs[1]["objectives"] == outs[0]["objectives"] and outs[1]["feasible"] is False
    assert outs[1]["constraints"]["lateral_drift"] > 0
    longer = json.loads(run_cli("evaluate", "--genome", str(plain), "--seconds", "1", "--json").stdout)
    assert longer["metrics"]["duration"] == 1.0


def test_human_output_lists_objectives_and_metrics():
    r = run_cli("evaluate", "--reference", "--seconds", "0.5")
    assert r.returncode == 0 and "torque" in r.stdout and "mean_speed" in r.stdout


def _variables(**change):
    values = genome.to_mapping(reference_genome())
    values.update(change)
    return values


BAD_FILES = {
    "malformed": ("{not json", "not valid JSON"),
    "wrong_length": (json.dumps({"x": [0.1] * 42}), "42 values"),
    "unknown_name": (json.dumps({"variables": _variables(bogus=1.0)}), "unknown genome variable"),
    "missing_name": (
        json.dumps({"variables": {k: v for k, v in _variables().items() if k != "speed"}}),
        "missing genome variable",
    ),
    "nan": (json.dumps({"x": [float("nan")] + reference_genome().tolist()[1:]}), "not finite"),
    "inf": (json.dumps({"variables": _variables(speed=float("inf"))}), "not finite"),
    "out_of_bounds": (json.dumps({"variables": _variables(speed=99.0)}), "outside its bounds"),
    "not_a_number": (json.dumps({"variables": _variables(speed="fast")}), "must be a number"),
    "wrong_shape": (json.dumps([1, 2, 3]), "must be an object"),
    "config_not_object": (json.dumps({"x": reference_genome().tolist(), "problem_config": [1]}), "must be an object"),
    "config_unknown_key": (json.dumps({"x": reference_genome().tolist(), "problem_config": {"nope": 1}}),
                           "unknown fixed-speed option"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_genome_files_exit_2_with_one_line(tmp_path, case):
    text, message = BAD_FILES[case]
    f = tmp_path / "g.json"
    f.write_text(text)
    r = run_cli("evaluate", "--genome", str(f))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("catgait:")]
    assert len(lines) == 1 and message in lines[0], r.stderr


@pytest.mark.parametrize("seconds", ["0", "-1", "nan", "inf", "abc"])
def test_non_positive_seconds_exit_2(seconds):
    r = run_cli("evaluate", "--reference", "--seconds", seconds)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "seconds" in r.stderr


def test_missing_file_exit_2(tmp_path):
    r = run_cli("evaluate", "--genome", str(tmp_path / "nope.json"))
    assert r.returncode == 2 and "cannot read" in r.stderr
