"""``/maps``: bundled maps (read-only) and stored ones (GeoJSON layouts, map_server YAML + image)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Depends, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

from trailerplan.errors import InvalidRequestError, check_label
from trailerplan.kinematics.train import MAX_NAME
from trailerplan.maps import refs as maprefs
from trailerplan.maps.bundled import BUNDLED
from trailerplan.maps.zones import MapRules, zones_to_geojson
from trailerplan.service.deps import RuntimeDep, require_api_key
from trailerplan.service.errors import ReadOnly, input_error_body, request_id
from trailerplan.service.routes.plans import GeoJSONResponse
from trailerplan.service.schemas import FeatureCollectionOut, MapListOut, MapOut
from trailerplan.service.work import geojson_upload_job, map_image_job, map_zones_job, ros_upload_job

router = APIRouter(prefix="/maps", tags=["maps"], dependencies=[Depends(require_api_key)])

_UPLOAD_BODY = {
    "requestBody": {
        "content": {
            "application/json": {
                "schema": {"type": "object", "description": "GeoJSON FeatureCollection layout"}
            },
            "application/geo+json": {
                "schema": {"type": "object", "description": "GeoJSON FeatureCollection layout"}
            },
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "properties": {
                        "yaml": {"type": "string", "format": "binary"},
                        "image": {"type": "string", "format": "binary"},
                        "name": {"type": "string", "maxLength": MAX_NAME},
                        "zones": {"type": "string", "format": "binary", "description": "GeoJSON overlay"},
                        "speed_mask": {"type": "string", "format": "binary"},
                        "speed_mask_image": {"type": "string", "format": "binary"},
                        "speed_filter": {"type": "string", "maxLength": 100, "description": "TYPE,BASE,MULT"},
                        "keepout_mask": {"type": "string", "format": "binary"},
                        "keepout_mask_image": {"type": "string", "format": "binary"},
                    },
                }
            },
        }
    }
}


async def _file(form: Any, key: str) -> bytes | None:
    part = form.get(key)
    if part is None:
        return None
    if not hasattr(part, "read"):
        raise InvalidRequestError("must be a file field", field=key)
    data: bytes = await part.read()
    return data


async def _rules(form: Any) -> MapRules | None:
    """A map_server upload's traffic rules, from its optional file fields.

    ``zones`` (a GeoJSON overlay), ``speed_mask`` + ``speed_mask_image`` with ``speed_filter``
    (``TYPE,BASE,MULT``, Nav2's filter_info), ``keepout_mask`` + ``keepout_mask_image``.
    """
    zones = await _file(form, "zones")
    masks = {}
    for key in ("speed_mask", "keepout_mask"):
        raw, image = await _file(form, key), await _file(form, f"{key}_image")
        if (raw is None) != (image is None):
            raise InvalidRequestError(f"give {key} and {key}_image together", field=key)
        masks[key] = (raw, image) if raw is not None and image is not None else None
    filt = str(form.get("speed_filter") or "2,0,0.01")
    try:
        kind, base, mult = (float(v) for v in filt.split(","))
    except ValueError:
        raise InvalidRequestError("must be TYPE,BASE,MULTIPLIER (numbers)", field="speed_filter") from None
    if kind not in (1, 2) or not all(math.isfinite(v) for v in (base, mult)):
        raise InvalidRequestError(
            "type is 1 (percent) or 2 (m/s); base and multiplier finite", field="speed_filter"
        )
    if zones is None and masks["speed_mask"] is None and masks["keepout_mask"] is None:
        return None
    if zones is not None and len(zones) > 2_000_000:
        raise InvalidRequestError("is over 2 MB", field="zones")
    try:
        text = zones.decode("utf-8") if zones is not None else None
    except UnicodeDecodeError:
        raise InvalidRequestError("is not UTF-8 text", field="zones") from None
    return MapRules(text, masks["speed_mask"], (int(kind), base, mult), masks["keepout_mask"])


async def _ref(map_id: str, rt: Any) -> maprefs.MapRef:
    """The reference of a bundled map by name or a stored one by id (NotFound if neither)."""
    if any(b.name == map_id for b in BUNDLED):
        return maprefs.BundledMap(map_id)
    stored: maprefs.MapRef = await run_in_threadpool(rt.stored_map, map_id)
    return stored


def _map_name(given: Any, filename: str | None) -> str:
    """The map's name: the form's ``name`` (a label, checked), else the YAML file's stem if it is one."""
    if given:
        return check_label(given, "name")
    stem = Path(str(filename or "")).stem
    return stem if 0 < len(stem) <= MAX_NAME and stem.isprintable() else "map"


@router.post("", status_code=201, response_model=MapOut, summary="Store a map", openapi_extra=_UPLOAD_BODY)
async def post_map(request: Request, rt: RuntimeDep) -> Any:
    """Store a GeoJSON layout (JSON body) or a map_server YAML plus its image (multipart).

    Decoding, rasterising and validating run in the worker pool, never on the event loop,
    within ``upload_cpu_s`` of the worker's CPU and its memory cap (past either: 422).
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
        rules = await _rules(form)
        result = await rt.pool.run(
            ros_upload_job, yaml_bytes, image_bytes, image_name, name, rt.settings.upload_cpu_s, rules
        )
    else:
        result = await rt.pool.run(geojson_upload_job, await request.body(), rt.settings.upload_cpu_s)
    if result.error is not None:
        return JSONResponse(input_error_body(result.error, request_id(request)), 422)
    assert result.map is not None  # no error: the checked map
    summary, files = dict(result.map.summary), dict(result.map.files)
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
    png = await rt.pool.run(map_image_job, await _ref(map_id, rt))
    # Ids are never reused and maps never change, so a browser may keep the picture.
    return Response(png, media_type="image/png", headers={"Cache-Control": "private, max-age=3600"})


@router.get(
    "/{map_id}/zones",
    response_model=FeatureCollectionOut,
    response_class=GeoJSONResponse,
    summary="The map's traffic rules: one-way and speed zones (GeoJSON, local metres)",
)
async def get_map_zones(map_id: str, rt: RuntimeDep) -> Any:
    """Each zone as a Polygon feature, with its ``role``, ``name`` and rule.

    ``role`` is ``one_way`` (with ``yaw``, rad, the direction of travel) or ``speed_limit``
    (with ``max_speed_mps``, or ``max_speed_percent`` for a Nav2 percent mask).
    """
    zones = await rt.pool.run(map_zones_job, await _ref(map_id, rt))
    return zones_to_geojson(zones)


@router.delete("/{map_id}", status_code=204, response_class=Response, summary="Delete a stored map")
def delete_map(map_id: str, rt: RuntimeDep) -> Response:
    """Delete a stored map; bundled maps are read-only (403)."""
    if any(b.name == map_id for b in BUNDLED):
        raise ReadOnly(f"{map_id} is a bundled map and read-only")
    rt.store.delete_map(map_id)
    return Response(status_code=204)
