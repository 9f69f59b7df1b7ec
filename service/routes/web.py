"""``/``: the viewer page and its assets, shipped in the package (no CDN: plants are often offline).

Also ``/docs`` and ``/redoc``, the API's documentation pages as FastAPI draws
them, each served with a policy that allows exactly what it loads.
"""

from __future__ import annotations

import re

from fastapi import APIRouter, FastAPI, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse

from trailerplan.render import STATIC
from trailerplan.render.report import csp_hash

__all__ = ["CSP", "STATIC", "add_docs", "router"]

# The page may talk to its own origin only; Leaflet positions tiles with inline styles.
CSP = (
    "default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; "
    "script-src 'self'; connect-src 'self'; object-src 'none'; frame-ancestors 'none'; "
    "base-uri 'none'; form-action 'none'"
)

# FastAPI's documentation pages load Swagger UI and ReDoc from this CDN, with FastAPI's
# icon (and ReDoc its fonts and logo); both fetch /openapi.json, and ReDoc runs its search
# in a worker made from a blob. Checked with Swagger UI 5.36 and ReDoc 2.5 in Chromium:
# both draw the API, and Swagger UI's "Try it out" gets its answer.
_CDN = "https://cdn.jsdelivr.net"
_ICON = "https://fastapi.tiangolo.com"
_DOCS_CSP = (
    "default-src 'none'; script-src {scripts}; style-src {cdn} 'unsafe-inline'; "
    "img-src 'self' data: {icon}; connect-src 'self'; "
    "frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
)
_REDOC_CSP = (
    "default-src 'none'; script-src {scripts}; style-src 'unsafe-inline' https://fonts.googleapis.com; "
    "font-src https://fonts.gstatic.com; img-src 'self' data: {icon} https://cdn.redoc.ly; "
    "connect-src 'self'; worker-src blob:; "
    "frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
)
_INLINE_SCRIPT = re.compile(r"<script>(.*?)</script>", re.DOTALL)

router = APIRouter(include_in_schema=False)


@router.get("/", response_class=FileResponse)
def viewer() -> FileResponse:
    """The viewer: maps, plans, planning from the page (``/?plan=ID`` opens a stored plan)."""
    return FileResponse(STATIC / "index.html", headers={"Content-Security-Policy": CSP})


def _with_policy(page: HTMLResponse, template: str) -> HTMLResponse:
    """The page with a policy that runs the CDN's scripts and its own inline ones, by hash."""
    body = bytes(page.body).decode("utf-8")
    scripts = " ".join([_CDN, *(csp_hash(s) for s in _INLINE_SCRIPT.findall(body))])
    page.headers["Content-Security-Policy"] = template.format(scripts=scripts, cdn=_CDN, icon=_ICON)
    return page


def add_docs(app: FastAPI) -> None:
    """``/docs`` (Swagger UI) and ``/redoc``, in place of FastAPI's own, which come with no policy."""
    # No OAuth2 redirect page: the API has no OAuth2 flow.

    @app.get("/docs", include_in_schema=False)
    async def swagger_ui(request: Request) -> HTMLResponse:
        url = request.scope.get("root_path", "") + str(app.openapi_url)
        page = get_swagger_ui_html(openapi_url=url, title=f"{app.title} - Swagger UI")
        return _with_policy(page, _DOCS_CSP)

    @app.get("/redoc", include_in_schema=False)
    async def redoc(request: Request) -> HTMLResponse:
        url = request.scope.get("root_path", "") + str(app.openapi_url)
        return _with_policy(get_redoc_html(openapi_url=url, title=f"{app.title} - ReDoc"), _REDOC_CSP)
