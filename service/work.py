"""The service's own worker functions: map uploads and pictures, run in the planning pool.

Planning itself is :func:`trailerplan.fleet.jobs.run_plan_job`, shared with
the batch runner and Dask. Input errors come back as plain data,
``{"error": ...}``, so the server maps them without unpickling exception types.
"""

from __future__ import annotations

import base64
from pathlib import Path
from typing import Any

from trailerplan.errors import InvalidInputError, error_info
from trailerplan.fleet.jobs import worker_state
from trailerplan.maps.geometry import build_geometry
from trailerplan.maps.layout import layout_from_bytes
from trailerplan.maps.refs import MapRef, load_map_ref
from trailerplan.maps.ros import ros_map_from_bytes
from trailerplan.maps.summary import map_summary

__all__ = ["geojson_upload_job", "map_image_job", "render_plan_job", "ros_upload_job"]

# Longest file name kept from a multipart upload; anything odd is replaced.
_MAX_FILENAME = 100


def _error(exc: InvalidInputError) -> dict[str, Any]:
    return {"error": error_info(exc)}


def geojson_upload_job(body: bytes) -> dict[str, Any]:
    """Parse and validate an uploaded GeoJSON layout (in a worker).

    Returns:
        ``{"ok": (summary, files)}`` or ``{"error": {...}}``.
    """
    try:
        m = layout_from_bytes(body, worker_state().limits, name=None, source="upload", field="body")
        summary = map_summary(m, build_geometry(m))
        # It parsed as UTF-8 JSON, so the text decodes; stored as sent.
        return {"ok": (summary, {"layout.geojson": body.decode("utf-8")})}
    except InvalidInputError as exc:
        return _error(exc)


def _image_name(given: str | None, data: bytes) -> str:
    name = Path(str(given or "")).name
    ok = 0 < len(name) <= _MAX_FILENAME and name.isprintable() and name not in (".", "..")
    ok = ok and all(c.isalnum() or c in "-_." for c in name)
    if ok:
        return name
    return "map.png" if data[:8] == b"\x89PNG\r\n\x1a\n" else "map.pgm"


def ros_upload_job(
    yaml_bytes: bytes, image_bytes: bytes, image_name: str | None, name: str
) -> dict[str, Any]:
    """Decode and validate an uploaded map_server YAML and image (in a worker).

    Returns:
        ``{"ok": (summary, files)}`` or ``{"error": {...}}``; messages name
        ``yaml`` or ``image``, never a temporary path.
    """
    try:
        # The upload's image is the map's image, whatever file name the YAML gives.
        limits = worker_state().limits
        m = ros_map_from_bytes(yaml_bytes, lambda _: image_bytes, limits, name=name, source="yaml")
        summary = {**map_summary(m, build_geometry(m)), "source": "upload"}
        image = _image_name(image_name, image_bytes)
        files = {"map.yaml": yaml_bytes.decode("utf-8"), image: base64.b64encode(image_bytes).decode()}
        return {"ok": (summary, files)}
    except InvalidInputError as exc:
        return _error(exc)


def render_plan_job(ref: MapRef, doc: dict[str, Any]) -> bytes:
    """Draw a plan document on its map as PNG bytes (in a worker)."""
    import io

    from trailerplan.planner.document import plan_from_dict
    from trailerplan.render.plot import render_plan

    buf = io.BytesIO()
    render_plan(load_map_ref(ref, worker_state().limits), plan_from_dict(doc), buf)
    return buf.getvalue()


def map_image_job(ref: MapRef) -> bytes:
    """The map's cells as a PNG (in a worker): see :func:`trailerplan.render.mapimage.map_png`."""
    from trailerplan.render.mapimage import map_png

    return map_png(load_map_ref(ref, worker_state().limits))
