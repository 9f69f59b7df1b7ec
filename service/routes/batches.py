"""``/batches``: a fleet's missions over HTTP, run by the same code as ``trailerplan batch``."""

from __future__ import annotations

import asyncio
import json
import threading
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from typing import Any

from fastapi import APIRouter, Body, Depends, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse

from trailerplan.fleet.batch import Fleet, FleetError, MissionRunner, fleet_from_doc, run_batch
from trailerplan.fleet.jobs import JobOutcome, PlanJob, run_plan_job
from trailerplan.render.report import report_policy
from trailerplan.service.deps import Answered, RuntimeDep, idempotent, require_api_key
from trailerplan.service.errors import Conflict, QueueFull, request_id
from trailerplan.service.pool import WorkerDied
from trailerplan.service.routes.plans import GeoJSONResponse
from trailerplan.service.schemas import BatchOut, FeatureCollectionOut
from trailerplan.service.tasks import BatchTask

router = APIRouter(prefix="/batches", tags=["batches"], dependencies=[Depends(require_api_key)])

_FLEET_EXAMPLE = {
    "map": "demo-warehouse",
    "trains": {
        "t3": {
            "tractor": {"kind": "car", "min_turning_radius": 1.2, "front": 0.6, "rear": 0.2, "width": 0.6},
            "trailers": [],
        }
    },
    "missions": [{"id": "dock-run", "train": "t3", "start": [6.0, 2.2, 0.0], "goal": [33.0, 8.2, 0.0]}],
    "defaults": {"time_limit": 5, "seed": 1},
}


def pool_runner(rt: Any, loop: asyncio.AbstractEventLoop, stop: threading.Event) -> MissionRunner:
    """Missions on the server's own pool, as many at once as it has workers (run from a thread)."""

    async def one(job: PlanJob) -> JobOutcome:
        try:
            outcome: JobOutcome = await rt.pool.run(run_plan_job, job)
        except WorkerDied as exc:
            outcome = JobOutcome.worker_died(str(exc))
        return outcome

    def run(jobs: Sequence[tuple[str, PlanJob]]) -> Iterator[tuple[str, JobOutcome]]:
        waiting = list(jobs)
        running: dict[Future[JobOutcome], str] = {}
        while waiting or running:
            while waiting and len(running) < rt.settings.workers and not stop.is_set():
                ident, job = waiting.pop(0)
                running[asyncio.run_coroutine_threadsafe(one(job), loop)] = ident
            if not running:
                return  # stopped: the rest stay pending
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in done:
                yield running.pop(fut), fut.result()

    return run


async def _run(rt: Any, task: BatchTask, fleet: Fleet) -> None:
    """Plan every mission in the pool with the batch runner the CLI uses, the summary growing."""
    task.status = "running"
    stop = threading.Event()
    runner = pool_runner(rt, asyncio.get_running_loop(), stop)

    def progress(_line: str) -> None:
        task.done += 1

    try:
        await run_in_threadpool(run_batch, fleet, task.folder, runner, progress=progress, partial=True)
        task.status = "done"
    except asyncio.CancelledError:
        stop.set()  # the thread ends once the missions on the workers are back
        task.status = "cancelled"
        raise
    except Exception as exc:  # recorded on the batch; the server goes on
        task.status, task.error = "failed", f"{type(exc).__name__}: {exc}"
    finally:
        task.finished = time.time()


@router.post(
    "",
    status_code=202,
    response_model=BatchOut,
    summary="Plan a fleet's missions (the fleet file's schema, as JSON)",
    responses={
        202: {"headers": {"Location": {"description": "/batches/{id}", "schema": {"type": "string"}}}}
    },
)
async def post_batch(
    request: Request,
    rt: RuntimeDep,
    fleet_doc: dict[str, Any] = Body(..., examples=[_FLEET_EXAMPLE]),  # noqa: B008
) -> Any:
    """Validate the fleet at once (422 lists every problem), then plan it in the background.

    Over HTTP the map must be bundled and every train an inline spec.
    """

    async def start() -> tuple[int, dict[str, Any]]:
        running = sum(t.finished is None for t in rt.tasks.batches.values())
        if running >= rt.settings.max_running_batches:
            raise QueueFull(f"{running} batches are planning (limit {rt.settings.max_running_batches})")
        try:
            fleet = await run_in_threadpool(
                fleet_from_doc, fleet_doc, "fleet", None, rt.settings.max_batch_missions
            )
        except FleetError as exc:
            rid = request_id(request)
            items = [
                {"field": p.split(": ", 1)[0], "message": p.split(": ", 1)[-1], "request_id": rid}
                for p in exc.problems
            ]
            raise Answered(JSONResponse({"detail": items}, status_code=422)) from None
        ident = rt.tasks.new_id()
        task = BatchTask(ident, rt.settings.data_dir / "batches" / ident, len(fleet.missions))
        rt.tasks.add_batch(task)
        task.task = asyncio.ensure_future(_run(rt, task, fleet))
        return 202, {"batch_id": ident}

    try:
        code, ref = await idempotent(request, rt, "batches", fleet_doc, start)
    except Answered as bad:
        return bad.response
    task = rt.tasks.batch(ref["batch_id"])
    return JSONResponse(task.view(), status_code=code, headers={"Location": f"/batches/{task.id}"})


@router.get("/{batch_id}", response_model=BatchOut, summary="A batch: status and the summary so far")
def get_batch(batch_id: str, rt: RuntimeDep) -> Any:
    """Per-mission status (``pending`` until planned), conflicts among the finished ones."""
    return rt.tasks.batch(batch_id).view()


@router.get(
    "/{batch_id}/footprints.geojson",
    response_model=FeatureCollectionOut,
    response_class=GeoJSONResponse,
    summary="Every finished mission's footprint (GeoJSON, local metres)",
)
def get_batch_footprints(batch_id: str, rt: RuntimeDep) -> Any:
    """The batch's ``footprints.geojson``, as far as it has got."""
    path = rt.tasks.batch(batch_id).folder / "footprints.geojson"
    if not path.exists():
        raise Conflict("no mission has finished yet; retry", retry_after=1)
    return json.loads(path.read_text())


@router.get(
    "/{batch_id}/report.html",
    summary="The batch's report page (once it is done)",
    response_class=FileResponse,
    responses={200: {"content": {"text/html": {}}}},
)
def get_batch_report(batch_id: str, rt: RuntimeDep) -> FileResponse:
    """The self-contained report ``trailerplan batch`` writes; 409 until the batch is done."""
    task = rt.tasks.batch(batch_id)
    path = task.folder / "report.html"
    if task.status != "done" or not path.exists():
        raise Conflict(f"the batch is {task.status}; the report comes when it is done", retry_after=2)
    # The page's own policy (its inline scripts by hash), from the file's <meta> tag.
    policy = report_policy(path.read_text(encoding="utf-8"))
    return FileResponse(path, media_type="text/html", headers={"Content-Security-Policy": policy})
