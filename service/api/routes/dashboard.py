"""The dashboard's pages and files: plain HTML + ES modules from `service/static` (no build step) and
Plotly's JavaScript from the installed `plotly` Python package (no CDN: lab machines are offline).

Page routes check their ids against the database first, so a bad link gives a readable HTML 404
page that says what was not found, not a JSON error or a blank page.
"""

from __future__ import annotations

import functools
import gzip
import hashlib
import html
from importlib import resources
from pathlib import Path as FsPath

from fastapi import APIRouter, Request, Response
from fastapi.responses import HTMLResponse

from service.api.deps import SessionDep
from service.storage import reads
from service.storage.errors import JobNotFound

STATIC_DIR = FsPath(__file__).resolve().parents[2] / "static"
CONTENT_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".svg": "image/svg+xml",
    ".png": "image/png",
    ".ico": "image/x-icon",
}
INT32_MAX = 2**31 - 1

router = APIRouter(include_in_schema=False)


@functools.cache
def _plotly() -> tuple[bytes, bytes, str]:
    """plotly.min.js read once from the plotly package, its gzip copy (4.8 MB -> ~1.4 MB) and ETag."""
    raw = (resources.files("plotly") / "package_data" / "plotly.min.js").read_bytes()
    return raw, gzip.compress(raw, compresslevel=6, mtime=0), '"plotly-' + hashlib.sha256(raw).hexdigest()[:16] + '"'


def not_found_page(title: str, detail: str, back: tuple[str, str] = ("/", "all jobs")) -> HTMLResponse:
    """A readable 404 in the dashboard's style, naming what was not found."""
    href, label = back
    body = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><meta name="viewport" content="width=device-width, initial-scale=1">
<title>catgait · not found</title><link rel="stylesheet" href="/static/style.css"></head>
<body><header class="top"><a class="brand" href="/">catgait <span>gait optimisation</span></a>
<nav><a href="/">Jobs</a><a href="/docs">API</a></nav></header>
<main><div class="card notfound" id="not-found"><p class="code">404</p><h1>{html.escape(title)}</h1>
<p class="muted">{html.escape(detail)}</p><p><a href="{html.escape(href)}">← Back to {html.escape(label)}</a></p>
</div></main></body></html>"""
    return HTMLResponse(body, status_code=404)


def _page(name: str) -> Response:
    return Response((STATIC_DIR / name).read_bytes(), media_type=CONTENT_TYPES[".html"],
                    headers={"Cache-Control": "no-cache"})


def _int(text: str, lo: int) -> int | None:
    """A path segment as an id, or None (so `/jobs/abc` is a 404 page, not a validation error)."""
    if not text.isdigit() or len(text) > 10:
        return None
    value = int(text)
    return value if lo <= value <= INT32_MAX else None


@router.get("/")
def jobs_page() -> Response:
    """Every job with its progress, and the submit form."""
    return _page("index.html")


def _missing_job(job_id: str, jid: int | None, session: SessionDep) -> Response | None:
    """The "no such job" page when `job_id` is not a job id or names no job of this database."""
    if jid is None:
        return not_found_page("No such job", f"“{job_id}” is not a job id (job ids are positive integers).")
    try:
        reads.get_job(session, job_id=jid)
    except JobNotFound:
        return not_found_page("No such job", f"There is no job {jid} in this database.")
    return None


def _job_page(job_id: str, session: SessionDep, page: str) -> Response:
    """`page`, or the "no such job" page."""
    missing = _missing_job(job_id, _int(job_id, 1), session)
    return missing if missing is not None else _page(page)


@router.get("/jobs/{job_id}")
def job_page(job_id: str, session: SessionDep) -> Response:
    """One job: Pareto front per generation, convergence, hypervolume, controls."""
    return _job_page(job_id, session, "job.html")


@router.get("/jobs/{job_id}/individuals/{generation}/{index}")
def individual_page(job_id: str, generation: str, index: str, session: SessionDep) -> Response:
    """One evaluated individual: objectives, constraints, metrics, gait plots, replay, genome file."""
    jid, gen, idx = _int(job_id, 1), _int(generation, 1), _int(index, 0)
    missing = _missing_job(job_id, jid, session)
    if missing is not None:
        return missing
    back = (f"/jobs/{jid}", f"job {jid}")
    if gen is None or idx is None:
        detail = f"“{generation}/{index}” is not a generation (≥ 1) and an index (≥ 0)."
        return not_found_page("No such individual", detail, back)
    if not reads.has_evaluation(session, job_id=jid, gen=gen, index=idx):
        return not_found_page("No such individual", f"Job {jid} has no evaluated individual {idx} in generation {gen}.",
                              back)
    return _page("individual.html")


@router.get("/jobs/{job_id}/compare")
def compare_page(job_id: str, session: SessionDep) -> Response:
    """Two or more individuals of a job side by side (`?ind=g/i,g/i,...`): objectives, constraints,
    metrics, gait diagrams, and torque and speed traces overlaid."""
    return _job_page(job_id, session, "compare.html")


@router.get("/static/vendor/plotly.min.js")
def plotly_js(request: Request) -> Response:
    """Plotly from the installed Python package; gzip when the browser accepts it; cached a day."""
    raw, gz, etag = _plotly()
    headers = {"ETag": etag, "Cache-Control": "public, max-age=86400", "Vary": "Accept-Encoding"}
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=304, headers=headers)
    if "gzip" in request.headers.get("accept-encoding", ""):
        return Response(gz, media_type=CONTENT_TYPES[".js"], headers={**headers, "Content-Encoding": "gzip"})
    return Response(raw, media_type=CONTENT_TYPES[".js"], headers=headers)


@router.get("/static/{name:path}")
def static_file(name: str, request: Request) -> Response:
    """The dashboard's own files; revalidated on every load (ETag) so an upgrade shows at once."""
    path = (STATIC_DIR / name).resolve()
    if not path.is_relative_to(STATIC_DIR) or not path.is_file() or path.suffix not in CONTENT_TYPES:
        return not_found_page("No such file", f"The dashboard has no file “{name}”.")
    st = path.stat()
    etag = f'"{st.st_mtime_ns:x}-{st.st_size:x}"'
    headers = {"ETag": etag, "Cache-Control": "no-cache"}
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=304, headers=headers)
    return Response(path.read_bytes(), media_type=CONTENT_TYPES[path.suffix], headers=headers)
