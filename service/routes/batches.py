"""``/batches``: a fleet's missions over HTTP, run by the same code as ``trailerplan batch``."""

from __future__ import annotations

import asyncio
import json
import logging
import threading
import time
from collections.abc import Callable, Coroutine, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from pathlib import Path
from typing import Any, TypeVar

from fastapi import APIRouter, Body, Depends, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse

from trailerplan.fleet.batch import Fleet, FleetError, MissionRunner, TourRunner, fleet_from_doc, run_batch
from trailerplan.fleet.jobs import JobOutcome, PlanJob, run_plan_job
from trailerplan.fleet.milkrun import TourJob, TourOutcome, run_tour_job
from trailerplan.render.report import report_policy
from trailerplan.service.deps import (
    SHUTDOWN_REASON,
    Answered,
    Runtime,
    RuntimeDep,
    Ticket,
    idempotent,
    require_api_key,
)
from trailerplan.service.durable import LocalWork, finish
from trailerplan.service.errors import Conflict, QueueFull, request_id, safe_text
from trailerplan.service.pool import Control, WorkerDied
from trailerplan.service.routes.plans import GeoJSONResponse
from trailerplan.service.schemas import BatchOut, FeatureCollectionOut
from trailerplan.service.storage import WorkRow, is_disk_full
from trailerplan.service.tasks import FINAL, BatchTask, batch_row_view

router = APIRouter(prefix="/batches", tags=["batches"], dependencies=[Depends(require_api_key)])
log = logging.getLogger("trailerplan.service")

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


# A batch's 422 lists at most this many problems (each message cut), so its answer stays small.
MAX_PROBLEMS_SHOWN = 100
_MAX_MESSAGE = 500
# How often a mission waiting for a worker looks whether its batch was cancelled (s).
_STOP_POLL_S = 0.1


J = TypeVar("J")
R = TypeVar("R")


def _feed(
    loop: asyncio.AbstractEventLoop,
    one: Callable[[J], Coroutine[Any, Any, R]],
    width: int,
    stop: threading.Event | Control,
) -> Callable[[Sequence[tuple[str, J]]], Iterator[tuple[str, R]]]:
    """A runner (for run_batch, from a thread) that keeps ``width`` jobs going through ``one`` on the loop."""

    def run(jobs: Sequence[tuple[str, J]]) -> Iterator[tuple[str, R]]:
        waiting = list(jobs)
        running: dict[Future[R], str] = {}
        while waiting or running:
            while waiting and len(running) < width and not stop.is_set():
                ident, job = waiting.pop(0)
                running[asyncio.run_coroutine_threadsafe(one(job), loop)] = ident
            if not running:
                return  # stopped: the rest stay pending
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in done:
                yield running.pop(fut), fut.result()

    return run


def _pool_runner(rt: Any, loop: asyncio.AbstractEventLoop, task: BatchTask, width: int) -> MissionRunner:
    """Missions on the server's own pool, ``width`` at once, behind every plan (run from a thread).

    ``width`` is the number of queue places the batch holds; its missions go to the
    pool as background work, so a plan waits for at most one running mission per
    worker, never for the batch. Once the batch is cancelled no mission starts, and
    the running ones are cancelled through ``task.cancel``: they come back
    ``cancelled`` and stay pending.
    """

    async def one(job: PlanJob) -> JobOutcome:
        run = asyncio.ensure_future(rt.pool.run(run_plan_job, job, task.cancel, None, background=True))
        while not run.done():
            await asyncio.wait({run}, timeout=_STOP_POLL_S)
            if task.cancel.is_set() and not run.done():
                # Still waiting for a worker (behind plans, or another batch): no worker takes it
                # now. On a worker already: it stops at the cancel event within about 50 ms.
                run.cancel()
                return JobOutcome("cancelled")
        try:
            outcome: JobOutcome = run.result()
        except WorkerDied as exc:
            return JobOutcome.worker_died(str(exc))
        if task.cancel.is_set() and not outcome.solved:
            return JobOutcome("cancelled")  # cut short by the cancel: not planned, stays pending
        return outcome

    return _feed(loop, one, width, task.cancel)


def _tour_runner(rt: Any, loop: asyncio.AbstractEventLoop, task: BatchTask, width: int) -> TourRunner:
    """A batch's tours on the server's pool, ``width`` at once, as background work (run from a thread).

    A tour is one drive, planned leg after leg in one worker: once the batch is
    cancelled no tour starts, and one waiting for a worker is dropped (it stays pending).
    """

    async def one(job: TourJob) -> TourOutcome:
        run = asyncio.ensure_future(rt.pool.run(run_tour_job, job, background=True))
        while not run.done():
            await asyncio.wait({run}, timeout=_STOP_POLL_S)
            if task.cancel.is_set() and not run.done():
                run.cancel()
                return TourOutcome("no_path", reason="cancelled")  # dropped by run_batch: stays pending
        try:
            outcome: TourOutcome = run.result()
        except WorkerDied as exc:
            return TourOutcome("no_path", reason=f"the worker planning it died: {exc}")
        return outcome

    return _feed(loop, one, width, task.cancel)


def pool_runner(rt: Any, loop: asyncio.AbstractEventLoop, stop: threading.Event) -> MissionRunner:
    """Pairs or legs on the server's own pool (a matrix's, a tour's), one per worker at once (from a thread).

    Stopped through ``stop``: no more start, the rest are not planned.
    """

    async def one(job: PlanJob) -> JobOutcome:
        try:
            # Background work, as a batch's: a plan never waits behind a matrix or a tour's pairs.
            outcome: JobOutcome = await rt.pool.run(run_plan_job, job, None, None, background=True)
        except WorkerDied as exc:
            outcome = JobOutcome.worker_died(str(exc))
        return outcome

    return _feed(loop, one, rt.settings.workers, stop)


async def _run(rt: Runtime, task: BatchTask, fleet: Fleet, ticket: Ticket) -> None:
    """Plan every mission in the pool with the batch runner the CLI uses, the summary growing.

    Resumable: a mission whose record is in the folder with the same inputs is kept
    (run_batch), so a batch taken up again after a restart plans only the rest.
    """
    task.status = "running"
    loop = asyncio.get_running_loop()
    runner = _pool_runner(rt, loop, task, ticket.count)
    tours = _tour_runner(rt, loop, task, ticket.count)

    def progress(_line: str) -> None:
        task.done += 1

    try:
        await run_in_threadpool(lambda: rt.store.update_work(task.id, status="running"))
        await run_in_threadpool(
            run_batch,
            fleet,
            task.folder,
            runner,
            progress=progress,
            partial=True,
            tour_runner=tours,
            should_stop=task.cancel.is_set,
        )
        if task.cancel.reason == SHUTDOWN_REASON:
            task.status, task.reason = "interrupted", SHUTDOWN_REASON
        else:
            task.status = "cancelled" if task.cancel.is_set() else "done"
    except asyncio.CancelledError:
        _stop(task)  # the thread ends once the missions on the workers are back
        task.status, task.reason = "interrupted", SHUTDOWN_REASON
        raise
    except Exception as exc:  # recorded on the batch; the server goes on
        task.status = "failed"
        if is_disk_full(exc):
            task.error = "the server's disk is full: the batch's files could not be written"
        else:
            # The text of an exception may hold server paths or the client's values: the log has it.
            log.exception("batch %s failed", task.id)
            task.error = f"internal error; the server's log has the details (batch {task.id})"
    finally:
        ticket.release()
        done = {"done": task.done, "missions": task.total}
        await asyncio.shield(finish(rt, task.id, task.status, {"error": task.error}, task.reason, done))
        task.finished = time.time()


def start(rt: Runtime, ident: str, fleet: Fleet, ticket: Ticket, row: WorkRow | None = None) -> BatchTask:
    """Run a batch whose row is stored (a new one, or an interrupted one taken up again: ``row``)."""
    task = BatchTask(ident, folder(rt, ident), len(fleet.entries), cancel=rt.control())
    if row is not None:
        task.created, task.reason = row.created, row.reason
    rt.tasks.add_batch(task)
    rt.supervisor.add(
        ident, LocalWork("batch", lambda: _stop(task), lambda: {"done": task.done, "missions": task.total})
    )
    task.task = asyncio.ensure_future(_run(rt, task, fleet, ticket))
    return task


def folder(rt: Runtime, ident: str) -> Path:
    """Where a batch's files are: ``data_dir/batches/ID``."""
    return rt.settings.data_dir / "batches" / ident


def _width(rt: Runtime, fleet: Fleet) -> int:
    """Queue places a batch holds: its missions, at most one per worker."""
    return max(1, min(len(fleet.entries), rt.settings.workers, rt.settings.queue_size))


async def resume(rt: Runtime, row: WorkRow) -> bool:
    """Take an interrupted batch up again (``requeue_interrupted``); ``False``: no places free yet.

    Its finished missions are kept from its folder, the rest planned.
    """
    try:
        fleet = await run_in_threadpool(fleet_from_doc, row.request, "fleet", None, rt.admission)
    except FleetError as exc:
        await finish(rt, row.id, "failed", {"error": f"its fleet no longer holds: {exc}"[:500]}, row.reason)
        return True
    try:
        ticket = rt.slots.take(_width(rt, fleet))
    except QueueFull:
        return False
    start(rt, row.id, fleet, ticket, row)
    return True


def _stop(task: BatchTask) -> None:
    task.cancel.set()


def _problems_answer(exc: FleetError, rid: str) -> JSONResponse:
    """The 422 of an invalid fleet: every problem named by its field, the whole answer bounded."""
    shown = exc.problems[:MAX_PROBLEMS_SHOWN]
    items = [
        {"field": p.field, "message": safe_text(p.message)[:_MAX_MESSAGE], "request_id": rid} for p in shown
    ]
    if len(exc.problems) > len(shown):
        more = len(exc.problems) - len(shown)
        items.append({"field": None, "message": f"and {more} more problems", "request_id": rid})
    return JSONResponse({"detail": items}, status_code=422)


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

    The fleet may hold ``tours`` beside its ``missions`` (each a ``POST /tours`` tour with
    an ``id``, a ``train`` of the fleet's, ``depart_at`` and ``priority``): each is planned
    as one drive on a worker, and its dwells count in the conflicts in time.

    Over HTTP the map must be bundled and every train an inline spec. Every mission is
    admitted as ``POST /plan`` is: the server's time limits and train limits. The batch
    holds places in the one planning queue (as many as it runs at once: its missions,
    at most one per worker), and is refused with a 503 when they are not free.
    """

    async def produce() -> tuple[int, dict[str, Any]]:
        running = sum(t.finished is None for t in rt.tasks.batches.values())
        if running >= rt.settings.max_running_batches:
            raise QueueFull(f"{running} batches are planning (limit {rt.settings.max_running_batches})")
        try:
            fleet = await run_in_threadpool(fleet_from_doc, fleet_doc, "fleet", None, rt.admission)
        except FleetError as exc:
            raise Answered(_problems_answer(exc, request_id(request))) from None
        rt.require_space()
        ticket = rt.slots.take(_width(rt, fleet))
        try:
            ident = rt.tasks.new_id()
            await run_in_threadpool(rt.store.add_work, "batch", ident, rt.settings.replica_id, fleet_doc)
        except BaseException:
            ticket.release()  # the batch never started: its places are free again
            raise
        start(rt, ident, fleet, ticket)
        return 202, {"batch_id": ident}

    try:
        code, ref = await idempotent(request, rt, "batches", fleet_doc, produce)
    except Answered as bad:
        return bad.response
    view = await batch_view(rt, ref["batch_id"])
    return JSONResponse(view, status_code=code, headers={"Location": f"/batches/{view['id']}"})


async def batch_view(rt: Runtime, ident: str) -> dict[str, Any]:
    """The batch as it runs here, else as its row says (its files in this data dir).

    Raises:
        NotFound: no such batch.
    """
    return await rt.work_view(
        "batch", ident, rt.tasks.batches, lambda row: batch_row_view(row, folder(rt, ident))
    )


@router.delete("/{batch_id}", response_model=BatchOut, summary="Cancel a batch")
async def delete_batch(batch_id: str, rt: RuntimeDep) -> Any:
    """Cancel a queued or running batch: no further mission starts, the running ones stop.

    Missions not planned stay ``pending``; the batch ends ``cancelled`` with the summary
    of what it finished. A finished batch stays as it is.
    """
    task = rt.tasks.batches.get(batch_id)
    if task is None:
        # On another replica (or not running): asked through the store, answered from the row.
        if await run_in_threadpool(rt.store.request_cancel, batch_id):
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline:
                view = await batch_view(rt, batch_id)
                if view["status"] in FINAL:
                    return view
                await asyncio.sleep(0.25)
        return await batch_view(rt, batch_id)
    if task.finished is None:
        _stop(task)
        if task.task is not None:
            # Wait for the running missions to let go (within about 50 ms each), so that the
            # answer, and /health, show the batch's places free.
            await asyncio.wait({task.task}, timeout=10.0)
    return await run_in_threadpool(task.view)


@router.get("/{batch_id}", response_model=BatchOut, summary="A batch: status and the summary so far")
async def get_batch(batch_id: str, rt: RuntimeDep) -> Any:
    """Per-mission status (``pending`` until planned), conflicts among the finished ones.

    ``interrupted`` when the server stopped while it ran; with
    ``TRAILERPLAN_REQUEUE_INTERRUPTED`` it resumes after the restart, its finished missions kept.
    """
    return await batch_view(rt, batch_id)


@router.get(
    "/{batch_id}/footprints.geojson",
    response_model=FeatureCollectionOut,
    response_class=GeoJSONResponse,
    summary="Every finished mission's footprint (GeoJSON, local metres)",
)
def get_batch_footprints(batch_id: str, rt: RuntimeDep) -> Any:
    """The batch's ``footprints.geojson``, as far as it has got."""
    rt.store.work(batch_id, "batch")  # a 404 for an unknown batch
    path = folder(rt, batch_id) / "footprints.geojson"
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
    status = rt.store.work(batch_id, "batch").status
    path = folder(rt, batch_id) / "report.html"
    if status != "done" or not path.exists():
        raise Conflict(f"the batch is {status}; the report comes when it is done", retry_after=2)
    # The page's own policy (its inline scripts by hash), from the file's <meta> tag.
    policy = report_policy(path.read_text(encoding="utf-8"))
    return FileResponse(path, media_type="text/html", headers={"Content-Security-Policy": policy})
