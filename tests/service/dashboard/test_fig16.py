"""Fig. 16 of a cpg-gru job: the API resource against the stored evaluations, and the job page drawing
it in a real browser (Debian's Chromium) for the initialised and the best optimised member."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.service.dashboard.conftest import Server, screenshot

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]


def _fig16(server: Server) -> dict:
    with server.client() as c:
        r = c.get(f"/api/jobs/{server.cpg_job}/fig16")
    assert r.status_code == 200, r.text
    return r.json()


def test_fig16_resource_is_the_seed_and_the_best_feasible_member_as_stored(server: Server) -> None:
    fig = _fig16(server)
    initial, best = fig["runs"]
    with server.client() as c:
        job = c.get(f"/api/jobs/{server.cpg_job}").json()
        seed = c.get(f"/api/jobs/{server.cpg_job}/individuals/1/0").json()
        members = c.get(f"/api/jobs/{server.cpg_job}/generations/{job['generation']}/members").json()["members"]
    assert fig["generation"] == job["generation"] == 2
    # the initialised panel is generation 1 member 0, the job's seed, exactly as its rollout stored it
    assert (initial["label"], initial["generation"], initial["index"]) == ("initialised", 1, 0)
    assert initial["achieved"] == seed["metrics"]["speed_trace"]["achieved"]
    assert initial["target"] == seed["metrics"]["speed_trace"]["target"]
    assert initial["speed_error"] == seed["objectives"]["speed_error"]
    assert initial["feasible"] == seed["feasible"]
    # the best panel: lowest speed error among the latest generation's feasible members (else all)
    feasible = [m for m in members if m["cv"] <= 0]
    pool = feasible or members
    low = min(m["objectives"][1] for m in pool)
    assert best["speed_error"] == low and best["feasible"] == bool(feasible)
    chosen = next(m for m in members if (m["generation"], m["index"]) == (best["generation"], best["index"]))
    assert chosen["objectives"][1] == low
    # the gait summary is the stored realised gait (FL is the phase origin)
    for leg in ("FL", "FR", "HL", "HR"):
        stored = seed["metrics"][f"duty_{leg}"]
        assert initial["gait"]["duty"][leg] == (stored if math.isfinite(stored) else None)
    # FL is the phase origin; the seed's 3.5 s walk is long enough for the readout to find its stride
    assert initial["gait"]["stride_frequency"] == seed["metrics"]["stride_frequency"]
    assert initial["gait"]["phase"]["FL"] == 0.0
    assert initial["gait"]["phase"]["HL"] == seed["metrics"]["phase_HL"]


def test_fig16_is_refused_for_jobs_that_cannot_draw_it(server: Server) -> None:
    with server.client() as c:
        fixed = c.get(f"/api/jobs/{server.fixed_job}/fig16")
        missing = c.get("/api/jobs/99999/fig16")
    assert fixed.status_code == 409 and "cpg-gru" in fixed.json()["detail"]
    assert missing.status_code == 404 and "99999" in missing.json()["detail"]


def test_job_page_draws_fig16_side_by_side(page, server: Server) -> None:
    fig = _fig16(server)
    page.goto(f"/jobs/{server.cpg_job}")
    page.wait_for_selector("body[data-ready]")
    page.wait_for_selector("#fig16-card[data-generation]")
    runs = page.locator("#fig16-panels .fig16-run")
    assert runs.count() == 2
    assert [runs.nth(k).get_attribute("data-label") for k in range(2)] == [r["label"] for r in fig["runs"]]
    for k, run in enumerate(fig["runs"]):
        drawn = page.evaluate(
            f"() => document.getElementById('fig16-speed-{k}').data.map(t => Array.from(t.y))"
        )
        assert drawn == [run["target"], run["achieved"]]  # target and achieved, sample for sample
        summary = runs.nth(k).locator(".fig16-summary").inner_text()
        assert f"{run['speed_error']:.3f}" in summary
        bars = page.evaluate(
            f"() => document.getElementById('fig16-gait-{k}').data.map(t => ({{name: t.name,"
            " len: Array.from(t.x).reduce((a, b) => a + b, 0)}))"
        )
        for bar in bars:  # one stride's stance per leg adds up to its realised duty factor
            duty = run["gait"]["duty"][bar["name"]]
            phase = run["gait"]["phase"][bar["name"]]
            expected = 0.0 if duty is None or phase is None else min(max(duty, 0.0), 1.0)
            assert bar["len"] == pytest.approx(expected, abs=1e-12)
        # the panel links to the individual it shows
        href = runs.nth(k).locator("h3 a").get_attribute("href")
        assert href == f"/jobs/{server.cpg_job}/individuals/{run['generation']}/{run['index']}"
    # both panels share one speed axis
    ranges = page.evaluate(
        "() => [0, 1].map(k => document.getElementById(`fig16-speed-${k}`).layout.yaxis.range)"
    )
    assert np.allclose(ranges[0], ranges[1])
    screenshot(page, "job_cpg_fig16")


def test_fig16_card_stays_hidden_for_other_problems(page, server: Server) -> None:
    page.goto(f"/jobs/{server.fixed_job}")
    page.wait_for_selector("body[data-ready]")
    assert page.locator("#fig16-card").is_hidden()
