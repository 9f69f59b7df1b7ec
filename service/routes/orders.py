"""``/orders``: orders sent to vehicles, followed over the vehicles' own ``state`` messages.

``POST /plans/{id}/dispatch`` makes one (202, ``Location: /orders/{order_id}``).
An order is ``sent``, then ``accepted`` when the vehicle's state carries its
id, ``running`` while it drives it, and ``finished`` when no node or edge is
left, or ``rejected``, ``cancelled``, ``failed`` or ``unacknowledged``.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from typing import Any

from fastapi import APIRouter, Depends, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, StreamingResponse

from trailerplan.service.deps import RuntimeDep, require_api_key
from trailerplan.service.schemas import ErrorBody, OrderListOut, VehicleOrderOut
from trailerplan.vda5050.link import VehicleId
from trailerplan.vda5050.tracking import TrackedOrder

router = APIRouter(prefix="/orders", tags=["orders"], dependencies=[Depends(require_api_key)])

MAX_PAGE = 200
# How often the event stream looks at an order (s).
EVENT_PERIOD_S = 0.2
NO_BROKER: dict[int | str, dict[str, Any]] = {
    409: {"model": ErrorBody, "description": "no MQTT broker is configured"}
}


def order_view(order: TrackedOrder) -> VehicleOrderOut:
    """The API's view of an order."""
    url = f"/orders/{order.order_id}"
    return VehicleOrderOut(
        id=order.order_id,
        status=order.status,
        manufacturer=order.manufacturer,
        serialNumber=order.serial,
        version=order.version,  # one of VERSIONS, checked when it was sent
        plan_id=order.plan_id,
        topic=order.topic,
        orderId=order.order_id,
        headerId=order.header_id,
        timestamp=order.timestamp,
        sent_at=order.sent_at,
        updated=order.updated,
        nodes_done=order.nodes_done,
        nodes_total=order.nodes_total,
        released_nodes=order.released,
        release_ahead=order.release_ahead,
        order_update_id=order.order_update_id,
        last_node_id=order.last_node_id,
        cancel_requested=order.cancel_action_id is not None,
        error=order.error.as_dict() if order.error is not None else None,
        reason=order.reason or None,
        history=[{"status": s, "at": t} for s, t in order.history],
        url=url,
        events_url=f"{url}/events",
    )


@router.get(
    "", response_model=OrderListOut, summary="Orders sent to vehicles, newest first", responses=NO_BROKER
)
def list_orders(
    rt: RuntimeDep,
    manufacturer: str | None = Query(None, max_length=100, pattern=r"^[A-Za-z0-9_.:-]+$"),
    serialNumber: str | None = Query(None, max_length=100, pattern=r"^[A-Za-z0-9_.:-]+$"),
    limit: int = Query(20, ge=1, le=MAX_PAGE),
    offset: int = Query(0, ge=0, le=10**9),
) -> OrderListOut:
    """A page of orders; give ``manufacturer`` and ``serialNumber`` for one vehicle's."""
    vehicle = VehicleId(manufacturer, serialNumber) if manufacturer and serialNumber else None
    total, page = rt.vehicles().orders(vehicle, limit, offset)
    nxt = offset + limit if offset + limit < total else None
    return OrderListOut(
        orders=[order_view(o) for o in page], total=total, limit=limit, offset=offset, next_offset=nxt
    )


@router.get(
    "/{order_id}", response_model=VehicleOrderOut, summary="An order and where it stands", responses=NO_BROKER
)
def get_order(order_id: str, rt: RuntimeDep) -> VehicleOrderOut:
    """Its status by the vehicle's last state: nodes done of nodes total, the vehicle's error if any."""
    return order_view(rt.vehicles().order(order_id))


@router.delete(
    "/{order_id}",
    status_code=202,
    response_model=VehicleOrderOut,
    summary="Cancel an order (cancelOrder instant action)",
    responses={409: {"model": ErrorBody, "description": "the order has ended, or no broker is configured"}},
)
async def cancel(order_id: str, rt: RuntimeDep) -> JSONResponse:
    """Publish ``instantActions`` with ``cancelOrder``.

    The order is ``cancelled`` once the vehicle's state confirms it (follow ``/orders/{id}/events``).
    """
    order = await run_in_threadpool(rt.vehicles().cancel, order_id)
    return JSONResponse(order_view(order).model_dump(mode="json"), status_code=202)


@router.get(
    "/{order_id}/events",
    summary="The order's life as server-sent events",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/event-stream": {"schema": {"type": "string"}}}}, **NO_BROKER},
)
async def order_events(order_id: str, request: Request, rt: RuntimeDep) -> StreamingResponse:
    """``event: status`` with the order whenever it changes, then one ``event: end``.

    The end comes once it is finished, rejected, cancelled, failed or unacknowledged (a late
    acknowledgement still shows at ``GET /orders/{id}``).
    """
    dispatcher = rt.vehicles()
    dispatcher.order(order_id)  # 404 now, not inside the stream

    async def stream() -> AsyncIterator[str]:
        last = None
        while True:
            view = order_view(await run_in_threadpool(dispatcher.order, order_id)).model_dump(mode="json")
            if view["status"] in ("finished", "rejected", "cancelled", "failed", "unacknowledged"):
                yield f"event: end\ndata: {json.dumps(view)}\n\n"
                return
            shown = json.dumps({k: view[k] for k in ("status", "nodes_done", "cancel_requested")})
            if shown != last:
                last = shown
                yield f"event: status\ndata: {json.dumps(view)}\n\n"
            if await request.is_disconnected():
                return
            await asyncio.sleep(EVENT_PERIOD_S)

    return StreamingResponse(stream(), media_type="text/event-stream", headers={"Cache-Control": "no-store"})
