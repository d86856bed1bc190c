"""The README flow end to end, with real processes and the CLI only:

1. `catgait demo --exit` in an empty directory: starts `catgait serve` on the embedded default (SQLite
   file in the working directory, local Ray), runs the short fixed-speed job, follows it, prints the
   dashboard URL and stops the server.
2. `catgait serve` again in that directory (same SQLite file: the demo job is still there), then
   `catgait submit --follow` for zdt1 and for a short fixed-speed job, `status`, `export` in every
   format, read back with the csv module, json and numpy.load, and cross-checked.
3. Errors are one line and a non-zero exit: unknown id, illegal transition, busy port, no server.
"""

from __future__ import annotations

import csv
import json
import socket
import subprocess
import sys
from pathlib import Path

import httpx
import numpy as np
import pytest

from tests.service.api.conftest import free_port, start_server

pytestmark = pytest.mark.timeout(420)


def catgait(*args: str, cwd: Path, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "service.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


def _one_line_error(proc: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("catgait: error: "), proc.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])


def test_readme_flow(tmp_path: Path) -> None:
    ray_available = Path(__file__).resolve().parents[3].joinpath("workers", "ray_evaluator.py").exists()

    # 1. the main command
    port = free_port()
    demo = catgait("demo", "--exit", "--port", str(port), "--cpus", "2", cwd=tmp_path, timeout=300)
    assert demo.returncode == 0, (demo.stdout, demo.stderr, (tmp_path / "catgait-serve.log").read_text()[-3000:])
    assert f"dashboard: http://127.0.0.1:{port}/" in demo.stdout
    assert "first front of generation 3" in demo.stdout and "completed" in demo.stderr  # the bar's last state
    assert (tmp_path / "catgait.sqlite").exists()  # the embedded default, in the working directory
    serve_log = (tmp_path / "catgait-serve.log").read_text()
    assert ("runner ray" in serve_log) == ray_available and "Traceback" not in serve_log
    with pytest.raises(httpx.HTTPError):  # --exit stopped the server
        httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=2)

    # 2. serve again over the same database; submit, follow, status, export
    server = start_server(["--evaluator", "serial"], cwd=tmp_path)
    url = ["--server", server.url]
    try:
        first = httpx.get(f"{server.url}/api/jobs/1").json()
        assert first["status"] == "completed" and first["problem"] == "fixed-speed" and first["generation"] == 3

        z = catgait("submit", "--problem", "zdt1", "--pop", "16", "--generations", "8", "--seed", "1", "--follow",
                    *url, cwd=tmp_path)
        assert z.returncode == 0, z.stderr
        zid = int(z.stdout.splitlines()[0])
        assert f"job {zid} completed: 8 generations, 128 evaluations, hypervolume" in z.stdout
        assert "eval/s" in z.stderr and "HV" in z.stderr  # the progress bar

        f = catgait("submit", "--problem", "fixed-speed", "--pop", "8", "--generations", "2", "--seconds", "1",
                    "--seed", "2", "--seed-reference", "--follow", *url, cwd=tmp_path)
        assert f.returncode == 0, f.stderr
        fid = int(f.stdout.splitlines()[0])

        status = catgait("status", *url, cwd=tmp_path)
        assert status.returncode == 0
        rows = status.stdout.splitlines()[1:]
        assert [int(r.split()[0]) for r in rows] == [fid, zid, 1] and all("completed" in r for r in rows)
        one = catgait("status", str(zid), "--json", *url, cwd=tmp_path)
        assert json.loads(one.stdout)["evaluations_done"] == 128

        for jid, n_obj_names, pop, gens in ((zid, ["f1", "f2"], 16, 8), (fid, ["torque", "speed"], 8, 2)):
            files = {fmt: tmp_path / f"job{jid}.{fmt}" for fmt in ("csv", "json", "npz")}
            for fmt, path in files.items():
                e = catgait("export", str(jid), "--format", fmt, "--out", str(path), *url, cwd=tmp_path)
                assert e.returncode == 0 and f"wrote {path}" in e.stdout, e.stderr
            with files["csv"].open(newline="") as fh:
                table = list(csv.DictReader(fh))
            doc = json.loads(files["json"].read_text())
            with np.load(files["npz"], allow_pickle=False) as npz:
                F = npz["F"]
                assert list(npz["objective_names"]) == n_obj_names
                assert json.loads(str(npz["job_json"]))["id"] == jid
            assert len(table) == pop * gens == len(F) and len(doc["generations"]) == gens
            csv_F = np.array([[float(r[f"f_{n}"]) for n in n_obj_names] for r in table])
            json_F = np.array([o for g in doc["generations"] for o in g["objectives"]])
            assert np.array_equal(csv_F, F) and np.array_equal(json_F, F)  # exact: floats round-trip
            latest = httpx.get(f"{server.url}/api/jobs/{jid}/generations/{gens}").json()
            assert F[-pop:].tolist() == latest["objectives"]

        # 3. errors: one line, exit 2
        _one_line_error(catgait("status", "424242", *url, cwd=tmp_path), "job 424242 not found", "404")
        _one_line_error(catgait("resume", str(zid), *url, cwd=tmp_path), f"cannot resume job {zid}", "409")
        _one_line_error(catgait("submit", "--problem", "zdt1", "--pop", "2", *url, cwd=tmp_path), "pop_size")
        _one_line_error(catgait("export", str(zid), "--format", "csv", "--out", str(tmp_path / "no" / "x.csv"),
                                *url, cwd=tmp_path), "cannot write")
        with socket.socket() as busy:
            busy.bind(("127.0.0.1", 0))
            busy.listen(1)
            _one_line_error(catgait("serve", "--port", str(busy.getsockname()[1]), cwd=tmp_path, timeout=60),
                            "cannot listen on 127.0.0.1")
    finally:
        assert server.stop() == 0
    assert "Traceback" not in server.output()
    _one_line_error(catgait("status", *url, cwd=tmp_path), "cannot reach the catgait server", server.url)
    _one_line_error(catgait("cancel", "1", *url, cwd=tmp_path), "cannot reach")
