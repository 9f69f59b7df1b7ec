"""``/vehicles``: what the vehicles last said, and planning again from where a vehicle is.

A vehicle's view has its last state, connection, position, current order and errors.
"""

from __future__ import annotations

import json
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Path, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

from trailerplan.errors import InvalidRequestError
from trailerplan.service.deps import Runtime, RuntimeDep, plan_while_connected, require_api_key
from trailerplan.service.dispatch import Dispatcher
from trailerplan.service.errors import error_body, input_error_body, request_id
from trailerplan.service.routes.orders import NO_BROKER, order_view
from trailerplan.service.schemas import (
    ErrorBody,
    LinkOut,
    MapRef,
    PlanRequest,
    StartIn,
    VehicleListOut,
    VehicleOut,
    VehiclePlanIn,
    VehiclePlanOut,
    VehicleStartOut,
)
from trailerplan.service.storage import NotFound
from trailerplan.vda5050.link import LinkStats, VehicleId, VehicleSeen

router = APIRouter(prefix="/vehicles", tags=["vehicles"], dependencies=[Depends(require_api_key)])

Name = Annotated[str, Path(min_length=1, max_length=100, pattern=r"^[A-Za-z0-9_.:-]+$")]


def link_view(stats: LinkStats | None) -> LinkOut:
    """The link's counters for the API (``configured: false`` without a broker)."""
    if stats is None:
        return LinkOut(configured=False, connected=False)
    return LinkOut(
        configured=True,
        connected=stats.connected,
        connects=stats.connects,
        disconnects=stats.disconnects,
        received=stats.received,
        dropped=stats.dropped,
        dropped_oversized=stats.dropped_oversized,
        dropped_malformed=stats.dropped_malformed,
        dropped_foreign=stats.dropped_foreign,
        listener_errors=stats.listener_errors,
        followed=stats.followed,
    )


def _view(d: Dispatcher, vehicle: VehicleId, seen: VehicleSeen) -> VehicleOut:
    state = seen.state
    conn = seen.connection
    version, source = d.version_for(vehicle, None)
    current = d.current_order(vehicle, seen)
    pos = state.position if state is not None else None
    return VehicleOut(
        manufacturer=vehicle.manufacturer,
        serialNumber=vehicle.serial,
        followed=d.link.is_followed(vehicle),
        version={"version": version, "source": source},
        connection=(
            {"state": conn.state, "timestamp": conn.timestamp, "received_at": seen.connection_at}
            if conn is not None
            else None
        ),
        position=(
            {
                "x": pos.x,
                "y": pos.y,
                "theta": pos.theta,
                "mapId": pos.map_id,
                "positionInitialized": pos.initialized,
            }
            if pos is not None
            else None
        ),
        driving=state.driving if state is not None else None,
        paused=state.paused if state is not None else None,
        order_id=state.order_id if state is not None else None,
        last_node_id=state.last_node_id if state is not None else None,
        current_order=order_view(current) if current is not None else None,
        errors=[e.as_dict() for e in state.errors] if state is not None else [],
        state=json.loads(seen.state_json) if seen.state_json else None,
        state_received_at=seen.state_at,
        messages=seen.messages,
        url=f"/vehicles/{vehicle.manufacturer}/{vehicle.serial}",
    )


@router.get(
    "", response_model=VehicleListOut, summary="Every vehicle followed or heard from", responses=NO_BROKER
)
def list_vehicles(rt: RuntimeDep) -> VehicleListOut:
    """Each vehicle's last state, connection, position, current order and errors; the link's counters."""
    d = rt.vehicles()
    return VehicleListOut(vehicles=[_view(d, v, s) for v, s in d.vehicles()], link=link_view(d.stats()))


@router.get(
    "/{manufacturer}/{serialNumber}",
    response_model=VehicleOut,
    summary="One vehicle as its last messages describe it",
    responses=NO_BROKER,
)
def get_vehicle(manufacturer: Name, serialNumber: Name, rt: RuntimeDep) -> VehicleOut:
    """Its last state verbatim, connection, position, the order it is on and its errors."""
    d = rt.vehicles()
    vehicle = VehicleId(manufacturer, serialNumber)
    return _view(d, vehicle, d.vehicle(vehicle))


def _executing_plan(rt: Runtime, d: Dispatcher, vehicle: VehicleId) -> dict[str, Any] | None:
    order = d.current_order(vehicle, d.vehicle(vehicle))
    if order is None:
        return None
    try:
        return rt.store.plan(order.plan_id)
    except NotFound:
        return None


def _map_of(plan: dict[str, Any]) -> MapRef | None:
    ref = plan["inputs"]["map"].get("ref") or {}
    if "bundled" in ref:
        return MapRef(name=ref["bundled"])
    if "stored" in ref:
        return MapRef(id=ref["stored"])
    if "geojson" in ref:
        return MapRef(geojson=ref["geojson"])
    return None


@router.post(
    "/{manufacturer}/{serialNumber}/plan",
    response_model=VehiclePlanOut,
    summary="Plan from where the vehicle is to a goal",
    responses={409: {"model": ErrorBody, "description": "no position reported, or no broker configured"}},
)
async def plan_from_vehicle(
    manufacturer: Name, serialNumber: Name, body: VehiclePlanIn, request: Request, rt: RuntimeDep
) -> Any:
    """Plan from the vehicle's reported ``agvPosition`` to a goal.

    The trailers' headings come from the plan it is executing, at its progress (or the train is
    straight when it executes none of ours): the answer's ``start`` says which. ``map`` and
    ``train`` default to the executing plan's. Dispatch the new plan with ``POST {dispatch_url}``.
    """
    d = rt.vehicles()
    vehicle = VehicleId(manufacturer, serialNumber)
    base = await run_in_threadpool(_executing_plan, rt, d, vehicle)
    map_ref = body.map or (_map_of(base) if base is not None else None)
    if map_ref is None:
        raise InvalidRequestError("is required: the vehicle executes no plan of this server's", field="map")
    raw_train = body.train or (base["inputs"]["train"] if base is not None else None)
    if raw_train is None:
        raise InvalidRequestError("is required: the vehicle executes no plan of this server's", field="train")
    train = await run_in_threadpool(rt.train, raw_train)
    start = await run_in_threadpool(d.start_from, vehicle, len(train.trailers))
    req = PlanRequest(
        map=map_ref,
        train=raw_train,
        start=StartIn(
            x=start.x,
            y=start.y,
            yaw=start.yaw,
            trailer_yaws=list(start.trailer_yaws) if start.trailer_yaws is not None else None,
        ),
        goal=body.goal,
        options=body.options,
    )
    # A place in the one bounded queue, and planning as POST /plan plans.
    outcome, cancel = await plan_while_connected(rt, *rt.job_for(req), request)
    rid = request_id(request)
    if outcome.status == "cancelled" or cancel.is_set():
        return JSONResponse(error_body("cancelled by the client", None, rid), 499)
    if outcome.error is not None:
        return JSONResponse(input_error_body(outcome.error, rid), status_code=422)
    assert outcome.document is not None  # solved or no_path
    plan_id = await rt.store_plan(outcome.document)
    plan = await run_in_threadpool(rt.store.plan, plan_id)
    return VehiclePlanOut(
        start=VehicleStartOut(
            x=start.x,
            y=start.y,
            yaw=start.yaw,
            mapId=start.map_id,
            trailer_yaws=list(start.trailer_yaws) if start.trailer_yaws is not None else None,
            trailer_yaws_from=start.trailer_yaws_from,
            order_id=start.order_id,
            plan_id=start.plan_id,
            progress_s=start.progress_s,
            off_plan_m=start.off_plan_m,
            reason=start.reason or None,
        ),
        plan=plan,
        plan_url=f"/plans/{plan_id}",
        dispatch_url=f"/plans/{plan_id}/dispatch",
    )
