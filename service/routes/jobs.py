"""``/jobs``: planning without holding the request open, with progress, events and cancelling."""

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
from trailerplan.fleet.jobs import JobOutcome, run_plan_job
from trailerplan.service.deps import SHUTDOWN_REASON, RuntimeDep, Ticket, idempotent, require_api_key
from trailerplan.service.pool import WorkerDied
from trailerplan.service.schemas import JobOut, PlanRequest
from trailerplan.service.storage import is_disk_full
from trailerplan.service.tasks import FINAL, PlanTask

router = APIRouter(prefix="/jobs", tags=["jobs"], dependencies=[Depends(require_api_key)])
log = logging.getLogger("trailerplan.service")

# How often the event stream looks at a job (s).
EVENT_PERIOD_S = 0.25


async def _run(rt: Any, task: PlanTask, ticket: Ticket) -> None:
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
        task.finished = time.time()


@router.post(
    "",
    status_code=202,
    response_model=JobOut,
    summary="Start planning; poll the job, or follow its events",
    responses={202: {"headers": {"Location": {"description": "/jobs/{id}", "schema": {"type": "string"}}}}},
)
async def post_job(req: PlanRequest, request: Request, rt: RuntimeDep) -> Any:
    """Queue a plan (same body as ``POST /plan``); answers at once with the job and its ``Location``."""

    async def start() -> tuple[int, dict[str, Any]]:
        job, ticket = rt.job_for(req)
        try:
            task = PlanTask(rt.tasks.new_id(), job, rt.control())
        except BaseException:
            ticket.release()  # the job never started: its place is free again
            raise
        rt.tasks.add_job(task)
        task.task = asyncio.ensure_future(_run(rt, task, ticket))
        return 202, {"job_id": task.id}

    code, ref = await idempotent(request, rt, "jobs", req.model_dump(mode="json"), start)
    task = rt.tasks.job(ref["job_id"])
    return JSONResponse(task.view(), status_code=code, headers={"Location": f"/jobs/{task.id}"})


@router.get("/{job_id}", response_model=JobOut, summary="A job: its status, progress and result")
def get_job(job_id: str, rt: RuntimeDep) -> Any:
    """``queued``, ``running``, then ``solved``, ``no_path``, ``error`` or ``cancelled``."""
    return rt.tasks.job(job_id).view()


@router.delete("/{job_id}", response_model=JobOut, summary="Cancel a job")
async def delete_job(job_id: str, rt: RuntimeDep) -> Any:
    """Cancel a queued or running job; its worker is free within about 50 ms. A finished job stays."""
    task = rt.tasks.job(job_id)
    if task.status not in FINAL:
        task.cancel.set()
        if task.task is not None:
            # Wait for the worker to let go, so the answer (and /health) shows it free.
            await asyncio.wait({task.task}, timeout=5.0)
    return task.view()


@router.get(
    "/{job_id}/events",
    summary="The job's progress as server-sent events, until it ends",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/event-stream": {"schema": {"type": "string"}}}}},
)
async def job_events(job_id: str, request: Request, rt: RuntimeDep) -> StreamingResponse:
    """``event: progress`` with the job whenever it changes, then one ``event: end`` with its final state."""
    task = rt.tasks.job(job_id)

    async def stream() -> AsyncIterator[str]:
        last = None
        while True:
            view = await run_in_threadpool(task.view)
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
