"""``POST /plan`` and ``/plans/{id}``: planning, stored plans, their footprints, picture and order."""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter, Depends, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

from trailerplan.maps import refs as maprefs
from trailerplan.service.deps import Answered, RuntimeDep, idempotent, plan_while_connected, require_api_key
from trailerplan.service.errors import error_body, input_error_body, request_id
from trailerplan.service.schemas import (
    DispatchIn,
    ErrorBody,
    FeatureCollectionOut,
    OrderOut,
    PlanListOut,
    PlanOut,
    PlanRequest,
    PlanSummaryOut,
    VehicleOrderOut,
)
from trailerplan.service.work import render_plan_job

MAX_PAGE = 200

router = APIRouter(tags=["plans"], dependencies=[Depends(require_api_key)])


class GeoJSONResponse(JSONResponse):
    """JSON served as ``application/geo+json``."""

    media_type = "application/geo+json"


@router.post("/plan", response_model=PlanOut, summary="Plan a path for a train")
async def post_plan(req: PlanRequest, request: Request, rt: RuntimeDep) -> Any:
    """Plan in a worker process; ``solved`` and ``no_path`` are both 200. Hanging up cancels it.

    With an ``Idempotency-Key`` header, a repeat of the same body gets the first plan again,
    and nothing more is stored.
    """

    async def produce() -> tuple[int, dict[str, Any]]:
        outcome, cancel = await plan_while_connected(rt, *rt.job_for(req), request)
        rid = request_id(request)
        if outcome.status == "cancelled" or cancel.is_set():
            # The client is gone: nothing to answer and nothing worth storing.
            raise Answered(JSONResponse(error_body("cancelled by the client", None, rid), 499))
        if outcome.error is not None:
            raise Answered(JSONResponse(input_error_body(outcome.error, rid), status_code=422))
        doc = outcome.document
        assert doc is not None  # solved or no_path: a plan document
        request.state.planning_time_s = doc["metrics"].get("planning_time_s")
        return 200, {"plan_id": await rt.store_plan(doc)}

    try:
        _, answer = await idempotent(request, rt, "plan", req.model_dump(mode="json"), produce)
    except Answered as done:
        return done.response
    # The stored JSON text as it is: validating and encoding a plan of thousands of poses
    # again would take tens of milliseconds of the event loop per answer (and /health waits).
    text = await run_in_threadpool(rt.store.plan_json, answer["plan_id"])
    return Response(text, media_type="application/json")


@router.get("/plans", response_model=PlanListOut, summary="Stored plans, newest first")
def list_plans(
    rt: RuntimeDep,
    limit: int = Query(20, ge=1, le=MAX_PAGE),
    offset: int = Query(0, ge=0, le=10**9),
) -> PlanListOut:
    """A page of stored plans' summaries (no poses); follow ``next_offset`` for the next page."""
    total, page = rt.store.list_plans(limit, offset)
    nxt = offset + limit if offset + limit < total else None
    return PlanListOut(
        plans=[PlanSummaryOut(**p) for p in page], total=total, limit=limit, offset=offset, next_offset=nxt
    )


@router.get("/plans/{plan_id}", response_model=PlanOut, summary="A stored plan")
def get_plan(plan_id: str, rt: RuntimeDep) -> Any:
    """A stored plan by id."""
    return rt.store.plan(plan_id)


@router.delete("/plans/{plan_id}", status_code=204, response_class=Response, summary="Delete a stored plan")
def delete_plan(plan_id: str, rt: RuntimeDep) -> Response:
    """Delete a stored plan."""
    rt.store.delete_plan(plan_id)
    return Response(status_code=204)


@router.get(
    "/plans/{plan_id}/footprints.geojson",
    response_model=FeatureCollectionOut,
    response_class=GeoJSONResponse,
    summary="The plan's swept footprints (GeoJSON, local metres)",
)
def get_footprints(plan_id: str, rt: RuntimeDep) -> Any:
    """Each vehicle's swept polygon, then their union."""
    return rt.store.plan(plan_id)["footprints"]


@router.get("/plans/{plan_id}/vda5050", response_model=OrderOut, summary="The plan as a VDA 5050 order")
def get_vda5050(plan_id: str, rt: RuntimeDep, version: Literal["2.0.0", "2.1.0", "3.0.0"] = "2.1.0") -> Any:
    """The order the CLI's ``export vda5050`` writes, for a solved plan."""
    from trailerplan.vda5050.orders import order_from_plan

    return order_from_plan(rt.store.plan(plan_id), version)


@router.get(
    "/plans/{plan_id}/plan.png",
    summary="A picture of the plan",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}},
)
async def get_png(plan_id: str, rt: RuntimeDep) -> Response:
    """The plan drawn on its map; drawing is CPU work, so it runs in the worker pool."""
    doc = await run_in_threadpool(rt.store.plan, plan_id)
    raw = doc["inputs"]["map"].get("ref") or {"bundled": doc["inputs"]["map"]["name"]}
    ref = await run_in_threadpool(maprefs.ref_from_dict, raw, rt.stored_map)
    return Response(await rt.pool.run(render_plan_job, ref, doc), media_type="image/png")


@router.post(
    "/plans/{plan_id}/dispatch",
    status_code=202,
    response_model=VehicleOrderOut,
    summary="Send the plan's VDA 5050 order to a vehicle over MQTT, and follow it",
    responses={
        200: {"model": VehicleOrderOut, "description": "this plan went to this vehicle within the window"},
        202: {"headers": {"Location": {"description": "/orders/{order_id}", "schema": {"type": "string"}}}},
        409: {"model": ErrorBody, "description": "no MQTT broker is configured"},
    },
)
async def dispatch(plan_id: str, target: DispatchIn, rt: RuntimeDep) -> JSONResponse:
    """Publish the order at QoS 0 and follow it on the vehicle's ``state``: 202, ``Location: /orders/{id}``.

    The topic is ``{interfaceName}/{majorVersion}/{manufacturer}/{serialNumber}/order``.

    ``headerId`` counts up per vehicle (kept in SQLite); ``timestamp`` is ISO 8601 UTC. The
    same plan to the same vehicle within ``dispatch_window_s`` gives the first order back (200),
    unless ``force``.
    """
    from trailerplan.service.routes.orders import order_view
    from trailerplan.vda5050.link import VehicleId

    dispatcher = rt.vehicles()
    doc = await run_in_threadpool(rt.store.plan, plan_id)
    vehicle = VehicleId(target.manufacturer, target.serialNumber)
    order, created = await run_in_threadpool(
        dispatcher.dispatch, doc, vehicle, target.version, target.force, target.release_ahead
    )
    return JSONResponse(
        order_view(order).model_dump(mode="json"),
        status_code=202 if created else 200,
        headers={"Location": f"/orders/{order.order_id}"},
    )
