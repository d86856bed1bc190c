"""`catgait replay`: a real recorded rollout rendered to an animated GIF, plots and the report."""

import json
import subprocess
import sys

from PIL import Image


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "service.cli", *args], capture_output=True, text=True, timeout=180)


def test_replay_writes_gif_plots_and_report(tmp_path):
    out = tmp_path / "replay"
    r = run_cli("replay", "--reference", "--seconds", "1.5", "--out", str(out))
    assert r.returncode == 0, r.stderr
    gif = Image.open(out / "replay.gif")
    assert gif.n_frames >= 30  # 25 frames per simulated second
    for name in ("gait.png", "torques.png", "speed.png"):
        assert Image.open(out / name).size[0] > 300
    report = json.loads((out / "report.json").read_text())
    assert set(report["footfalls"]) == {"FL", "FR", "HL", "HR"}
    assert report["simulated"] and abs(report["duration"] - 1.5) < 1e-9


def test_replay_rejects_bad_input_with_one_line(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"x": [1, 2]}')
    for args in (["--genome", str(bad)], ["--reference", "--seconds", "-1"], ["--reference", "--profile", "1:2:3"]):
        r = run_cli("replay", *args, "--out", str(tmp_path / "o"))
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert len([ln for ln in r.stderr.splitlines() if ln.startswith("catgait:")]) == 1
