"""ASGI middleware of the service: security headers, the body-size limit and the JSON access log.

All are pure ASGI (not ``BaseHTTPMiddleware``), so a client's disconnect stays
visible to the planning route, which cancels the solve when it sees one.
"""

from __future__ import annotations

import json
import logging
import time
import uuid
from collections.abc import Callable
from typing import Any

from trailerplan.service.errors import error_body
from trailerplan.service.headers import FALLBACK_CSP, SECURITY_HEADERS

__all__ = ["AccessLog", "BodyLimit", "SecurityHeaders"]

log = logging.getLogger("trailerplan.service")


class BodyLimit:
    """Answer 413 for bodies over the limit, declared or streamed."""

    def __init__(self, app: Any, limit: int):
        self.app = app
        self.limit = limit

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        """Pass the request on, counting its body."""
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


class SecurityHeaders:
    """``nosniff``, no referrer and no framing on every answer; a no-script policy on any page without one.

    Outermost of our middleware, so it sees the 413 and every other early answer too.
    """

    def __init__(self, app: Any):
        self.app = app
        self.extra = [(k.lower().encode(), v.encode()) for k, v in SECURITY_HEADERS.items()]

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        """Pass the request on, adding the headers to the answer's start."""
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def sending(message: dict) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers") or [])
                names = {k.lower() for k, _ in headers}
                headers += [(k, v) for k, v in self.extra if k not in names]
                ctype = next((v for k, v in headers if k.lower() == b"content-type"), b"")
                if ctype.startswith(b"text/html") and b"content-security-policy" not in names:
                    headers.append((b"content-security-policy", FALLBACK_CSP.encode()))
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, sending)


class AccessLog:
    """One JSON log line per request, with its planning time (pure ASGI: keeps disconnects visible)."""

    def __init__(self, app: Any):
        self.app = app

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        """Pass the request on and log one line when it ends."""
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
