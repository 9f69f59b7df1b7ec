"""``/maps``: bundled maps (read-only) and stored ones (GeoJSON layouts, map_server YAML + image)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi import APIRouter, Depends, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

from trailerplan.errors import InvalidRequestError, check_label
from trailerplan.kinematics.train import MAX_NAME
from trailerplan.maps import refs as maprefs
from trailerplan.maps.bundled import BUNDLED
from trailerplan.service.deps import RuntimeDep, require_api_key
from trailerplan.service.errors import ReadOnly, input_error_body, request_id
from trailerplan.service.schemas import MapListOut, MapOut
from trailerplan.service.work import geojson_upload_job, map_image_job, ros_upload_job

router = APIRouter(prefix="/maps", tags=["maps"], dependencies=[Depends(require_api_key)])

_UPLOAD_BODY = {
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
                        "name": {"type": "string", "maxLength": MAX_NAME},
                    },
                }
            },
        }
    }
}


def _map_name(given: Any, filename: str | None) -> str:
    """The map's name: the form's ``name`` (a label, checked), else the YAML file's stem if it is one."""
    if given:
        return check_label(given, "name")
    stem = Path(str(filename or "")).stem
    return stem if 0 < len(stem) <= MAX_NAME and stem.isprintable() else "map"


@router.post("", status_code=201, response_model=MapOut, summary="Store a map", openapi_extra=_UPLOAD_BODY)
async def post_map(request: Request, rt: RuntimeDep) -> Any:
    """Store a GeoJSON layout (JSON body) or a map_server YAML plus its image (multipart).

    Decoding, rasterising and validating run in the worker pool, never on the event loop.
    """
    rt.require_space()
    if request.headers.get("content-type", "").startswith("multipart/form-data"):
        form = await request.form()
        yaml_part, image_part = form.get("yaml"), form.get("image")
        if not hasattr(yaml_part, "read") or not hasattr(image_part, "read"):
            raise InvalidRequestError("multipart needs file fields 'yaml' and 'image'", field="body")
        yaml_bytes = await yaml_part.read()  # type: ignore[union-attr]
        image_bytes = await image_part.read()  # type: ignore[union-attr]
        name = _map_name(form.get("name"), getattr(yaml_part, "filename", None))
        image_name = getattr(image_part, "filename", None)
        result = await rt.pool.run(ros_upload_job, yaml_bytes, image_bytes, image_name, name)
    else:
        result = await rt.pool.run(geojson_upload_job, await request.body())
    if "error" in result:
        return JSONResponse(input_error_body(result["error"], request_id(request)), 422)
    summary, files = result["ok"]
    ident = await run_in_threadpool(rt.store.add_map, summary["name"], summary["kind"], summary, files)
    return MapOut(**{**summary, "id": ident, "source": f"stored:{ident}", "read_only": False})


@router.get("", response_model=MapListOut, summary="Bundled and stored maps")
def list_maps(rt: RuntimeDep) -> MapListOut:
    """Bundled maps first, then stored ones, oldest first."""
    stored = [{**m, "read_only": False} for m in rt.store.list_maps()]
    return MapListOut(maps=[MapOut(**m) for m in rt.bundled_summaries() + stored])


@router.get("/{map_id}", response_model=MapOut, summary="One map")
def get_map(map_id: str, rt: RuntimeDep) -> MapOut:
    """A bundled map by name, or a stored one by id."""
    for b in rt.bundled_summaries():
        if b["id"] == map_id:
            return MapOut(**b)
    return MapOut(**{**rt.store.map_summary(map_id), "read_only": False})


@router.get(
    "/{map_id}/image.png",
    summary="The map as a picture",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}},
)
async def get_map_image(map_id: str, rt: RuntimeDep) -> Response:
    """One pixel per cell (big scans shrunk), north up, covering the map's ``extent``.

    Free floor is white, obstacles dark grey, unknown cells blue-grey, keepout
    zones pink, and floor outside a layout's boundary mid grey. Drawn in the
    worker pool: a big scan is CPU work.
    """
    ref: maprefs.MapRef
    if any(b.name == map_id for b in BUNDLED):
        ref = maprefs.BundledMap(map_id)
    else:
        ref = await run_in_threadpool(rt.stored_map, map_id)
    png = await rt.pool.run(map_image_job, ref)
    # Ids are never reused and maps never change, so a browser may keep the picture.
    return Response(png, media_type="image/png", headers={"Cache-Control": "private, max-age=3600"})


@router.delete("/{map_id}", status_code=204, response_class=Response, summary="Delete a stored map")
def delete_map(map_id: str, rt: RuntimeDep) -> Response:
    """Delete a stored map; bundled maps are read-only (403)."""
    if any(b.name == map_id for b in BUNDLED):
        raise ReadOnly(f"{map_id} is a bundled map and read-only")
    rt.store.delete_map(map_id)
    return Response(status_code=204)
