"""The one place where errors become HTTP answers, all in one JSON shape.

Every 4xx and 5xx body is ``{"detail": {"field": ..., "message": ...,
"request_id": ...}}`` (plus ``type``, ``problem`` and ``vehicle`` for domain
errors), or ``{"detail": [ ... ]}`` with one such object per problem when a
request body fails validation. ``field`` is a dotted path (``goal.yaw``,
``train.trailers[1].link_length``) or ``null`` when no field is at fault.
Values from the request are never echoed whole (they may be 5 MB long, NaN or
a lone surrogate, which JSON cannot carry): a message shows at most a value's
type and a cut repr (:func:`trailerplan.errors.shown`). A full disk answers
507, whatever write found it full. A catch-all answers a JSON 500 with the
request id, and the log has the traceback under the same id.
"""

from __future__ import annotations

import logging
import math
import sqlite3
import types
import typing
import uuid
from typing import Any

import sqlalchemy as sa
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute
from pydantic import BaseModel
from starlette.exceptions import HTTPException as StarletteHTTPException

from trailerplan.errors import (
    ErrorInfo,
    InvalidInputError,
    closest,
    error_info,
    http_status,
    shown,
    suggest,
)
from trailerplan.maps.bundled import BUNDLED
from trailerplan.service.headers import SECURITY_HEADERS
from trailerplan.service.pool import WorkerDied
from trailerplan.service.storage import NotFound, StorageFull, is_disk_full
from trailerplan.vda5050.mqtt import BrokerUnreachable

__all__ = [
    "Conflict",
    "CrossSite",
    "QueueFull",
    "ReadOnly",
    "ShuttingDown",
    "Unauthorized",
    "UnsupportedMediaType",
    "error_body",
    "input_error_body",
    "install_handlers",
    "request_id",
    "safe_text",
]

log = logging.getLogger("trailerplan.service")


class QueueFull(RuntimeError):
    """Every planning slot is taken; the client should retry later."""


class ShuttingDown(RuntimeError):
    """The server's shutdown cut this request's work short (503 with ``Retry-After``: ask another replica)."""


class Conflict(RuntimeError):
    """The request cannot be done in the server's present state (409): a key in use, no broker."""

    def __init__(self, message: str, field: str | None = None, retry_after: int | None = None):
        self.field = field
        self.retry_after = retry_after
        super().__init__(message)


class ReadOnly(PermissionError):
    """A bundled map cannot be changed."""


class Unauthorized(PermissionError):
    """Missing or wrong API key."""


class UnsupportedMediaType(ValueError):
    """A request body sent with a content type its route does not declare (415)."""

    def __init__(self, declared: list[str]):
        self.declared = declared
        names = ", ".join(declared[:-1]) + (" or " if len(declared) > 1 else "") + declared[-1]
        super().__init__(f"this route takes a body of type {names}")


class CrossSite(PermissionError):
    """A browser sent this write from a page of another site (403)."""


def request_id(request: Request) -> str:
    """The id of this request (``X-Request-ID`` if the client sent a sane one)."""
    rid = getattr(request.state, "request_id", None)
    if rid is None:
        sent = request.headers.get("x-request-id", "")
        rid = sent if 0 < len(sent) <= 64 and sent.isascii() and sent.isprintable() else uuid.uuid4().hex
        request.state.request_id = rid
    return str(rid)


def safe_text(text: Any) -> str:
    """A message that survives JSON encoding whatever the client sent (at most 2,000 characters)."""
    return str(text).encode("utf-8", "replace").decode("utf-8")[:2000]


def error_body(message: str, field: str | None, rid: str, **extra: Any) -> dict[str, Any]:
    """``{"detail": {"field", "message", "request_id", ...}}``."""
    detail = {"field": field, "message": safe_text(message), "request_id": rid}
    detail.update({k: (safe_text(v) if isinstance(v, str) else v) for k, v in extra.items() if v is not None})
    return {"detail": detail}


def input_error_body(exc: InvalidInputError | ErrorInfo, rid: str) -> dict[str, Any]:
    """The body of a domain input error (an exception, or the data a worker sent back)."""
    info = exc if isinstance(exc, ErrorInfo) else error_info(exc)
    return error_body(
        info.message, info.field, rid, type=info.type, problem=info.problem, vehicle=info.vehicle
    )


def _loc(loc: tuple[Any, ...]) -> str | None:
    parts = [p for p in loc if p not in ("body", "query", "path", "header")]
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or None


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    """The pydantic models an annotation may hold (through ``X | None``, lists and dicts)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    if typing.get_origin(annotation) in (typing.Union, types.UnionType, list, dict, tuple):
        return [m for arg in typing.get_args(annotation) for m in _models_in(arg)]
    return []


def fields_at(model: type[BaseModel], path: tuple[Any, ...]) -> list[str]:
    """The field names the model nested at ``path`` in ``model`` has (none: no model there).

    >>> from trailerplan.service.schemas import PlanRequest
    >>> fields_at(PlanRequest, ("goal",))[:3]
    ['straight_tolerance', 'straight_train', 'tolerance_xy']
    >>> fields_at(PlanRequest, ("train",))
    []
    """
    models = [model]
    for part in path:
        if isinstance(part, int):
            continue  # a list's item: the models stay those of the list
        models = [
            inner
            for outer in models
            if part in outer.model_fields
            for inner in _models_in(outer.model_fields[part].annotation)
        ]
    names = {name for model in models for name in model.model_fields}
    return sorted(names)


def _validation_message(err: dict[str, Any], body_model: type[BaseModel] | None) -> str:
    msg = str(err.get("msg", "invalid"))
    value = err.get("input")
    if isinstance(value, float) and not math.isfinite(value):
        msg += " (got a non-finite number)"
    loc = tuple(err.get("loc", ()))
    if err.get("type") == "extra_forbidden" and body_model is not None and loc[:1] == ("body",) and loc[1:]:
        # As the CLI does: the closest known field, and the valid ones.
        known = fields_at(body_model, loc[1:-1])
        if known:
            msg = f"unknown field {shown(loc[-1])}{suggest(loc[-1], known)}"
    return msg


def _not_found_message(exc: NotFound) -> str:
    """The 404's message, with the bundled maps' names when a map name was misspelt (as the CLI does)."""
    names = [b.name for b in BUNDLED]
    if exc.kind == "bundled map":
        return f"no bundled map named {shown(exc.ident)}{suggest(exc.ident, names)}"
    if exc.kind == "map" and isinstance(exc.ident, str):
        match = closest(exc.ident, names)  # a stored id is random hex: a close name is a typo
        if match is not None:
            return f"{exc}; did you mean the bundled map {match!r}?"
    return str(exc)


def _body_model(request: Request) -> type[BaseModel] | None:
    """The pydantic model of the matched route's body, if it has one."""
    route = request.scope.get("route")
    field = route.body_field if isinstance(route, APIRoute) else None
    annotation = getattr(getattr(field, "field_info", None), "annotation", None)
    models = _models_in(annotation)
    return models[0] if len(models) == 1 else None


def install_handlers(app: FastAPI) -> None:
    """Map every error to its status and the one shape: 422, 404, 403, 401, 409, 413, 415, 503, 507, 500."""

    def answer(
        request: Request, status: int, message: str, field: str | None = None, **kw: Any
    ) -> JSONResponse:
        headers = kw.pop("headers", None)
        return JSONResponse(error_body(message, field, request_id(request), **kw), status, headers=headers)

    @app.exception_handler(InvalidInputError)
    async def _invalid(request: Request, exc: InvalidInputError) -> JSONResponse:
        return JSONResponse(input_error_body(exc, request_id(request)), status_code=http_status(exc))

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        rid = request_id(request)
        model = _body_model(request)
        items = [
            {
                "field": _loc(tuple(e.get("loc", ()))),
                "message": safe_text(_validation_message(e, model)),
                "request_id": rid,
            }
            for e in exc.errors()
        ]
        return JSONResponse({"detail": items}, status_code=422)

    @app.exception_handler(NotFound)
    async def _missing(request: Request, exc: NotFound) -> JSONResponse:
        return answer(request, 404, _not_found_message(exc))

    @app.exception_handler(ReadOnly)
    async def _read_only(request: Request, exc: ReadOnly) -> JSONResponse:
        return answer(request, 403, str(exc))

    @app.exception_handler(Unauthorized)
    async def _unauthorized(request: Request, exc: Unauthorized) -> JSONResponse:
        return answer(request, 401, "missing or wrong X-API-Key", "X-API-Key")

    @app.exception_handler(UnsupportedMediaType)
    async def _media(request: Request, exc: UnsupportedMediaType) -> JSONResponse:
        return answer(request, 415, str(exc), "Content-Type")

    @app.exception_handler(CrossSite)
    async def _cross_site(request: Request, exc: CrossSite) -> JSONResponse:
        return answer(request, 403, str(exc), "Sec-Fetch-Site")

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        if request.scope.get("trailerplan.body_too_large"):
            return answer(request, 413, "request body over the limit", "body")
        # A body that cannot even be parsed is invalid input like any other: 422.
        status = 422 if exc.status_code == 400 else exc.status_code
        message = (
            f"request body cannot be parsed: {exc.detail}" if exc.status_code == 400 else str(exc.detail)
        )
        return answer(request, status, message, "body" if status == 422 else None, headers=exc.headers)

    @app.exception_handler(Conflict)
    async def _conflict(request: Request, exc: Conflict) -> JSONResponse:
        headers = {"Retry-After": str(exc.retry_after)} if exc.retry_after else None
        return answer(request, 409, str(exc), exc.field, headers=headers)

    @app.exception_handler(QueueFull)
    async def _full(request: Request, exc: QueueFull) -> JSONResponse:
        return answer(request, 503, str(exc), headers={"Retry-After": "2"})

    @app.exception_handler(ShuttingDown)
    async def _stopping(request: Request, exc: ShuttingDown) -> JSONResponse:
        return answer(request, 503, str(exc), headers={"Retry-After": "1", "Connection": "close"})

    @app.exception_handler(BrokerUnreachable)
    async def _broker(request: Request, exc: BrokerUnreachable) -> JSONResponse:
        return answer(request, 503, str(exc), headers={"Retry-After": "5"})

    @app.exception_handler(WorkerDied)
    async def _died(request: Request, exc: WorkerDied) -> JSONResponse:
        return answer(request, 503, str(exc), headers={"Retry-After": "1"})

    @app.exception_handler(Exception)
    async def _crash(request: Request, exc: Exception) -> JSONResponse:
        rid = request_id(request)
        log.exception("unhandled error in request %s", rid)
        # Starlette answers this one outside every middleware: the headers come from here.
        return JSONResponse(
            error_body("internal error; the log has the details", None, rid),
            status_code=500,
            headers=SECURITY_HEADERS,
        )

    async def _disk(request: Request, exc: Exception) -> JSONResponse:
        if not is_disk_full(exc):
            return await _crash(request, exc)
        log.warning("request %s: the disk is full (%s)", request_id(request), type(exc).__name__)
        given = exc.strerror if isinstance(exc, StorageFull) else None
        return answer(request, 507, given or "the server's disk is full; nothing was stored")

    async def _database(request: Request, exc: Exception) -> JSONResponse:
        # A database that cannot be reached (PostgreSQL restarting, a network cut) or is busy past
        # the timeout (SQLite locked by another process) is the server's trouble, and passes.
        if is_disk_full(exc) or not isinstance(exc, sa.exc.OperationalError):
            return await _disk(request, exc)
        orig = type(exc.orig).__name__ if exc.orig is not None else type(exc).__name__
        log.warning("request %s: the database is unavailable (%s)", request_id(request), orig)
        return answer(
            request, 503, "the database is unavailable or busy; retry", headers={"Retry-After": "1"}
        )

    # An OSError's text may carry a server path: only a full disk gets an answer of its own.
    app.add_exception_handler(OSError, _disk)
    app.add_exception_handler(sqlite3.Error, _disk)
    app.add_exception_handler(sa.exc.DBAPIError, _database)
