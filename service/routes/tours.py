"""Milk runs over HTTP: ``POST /tours``, ``POST /matrix`` and ``GET /maps/{id}/stations``.

The same functions as ``trailerplan tour``, ``trailerplan matrix`` and
``trailerplan maps stations``; maps load, pairs and tours plan in the worker pool.
A matrix of more pairs than the server's ``matrix_job_pairs`` (or one asked with
``"async": true``) runs as a job: ``202`` with ``Location: /matrix/jobs/{id}``,
whose progress is pairs done of all; ``GET`` gives the matrix once done,
``DELETE`` cancels it. Its result is written to ``data_dir/matrices/ID/`` as a
batch's and an audit's are.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from pathlib import Path
from typing import Any, Literal

from fastapi import APIRouter, Depends, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field

from trailerplan.errors import InvalidRequestError
from trailerplan.fleet.batch import atomic_write
from trailerplan.fleet.matrix import (
    MAX_MATRIX_POINTS,
    Matrix,
    MatrixPoint,
    compute_matrix,
    matrix_key,
    station_points,
)
from trailerplan.fleet.milkrun import (
    MapStations,
    TourOutcome,
    map_stations_job,
    order_tour,
    run_tour_job,
    tour_job_from_doc,
)
from trailerplan.fleet.tours import MAX_STOPS
from trailerplan.kinematics.train import Train
from trailerplan.maps import refs as maprefs
from trailerplan.maps.bundled import BUNDLED, route_graph_path
from trailerplan.maps.stations import find_station, stations_from_route_graph, stations_to_list
from trailerplan.planner.problem import PlanOptions, split_settings
from trailerplan.service.deps import RuntimeDep, require_api_key
from trailerplan.service.errors import Conflict, QueueFull, input_error_body, request_id
from trailerplan.service.routes.batches import pool_runner
from trailerplan.service.schemas import (
    ERROR_RESPONSES,
    MapRef,
    MatrixJobOut,
    MatrixOut,
    StationListOut,
    TourNoPathOut,
    TourOut,
)
from trailerplan.service.tasks import MatrixTask

router = APIRouter(tags=["tours"], dependencies=[Depends(require_api_key)])
log = logging.getLogger("trailerplan.service")


class TourRequest(BaseModel):
    """``POST /tours``: a map, a train and the tour (start, stops, return_to_start, order, options)."""

    model_config = ConfigDict(extra="forbid")
    map: MapRef
    train: dict[str, Any]
    tour: dict[str, Any]


class MatrixRequest(BaseModel):
    """``POST /matrix``: every ordered pair of stations (default: all of the map's)."""

    model_config = ConfigDict(extra="forbid")
    map: MapRef
    train: dict[str, Any]
    stations: list[str] | None = Field(None, max_length=MAX_MATRIX_POINTS)
    route_graph_nodes: list[int] | None = Field(None, max_length=MAX_MATRIX_POINTS)
    align: Literal["tractor"] | int = "tractor"
    options: dict[str, Any] = Field(default_factory=dict)
    format: Literal["json", "csv"] = "json"
    as_job: bool = Field(
        False,
        alias="async",
        description="run as a job (202, /matrix/jobs/{id}) whatever its size; larger matrices always do",
    )


async def _stations(rt: Any, ref: maprefs.MapRef, request: Request) -> MapStations | JSONResponse:
    found: MapStations = await rt.pool.run(map_stations_job, ref)
    if found.error is not None:
        return JSONResponse(input_error_body(found.error, request_id(request)), 422)
    return found


@router.get(
    "/maps/{map_id}/stations", response_model=StationListOut, summary="A map's stations", tags=["maps"]
)
async def get_stations(map_id: str, request: Request, rt: RuntimeDep) -> Any:
    """The map's named stations: ``name``, ``x``, ``y``, ``yaw`` (rad), ``side``."""
    ref: maprefs.MapRef
    if any(b.name == map_id for b in BUNDLED):
        ref = maprefs.BundledMap(map_id)
    else:
        ref = await run_in_threadpool(rt.stored_map, map_id)
    found = await _stations(rt, ref, request)
    if isinstance(found, JSONResponse):
        return found
    return {"map": map_id, "stations": stations_to_list(found.stations)}


@router.post(
    "/tours",
    response_model=TourOut | TourNoPathOut,
    summary="Plan a milk run as one drive",
    responses=ERROR_RESPONSES,
)
async def post_tour(req: TourRequest, request: Request, rt: RuntimeDep) -> Any:
    """Plan the tour in a worker; ``order: optimise`` first plans the matrix over its stops on the pool.

    ``solved`` answers the tour's plan document (``tour.legs``, ``tour.stops``); a stop
    with no path answers ``no_path`` naming it; an invalid stop a 422 naming its field.
    """
    ref = rt.map_ref(req.map)
    train = rt.train(req.train)
    raw_stops = req.tour.get("stops")
    if isinstance(raw_stops, list) and len(raw_stops) > MAX_STOPS:
        raise InvalidRequestError(
            f"has {len(raw_stops)} stops, over the limit of {MAX_STOPS}", field="tour.stops"
        )
    found = await _stations(rt, ref, request)
    if isinstance(found, JSONResponse):
        return found
    job = tour_job_from_doc(req.tour, ref, found.stations, train)
    report = None
    if job.tour.order == "optimise":
        runner = pool_runner(rt, asyncio.get_running_loop(), _never())
        job, report = await run_in_threadpool(order_tour, job, found.content_hash, runner, rt.matrices)
    outcome: TourOutcome = await rt.pool.run(run_tour_job, job)
    if outcome.error is not None:
        return JSONResponse(input_error_body(outcome.error, request_id(request)), 422)
    if outcome.document is None:
        return {"status": "no_path", "failed_stop": outcome.failed_stop, "reason": outcome.reason}
    doc = outcome.document
    if report is not None:
        report["planned_length_m"] = doc["metrics"]["length_m"]
        doc["tour"]["order"] = report
    return doc


def _never() -> Any:
    import threading

    return threading.Event()


@router.post(
    "/matrix",
    response_model=MatrixOut,
    summary="Drivable lengths and times between stations, for this train",
    responses={
        **ERROR_RESPONSES,
        200: {"content": {"text/csv": {}}},
        202: {
            "model": MatrixJobOut,
            "description": "a large matrix (or one asked with async): a job to follow at Location",
            "headers": {"Location": {"description": "/matrix/jobs/{id}", "schema": {"type": "string"}}},
        },
    },
)
async def post_matrix(req: MatrixRequest, request: Request, rt: RuntimeDep) -> Any:
    """Every ordered pair planned on the pool (cached by map hash, train, stations and options).

    ``length_m[i][j]`` is ``null`` where there is no path, ``reasons[i][j]`` says why.
    ``format: csv`` answers one row per pair. More pairs than the server's
    ``matrix_job_pairs`` (or ``"async": true``) answer 202 with a job, unless the
    matrix is cached.
    """
    ref = rt.map_ref(req.map)
    train = rt.train(req.train)
    if isinstance(req.align, int) and not 0 <= req.align <= len(train.trailers):
        raise InvalidRequestError(f"the train has trailers 1 to {len(train.trailers)}", field="align")
    goal_kw, options = split_settings({"restarts": 1, **req.options}, field="options")
    if goal_kw:
        raise InvalidRequestError(f"{', '.join(goal_kw)}: not settable for a matrix", field="options")
    if options.time_limit > rt.settings.max_time_limit:
        raise InvalidRequestError(
            f"must be at most {rt.settings.max_time_limit:g}", field="options.time_limit"
        )
    found = await _stations(rt, ref, request)
    if isinstance(found, JSONResponse):
        return found
    stations = found.stations
    if req.route_graph_nodes is not None:
        name = req.map.name
        graph = route_graph_path(name) if name is not None else None
        if graph is None:
            raise InvalidRequestError(
                "only a bundled map with a route graph has nodes", field="route_graph_nodes"
            )
        text = await run_in_threadpool(graph.read_text)
        stations = stations_from_route_graph(json.loads(text), graph.name, req.route_graph_nodes)
    if req.stations is not None:
        stations = tuple(find_station(stations, n, f"stations[{i}]") for i, n in enumerate(req.stations))
    points = station_points(train, stations, 0 if req.align == "tractor" else req.align)
    pairs = len(points) * (len(points) - 1)
    if req.as_job or pairs > rt.settings.matrix_job_pairs:
        key = matrix_key(found.content_hash, train, points, options)
        if rt.matrices.get(key) is None:
            return _start_job(rt, ref, found.content_hash, train, points, options)
    runner = pool_runner(rt, asyncio.get_running_loop(), _never())
    matrix = await run_in_threadpool(
        compute_matrix,
        ref,
        found.content_hash,
        train,
        points,
        options,
        runner,
        cache=rt.matrices,
    )
    if req.format == "csv":
        return Response(matrix.to_csv(), media_type="text/csv")
    return matrix.to_dict()


def _start_job(
    rt: Any,
    ref: maprefs.MapRef,
    map_hash: str,
    train: Train,
    points: tuple[MatrixPoint, ...],
    options: PlanOptions,
) -> JSONResponse:
    """A matrix job, started now (nothing awaited: the count of running jobs holds)."""
    running = sum(t.finished is None for t in rt.tasks.matrices.values())
    if running >= rt.settings.max_running_matrices:
        raise QueueFull(f"{running} matrix jobs are running (limit {rt.settings.max_running_matrices})")
    rt.require_space()
    ident = rt.tasks.new_id()
    n = len(points)
    task = MatrixTask(ident, rt.settings.data_dir / "matrices" / ident, n * (n - 1))
    rt.tasks.add_matrix(task)
    task.task = asyncio.ensure_future(_run_job(rt, task, ref, map_hash, train, points, options))
    return JSONResponse(task.view(), status_code=202, headers={"Location": f"/matrix/jobs/{ident}"})


def _write(folder: Path, matrix: Matrix) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write(folder / "matrix.csv", matrix.to_csv())
    atomic_write(folder / "matrix.json", json.dumps(matrix.to_dict()))


async def _run_job(
    rt: Any,
    task: MatrixTask,
    ref: maprefs.MapRef,
    map_hash: str,
    train: Train,
    points: tuple[MatrixPoint, ...],
    options: PlanOptions,
) -> None:
    """Plan every pair on the pool with the matrix the CLI computes, counting pairs as they come."""
    task.status = "running"
    runner = pool_runner(rt, asyncio.get_running_loop(), task.stop)

    def progress(done: int, _total: int) -> None:
        task.done = done

    try:
        matrix = await run_in_threadpool(
            compute_matrix,
            ref,
            map_hash,
            train,
            points,
            options,
            runner,
            cache=rt.matrices,
            progress=progress,
        )
        if task.stop.is_set():
            task.status = "cancelled"  # a part of the pairs: neither cached nor written
            return
        await run_in_threadpool(_write, task.folder, matrix)
        task.status = "done"
    except asyncio.CancelledError:
        task.stop.set()  # the thread ends once the pairs on the workers are back
        task.status = "cancelled"
        raise
    except Exception:  # recorded on the job; the server goes on
        log.exception("matrix job %s failed", task.id)
        task.status = "failed"
        task.error = f"internal error; the server's log has the details (matrix job {task.id})"
    finally:
        task.finished = time.time()


@router.get(
    "/matrix/jobs/{job_id}", response_model=MatrixJobOut, summary="A matrix job: progress, then the matrix"
)
def get_matrix_job(job_id: str, rt: RuntimeDep) -> Any:
    """``queued``, ``running`` (``done`` of ``pairs``), then ``done`` with the matrix, or ``failed``."""
    return rt.tasks.matrix(job_id).view()


@router.get(
    "/matrix/jobs/{job_id}/matrix.csv",
    summary="A matrix job's result as CSV, one row per pair",
    response_class=Response,
    responses={200: {"content": {"text/csv": {}}}},
)
def get_matrix_job_csv(job_id: str, rt: RuntimeDep) -> Response:
    """``from,to,length_m,duration_s,lower_bound_m,reason``; 409 until the job is done."""
    task = rt.tasks.matrix(job_id)
    path = task.folder / "matrix.csv"
    if task.status != "done" or not path.exists():
        raise Conflict(f"the matrix job is {task.status}; its result comes when it is done", retry_after=2)
    return Response(path.read_text(encoding="utf-8"), media_type="text/csv")


@router.delete("/matrix/jobs/{job_id}", response_model=MatrixJobOut, summary="Cancel a matrix job")
async def delete_matrix_job(job_id: str, rt: RuntimeDep) -> Any:
    """No further pair starts; the job ends ``cancelled`` once the running pairs are back.

    A finished job stays as it is.
    """
    task = rt.tasks.matrix(job_id)
    if task.finished is None:
        task.stop.set()
        if task.task is not None:
            await asyncio.wait({task.task}, timeout=10.0)
    return await run_in_threadpool(task.view)
