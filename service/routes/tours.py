"""Milk runs over HTTP: ``POST /tours``, ``POST /matrix`` and ``GET /maps/{id}/stations``.

The same functions as ``trailerplan tour``, ``trailerplan matrix`` and
``trailerplan maps stations``; maps load, pairs and tours plan in the worker pool.
"""

from __future__ import annotations

import asyncio
import json
from typing import Any, Literal

from fastapi import APIRouter, Depends, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field

from trailerplan.errors import InvalidRequestError
from trailerplan.fleet.matrix import MAX_MATRIX_POINTS, compute_matrix, station_points
from trailerplan.fleet.milkrun import (
    MapStations,
    TourOutcome,
    map_stations_job,
    order_tour,
    run_tour_job,
    tour_job_from_doc,
)
from trailerplan.fleet.tours import MAX_STOPS
from trailerplan.maps import refs as maprefs
from trailerplan.maps.bundled import BUNDLED, route_graph_path
from trailerplan.maps.stations import find_station, stations_from_route_graph, stations_to_list
from trailerplan.planner.problem import split_settings
from trailerplan.service.deps import RuntimeDep, require_api_key
from trailerplan.service.errors import input_error_body, request_id
from trailerplan.service.routes.batches import pool_runner
from trailerplan.service.schemas import (
    ERROR_RESPONSES,
    MapRef,
    MatrixOut,
    StationListOut,
    TourNoPathOut,
    TourOut,
)

router = APIRouter(tags=["tours"], dependencies=[Depends(require_api_key)])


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
    responses={**ERROR_RESPONSES, 200: {"content": {"text/csv": {}}}},
)
async def post_matrix(req: MatrixRequest, request: Request, rt: RuntimeDep) -> Any:
    """Every ordered pair planned on the pool (cached by map hash, train, stations and options).

    ``length_m[i][j]`` is ``null`` where there is no path, ``reasons[i][j]`` says why.
    ``format: csv`` answers one row per pair.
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
