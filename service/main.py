"""The FastAPI application: `create_app(settings)` wires settings, one database engine, middleware,
error handlers and the routers together. Serving it (with the runner and Ray) is `catgait serve`."""

from __future__ import annotations

import importlib
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles

from service.api import errors
from service.api.middleware import BodySizeLimit
from service.api.routes import export, jobs, results, system
from service.settings import Settings
from service.storage.engine import create_db_engine, session_factory
from service.storage.migrate import ensure_current

STATIC_DIR = Path(__file__).resolve().parent / "static"


# routers of the dashboard issue (6), included when present so the API works before and without them:
# analysis = per-individual plot data, replay, genome file; dashboard = pages, /static/*, Plotly from the
# installed package. The dashboard's page routes come last since they own "/" and "/static".
OPTIONAL_ROUTERS = ("service.api.routes.analysis", "service.api.routes.dashboard")


def _optional_routers(app: FastAPI) -> bool:
    """Include the optional routers that exist; True if the dashboard's pages are among them."""
    pages = False
    for name in OPTIONAL_ROUTERS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        app.include_router(module.router)
        pages = pages or name.endswith(".dashboard")
    return pages


def _fallback_pages(app: FastAPI) -> None:
    """Without the dashboard router: plain static files under /static and a pointer at "/"."""
    if STATIC_DIR.is_dir():
        app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    index = STATIC_DIR / "index.html"

    @app.get("/", include_in_schema=False, response_model=None)
    def root() -> FileResponse | JSONResponse:
        if index.is_file():
            return FileResponse(index)
        return JSONResponse({"service": "catgait", "api": "/api/jobs", "docs": "/docs", "openapi": "/openapi.json"})


def create_app(settings: Settings | None = None) -> FastAPI:
    """A new app for `settings` (default: from the environment). The database must be migrated to head
    (`catgait db upgrade`; `catgait serve` does it): the app refuses to start otherwise."""
    settings = settings or Settings()
    engine = create_db_engine(settings.db_url)

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        ensure_current(engine)
        yield
        engine.dispose()

    app = FastAPI(
        title="catgait",
        version="0.1.0",
        summary="Distributed evolutionary gait optimisation: NSGA-II jobs over PyBullet rollouts",
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.engine = engine
    app.state.sessions = session_factory(engine)
    app.state.cache_ns = engine.url.render_as_string(hide_password=True)

    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST"],
            allow_headers=["Authorization", "Content-Type"],
        )
    errors.install(app)
    for module in (system, jobs, results, export):
        app.include_router(module.router)
    if not _optional_routers(app):
        _fallback_pages(app)
    return app
