"""The one place where errors become HTTP answers."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from trailerplan.errors import InvalidInputError
from trailerplan.service.storage import NotFound

__all__ = ["QueueFull", "ReadOnly", "input_error_body", "install_handlers"]


class QueueFull(RuntimeError):
    """Every planning slot is taken; the client should retry later."""


class ReadOnly(PermissionError):
    """A bundled map cannot be changed."""


def input_error_body(exc: InvalidInputError | dict[str, Any]) -> dict[str, Any]:
    """``{"detail": {...}}`` naming the field and the problem (and the vehicle, if any)."""
    if isinstance(exc, dict):
        info = exc
    else:
        info = {
            "type": type(exc).__name__,
            "message": str(exc),
            "field": exc.field,
            "problem": exc.problem,
            "vehicle": getattr(exc, "vehicle", None),
        }
    return {"detail": {k: v for k, v in info.items() if v is not None}}


def install_handlers(app: FastAPI) -> None:
    """Map the domain's errors to status codes: 422, 404, 403, 503."""

    @app.exception_handler(InvalidInputError)
    async def _invalid(_: Request, exc: InvalidInputError) -> JSONResponse:
        return JSONResponse(input_error_body(exc), status_code=422)

    @app.exception_handler(NotFound)
    async def _missing(_: Request, exc: NotFound) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=404)

    @app.exception_handler(ReadOnly)
    async def _read_only(_: Request, exc: ReadOnly) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=403)

    @app.exception_handler(StarletteHTTPException)
    async def _http(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        # A body that cannot even be parsed is invalid input like any other: 422.
        status = 422 if exc.status_code == 400 else exc.status_code
        detail = f"request body cannot be parsed: {exc.detail}" if exc.status_code == 400 else exc.detail
        return JSONResponse({"detail": detail}, status_code=status, headers=exc.headers)

    @app.exception_handler(QueueFull)
    async def _full(_: Request, exc: QueueFull) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=503, headers={"Retry-After": "2"})
