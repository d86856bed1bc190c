"""`catgait climb` against a real `catgait serve` (SQLite, serial evaluator), through the CLI only:

- the stages are ordinary jobs named NAME/k; a pinned stage's spec carries the window, the push and
  the fastest genomes that walked before it, moved into its window;
- the climb client SIGKILLed mid-stage and started again finds its jobs by name and ends with the
  same front, bit for bit, as a climb that was never interrupted; run a third time, it submits nothing;
- bad input is one line and exit code 2.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from catgait_core.climb import I_SPEED
from tests.service.api.conftest import start_server

pytestmark = pytest.mark.timeout(600)

STAGES = "open:6x2,0.8-1.2:4x2"


def climb(name: str, *args: str, server: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "service.cli", "climb", name, "--stages", STAGES, "--seconds", "0.3",
                           "--interval", "0.2", "--server", server, *args],
                          cwd=cwd, capture_output=True, text=True, timeout=300)


def test_climb_stages_resume_and_errors(tmp_path: Path) -> None:
    server = start_server(["--evaluator", "serial"], cwd=tmp_path)
    try:
        http = httpx.Client(base_url=server.url, timeout=30)

        whole = climb("whole", "--out", "whole.json", server=server.url, cwd=tmp_path)
        assert whole.returncode == 0, (whole.stdout, whole.stderr)
        assert "stage whole/0" in whole.stdout and "stage whole/1" in whole.stdout
        doc = json.loads((tmp_path / "whole.json").read_text())
        assert [s["name"] for s in doc["stages"]] == ["whole/0", "whole/1"]
        assert doc["stages"][1]["window"] == [0.8, 1.2]

        pinned = http.get(f"/api/jobs/{doc['stages'][1]['job']}").json()
        assert pinned["name"] == "whole/1" and pinned["status"] == "completed"
        config = pinned["spec"]["problem_config"]
        assert (config["speed_min"], config["speed_max"], config["speed_push"]) == (0.8, 1.2, 0.2)
        assert all(0.8 <= x[I_SPEED] <= 1.2 for x in config["seeds"])
        assert pinned["spec"]["trial_seconds"] == 0.3 and pinned["spec"]["seed_with_reference"]
        open_stage = http.get(f"/api/jobs/{doc['stages'][0]['job']}").json()
        assert "speed_min" not in open_stage["spec"]["problem_config"]
        assert pinned["spec"]["seed"] == open_stage["spec"]["seed"] + 1

        # the climb client killed while its first stage runs, then started again
        proc = subprocess.Popen([sys.executable, "-m", "service.cli", "climb", "again", "--stages", STAGES,
                                 "--seconds", "0.3", "--interval", "0.2", "--server", server.url,
                                 "--out", "again.json"], cwd=tmp_path, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 120
        while not [j for j in http.get("/api/jobs", params={"q": "again/0"}).json()["items"]]:
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.1)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert not (tmp_path / "again.json").exists()
        again = climb("again", "--out", "again.json", server=server.url, cwd=tmp_path)
        assert again.returncode == 0, again.stderr
        redo = json.loads((tmp_path / "again.json").read_text())
        assert redo["front"] == doc["front"]  # the same genomes and objectives, bit for bit
        assert len(redo["front"]) > 0

        before = http.get("/api/jobs").json()["total"]
        third = climb("again", "--out", "third.json", server=server.url, cwd=tmp_path)
        assert third.returncode == 0, third.stderr
        assert http.get("/api/jobs").json()["total"] == before  # found every stage, submitted nothing
        assert json.loads((tmp_path / "third.json").read_text())["front"] == doc["front"]

        # errors: one line, exit 2
        other = climb("again", "--seed", "5", server=server.url, cwd=tmp_path)
        assert other.returncode == 2 and "has another spec" in other.stderr
        bad = subprocess.run([sys.executable, "-m", "service.cli", "climb", "x", "--stages", "2-1:8x2",
                              "--server", server.url], cwd=tmp_path, capture_output=True, text=True, timeout=60)
        assert bad.returncode == 2 and bad.stderr.strip().splitlines()[-1].startswith("catgait: error: --stages")
        owned = subprocess.run([sys.executable, "-m", "service.cli", "climb", "x", "--config", "speed_min=1",
                                "--server", server.url], cwd=tmp_path, capture_output=True, text=True, timeout=60)
        assert owned.returncode == 2 and "set by the climb" in owned.stderr
    finally:
        server.stop()
