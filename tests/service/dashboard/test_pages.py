"""The dashboard in a real browser (Debian's Chromium via Playwright) against a real server process
whose database holds jobs finished by the real runner. Each test saves screenshots of its pages
under artifacts/screenshots/."""

from __future__ import annotations

import json
import re
import subprocess
import time

import numpy as np
import pytest

from service.cli.core_commands import load_genome_file
from tests.service.dashboard.conftest import FIXED_SPEC, ZDT_SPEC, Server, screenshot
from tests.service.helpers import REPO, catgait_cmd

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]


def _front_trace(page):  # type: ignore[no-untyped-def]
    """x, y and customdata of the current generation's trace (the last one) of the front plot."""
    return page.evaluate(
        "() => { const d = document.getElementById('front-plot').data; const t = d[d.length - 1];"
        " return {n: d.length, x: Array.from(t.x), y: Array.from(t.y), c: t.customdata}; }"
    )


def test_jobs_page_lists_jobs_with_progress(page, server: Server) -> None:
    page.goto("/")
    page.wait_for_selector("body[data-ready]")
    for job_id, problem in ((server.zdt_job, "zdt1"), (server.fixed_job, "fixed-speed")):
        row = page.locator(f'#jobs-body tr[data-job-id="{job_id}"]')
        text = row.inner_text()
        assert problem in text and "completed" in text, text
        assert row.locator(".progress .label").inner_text() == "100 %"
    zdt_row = page.locator(f'#jobs-body tr[data-job-id="{server.zdt_job}"]').inner_text()
    assert f"{ZDT_SPEC['generations']} / {ZDT_SPEC['generations']}" in zdt_row
    screenshot(page, "jobs")
    page.locator(f'#jobs-body tr[data-job-id="{server.zdt_job}"] a').click()
    page.wait_for_url(f"**/jobs/{server.zdt_job}")


def test_submit_form_uses_the_api_and_its_token(page, server: Server) -> None:
    page.goto("/")
    page.wait_for_selector("body[data-ready]")
    page.select_option("#f-problem", "zdt2")
    assert page.locator("#f-seconds-wrap").is_hidden()  # no trial length for a problem without rollout
    page.fill("input[name=name]", "from the form")
    page.fill("input[name=pop_size]", "10")
    page.fill("input[name=generations]", "3")
    page.fill("input[name=seed]", "42")
    with server.client() as c:
        before = c.get("/api/jobs").json()["total"]
    page.click("#submit-button")  # no token yet: the server refuses, the page says why
    page.wait_for_selector("#submit-msg.error")
    assert "401" in page.inner_text("#submit-msg") or "token" in page.inner_text("#submit-msg")
    with server.client() as c:
        assert c.get("/api/jobs").json()["total"] == before
    page.fill("#api-token", server.token)
    page.locator("#api-token").blur()
    page.click("#submit-button")
    link = page.wait_for_selector("#created-job-link")
    job_id = int(re.search(r"#(\d+)", link.inner_text()).group(1))
    with server.client() as c:
        job = c.get(f"/api/jobs/{job_id}").json()
    assert job["problem"] == "zdt2" and job["name"] == "from the form" and job["status"] == "queued"
    assert (job["spec"]["pop_size"], job["spec"]["generations"], job["spec"]["seed"]) == (10, 3, 42)
    page.wait_for_selector(f'#jobs-body tr[data-job-id="{job_id}"]')
    screenshot(page, "jobs-submitted")
    page.reload()  # the token is kept in localStorage
    assert page.input_value("#api-token") == server.token


def test_front_slider_overlays_and_convergence(page, server: Server) -> None:
    jid, last = server.zdt_job, ZDT_SPEC["generations"]
    with server.client() as c:
        front_last = c.get(f"/api/jobs/{jid}/pareto").json()
        front_first = c.get(f"/api/jobs/{jid}/pareto?generation=1").json()
    page.goto(f"/jobs/{jid}")
    page.wait_for_selector(f'#front-plot[data-generation="{last}"]')
    assert int(page.get_attribute("#front-plot", "data-points")) == front_last["size"]
    shown = _front_trace(page)
    assert len(shown["x"]) == front_last["size"]
    assert sorted(shown["x"]) == sorted(f[0] for f in front_last["objectives"])  # zdt: f1 on x as stored
    assert page.locator("#front-plot .scatterlayer .trace").last.locator("path.point").count() == front_last["size"]
    assert page.locator("#hv-plot").get_attribute("data-points") == str(last)
    for name in ("f1", "f2"):
        assert page.evaluate(f"() => document.getElementById('conv-{name}').data.length") == 4
    screenshot(page, "job-front")

    page.focus("#gen-slider")
    page.keyboard.press("Home")  # slider to generation 1
    page.wait_for_selector('#front-plot[data-generation="1"]')
    shown = _front_trace(page)
    assert sorted(shown["x"]) == sorted(f[0] for f in front_first["objectives"])
    assert len(shown["x"]) == front_first["size"]
    assert page.inner_text("#gen-label") == f"generation 1 of {last}"
    assert not page.is_checked("#follow-latest")
    page.click("#btn-spread")  # overlay generations 1..last: one trace per generation
    page.wait_for_function(f"() => document.getElementById('front-plot').data.length === {last}")
    page.check("#show-population")
    page.wait_for_function(
        f"() => document.getElementById('front-plot').dataset.points === '{ZDT_SPEC['pop_size']}'"
    )
    screenshot(page, "job-front-overlay")


def test_pause_resume_cancel_buttons(page, server: Server) -> None:
    with server.client(auth=True) as c:
        job_id = c.post("/api/jobs", json={"problem": "zdt1", "pop_size": 8, "generations": 2, "seed": 1}).json()["id"]

    def status() -> str:
        with server.client() as c:
            return c.get(f"/api/jobs/{job_id}").json()["status"]

    page.goto(f"/jobs/{job_id}")
    page.wait_for_selector("#job-status .badge.queued")
    assert page.is_disabled("#btn-resume") and page.is_enabled("#btn-pause")
    page.click("#btn-pause")  # no token: refused by the API, and the page says so
    page.wait_for_selector("#control-msg.error")
    assert "token" in page.inner_text("#control-msg") and status() == "queued"
    page.fill("#api-token", server.token)
    page.locator("#api-token").blur()
    page.click("#btn-pause")
    page.wait_for_selector("#job-status .badge.paused")
    assert status() == "paused" and page.is_enabled("#btn-resume") and page.is_disabled("#btn-pause")
    page.click("#btn-resume")
    page.wait_for_selector("#job-status .badge.queued")
    assert status() == "queued"
    page.once("dialog", lambda d: d.accept())  # "Cancel job? A cancelled job cannot be resumed."
    page.click("#btn-cancel")
    page.wait_for_selector("#job-status .badge.cancelled")
    assert status() == "cancelled"
    assert page.is_disabled("#btn-pause") and page.is_disabled("#btn-resume") and page.is_disabled("#btn-cancel")
    screenshot(page, "job-cancelled")


def test_click_on_front_opens_individual_with_plots_replay_and_genome(page, server: Server, tmp_path) -> None:
    jid = server.fixed_job
    with server.client() as c:
        front = c.get(f"/api/jobs/{jid}/pareto").json()
    page.goto(f"/jobs/{jid}")
    page.wait_for_selector('#front-plot[data-generation="2"]')
    screenshot(page, "job-fixed-speed")
    point = page.locator("#front-plot .scatterlayer .trace").last.locator("path.point").first
    box = point.bounding_box()
    page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.wait_for_url(re.compile(r"/jobs/\d+/individuals/\d+/\d+$"))
    gen, index = map(int, page.url.rsplit("/", 2)[1:])
    k = next(i for i, o in enumerate(front["origin"]) if (o["generation"], o["index"]) == (gen, index))
    page.wait_for_selector("body[data-ready]")
    assert page.locator("#objectives-table").inner_text().count("\n") >= 1
    page.wait_for_selector("body[data-plots]", timeout=120_000)
    page.wait_for_selector("#replay-img[data-loaded]", timeout=120_000)
    traces = page.evaluate(
        "() => ['gait-plot', 'torque-plot', 'speed-plot'].map(id => document.getElementById(id).data.length)"
    )
    assert traces == [4, 3, 2]  # legs FL..HR; hip/knee/ankle; achieved/target
    assert page.evaluate("() => document.getElementById('gait-plot').data.some(t => t.x.length > 0)")
    assert page.evaluate("() => document.getElementById('replay-img').naturalWidth") > 0
    assert "bit for bit" in page.inner_text("#analysis-msg")
    page.click("#genome-details summary")
    screenshot(page, "individual")

    with page.expect_download() as dl:
        page.click("#genome-download button")
    path = tmp_path / "genome.json"
    dl.value.save_as(path)
    kind, x = load_genome_file(str(path))
    assert kind == "fixed-speed"
    assert np.array_equal(x, np.asarray(front["genomes"][k], dtype=np.float64))  # full float64 precision
    cmd = catgait_cmd("evaluate", "--genome", str(path), "--seconds", str(FIXED_SPEC["trial_seconds"]), "--json")
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=str(REPO), timeout=120)
    assert out.returncode == 0, out.stderr
    assert list(json.loads(out.stdout)["objectives"].values()) == front["objectives"][k]


def test_zdt_individual_shows_objectives_without_rollout(page, server: Server) -> None:
    with server.client() as c:
        o = c.get(f"/api/jobs/{server.zdt_job}/pareto").json()["origin"][0]
    page.goto(f"/jobs/{server.zdt_job}/individuals/{o['generation']}/{o['index']}")
    page.wait_for_selector("body[data-ready]")
    page.wait_for_function("() => document.getElementById('analysis-msg').textContent.includes('Nothing to plot')")
    assert page.locator("#sim-cards").is_hidden()
    text = page.inner_text("#objectives-table")
    assert "f1" in text and "f2" in text
    page.wait_for_selector("#genome-download:not(.hidden)")
    screenshot(page, "individual-zdt")


def test_bad_ids_give_a_readable_404_page(page, server: Server) -> None:
    cases = [
        ("/jobs/999999", "There is no job 999999"),
        ("/jobs/abc", "not a job id"),
        (f"/jobs/{server.zdt_job}/individuals/99/0", "has no evaluated individual 0 in generation 99"),
        (f"/jobs/{server.zdt_job}/individuals/1/x", "is not a generation"),
        ("/static/no-such-file.js", "no file"),
    ]
    for k, (path, expected) in enumerate(cases):
        resp = page.goto(path)
        assert resp.status == 404, path
        text = page.inner_text("#not-found")
        assert expected in text and "Traceback" not in page.content(), (path, text)
        if k in (0, 2):
            screenshot(page, f"not-found-{'job' if k == 0 else 'individual'}")


def test_job_page_follows_a_running_job_live(page, server: Server) -> None:
    """Generations appear on the page as the real runner commits them (the page polls). The job is
    paused part-way, so the page is checked on a generation that is neither the first nor the last
    without depending on how fast it polls."""
    spec = {"problem": "zdt3", "pop_size": 8, "generations": 6, "seed": 9, "problem_config": {"eval_delay": 0.3}}
    with server.client(auth=True) as c:
        job_id = c.post("/api/jobs", json=spec).json()["id"]
    page.goto(f"/jobs/{job_id}")
    page.wait_for_function("() => document.getElementById('front-note').textContent.includes('waiting')")

    proc = subprocess.Popen(catgait_cmd("run-job", "--db", server.db_url, "--job", str(job_id)), cwd=str(REPO),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        with server.client(auth=True) as c:
            deadline = time.monotonic() + 120
            while c.get(f"/api/jobs/{job_id}").json()["generation"] < 2:
                assert time.monotonic() < deadline and proc.poll() is None, "the runner made no progress"
                time.sleep(0.05)
            r = c.post(f"/api/jobs/{job_id}/pause")  # ~2.4 s per generation: generations 3-6 still ahead
            assert r.status_code == 200, r.text
            paused = c.get(f"/api/jobs/{job_id}").json()
            while paused["lease_owner"] is not None:  # the runner stops after the evaluation in flight
                assert time.monotonic() < deadline, paused
                time.sleep(0.05)
                paused = c.get(f"/api/jobs/{job_id}").json()
        assert paused["status"] == "paused" and 2 <= paused["generation"] < 6, paused
        page.wait_for_selector("#job-status .badge.paused")
        page.wait_for_selector(f'#front-plot[data-generation="{paused["generation"]}"]')
        assert page.get_attribute("#gen-slider", "max") == str(paused["generation"])
        with server.client(auth=True) as c:
            assert c.post(f"/api/jobs/{job_id}/resume").status_code == 200  # the same runner goes on
        assert proc.wait(timeout=120) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    page.wait_for_selector("#job-status .badge.completed", timeout=30_000)
    page.wait_for_selector('#front-plot[data-generation="6"]')
    page.wait_for_selector('#hv-plot[data-points="6"]')
    assert page.get_attribute("#gen-slider", "max") == "6"
    screenshot(page, "job-live-completed")
