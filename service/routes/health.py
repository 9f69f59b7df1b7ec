"""``GET /health``: liveness, the planning pool's real state and the data dir's free space."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from trailerplan.service.deps import RuntimeDep
from trailerplan.service.routes.vehicles import link_view
from trailerplan.service.schemas import DiskOut, HealthOut, PoolOut

router = APIRouter(tags=["health"])


@router.get(
    "/health",
    response_model=HealthOut,
    summary="Liveness, the planning pool's state and free disk (503 while degraded)",
    responses={
        503: {
            "model": HealthOut,
            "description": "degraded: workers still starting, a worker that died being replaced, "
            "or the disk low",
        }
    },
)
async def health(rt: RuntimeDep) -> JSONResponse:
    """The pool's state, workers, restarts and queue, the vehicle link's, and the disk's free bytes.

    Never behind the API key.
    """
    state = rt.pool.state
    link = rt.dispatcher.stats() if rt.dispatcher is not None else None
    free = rt.store.free_bytes()  # one statvfs: microseconds, fine on the loop
    low = free < rt.store.min_free_bytes
    out = HealthOut(
        status="ok" if state == "ok" and not low else "degraded",
        pool=PoolOut(
            state=state if state in ("ok", "starting") else "rebuilding",
            workers=rt.settings.workers,
            worker_pids=rt.pool.pids(),
            restarts=rt.pool.restarts,
            in_flight=rt.in_flight,
            queue_size=rt.settings.queue_size,
        ),
        vehicle_link=link_view(link) if link is not None else None,
        disk=DiskOut(state="low" if low else "ok", free_bytes=free, min_free_bytes=rt.store.min_free_bytes),
    )
    return JSONResponse(out.model_dump(), status_code=200 if out.status == "ok" else 503)
