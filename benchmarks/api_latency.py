"""Latency of every endpoint the dashboard uses, export streaming memory, and the job page in
Chromium, against one (thesis-sized) job: a real `catgait serve --no-runner` process over the given
database.

- endpoints: median and p95 over `--repeats` requests (after one warm-up request each);
- exports (csv, json, npz): wall time, bytes, and the server's peak RSS above its RSS before the
  request (sampled every 10 ms from /proc), i.e. what streaming the export costs in memory;
- the job page: headless Chromium from navigation until the front plot shows the latest
  generation (`#front-plot[data-generation=…]`), median of `--page-repeats` fresh page loads.

    .venv/bin/python benchmarks/api_latency.py --db postgresql://root@127.0.0.1:5432/catgait_thesis
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx

from service.cli.demo import stop_server

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def rss_bytes(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    return 0


def start_server(db: str, port: int, log: Path) -> subprocess.Popen:
    exe = Path(sys.executable).parent / "catgait"
    proc = subprocess.Popen(
        [str(exe), "serve", "--db", db, "--port", str(port), "--no-runner", "--log-level", "warning"],
        stdout=open(log, "wb"),  # noqa: SIM115
        stderr=subprocess.STDOUT,
        cwd=str(REPO),
        start_new_session=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=2).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        if proc.poll() is not None:
            raise RuntimeError(f"serve exited: {log.read_text()[-2000:]}")
        time.sleep(0.2)
    raise RuntimeError("serve did not become healthy")


def timed(client: httpx.Client, path: str, repeats: int) -> tuple[float, float, float, int]:
    """(first request, median, p95 of the next `repeats`, bytes): the first one fills the caches."""
    t = time.perf_counter()
    r = client.get(path)
    cold = time.perf_counter() - t
    r.raise_for_status()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        r = client.get(path)
        times.append(time.perf_counter() - t)
        r.raise_for_status()
    times.sort()
    p95 = times[min(len(times) - 1, int(round(0.95 * (len(times) - 1))))]
    return cold, statistics.median(times), p95, len(r.content)


def export_memory(base: str, pid: int, job_id: int, fmt: str) -> tuple[float, int, int, int]:
    """(seconds, bytes, peak RSS above the RSS before the request, the same over the first half of
    the streaming time only) for one streamed export: equal halves mean memory does not grow with
    the generations streamed."""
    before = rss_bytes(pid)
    samples: list[tuple[float, int]] = []
    stop = threading.Event()

    def sample() -> None:
        while not stop.is_set():
            samples.append((time.perf_counter(), rss_bytes(pid)))
            time.sleep(0.01)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    n = 0
    t = time.perf_counter()
    with httpx.stream("GET", f"{base}/api/jobs/{job_id}/export", params={"format": fmt}, timeout=3600) as r:
        r.raise_for_status()
        for chunk in r.iter_bytes(1 << 16):
            n += len(chunk)
    dt = time.perf_counter() - t
    stop.set()
    th.join()
    peak = max([before, *(r for _, r in samples)])
    first_half = max([before, *(r for s, r in samples if s < t + dt / 2)])
    return dt, n, peak - before, first_half - before


def page_load(base: str, job_id: int, last: int, repeats: int) -> list[tuple[float, float]]:
    """Per fresh load: (seconds until the newest front is drawn, until the convergence plots and the
    parallel coordinates are drawn too)."""
    from playwright.sync_api import sync_playwright

    out = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            for _ in range(repeats):
                page = browser.new_page(base_url=base)
                t = time.perf_counter()
                page.goto(f"/jobs/{job_id}")
                page.wait_for_selector(f'#front-plot[data-generation="{last}"]', timeout=120_000)
                front = time.perf_counter() - t
                page.wait_for_function("() => Number(document.getElementById('hv-plot').dataset.points) > 0"
                                       " && Number(document.getElementById('parcoords-plot').dataset.dims) > 0",
                                       timeout=120_000)
                out.append((front, time.perf_counter() - t))
                page.close()
        finally:
            browser.close()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", required=True)
    ap.add_argument("--job", type=int, default=None, help="default: the newest job")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--heavy-repeats", type=int, default=5, help="for the full (not downsampled) history")
    ap.add_argument("--page-repeats", type=int, default=3)
    ap.add_argument("--no-exports", action="store_true")
    ap.add_argument("--export-formats", default="csv,json,npz", help="comma-separated subset of csv,json,npz")
    ap.add_argument("--no-browser", action="store_true")
    ap.add_argument("--no-endpoints", action="store_true")
    ap.add_argument("--only", default=None, metavar="TEXT",
                    help="only the endpoints whose path contains TEXT (e.g. /members), to re-measure one")
    args = ap.parse_args(argv)
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    log = Path(os.environ.get("TMPDIR", "/tmp")) / f"api_latency_{port}.log"
    proc = start_server(args.db, port, log)
    try:
        client = httpx.Client(base_url=base, timeout=600)
        job_id = args.job or client.get("/api/jobs", params={"limit": 1}).json()["items"][0]["id"]
        job = client.get(f"/api/jobs/{job_id}").json()
        last = int(job["generation"])
        keep_k = int(job.get("spec", {}).get("keep_every_k", 200))
        pruned = last - 1 if (last - 1) % keep_k else last - 2
        print(f"job {job_id}: {last} committed generations, pop {job.get('spec', {}).get('pop_size')}; "
              f"load {os.getloadavg()[0]:.1f}")
        g, pg = f"/api/jobs/{job_id}/generations/{last}", f"/api/jobs/{job_id}/pareto?generation={last}"
        d = "  [dashboard]"
        endpoints = [  # (path, repeats, what it is); [dashboard]: what the job page requests
            ("/api/jobs", args.repeats, d),
            (f"/api/jobs/{job_id}", args.repeats, d),
            ("/api/problems?brief=true", args.repeats, d),
            ("/api/job-statuses", args.repeats, d),
            ("/api/problems/cpg-gru", args.repeats, d),
            (f"{pg}&genomes=false", args.repeats, d + " newest front, scatter"),
            (f"{pg}&genes=0-59", args.repeats, d + " newest front, parallel coordinates"),
            (f"{g}?genomes=false", args.repeats, d + " newest population, scatter"),
            (f"{g}?genes=0-59", args.repeats, d + " newest population, parallel coordinates"),
            (f"/api/jobs/{job_id}/generations/{last - 1}?genomes=false", args.repeats, d + " pruned"),
            (f"/api/jobs/{job_id}/pareto?generation={last // 2}&genomes=false", args.repeats, d),
            (f"{g}/members?metrics=mean_speed,stride_frequency,stride_length,fell", args.repeats,
             d + " members table"),
            (f"{g}/members", args.repeats, "  members with every metric"),
            (f"/api/jobs/{job_id}/evaluations", args.repeats, d + " evaluations card"),
            (f"/api/jobs/{job_id}/history?max_points=1000", args.heavy_repeats, d + " first load"),
            (f"/api/jobs/{job_id}/history?since={last}", args.repeats, d + " poll"),
            (f"/api/jobs/{job_id}/individuals/{last}/0", args.repeats, d + " individual page"),
            (f"/api/jobs/{job_id}/individuals/{pruned}/3", args.repeats, d + " individual page, pruned"),
            ("/metrics", args.repeats, ""),
            ("/healthz", args.repeats, ""),
            (f"/jobs/{job_id}", args.repeats, d),
            ("/static/job.js", args.repeats, d),
            # whole genomes, for comparison (API clients, not the dashboard)
            (g, args.heavy_repeats, "  all genomes"),
            (pg, args.repeats, "  all genomes"),
            (f"/api/jobs/{job_id}/history?max_points=200", args.repeats, ""),
            (f"/api/jobs/{job_id}/history", args.heavy_repeats, "  every generation"),
            (f"{g}/genomes?offset=0&limit=50", args.repeats, "  a page of 50 genomes"),
            (f"/api/jobs/{job_id}/generations/{max(1, last // keep_k * keep_k)}/genomes", args.heavy_repeats,
             "  a keyframe's genomes"),
        ]
        print(f"{'endpoint':<58} {'first ms':>9} {'median ms':>10} {'p95 ms':>9} {'bytes':>11}")
        if args.only is not None:
            endpoints = [e for e in endpoints if args.only in e[0]]
        for path, n, what in [] if args.no_endpoints else endpoints:
            cold, med, p95, size = timed(client, path, n)
            print(f"{path:<58} {1000 * cold:>9.1f} {1000 * med:>10.1f} {1000 * p95:>9.1f} {size:>11}{what}", flush=True)
        if not args.no_exports:
            print(f"{'export':<10} {'seconds':>8} {'MB':>9} {'MB/s':>7} {'peak RSS +MB':>13} {'first half':>11}")
            for fmt in [f for f in args.export_formats.split(",") if f]:
                dt, n, extra, half = export_memory(base, proc.pid, job_id, fmt)
                print(f"{fmt:<10} {dt:>8.1f} {n / 1e6:>9.1f} {n / 1e6 / dt:>7.1f} {extra / 1e6:>13.1f} "
                      f"{half / 1e6:>11.1f}", flush=True)
        if not args.no_browser:
            times = page_load(base, job_id, last, args.page_repeats)
            fronts, alls = [t[0] for t in times], [t[1] for t in times]
            print(f"job page in Chromium until the latest front is drawn: median {statistics.median(fronts):.2f} s "
                  f"(runs: {', '.join(f'{t:.2f}' for t in fronts)}); until history and parallel coordinates too: "
                  f"median {statistics.median(alls):.2f} s (runs: {', '.join(f'{t:.2f}' for t in alls)})")
    finally:
        stop_server(proc, timeout=20)
    return 0


if __name__ == "__main__":
    sys.exit(main())
