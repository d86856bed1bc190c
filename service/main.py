"""The FastAPI application: `create_app(settings)` wires settings, one database engine, middleware,
error handlers and the routers together. Serving it (with the runner and Ray) is `catgait serve`."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware

from service.api import errors
from service.api.middleware import BodySizeLimit
from service.api.routes import analysis, dashboard, export, jobs, results, system
from service.api.warmup import describe_problems, freeze_startup_heap, warm_up
from service.settings import Settings
from service.storage.engine import create_db_engine, session_factory
from service.storage.migrate import ensure_current


def create_app(settings: Settings | None = None, *, freeze_heap: bool = False) -> FastAPI:
    """A new app for `settings` (default: from the environment). The database must be migrated to head
    (`catgait db upgrade`; `catgait serve` does it): the app refuses to start otherwise. `freeze_heap`:
    after the startup warm-up, leave the process's objects out of later garbage collections (for the
    serving process, see `freeze_startup_heap`)."""
    settings = settings or Settings()
    engine = create_db_engine(settings.db_url)

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        ensure_current(engine)
        await warm_up(_app)  # the process's one-time costs, before the first request rather than in it
        _app.state.problem_warmup = describe_problems(_app)  # not waited for (PyTorch: seconds)
        if freeze_heap:
            freeze_startup_heap()
        yield
        _app.state.problem_warmup.join(timeout=60)  # it reads through the engine disposed next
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
    # the dashboard's page routes come last: they own "/" and "/static"
    for module in (system, jobs, results, export, analysis, dashboard):
        app.include_router(module.router)
    return app
