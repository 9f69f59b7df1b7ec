"""``GET /health``: liveness and the planning pool's real state."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from trailerplan.service.deps import RuntimeDep
from trailerplan.service.routes.vehicles import link_view
from trailerplan.service.schemas import HealthOut, PoolOut

router = APIRouter(tags=["health"])


@router.get(
    "/health",
    response_model=HealthOut,
    summary="Liveness and the planning pool's state (503 while it is rebuilt)",
    responses={503: {"model": HealthOut, "description": "the pool is being rebuilt after a worker died"}},
)
async def health(rt: RuntimeDep) -> JSONResponse:
    """The pool's state, workers, restarts and queue, and the vehicle link's; never behind the API key."""
    state = rt.pool.state
    link = rt.dispatcher.stats() if rt.dispatcher is not None else None
    out = HealthOut(
        status="ok" if state == "ok" else "degraded",
        pool=PoolOut(
            state="ok" if state == "ok" else "rebuilding",
            workers=rt.settings.workers,
            worker_pids=rt.pool.pids(),
            restarts=rt.pool.restarts,
            in_flight=rt.in_flight,
            queue_size=rt.settings.queue_size,
        ),
        vehicle_link=link_view(link) if link is not None else None,
    )
    return JSONResponse(out.model_dump(), status_code=200 if state == "ok" else 503)
