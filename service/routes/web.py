"""``/``: the viewer page and its assets, shipped in the package (no CDN: plants are often offline).

Also ``/docs`` and ``/redoc``, the API's documentation pages as FastAPI draws
them, each served with a policy that allows exactly what it loads.
"""

from __future__ import annotations

import re
from pathlib import Path

import fastapi_offline
from fastapi import APIRouter, FastAPI, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse
from fastapi.staticfiles import StaticFiles

from trailerplan.render import STATIC
from trailerplan.render.report import csp_hash

__all__ = ["CSP", "DOCS_ASSETS", "DOCS_ASSETS_URL", "STATIC", "add_docs", "router"]

# The page may talk to its own origin only; Leaflet positions tiles with inline styles.
CSP = (
    "default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; "
    "script-src 'self'; connect-src 'self'; object-src 'none'; frame-ancestors 'none'; "
    "base-uri 'none'; form-action 'none'"
)

# Swagger UI and ReDoc come from the package (fastapi-offline bundles their builds), not
# from a CDN: a plant network is often offline, and /docs was blank there. Both fetch
# /openapi.json; ReDoc runs its search in a worker made from a blob. Both pages load
# from this server only; their inline start-up scripts are allowed by hash. ReDoc's
# "API docs by Redocly" logo, its one off-site image, is refused (its alt text shows).
DOCS_ASSETS = Path(fastapi_offline.__file__).parent / "static"
DOCS_ASSETS_URL = "/static/docs"
_DOCS_CSP = (
    "default-src 'none'; script-src {scripts}; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; connect-src 'self'; "
    "frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
)
_REDOC_CSP = (
    "default-src 'none'; script-src {scripts}; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; connect-src 'self'; worker-src blob:; "
    "frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
)
_INLINE_SCRIPT = re.compile(r"<script>(.*?)</script>", re.DOTALL)

router = APIRouter(include_in_schema=False)


@router.get("/", response_class=FileResponse)
def viewer() -> FileResponse:
    """The viewer: maps, plans, planning from the page (``/?plan=ID`` opens a stored plan)."""
    return FileResponse(STATIC / "index.html", headers={"Content-Security-Policy": CSP})


def _with_policy(page: HTMLResponse, template: str) -> HTMLResponse:
    """The page with a policy that runs our own scripts, and its inline ones by hash."""
    body = bytes(page.body).decode("utf-8")
    scripts = " ".join(["'self'", *(csp_hash(s) for s in _INLINE_SCRIPT.findall(body))])
    page.headers["Content-Security-Policy"] = template.format(scripts=scripts)
    return page


def add_docs(app: FastAPI) -> None:
    """``/docs`` (Swagger UI) and ``/redoc``, with their assets under :data:`DOCS_ASSETS_URL`.

    In place of FastAPI's own pages, which come with no policy and load from a CDN.
    """
    # Mounted before /static, which would otherwise answer /static/docs/... with a 404.
    app.mount(DOCS_ASSETS_URL, StaticFiles(directory=DOCS_ASSETS), name="docs-assets")
    # No OAuth2 redirect page: the API has no OAuth2 flow.

    @app.get("/docs", include_in_schema=False)
    async def swagger_ui(request: Request) -> HTMLResponse:
        root = request.scope.get("root_path", "")
        assets = root + DOCS_ASSETS_URL
        page = get_swagger_ui_html(
            openapi_url=root + str(app.openapi_url),
            title=f"{app.title} - Swagger UI",
            swagger_js_url=f"{assets}/swagger-ui-bundle.js",
            swagger_css_url=f"{assets}/swagger-ui.css",
            swagger_favicon_url=f"{assets}/favicon.png",
        )
        return _with_policy(page, _DOCS_CSP)

    @app.get("/redoc", include_in_schema=False)
    async def redoc(request: Request) -> HTMLResponse:
        root = request.scope.get("root_path", "")
        assets = root + DOCS_ASSETS_URL
        page = get_redoc_html(
            openapi_url=root + str(app.openapi_url),
            title=f"{app.title} - ReDoc",
            redoc_js_url=f"{assets}/redoc.standalone.js",
            redoc_favicon_url=f"{assets}/favicon.png",
            with_google_fonts=False,
        )
        return _with_policy(page, _REDOC_CSP)
