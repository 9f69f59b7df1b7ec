"""``/jobs``: planning without holding the request open, with progress, events and cancelling.

A job is a row in the store (service/durable.py) from before its 202 to its
end, so that it is answered after a restart (``interrupted``, or planned again
with ``requeue_interrupted``) and through any replica: ``GET``, the event
stream and ``DELETE`` work on a job that runs on another replica sharing the
database.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from collections.abc import AsyncIterator
from typing import Any

from fastapi import APIRouter, Depends, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, StreamingResponse

from trailerplan.errors import InvalidInputError, error_info
from trailerplan.fleet.jobs import JobOutcome, PlanJob, run_plan_job
from trailerplan.service.deps import SHUTDOWN_REASON, Runtime, RuntimeDep, Ticket, idempotent, require_api_key
from trailerplan.service.durable import LocalWork, finish
from trailerplan.service.errors import QueueFull
from trailerplan.service.pool import WorkerDied
from trailerplan.service.schemas import JobOut, PlanRequest
from trailerplan.service.storage import NotFound, StorageFull, WorkRow, is_disk_full
from trailerplan.service.tasks import FINAL, PlanTask, job_row_view

router = APIRouter(prefix="/jobs", tags=["jobs"], dependencies=[Depends(require_api_key)])
log = logging.getLogger("trailerplan.service")

# How often the event stream looks at a job (s).
EVENT_PERIOD_S = 0.25
# Longest a DELETE waits for the job to let go (s): here, or on the replica running it.
_CANCEL_WAIT_S = 5.0


async def _run(rt: Runtime, task: PlanTask, ticket: Ticket) -> None:
    """Plan a job in the pool and record how it ended (always: a job never stays ``running``)."""
    try:
        outcome: JobOutcome = await rt.pool.run(run_plan_job, task.job, task.cancel, task.cancel)
        if task.cancel.reason == SHUTDOWN_REASON:
            task.status, task.reason = "interrupted", SHUTDOWN_REASON
        elif outcome.status == "cancelled" or task.cancel.is_set():
            task.status = "cancelled"
        elif outcome.document is not None:
            task.plan_id = await rt.store_plan(outcome.document)
            task.status = outcome.status
        else:
            assert outcome.error is not None  # invalid or failed
            task.status, task.error = "error", outcome.error.as_dict()
    except asyncio.CancelledError:
        # Stopped with the server past its grace period: the row says so, for the restart.
        task.status, task.reason = "interrupted", SHUTDOWN_REASON
        raise
    except (WorkerDied, InvalidInputError) as exc:
        task.status = "error"
        task.error = (
            error_info(exc).as_dict()
            if isinstance(exc, InvalidInputError)
            else {"message": str(exc), "field": None}
        )
    except Exception as exc:  # the plan could not be stored (a full disk), or worse: said, not hidden
        task.status = "error"
        if is_disk_full(exc):
            task.error = {"message": "the server's disk is full: the plan could not be stored", "field": None}
        else:
            log.exception("job %s failed", task.id)
            task.error = {"message": "internal error; the log has the details", "field": None}
    finally:
        ticket.release()
        # The row first: once the job is seen finished here, another replica sees the same.
        await asyncio.shield(
            finish(rt, task.id, task.status, task.result(), task.reason, dict(task.cancel.progress))
        )
        task.finished = time.time()


def start(rt: Runtime, ident: str, job: PlanJob, ticket: Ticket, row: WorkRow | None = None) -> PlanTask:
    """Run a job whose row is stored (a new one, or an interrupted one taken up again: ``row``)."""
    task = PlanTask(ident, job, rt.control())
    if row is not None:
        task.created, task.reason = row.created, row.reason
    rt.tasks.add_job(task)
    rt.supervisor.add(
        ident,
        LocalWork(
            "job", task.cancel.set, lambda: dict(task.cancel.progress), lambda: bool(task.cancel.progress)
        ),
    )
    task.task = asyncio.ensure_future(_run(rt, task, ticket))
    return task


@router.post(
    "",
    status_code=202,
    response_model=JobOut,
    summary="Start planning; poll the job, or follow its events",
    responses={202: {"headers": {"Location": {"description": "/jobs/{id}", "schema": {"type": "string"}}}}},
)
async def post_job(req: PlanRequest, request: Request, rt: RuntimeDep) -> Any:
    """Queue a plan (same body as ``POST /plan``); answers at once with the job and its ``Location``.

    The job is stored before the answer: a retry with the same ``Idempotency-Key`` gets it,
    after a restart too.
    """
    body = req.model_dump(mode="json")

    async def produce() -> tuple[int, dict[str, Any]]:
        job, ticket = rt.job_for(req)
        try:
            ident = rt.tasks.new_id()
            await run_in_threadpool(rt.store.add_work, "job", ident, rt.settings.replica_id, body)
        except BaseException:
            ticket.release()  # the job never started: its place is free again
            raise
        start(rt, ident, job, ticket)
        return 202, {"job_id": ident}

    code, ref = await idempotent(request, rt, "jobs", body, produce)
    view = await job_view(rt, ref["job_id"])
    return JSONResponse(view, status_code=code, headers={"Location": f"/jobs/{view['id']}"})


async def job_view(rt: Runtime, ident: str) -> dict[str, Any]:
    """The job as it runs here, else as its row says.

    Raises:
        NotFound: no such job.
    """
    return await rt.work_view("job", ident, rt.tasks.jobs, job_row_view)


@router.get("/{job_id}", response_model=JobOut, summary="A job: its status, progress and result")
async def get_job(job_id: str, rt: RuntimeDep) -> Any:
    """``queued``, ``running``, then ``solved``, ``no_path``, ``error``, ``cancelled`` or ``interrupted``.

    ``interrupted``: the server stopped while it ran (``reason`` says so); with
    ``TRAILERPLAN_REQUEUE_INTERRUPTED`` it is planned again from its request after the restart.
    """
    return await job_view(rt, job_id)


@router.delete("/{job_id}", response_model=JobOut, summary="Cancel a job")
async def delete_job(job_id: str, rt: RuntimeDep) -> Any:
    """Cancel a queued or running job; its worker is free within about 50 ms. A finished job stays.

    A job running on another replica is cancelled through the store: that replica
    sees the request within a quarter of a second.
    """
    task = rt.tasks.jobs.get(job_id)
    if task is not None:
        if task.status not in FINAL:
            task.cancel.set()
            if task.task is not None:
                # Wait for the worker to let go, so the answer (and /health) shows it free.
                await asyncio.wait({task.task}, timeout=_CANCEL_WAIT_S)
        return task.view()
    if not await run_in_threadpool(rt.store.request_cancel, job_id):
        return await job_view(rt, job_id)  # finished already (or NotFound)
    deadline = time.monotonic() + _CANCEL_WAIT_S
    while True:
        view = await job_view(rt, job_id)
        if view["status"] in FINAL or time.monotonic() > deadline:
            return view
        await asyncio.sleep(EVENT_PERIOD_S)


@router.get(
    "/{job_id}/events",
    summary="The job's progress as server-sent events, until it ends",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/event-stream": {"schema": {"type": "string"}}}}},
)
async def job_events(job_id: str, request: Request, rt: RuntimeDep) -> StreamingResponse:
    """``event: progress`` with the job whenever it changes, then one ``event: end`` with its final state."""
    await job_view(rt, job_id)  # a 404 now, not inside the stream

    async def stream() -> AsyncIterator[str]:
        last = None
        while True:
            try:
                view = await job_view(rt, job_id)
            except NotFound:
                return  # deleted meanwhile
            finished = view["status"] in FINAL
            if finished:
                yield f"event: end\ndata: {json.dumps(view)}\n\n"
                return
            shown = json.dumps({k: view[k] for k in ("status", "progress")})
            if shown != last:
                last = shown
                yield f"event: progress\ndata: {json.dumps(view)}\n\n"
            if await request.is_disconnected():
                return
            if rt.draining:
                # The server stops: end the stream now, so that it does not hold the shutdown
                # up; a client follows the job again elsewhere (or polls it).
                return
            await asyncio.sleep(EVENT_PERIOD_S)

    return StreamingResponse(stream(), media_type="text/event-stream", headers={"Cache-Control": "no-store"})


async def resume(rt: Runtime, row: WorkRow) -> bool:
    """Plan an interrupted job again from its request (``requeue_interrupted``); ``False``: no place yet.

    A request that is no longer valid (its stored train or map deleted since) ends the job ``error``.
    """
    try:
        req = PlanRequest.model_validate(row.request)
        job, ticket = rt.job_for(req)  # on the loop: the queue's places are counted there
    except (QueueFull, StorageFull):
        return False  # tried again shortly: no place in the queue, or no room on the disk yet
    except (InvalidInputError, NotFound, ValueError) as exc:
        error = (
            error_info(exc).as_dict()
            if isinstance(exc, InvalidInputError)
            else {"message": f"its request no longer holds: {exc}"[:500], "field": None}
        )
        await finish(rt, row.id, "error", {"plan_id": None, "error": error}, row.reason)
        return True
    start(rt, row.id, job, ticket, row)
    return True
