"""``/``: the viewer page and its assets, shipped in the package (no CDN: plants are often offline)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import FileResponse

from trailerplan.render import STATIC

__all__ = ["CSP", "STATIC", "router"]

# The page may talk to its own origin only; Leaflet positions tiles with inline styles.
CSP = (
    "default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; "
    "script-src 'self'; connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
)

router = APIRouter(include_in_schema=False)


@router.get("/", response_class=FileResponse)
def viewer() -> FileResponse:
    """The viewer: maps, plans, planning from the page (``/?plan=ID`` opens a stored plan)."""
    return FileResponse(STATIC / "index.html", headers={"Content-Security-Policy": CSP})
