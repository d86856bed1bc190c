"""The dashboard's server side without a browser: analysis and replay endpoints over HTTP against the
real server, the in-process and on-disk caches with real rollouts, and the vendored Plotly."""

from __future__ import annotations

import asyncio
import io
import json
import time

import httpx
import numpy as np
import pytest
from PIL import Image

from catgait_core.genome import VAR_NAMES
from catgait_core.reference import reference_genome
from catgait_core.replay import replay_render_every
from service.api.individual_analysis import AnalysisCache, NoRollout, Subject
from tests.service.dashboard.conftest import FIXED_SPEC, Server

pytestmark = pytest.mark.timeout(300)


def _first_front_origin(server: Server, job_id: int) -> tuple[int, int]:
    with server.client() as c:
        o = c.get(f"/api/jobs/{job_id}/pareto").json()["origin"][0]
    return o["generation"], o["index"]


def test_analysis_endpoint_reproduces_the_stored_evaluation_and_caches(server: Server) -> None:
    g, i = _first_front_origin(server, server.fixed_job)
    url = f"/api/jobs/{server.fixed_job}/individuals/{g}/{i}/analysis"
    with server.client() as c:
        first = c.get(url)
        second = c.get(url)
        stored = c.get(f"/api/jobs/{server.fixed_job}/individuals/{g}/{i}").json()
    assert first.status_code == 200, first.text
    assert first.headers["x-catgait-cache"] in ("computed", "memory")  # memory if the browser test came first
    assert second.headers["x-catgait-cache"] == "memory" and second.content == first.content
    report = first.json()
    assert report["simulated"] is True and report["reproduced"] is True
    assert report["evaluation"]["objectives"] == list(stored["objectives"].values())
    assert set(report["footfalls"]) == {"FL", "FR", "HL", "HR"}
    assert all(a < b for leg in report["footfalls"].values() for a, b in leg)
    assert [c["leg"] for c in report["torque_cycles"]] == ["FL", "FR", "HL", "HR"]
    assert len(report["speed"]["t"]) == len(report["speed"]["v"]) == len(report["speed"]["target"])
    assert report["duration"] == pytest.approx(FIXED_SPEC["trial_seconds"])
    assert report["gait"]["duty"]["FL"]["planned"] == stored["genome"][VAR_NAMES.index("duty_FL")]


def test_replay_requests_wait_outside_the_thread_pool_and_compute_once(server: Server) -> None:
    """50 concurrent requests for an uncached replay: one rendering, 50 identical GIFs, and the
    rest of the API (sync endpoints on the thread pool) keeps answering while it renders."""
    g, i = _first_front_origin(server, server.fixed_job)
    url = f"/api/jobs/{server.fixed_job}/individuals/{g}/{i}/replay.gif"

    async def run() -> tuple[list[tuple[float, httpx.Response]], float]:
        async with httpx.AsyncClient(base_url=server.url, timeout=120,
                                     limits=httpx.Limits(max_connections=100)) as c:
            async def timed(path: str) -> tuple[float, httpx.Response]:
                r = await c.get(path)
                return time.monotonic(), r

            replays = [asyncio.create_task(timed(url)) for _ in range(50)]
            await asyncio.sleep(0.3)  # let them all arrive and queue
            health_done, health = await timed("/api/jobs")
            assert health.status_code == 200
            return list(await asyncio.gather(*replays)), health_done

    results, health_done = asyncio.run(run())
    assert all(r.status_code == 200 for _, r in results)
    assert len({r.content for _, r in results}) == 1
    sources = [r.headers["x-catgait-cache"] for _, r in results]
    assert sources.count("computed") == 1 and sources.count("memory") == 49, sources
    computed_at = next(t for t, r in results if r.headers["x-catgait-cache"] == "computed")
    assert health_done < computed_at  # the job list answered while the replay was still rendering


def test_replay_is_an_animated_gif_at_real_time(server: Server) -> None:
    g, i = _first_front_origin(server, server.fixed_job)
    with server.client() as c:
        resp = c.get(f"/api/jobs/{server.fixed_job}/individuals/{g}/{i}/replay.gif")
    assert resp.status_code == 200 and resp.headers["content-type"] == "image/gif"
    assert resp.headers["x-catgait-cache"] == "memory"  # rendered by the previous test
    gif = Image.open(io.BytesIO(resp.content))
    assert gif.size == (320, 240)
    assert gif.n_frames == int(FIXED_SPEC["trial_seconds"] * 25)  # one frame per 40 ms of simulated time
    assert gif.info["duration"] == 40


def test_analysis_errors_are_readable(server: Server) -> None:
    g, i = _first_front_origin(server, server.zdt_job)
    with server.client() as c:
        zdt = c.get(f"/api/jobs/{server.zdt_job}/individuals/{g}/{i}/analysis")
        zdt_replay = c.get(f"/api/jobs/{server.zdt_job}/individuals/{g}/{i}/replay.gif")
        missing = c.get(f"/api/jobs/{server.zdt_job}/individuals/99/0/analysis")
        no_job = c.get("/api/jobs/999999/individuals/1/0/replay.gif")
        genome = c.get(f"/api/jobs/{server.zdt_job}/individuals/{g}/{i}/genome.json")
        individual = c.get(f"/api/jobs/{server.zdt_job}/individuals/{g}/{i}").json()
    assert zdt.status_code == 200 and zdt.json()["simulated"] is False
    assert "no simulated rollout" in zdt.json()["reason"]
    assert zdt_replay.status_code == 404 and "no simulated rollout" in zdt_replay.json()["detail"]
    assert missing.status_code == 404 and "no individual 0 in generation 99" in missing.json()["detail"]
    assert no_job.status_code == 404 and "job 999999" in no_job.json()["detail"]
    assert genome.status_code == 200 and "attachment" in genome.headers["content-disposition"]
    assert genome.json()["x"] == individual["genome"]  # exact: JSON floats round-trip float64


def test_plotly_is_served_from_the_installed_package(server: Server) -> None:
    import plotly

    with server.client() as c:
        plain = c.get("/static/vendor/plotly.min.js", headers={"Accept-Encoding": "identity"})
        gz = c.get("/static/vendor/plotly.min.js", headers={"Accept-Encoding": "gzip"})
        again = c.get("/static/vendor/plotly.min.js", headers={"If-None-Match": plain.headers["etag"]})
        page = c.get("/")
    assert plain.status_code == 200 and plain.headers["content-type"].startswith("text/javascript")
    with open(plotly.__path__[0] + "/package_data/plotly.min.js", "rb") as fh:
        assert plain.content == fh.read()
    assert gz.headers["content-encoding"] == "gzip" and gz.content == plain.content  # httpx decodes
    assert again.status_code == 304
    assert page.status_code == 200 and "/static/jobs.js" in page.text and "cdn" not in page.text.lower()


def test_cache_memory_then_disk_with_real_rollouts(tmp_path) -> None:
    subject = Subject("fixed-speed", {"seconds": 0.6}, reference_genome())
    first = AnalysisCache(cache_dir=tmp_path)
    body, source = first.report(subject)
    assert source == "computed" and first.computed["report"] == 1
    assert first.report(subject) == (body, "memory") and first.computed["report"] == 1
    fresh = AnalysisCache(cache_dir=tmp_path)  # a restarted server: read back from disk, no rollout
    assert fresh.report(subject) == (body, "disk") and fresh.computed["report"] == 0
    assert json.loads(body)["simulated"] is True
    # the key is the exact genome: one ulp away is another individual
    other = Subject("fixed-speed", {"seconds": 0.6}, np.nextafter(reference_genome(), np.inf))
    assert other.key("report") != subject.key("report")
    assert Subject("fixed-speed", {"seconds": 0.7}, reference_genome()).key("report") != subject.key("report")


def test_cache_is_bounded_and_zdt_has_no_rollout() -> None:
    cache = AnalysisCache(max_bytes=10)
    cache.memory.put("a", b"12345678")
    cache.memory.put("b", b"12345678")
    assert cache.memory.get("a") is None and cache.memory.get("b") == b"12345678"
    with pytest.raises(NoRollout):
        cache.report(Subject("zdt1", {}, np.full(30, 0.5)))


def test_replay_frame_rate_is_capped_for_long_trials() -> None:
    assert replay_render_every(1.0, 1e-3) == 40  # 25 frames per simulated second
    assert replay_render_every(5.0, 1e-3) == 40  # 125 frames
    assert replay_render_every(30.0, 1e-3) == 200  # capped at 150 frames, still whole centiseconds
    assert replay_render_every(7.0, 1e-3) % 10 == 0
