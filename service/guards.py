"""The one check every write passes before its route runs: is this body meant for us.

A web page of any site can make the user's browser post to the service without
asking it first, as long as the body is ``text/plain``,
``application/x-www-form-urlencoded`` or ``multipart/form-data`` (a "simple"
request). Two rules close that door, for every route at once (an app-wide
dependency, keyed on the route the request matched):

* a body is taken only with a content type its route declares: JSON routes
  take ``application/json`` (a charset parameter is fine), ``POST /maps`` also
  ``application/geo+json`` and ``multipart/form-data``; anything else, and no
  content type at all, is a 415;
* a write that a browser marks as coming from another site
  (``Sec-Fetch-Site: cross-site`` or ``same-site``) is a 403. That covers the
  multipart upload, which a foreign page may send as a simple request.
  Clients that are not browsers send no such header and are not affected.
"""

from __future__ import annotations

from fastapi import Request
from fastapi.routing import APIRoute

from trailerplan.service.errors import CrossSite, UnsupportedMediaType

__all__ = ["declared_media_types", "guard_writes"]

_SAFE = frozenset({"GET", "HEAD", "OPTIONS"})
# What a browser says of a request it sends from our own page, or on the user's own action.
_OWN = frozenset({"same-origin", "none"})


def declared_media_types(route: APIRoute) -> tuple[str, ...]:
    """The media types a route's body may have, as its OpenAPI document declares them (none: no body)."""
    content = ((route.openapi_extra or {}).get("requestBody") or {}).get("content")
    if content:
        return tuple(sorted(content))
    if route.body_field is not None:
        return (str(getattr(route.body_field.field_info, "media_type", None) or "application/json"),)
    return ()


async def guard_writes(request: Request) -> None:
    """Refuse a cross-site write (403) and a body of an undeclared type (415)."""
    if request.method in _SAFE:
        return
    route = request.scope.get("route")
    declared = declared_media_types(route) if isinstance(route, APIRoute) else ()
    media = request.headers.get("content-type", "").split(";", 1)[0].strip().lower()
    if declared and media not in declared:
        raise UnsupportedMediaType(list(declared))
    site = request.headers.get("sec-fetch-site")
    if site is not None and site.lower() not in _OWN:
        raise CrossSite("a page of another site may not write here")
