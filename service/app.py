"""The REST service: ``create_app(settings)``; nothing is built at import time.

Planning runs in a pool of worker processes (OMPL holds the GIL while it
plans); the server's event loop only parses, queues, stores and answers.
"""

from __future__ import annotations

import asyncio
import hmac
import io
import json
import logging
import multiprocessing
import time
import uuid
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any, Literal

from fastapi import Depends, FastAPI, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

from trailerplan import __version__
from trailerplan.errors import InvalidRequestError
from trailerplan.kinematics.train import MAX_NAME, train_from_mapping, train_to_mapping
from trailerplan.maps.bundled import BUNDLED, load_map
from trailerplan.maps.model import MapLimits
from trailerplan.planner.document import plan_from_dict
from trailerplan.service.errors import (
    QueueFull,
    ReadOnly,
    Unauthorized,
    error_body,
    input_error_body,
    install_handlers,
    request_id,
)
from trailerplan.service.jobs import geojson_upload_job, load_map_ref, ros_upload_job, run_plan_job
from trailerplan.service.pool import PlanningPool
from trailerplan.service.schemas import ERROR_RESPONSES, PlanRequest, to_job
from trailerplan.service.serialize import map_summary
from trailerplan.service.settings import Settings
from trailerplan.service.storage import NotFound, Store

__all__ = ["create_app"]

log = logging.getLogger("trailerplan.service")


class _Runtime:
    """What the app builds at start-up and tears down at shutdown."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self.limits = MapLimits(max_cells=settings.max_map_cells, max_features=settings.max_map_features)
        self.store = Store(settings.sqlite_path())
        self.pool = PlanningPool(settings.workers, self.limits, settings.worker_memory_mb)
        self.manager = multiprocessing.get_context("spawn").Manager()
        self.in_flight = 0
        self._bundled: list[dict[str, Any]] | None = None

    def bundled_summaries(self) -> list[dict[str, Any]]:
        if self._bundled is None:
            self._bundled = [
                {**map_summary(load_map(b.name)), "id": b.name, "read_only": True} for b in BUNDLED
            ]
        return self._bundled

    def close(self) -> None:
        self.pool.shutdown()
        self.manager.shutdown()
        self.store.close()


class _BodyLimit:
    """Answer 413 for bodies over the limit, declared or streamed."""

    def __init__(self, app: Any, limit: int):
        self.app = app
        self.limit = limit

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.limit:
            await self._reject(send)
            return
        seen = 0

        async def counted() -> dict:
            nonlocal seen
            message: dict = await receive()
            seen += len(message.get("body", b""))
            if seen > self.limit:
                # Frameworks that read the body wrap our exception; the flag survives that.
                scope["trailerplan.body_too_large"] = True
                raise _TooLarge
            return message

        try:
            await self.app(scope, counted, send)
        except _TooLarge:
            await self._reject(send)

    async def _reject(self, send: Callable) -> None:
        message = f"request body over the limit of {self.limit} bytes"
        body = json.dumps(error_body(message, "body", uuid.uuid4().hex)).encode()
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})


class _TooLarge(Exception):
    pass


class _AccessLog:
    """One JSON log line per request, with its planning time (pure ASGI: keeps disconnects visible)."""

    def __init__(self, app: Any):
        self.app = app

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        t0 = time.perf_counter()
        status = {"code": 500}

        async def sending(message: dict) -> None:
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, sending)
        finally:
            record: dict[str, Any] = {
                "method": scope.get("method"),
                "path": scope.get("path"),
                "status": status["code"],
                "ms": round((time.perf_counter() - t0) * 1e3, 1),
            }
            planning = (scope.get("state") or {}).get("planning_time_s")
            if planning is not None:
                record["planning_time_s"] = planning
            log.info(json.dumps(record))


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the service for these settings (default: from the environment)."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        runtime = _Runtime(settings)
        app.state.runtime = runtime
        try:
            yield
        finally:
            runtime.close()

    app = FastAPI(
        title="trailerplan",
        version=__version__,
        description="Path planning for tugger trains: a tractor towing passive off-axle, "
        "on-axle and three-point trailers. Plans come with every trailer's swept footprint.",
        lifespan=lifespan,
        responses=ERROR_RESPONSES,
    )
    install_handlers(app)
    app.add_middleware(_BodyLimit, limit=settings.max_body_bytes)

    app.add_middleware(_AccessLog)

    def runtime(request: Request) -> _Runtime:
        rt: _Runtime = request.app.state.runtime
        return rt

    key = settings.api_key.encode() if settings.api_key is not None else None

    async def api_key(request: Request) -> None:
        if key is not None and not hmac.compare_digest(request.headers.get("x-api-key", "").encode(), key):
            raise Unauthorized

    guarded = [Depends(api_key)]

    @app.get("/health", summary="Liveness and the planning pool's state (503 while it is rebuilt)")
    async def health(request: Request) -> JSONResponse:
        rt = runtime(request)
        state = rt.pool.state
        doc = {
            "status": "ok" if state == "ok" else "degraded",
            "pool": {
                "state": state,
                "workers": settings.workers,
                "worker_pids": rt.pool.pids(),
                "restarts": rt.pool.restarts,
                "in_flight": rt.in_flight,
                "queue_size": settings.queue_size,
            },
        }
        return JSONResponse(doc, status_code=200 if state == "ok" else 503)

    # -- planning ----------------------------------------------------------------
    @app.post(
        "/plan",
        dependencies=guarded,
        summary="Plan a path for a train",
        responses={
            422: {"description": "invalid input, or start/goal in collision"},
            404: {"description": "unknown map or train id"},
            413: {"description": "body over the limit"},
            503: {"description": "queue full; see Retry-After"},
        },
    )
    async def post_plan(req: PlanRequest, request: Request) -> dict[str, Any]:
        rt = runtime(request)
        map_ref = _map_ref(rt, req.map.model_dump())
        train_spec = _train_spec(rt, req.train)
        job = to_job(req, map_ref, train_spec, settings.default_time_limit, settings.max_time_limit)
        if rt.in_flight >= settings.queue_size:
            raise QueueFull(f"{rt.in_flight} plans are queued or running (limit {settings.queue_size})")
        rt.in_flight += 1
        cancel = rt.manager.Event()
        try:
            task = asyncio.ensure_future(rt.pool.run(run_plan_job, job, cancel))
            while True:
                done, _ = await asyncio.wait({task}, timeout=0.1)
                if done:
                    break
                if await request.is_disconnected():
                    cancel.set()  # frees the worker within ~50 ms
            result = task.result()
        finally:
            rt.in_flight -= 1
        rid = request_id(request)
        if "error" in result:
            return JSONResponse(input_error_body(result["error"], rid), status_code=422)  # type: ignore[return-value]
        doc = result["ok"]
        if cancel.is_set():
            # The client is gone: nothing to answer and nothing worth storing.
            return JSONResponse(error_body("cancelled by the client", None, rid), 499)  # type: ignore[return-value]
        doc["id"] = await run_in_threadpool(rt.store.add_plan, doc)
        if settings.plan_retention is not None:
            await run_in_threadpool(rt.store.prune_plans, settings.plan_retention)
        request.state.planning_time_s = doc["metrics"].get("planning_time_s")
        return doc

    @app.get("/plans/{plan_id}", dependencies=guarded, summary="A stored plan")
    async def get_plan(plan_id: str, request: Request) -> dict[str, Any]:
        return runtime(request).store.plan(plan_id)

    @app.delete("/plans/{plan_id}", dependencies=guarded, status_code=204, summary="Delete a stored plan")
    async def delete_plan(plan_id: str, request: Request) -> Response:
        await run_in_threadpool(runtime(request).store.delete_plan, plan_id)
        return Response(status_code=204)

    @app.get(
        "/plans/{plan_id}/footprints.geojson",
        dependencies=guarded,
        summary="The plan's swept footprints (GeoJSON)",
    )
    async def get_footprints(plan_id: str, request: Request) -> JSONResponse:
        doc = runtime(request).store.plan(plan_id)
        return JSONResponse(doc["footprints"], media_type="application/geo+json")

    @app.get("/plans/{plan_id}/vda5050", dependencies=guarded, summary="The plan as a VDA 5050 order")
    async def get_vda5050(
        plan_id: str, request: Request, version: Literal["2.1.0", "3.0.0"] = "2.1.0"
    ) -> dict[str, Any]:
        from trailerplan.service.vda5050 import order_from_plan

        return order_from_plan(runtime(request).store.plan(plan_id), version)

    @app.get(
        "/plans/{plan_id}/plan.png",
        dependencies=guarded,
        summary="A picture of the plan",
        response_class=Response,
        responses={200: {"content": {"image/png": {}}}},
    )
    async def get_png(plan_id: str, request: Request) -> Response:
        rt = runtime(request)
        doc = rt.store.plan(plan_id)
        png = await run_in_threadpool(_render, rt, doc)
        return Response(png, media_type="image/png")

    # -- maps --------------------------------------------------------------------
    @app.post(
        "/maps",
        dependencies=guarded,
        status_code=201,
        summary="Store a map",
        openapi_extra={
            "requestBody": {
                "content": {
                    "application/json": {
                        "schema": {"type": "object", "description": "GeoJSON FeatureCollection layout"}
                    },
                    "multipart/form-data": {
                        "schema": {
                            "type": "object",
                            "properties": {
                                "yaml": {"type": "string", "format": "binary"},
                                "image": {"type": "string", "format": "binary"},
                            },
                        }
                    },
                }
            }
        },
    )
    async def post_map(request: Request) -> dict[str, Any]:
        rt = runtime(request)
        ctype = request.headers.get("content-type", "")
        if ctype.startswith("multipart/form-data"):
            form = await request.form()
            yaml_part, image_part = form.get("yaml"), form.get("image")
            if not hasattr(yaml_part, "read") or not hasattr(image_part, "read"):
                raise InvalidRequestError("multipart needs file fields 'yaml' and 'image'", field="body")
            yaml_bytes = await yaml_part.read()  # type: ignore[union-attr]
            image_bytes = await image_part.read()  # type: ignore[union-attr]
            name = _map_name(form.get("name") or Path(str(getattr(yaml_part, "filename", "") or "map")).stem)
            # Decoding and rasterising are CPU work: in the pool, never on the event loop.
            result = await rt.pool.run(
                ros_upload_job, yaml_bytes, image_bytes, getattr(image_part, "filename", None), name
            )
        else:
            result = await rt.pool.run(geojson_upload_job, await request.body())
        if "error" in result:
            return JSONResponse(input_error_body(result["error"], request_id(request)), 422)  # type: ignore[return-value]
        summary, files = result["ok"]
        name, kind = summary["name"], summary["kind"]
        ident = await run_in_threadpool(rt.store.add_map, name, kind, summary, files)
        return {"id": ident, **summary, "source": f"stored:{ident}"}

    @app.get("/maps", dependencies=guarded, summary="Bundled and stored maps")
    async def list_maps(request: Request) -> dict[str, Any]:
        rt = runtime(request)
        bundled = await run_in_threadpool(rt.bundled_summaries)
        return {"maps": bundled + [{**m, "read_only": False} for m in rt.store.list_maps()]}

    @app.get("/maps/{map_id}", dependencies=guarded, summary="One map")
    async def get_map(map_id: str, request: Request) -> dict[str, Any]:
        rt = runtime(request)
        for b in await run_in_threadpool(rt.bundled_summaries):
            if b["id"] == map_id:
                return b
        return {**rt.store.map_summary(map_id), "read_only": False}

    @app.delete("/maps/{map_id}", dependencies=guarded, status_code=204, summary="Delete a stored map")
    async def delete_map(map_id: str, request: Request) -> Response:
        if any(b.name == map_id for b in BUNDLED):
            raise ReadOnly(f"{map_id} is a bundled map and read-only")
        runtime(request).store.delete_map(map_id)
        return Response(status_code=204)

    # -- trains ------------------------------------------------------------------
    @app.post("/trains", dependencies=guarded, status_code=201, summary="Store a train configuration")
    async def post_train(spec: dict[str, Any], request: Request) -> dict[str, Any]:
        train = train_from_mapping(spec, source="train", max_trailers=settings.max_trailers)
        clean = train_to_mapping(train)
        ident = await run_in_threadpool(runtime(request).store.add_train, train.name, clean)
        return {"id": ident, "name": train.name, "spec": clean}

    @app.get("/trains", dependencies=guarded, summary="Stored trains")
    async def list_trains(request: Request) -> dict[str, Any]:
        return {"trains": runtime(request).store.list_trains()}

    @app.get("/trains/{train_id}", dependencies=guarded, summary="One stored train")
    async def get_train(train_id: str, request: Request) -> dict[str, Any]:
        return {"id": train_id, "spec": runtime(request).store.train(train_id)}

    @app.delete("/trains/{train_id}", dependencies=guarded, status_code=204, summary="Delete a train")
    async def delete_train(train_id: str, request: Request) -> Response:
        runtime(request).store.delete_train(train_id)
        return Response(status_code=204)

    return app


def _map_name(raw: Any) -> str:
    name = str(raw)
    if not 0 < len(name) <= MAX_NAME or not name.isprintable():
        raise InvalidRequestError(f"must be 1 to {MAX_NAME} printable characters", field="name")
    return name


def _map_ref(rt: _Runtime, ref: dict[str, Any]) -> dict[str, Any]:
    if ref.get("name") is not None:
        if not any(b.name == ref["name"] for b in BUNDLED):
            raise NotFound("bundled map", ref["name"])
        return {"bundled": ref["name"]}
    if ref.get("id") is not None:
        name, kind, files = rt.store.map_files(ref["id"])
        return {"kind": kind, "name": name, "files": files, "source": f"stored:{ref['id']}"}
    return {"geojson": ref["geojson"], "name": "inline", "source": "inline"}


def _train_spec(rt: _Runtime, raw: dict[str, Any]) -> dict[str, Any]:
    if set(raw) == {"id"}:
        return rt.store.train(str(raw["id"]))
    return train_to_mapping(train_from_mapping(raw, source="train", max_trailers=rt.settings.max_trailers))


def _render(rt: _Runtime, doc: dict[str, Any]) -> bytes:
    from trailerplan.service.plot import render_plan

    ref = doc["inputs"]["map"].get("ref") or {"bundled": doc["inputs"]["map"]["name"]}
    if "source" in ref and str(ref["source"]).startswith("stored:"):
        ident = str(ref["source"])[len("stored:") :]
        name, kind, files = rt.store.map_files(ident)
        ref = {"kind": kind, "name": name, "files": files, "source": ref["source"]}
    grid_map = load_map_ref(ref, rt.limits)
    buf = io.BytesIO()
    render_plan(grid_map, plan_from_dict(doc), buf)
    return buf.getvalue()
