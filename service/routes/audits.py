"""``/audits``: a route network's audit over HTTP, run by the same code as ``trailerplan audit``.

``POST /audits`` validates the map, the train and the route graph at once
(422 naming the field, or the graph's feature), answers 202 with a
``Location``, and checks every move in the server's supervised pool, as many
at once as it has workers, never on the event loop. ``GET /audits/{id}``
shows the progress, then the summary; the results are the files
``trailerplan audit`` writes, served from ``data_dir/audits/ID/``.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Depends, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse

from trailerplan.errors import InvalidInputError, InvalidRequestError
from trailerplan.fleet.audit import (
    AuditOptions,
    MoveResult,
    MoveRunner,
    MoveTask,
    check_move,
    count_moves,
    run_audit,
    write_audit,
)
from trailerplan.kinematics.train import Train
from trailerplan.maps import refs as maprefs
from trailerplan.maps.bundled import route_graph_path
from trailerplan.maps.refs import load_map_ref
from trailerplan.maps.routegraph import RouteGraph, load_route_graph, route_graph_from_doc
from trailerplan.service.deps import SHUTDOWN_REASON, Runtime, RuntimeDep, idempotent, require_api_key
from trailerplan.service.durable import LocalWork, finish
from trailerplan.service.errors import Conflict, QueueFull
from trailerplan.service.schemas import AuditOut, AuditRequest, ErrorBody
from trailerplan.service.storage import NotFound, WorkRow
from trailerplan.service.tasks import AuditTask, audit_row_view

router = APIRouter(prefix="/audits", tags=["audits"], dependencies=[Depends(require_api_key)])

# What each result file is served as.
_RESULTS = {
    "audit.json": "application/json",
    "audit.csv": "text/csv",
    "audit.geojson": "application/geo+json",
    "report.html": "text/html",
}


def _pool_runner(rt: Any, loop: asyncio.AbstractEventLoop, stop: threading.Event) -> MoveRunner:
    """Moves on the server's own pool, as many at once as it has workers (run from a thread)."""

    def run(tasks: Sequence[MoveTask]) -> Iterator[tuple[int, MoveResult]]:
        waiting = list(enumerate(tasks))
        running: dict[Future[MoveResult], int] = {}
        while waiting or running:
            while waiting and len(running) < rt.settings.workers and not stop.is_set():
                k, task = waiting.pop(0)
                running[asyncio.run_coroutine_threadsafe(rt.pool.run(check_move, task), loop)] = k
            if not running:
                return  # stopped: the rest are not checked
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in done:
                yield running.pop(fut), fut.result()

    return run


def _inputs(rt: Any, req: AuditRequest) -> tuple[maprefs.MapRef, Train, RouteGraph, AuditOptions, int]:
    """The domain values of a request, every one checked (and the map loaded once) before any work.

    Raises:
        InvalidInputError: naming the field (a graph's problems as ``graph.features[K]...``).
        NotFound: an unknown map or train id.
    """
    map_ref = rt.map_ref(req.map)
    train = rt.train(req.train)
    options = AuditOptions(**req.options.model_dump())
    if options.fallback_time_s > rt.settings.max_time_limit:
        raise InvalidRequestError(
            f"must be at most {rt.settings.max_time_limit:g} s (this server's maximum)",
            field="options.fallback_time_s",
        )
    if req.graph is None:
        path = route_graph_path(map_ref.name) if isinstance(map_ref, maprefs.BundledMap) else None
        if path is None:
            raise InvalidRequestError("is required: the map ships no route graph of its own", field="graph")
        graph = load_route_graph(path)
    else:
        try:
            graph = route_graph_from_doc(req.graph, "graph")
        except InvalidInputError as exc:
            field = f"graph.{exc.field}" if exc.field else "graph"
            raise InvalidRequestError(exc.problem, field=field) from None
    edges, turns, _ = count_moves(graph, options.reversals)
    if edges + turns > rt.settings.max_audit_moves:
        raise InvalidRequestError(
            f"has {edges} edges and {turns} turns, over this server's limit of "
            f"{rt.settings.max_audit_moves} moves",
            field="graph",
        )
    load_map_ref(map_ref, rt.limits)  # an invalid map is refused now, not in the background
    return map_ref, train, graph, options, edges + turns


async def _run(
    rt: Runtime,
    task: AuditTask,
    map_ref: maprefs.MapRef,
    train: Train,
    graph: RouteGraph,
    options: AuditOptions,
) -> None:
    """Check every move in the pool with the audit the CLI runs, then write its results."""
    task.status = "running"
    stop = threading.Event()
    runner = _pool_runner(rt, asyncio.get_running_loop(), stop)

    def progress(done: int, _total: int) -> None:
        task.done = done

    try:
        await run_in_threadpool(lambda: rt.store.update_work(task.id, status="running"))
        audit = await run_in_threadpool(
            run_audit, map_ref, train, graph, options, runner, progress=progress, limits=rt.limits
        )
        await run_in_threadpool(write_audit, audit, task.folder)
        task.status = "done"
    except asyncio.CancelledError:
        stop.set()  # the thread ends once the moves on the workers are back
        # Cancelled by the client (DELETE through another replica), or cut by the shutdown.
        if rt.draining:
            task.status, task.reason = "interrupted", SHUTDOWN_REASON
        else:
            task.status = "cancelled"
        raise
    except Exception as exc:  # recorded on the audit; the server goes on
        task.status, task.error = "failed", f"{type(exc).__name__}: {exc}"
    finally:
        done = {"done": task.done, "moves": task.total}
        await asyncio.shield(finish(rt, task.id, task.status, {"error": task.error}, task.reason, done))
        task.finished = time.time()


def folder(rt: Runtime, ident: str) -> Path:
    """Where an audit's files are: ``data_dir/audits/ID``."""
    return rt.settings.data_dir / "audits" / ident


def start(rt: Runtime, ident: str, req: AuditRequest, inputs: Any, row: WorkRow | None = None) -> AuditTask:
    """Run an audit whose row is stored (a new one, or an interrupted one taken up again: ``row``)."""
    map_ref, train, graph, options, total = inputs
    task = AuditTask(ident, folder(rt, ident), total)
    if row is not None:
        task.created, task.reason = row.created, row.reason

    def cancel() -> None:
        if task.task is not None:
            task.task.cancel()

    rt.tasks.add_audit(task)
    rt.supervisor.add(ident, LocalWork("audit", cancel, lambda: {"done": task.done, "moves": task.total}))
    task.task = asyncio.ensure_future(_run(rt, task, map_ref, train, graph, options))
    return task


@router.post(
    "",
    status_code=202,
    response_model=AuditOut,
    summary="Audit a route network: every edge and turn driven by the train",
    responses={202: {"headers": {"Location": {"description": "/audits/{id}", "schema": {"type": "string"}}}}},
)
async def post_audit(req: AuditRequest, request: Request, rt: RuntimeDep) -> Any:
    """Validate at once (422 names the field or the graph's feature), then audit in the background.

    Without ``graph``, a bundled map's own route graph is audited.
    """
    body = req.model_dump(mode="json")

    async def produce() -> tuple[int, dict[str, Any]]:
        running = sum(t.finished is None for t in rt.tasks.audits.values())
        if running >= rt.settings.max_running_audits:
            raise QueueFull(f"{running} audits are running (limit {rt.settings.max_running_audits})")
        inputs = await run_in_threadpool(_inputs, rt, req)
        ident = rt.tasks.new_id()
        await run_in_threadpool(rt.store.add_work, "audit", ident, rt.settings.replica_id, body)
        start(rt, ident, req, inputs)
        return 202, {"audit_id": ident}

    code, ref = await idempotent(request, rt, "audits", body, produce)
    view = await audit_view(rt, ref["audit_id"])
    return JSONResponse(view, status_code=code, headers={"Location": f"/audits/{view['id']}"})


async def audit_view(rt: Runtime, ident: str) -> dict[str, Any]:
    """The audit as it runs here, else as its row says (its files in this data dir).

    Raises:
        NotFound: no such audit.
    """
    return await rt.work_view(
        "audit", ident, rt.tasks.audits, lambda row: audit_row_view(row, folder(rt, ident))
    )


async def resume(rt: Runtime, row: WorkRow) -> bool:
    """Audit an interrupted audit's request again (``requeue_interrupted``); it starts over."""
    try:
        req = AuditRequest.model_validate(row.request)
        inputs = await run_in_threadpool(_inputs, rt, req)
    except (InvalidInputError, NotFound, ValueError) as exc:
        await finish(rt, row.id, "failed", {"error": f"its request no longer holds: {exc}"[:500]}, row.reason)
        return True
    start(rt, row.id, req, inputs, row)
    return True


@router.get("/{audit_id}", response_model=AuditOut, summary="An audit: its progress, then its summary")
async def get_audit(audit_id: str, rt: RuntimeDep) -> Any:
    """``queued``, ``running`` (``done`` of ``moves`` checked), then ``done`` with a summary or ``failed``.

    ``interrupted`` when the server stopped while it ran.
    """
    return await audit_view(rt, audit_id)


@router.get(
    "/{audit_id}/{name}",
    summary="An audit's results: audit.json, audit.csv, audit.geojson or report.html",
    response_class=FileResponse,
    responses={
        200: {
            "content": {
                "application/json": {},
                "text/csv": {},
                "application/geo+json": {},
                "text/html": {},
            }
        },
        409: {"model": ErrorBody, "description": "the audit is not done yet; retry after Retry-After s"},
    },
)
def get_audit_result(audit_id: str, name: str, rt: RuntimeDep) -> FileResponse:
    """One of the files ``trailerplan audit`` writes; 409 until the audit is done."""
    status = rt.store.work(audit_id, "audit").status
    if name not in _RESULTS:
        raise NotFound("audit result", name)
    path = folder(rt, audit_id) / name
    if status != "done" or not path.exists():
        raise Conflict(f"the audit is {status}; its results come when it is done", retry_after=2)
    return FileResponse(path, media_type=_RESULTS[name])
