"""Dashboard features in Chromium against the real server with jobs finished by the real runner:
members table (sort, filter, compare), parallel coordinates, feasible-per-generation and scaled
hypervolume plots, wall-time axis, exports, clone, job search, evaluations card, problem options in
the submit form, and the motor force limit on the torque plot."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.service.dashboard.conftest import FIXED_SPEC, ZDT_SPEC, Server, screenshot

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]


def _rows(page) -> list[list[str]]:  # type: ignore[no-untyped-def]
    return page.evaluate(
        "() => [...document.querySelectorAll('#members-table tbody tr')]"
        ".map(tr => [...tr.querySelectorAll('td')].map(td => td.textContent))"
    )


def test_members_table_sorts_filters_and_opens_compare(page, server: Server) -> None:
    jid = server.fixed_job
    with server.client() as c:
        members = c.get(f"/api/jobs/{jid}/generations/{FIXED_SPEC['generations']}/members").json()["members"]
        front = c.get(f"/api/jobs/{jid}/pareto").json()
    page.goto(f"/jobs/{jid}")
    page.wait_for_selector(f'#members-table[data-generation="{FIXED_SPEC["generations"]}"]')
    assert page.get_attribute("#members-table", "data-rows") == str(len(members))
    heads = page.evaluate("() => [...document.querySelectorAll('#members-table th')].map(th => th.textContent)")
    assert "Speed (m/s)" in heads and "fall" in heads and "worker" in heads, heads  # labels from the API
    rank_col = heads.index("rank")
    ranks = [int(r[rank_col]) for r in _rows(page)]
    assert ranks == sorted(ranks)  # sorted by rank first
    page.click('#members-table th[data-sort="rank"]')  # descending now
    assert [int(r[rank_col]) for r in _rows(page)] == sorted(ranks, reverse=True)
    page.fill("#members-filter", "rank=0")
    page.wait_for_function(f"() => document.getElementById('members-table').dataset.rows === '{front['size']}'")
    page.fill("#members-filter", "")
    boxes = page.locator("#members-table tbody input[type=checkbox]")
    boxes.nth(0).check()
    assert page.is_disabled("#btn-compare")
    boxes.nth(1).check()
    screenshot(page, "job-members")
    page.click("#btn-compare")
    page.wait_for_url(re.compile(r"/compare\?ind="))
    page.wait_for_selector("body[data-ready]")
    assert page.locator("#cmp-table thead th").count() == 3  # label column + two individuals
    page.wait_for_selector("body[data-plots]", timeout=180_000)
    n = int(page.get_attribute("#cmp-gaits", "data-plots"))
    assert 0 < n <= 2
    assert page.get_attribute("#cmp-speed", "data-traces") == str(n + 1)  # each plus the target
    assert page.get_attribute("#cmp-torque", "data-traces") == str(n)
    screenshot(page, "compare")


def test_parallel_coordinates_history_plots_and_evaluations(page, server: Server) -> None:
    jid = server.zdt_job
    with server.client() as c:
        front = c.get(f"/api/jobs/{jid}/pareto").json()
        hist = c.get(f"/api/jobs/{jid}/history").json()["generations"]
    page.goto(f"/jobs/{jid}")
    page.wait_for_selector('#parcoords-plot[data-dims="30"]')  # zdt1's 30 variables over the front
    assert page.get_attribute("#parcoords-plot", "data-lines") == str(front["size"])
    page.fill("#parcoords-genes", "x0, x1, 7")
    page.locator("#parcoords-genes").dispatch_event("change")
    page.wait_for_selector('#parcoords-plot[data-dims="3"]')
    # the page asks only for the plotted columns: each axis holds exactly that gene of the front
    dims = page.evaluate("() => document.getElementById('parcoords-plot').data[0].dimensions"
                         ".map(d => [d.label, Array.from(d.values)])")
    assert dims == [[f"x{i}", [x[i] for x in front["genomes"]]] for i in (0, 1, 7)]
    page.wait_for_selector(f'#feasible-plot[data-points="{ZDT_SPEC["generations"]}"]')
    ys = page.evaluate("() => Array.from(document.getElementById('feasible-plot').data[0].y)")
    assert ys == [g["n_feasible"] for g in hist]
    lo, hi = map(float, page.get_attribute("#hv-plot", "data-range").split(","))
    hvs = [g["hypervolume"] for g in hist]
    assert lo <= min(hvs) and hi >= max(hvs) and lo > 0  # scaled to the values, not from zero
    page.check("#hv-zero")
    page.wait_for_function("() => document.getElementById('hv-plot').dataset.range.startsWith('0.000000,')")
    page.select_option("#conv-x", "wall")
    xs = page.evaluate("() => Array.from(document.getElementById('conv-f1').data[0].x)")
    assert xs == sorted(xs) and len(xs) == len(hist) and xs != list(range(1, len(hist) + 1))
    page.wait_for_selector("#evals-workers[data-rows]")
    assert int(page.get_attribute("#evals-workers", "data-rows")) >= 1
    assert page.get_attribute("#evals-problems", "data-rows") == "0"
    screenshot(page, "job-plots-parcoords")


def test_export_buttons_and_clone(page, server: Server) -> None:
    jid = server.zdt_job
    page.goto(f"/jobs/{jid}")
    page.wait_for_selector("body[data-ready]")
    with server.client() as c:
        expected = c.get(f"/api/jobs/{jid}/export?format=csv").content
        job = c.get(f"/api/jobs/{jid}").json()
    with page.expect_download() as dl:
        page.click("#export-csv button")
    assert Path(dl.value.path()).read_bytes() == expected
    page.click("#clone-link button")
    page.wait_for_url(re.compile(rf"/\?clone={jid}$"))
    page.wait_for_selector("body[data-ready]")
    assert page.input_value("#f-problem") == job["problem"]
    assert page.input_value("input[name=pop_size]") == str(job["spec"]["pop_size"])
    assert page.input_value("input[name=seed]") == str(job["spec"]["seed"])
    assert "copy of #" in page.input_value("input[name=name]")


def test_job_list_search_and_status_filter(page, server: Server) -> None:
    page.goto("/")
    page.wait_for_selector("body[data-ready]")
    page.fill("#jobs-search", "short WALK")
    page.wait_for_function(
        "() => [...document.querySelectorAll('#jobs-body tr[data-job-id]')].map(r => r.dataset.jobId).join() === "
        f"'{server.fixed_job}'"
    )
    page.fill("#jobs-search", "zdt1")
    page.select_option("#jobs-status", "completed")
    rows = "[...document.querySelectorAll('#jobs-body tr[data-job-id]')]"
    page.wait_for_function(
        f"() => {rows}.some(r => r.dataset.jobId === '{server.zdt_job}')"
        f" && !{rows}.some(r => r.innerText.includes('queued'))"
    )
    page.fill("#jobs-search", "no job is called this")
    page.wait_for_function("() => document.getElementById('jobs-body').innerText.includes('No job matches')")


def test_submit_form_offers_problem_options(page, server: Server) -> None:
    page.goto("/")
    page.wait_for_selector("body[data-ready]")
    page.select_option("#f-problem", "fixed-speed")
    page.wait_for_selector('#f-options[data-problem="fixed-speed"]', state="attached")
    page.click("#f-options-wrap summary")
    field = page.locator('[data-option="max_lateral_drift"]')
    with server.client() as c:
        fixed = next(p for p in c.get("/api/problems").json() if p["name"] == "fixed-speed")
    default = next(o for o in fixed["options"] if o["name"] == "max_lateral_drift")["default"]
    assert field.get_attribute("placeholder") == str(default)
    assert page.locator('[data-option="seconds"]').count() == 0  # set through trial_seconds instead
    page.fill("#api-token", server.token)
    page.locator("#api-token").blur()
    page.fill("input[name=pop_size]", "4")
    page.fill("input[name=generations]", "1")
    field.fill("0.2")
    seeds = page.locator('[data-option="seeds"]')  # a word or a list of genomes: typed as text
    assert seeds.get_attribute("type") == "text"
    seeds.fill("ladder")
    page.click("#submit-button")
    link = page.wait_for_selector("#created-job-link")
    job_id = int(re.search(r"#(\d+)", link.inner_text()).group(1))
    with server.client(auth=True) as c:
        job = c.get(f"/api/jobs/{job_id}").json()
        c.post(f"/api/jobs/{job_id}/cancel")
    assert job["spec"]["problem_config"] == {"max_lateral_drift": 0.2, "seeds": "ladder"}
    screenshot(page, "jobs-submit-options")

    page.select_option("#f-problem", "cpg-gru")  # a string option of the cpg-gru problem
    page.wait_for_selector('#f-options[data-problem="cpg-gru"]', state="attached")
    duty = page.locator('[data-option="duty_generator"]')
    assert duty.get_attribute("type") == "text"
    duty.fill("wide")
    page.fill("input[name=pop_size]", "4")
    page.click("#submit-button")
    page.wait_for_function("old => document.querySelector('#created-job-link')?.textContent !== old",
                           arg=link.inner_text())
    job_id = int(re.search(r"#(\d+)", page.inner_text("#created-job-link")).group(1))
    with server.client(auth=True) as c:
        job = c.get(f"/api/jobs/{job_id}").json()
        c.post(f"/api/jobs/{job_id}/cancel")
    assert job["spec"]["problem_config"] == {"duty_generator": "wide"}


def test_torque_plot_draws_the_motor_force_limit(page, server: Server) -> None:
    jid = server.fixed_job
    with server.client() as c:
        job = c.get(f"/api/jobs/{jid}").json()
        o = c.get(f"/api/jobs/{jid}/pareto").json()["origin"][0]
    page.goto(f"/jobs/{jid}/individuals/{o['generation']}/{o['index']}")
    page.wait_for_selector("body[data-plots]", timeout=120_000)
    limit = job["problem_settings"]["sim"]["force_limit"]
    assert float(page.get_attribute("#torque-plot", "data-force-limit")) == limit
    shapes = page.evaluate("() => document.getElementById('torque-plot').layout.shapes.map(s => s.y0)")
    assert sorted(shapes) == [-limit, limit]
