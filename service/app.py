"""The REST service: ``create_app(settings)``; nothing is built at import time.

Planning, map uploads and pictures run in a supervised pool of worker
processes (OMPL holds the GIL while it plans); the server's event loop only
parses, queues, stores and answers. One router per resource lives in
:mod:`trailerplan.service.routes`, their shared dependencies in
:mod:`trailerplan.service.deps`, and every error answer is made in
:mod:`trailerplan.service.errors`.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import Depends, FastAPI
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from trailerplan import __version__
from trailerplan.service.deps import Runtime, require_api_key
from trailerplan.service.errors import install_handlers
from trailerplan.service.guards import guard_writes
from trailerplan.service.middleware import AccessLog, BodyLimit, SecurityHeaders
from trailerplan.service.recovery import recover, requeue
from trailerplan.service.routes import (
    audits,
    batches,
    health,
    jobs,
    maps,
    orders,
    plans,
    tours,
    trains,
    vehicles,
    web,
)
from trailerplan.service.schemas import ERROR_RESPONSES
from trailerplan.service.settings import Settings

__all__ = ["create_app"]


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the service for these settings (default: from the environment)."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        runtime = Runtime(settings)
        runtime.loop = asyncio.get_running_loop()
        app.state.runtime = runtime
        try:
            await recover(runtime)
            if settings.requeue_interrupted:
                runtime.supervisor.requeue = lambda: requeue(runtime)
            runtime.supervisor.start()
            yield
        finally:
            await runtime.aclose()

    hide_docs = settings.api_key is not None and settings.docs_require_key
    app = FastAPI(
        title="trailerplan",
        version=__version__,
        description="Path planning for tugger trains: a tractor towing passive off-axle, "
        "on-axle and three-point trailers. Plans come with every trailer's swept footprint.",
        lifespan=lifespan,
        responses=ERROR_RESPONSES,
        # Every write: a body only of its route's declared type, and none from another site.
        dependencies=[Depends(guard_writes)],
        # Behind the key the schema is served by a guarded route below, and the browser
        # pages are off: they fetch the schema without the key. Otherwise web.add_docs
        # serves them, each with its own Content-Security-Policy.
        docs_url=None,
        redoc_url=None,
        openapi_url=None if hide_docs else "/openapi.json",
    )
    install_handlers(app)
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes)
    app.add_middleware(AccessLog)
    # Last added is outermost: the 413 and every early answer get the headers too.
    app.add_middleware(SecurityHeaders)
    for module in (health, plans, jobs, batches, audits, maps, trains, tours, orders, vehicles, web):
        app.include_router(module.router)
    if hide_docs:
        guarded = [Depends(require_api_key)]

        @app.get("/openapi.json", dependencies=guarded, include_in_schema=False)
        async def openapi() -> JSONResponse:
            return JSONResponse(app.openapi())
    else:
        web.add_docs(app)
    app.mount("/static", StaticFiles(directory=web.STATIC), name="static")
    return app
