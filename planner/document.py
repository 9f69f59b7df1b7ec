"""The plan as a JSON document: one format for the CLI, the service, the batch runner and the API.

A batch writes each mission as a *record* ``{"id", "input_hash", "plan"}``;
:func:`read_plan_file` accepts that as well as a plain plan, so every command
that reads a plan reads both.

Footprints are GeoJSON with counter-clockwise exterior rings (RFC 7946
§3.1.6), but their coordinates are local planar metres in the map's frame,
not WGS 84: every feature says so in its properties, and the collection in
its ``coordinate_system`` member.
"""

from __future__ import annotations

import gc
import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import shapely.geometry

from trailerplan._parse import parse_text, read_bytes
from trailerplan.errors import InvalidRequestError
from trailerplan.maps.model import COORDINATE_SYSTEM

__all__ = [
    "COORDINATE_SYSTEM",
    "corridor_polygon",
    "footprints_geojson",
    "geojson_polygon",
    "on_grid",
    "plan_from_dict",
    "plan_to_dict",
    "read_json_file",
    "read_plan_file",
    "union_feature",
    "unwrap_plan",
]

_FRAME_PROPS = {"frame": "map", "units": "m"}
_PLAN_KEYS = {"status", "poses", "s", "corridor", "inputs"}


def _round(a: Any, digits: int = 4) -> Any:
    return np.round(np.asarray(a, dtype=float), digits).tolist()


# Served polygons' coordinates are on a grid of 10**-_GRID_DIGITS m, and grown by twice as much first.
_GRID_DIGITS = 4
_GRID_M = 10.0**-_GRID_DIGITS


def geojson_polygon(geom: shapely.Geometry) -> dict[str, Any]:
    """A (multi)polygon as GeoJSON geometry, exteriors counter-clockwise, to 0.1 mm.

    It is grown by twice the grid first, so the served polygon still holds
    every point of ``geom`` (:func:`on_grid`).

    >>> geojson_polygon(shapely.box(0.0, 0.0, 1.0, 2.0 / 3.0))["coordinates"][0][:3]
    [[1.0002, -0.0002], [1.0002, 0.6669], [-0.0002, 0.6669]]
    """
    return _geojson_geometry(shapely.orient_polygons(on_grid(geom), exterior_cw=False))


def on_grid(geom: shapely.Geometry) -> shapely.Geometry:
    """``geom`` grown by twice :data:`_GRID_M` (mitred), its vertices then rounded to the grid.

    Rounding moves a vertex, and so every point of the outline, by at most half the
    grid's diagonal (0.07 mm), less than the growth: every point of ``geom`` stays
    inside, so long as the rounded outline is still a valid one with as many rings.
    Where it is not (two vertices a rounding apart, a hole thinner than the grid),
    GEOS's snap rounding of the outline grown round does it instead; rounding the
    vertices is one pass over them, where snap rounding nodes every edge anew.
    """
    grown = shapely.buffer(geom, 2 * _GRID_M, join_style="mitre")
    rings = len(shapely.get_rings(shapely.get_parts(grown)))
    rounded = shapely.transform(grown, lambda xy: np.round(xy, _GRID_DIGITS))
    try:
        served = shapely.remove_repeated_points(rounded)
        if shapely.is_valid(served) and len(shapely.get_rings(shapely.get_parts(served))) == rings:
            return served
    except shapely.errors.GEOSException:
        pass  # a ring rounded down to fewer than four points
    return shapely.set_precision(shapely.buffer(geom, 2 * _GRID_M), _GRID_M)


def _polygon_rings(polygon: shapely.Geometry) -> list[list[list[float]]]:
    rings = shapely.get_rings(polygon)
    coords, index = shapely.get_coordinates(rings, return_index=True)
    cut = np.flatnonzero(np.diff(index)) + 1
    return [part.tolist() for part in np.split(coords, cut)]


def _geojson_geometry(geom: shapely.Geometry) -> dict[str, Any]:
    """GeoJSON of a (multi)polygon: what ``shapely.geometry.mapping`` gives, in lists.

    Each ring's coordinates come from one array, not from a loop over every vertex in Python.
    """
    if isinstance(geom, shapely.Polygon):
        return {"type": "Polygon", "coordinates": _polygon_rings(geom) if not geom.is_empty else []}
    if isinstance(geom, shapely.MultiPolygon):
        return {"type": "MultiPolygon", "coordinates": [_polygon_rings(g) for g in geom.geoms]}
    return dict(shapely.geometry.mapping(geom))


def corridor_polygon(path: np.ndarray, left: np.ndarray, right: np.ndarray) -> shapely.Geometry | None:
    """The corridor band: the tractor path (K, 3) widened by ``left``/``right`` (K,) metres.

    Made valid, so a tight turn's folded edge still gives a polygon; ``None``
    for fewer than two samples.
    """
    path = np.asarray(path, dtype=float)
    if len(path) < 2 or len(left) != len(path) or len(right) != len(path):
        return None
    n = np.stack([-np.sin(path[:, 2]), np.cos(path[:, 2])], axis=1)
    lhs = path[:, :2] + n * np.asarray(left)[:, None]
    rhs = path[:, :2] - n * np.asarray(right)[:, None]
    ring = np.vstack([lhs, rhs[::-1], lhs[:1]])
    return shapely.make_valid(shapely.Polygon(ring))


def footprints_geojson(plan: Any) -> dict[str, Any]:
    """GeoJSON FeatureCollection: each vehicle's swept polygon, then their union.

    Vehicle features carry ``"vehicle": i`` (0 the tractor) and
    ``"union": false``; the union carries ``"union": true`` and the list of
    ``vehicles`` it covers.
    """
    names = ["tractor"] + [f"trailer {i}" for i in range(1, plan.train.n_vehicles)]
    feats = []
    for v, geom in enumerate(plan.footprints):
        props = {"vehicle": v, "name": names[v], "union": False, "area_m2": round(geom.area, 4)}
        feats.append(
            {"type": "Feature", "properties": {**props, **_FRAME_PROPS}, "geometry": geojson_polygon(geom)}
        )
    if plan.footprints:
        props = {
            "name": "train",
            "union": True,
            "vehicles": list(range(len(plan.footprints))),
            "area_m2": round(plan.swept.area, 4),
        }
        feats.append(
            {
                "type": "Feature",
                "properties": {**props, **_FRAME_PROPS},
                "geometry": geojson_polygon(plan.swept),
            }
        )
    return {"type": "FeatureCollection", "coordinate_system": COORDINATE_SYSTEM, "features": feats}


@contextmanager
def _collector_paused() -> Iterator[None]:
    """Python's cycle collector held off while the arrays become lists, and then as it was.

    A plan's poses alone are tens of thousands of small lists; made in one go, they
    set off the collector's full passes over every object of a warm worker (a quarter
    of a million), which cost 6 ms of the 9 a plan's document took. Lists of numbers
    make no cycles for it to find. Another thread's pause may overlap this one: the
    collector ends up as it was before the first.
    """
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def plan_to_dict(plan: Any) -> dict[str, Any]:
    """The plan JSON the CLI writes and the service returns (DESIGN §2)."""
    with _collector_paused():
        doc: dict[str, Any] = {
            "status": plan.status,
            "poses": _round(plan.poses, 5),
            "s": _round(plan.s, 5),
            "footprints": footprints_geojson(plan),
            "corridor": {
                "s": _round(plan.s, 4),
                "left_m": _round(plan.corridor_left),
                "right_m": _round(plan.corridor_right),
            },
            "metrics": plan.metrics,
            "inputs": plan.inputs,
        }
        if len(plan.t):
            doc["t"] = _round(plan.t, 4)
            doc["v"] = _round(plan.v, 4)
            doc["kappa"] = _round(plan.kappa, 5)
    if plan.zone_limit is not None:
        doc["zone_limit_mps"] = [round(float(v), 4) if math.isfinite(v) else None for v in plan.zone_limit]
    if plan.reason:
        doc["reason"] = plan.reason
    if plan.explanation is not None:
        doc["explanation"] = plan.explanation.to_dict()
    if plan.largest_feasible_clearance_m is not None:
        doc["largest_feasible_clearance_m"] = plan.largest_feasible_clearance_m
    if plan.narrowest is not None:
        doc["narrowest"] = plan.narrowest.to_dict()
    return doc


def _is_union(feature: dict[str, Any]) -> bool:
    return bool(feature["properties"].get("union"))


def union_feature(doc: dict[str, Any]) -> dict[str, Any] | None:
    """The whole train's footprint feature of a plan document, if it has one."""
    return next((f for f in doc.get("footprints", {}).get("features", []) if _is_union(f)), None)


def plan_from_dict(doc: dict[str, Any]) -> Any:
    """Rebuild a :class:`trailerplan.planner.plan.Plan` from its JSON (for drawing a stored plan)."""
    from trailerplan.kinematics.train import train_from_mapping
    from trailerplan.planner.explain import Explanation
    from trailerplan.planner.plan import Narrowest, Plan

    train = train_from_mapping(doc["inputs"]["train"])
    feats = doc["footprints"]["features"]
    per_vehicle = tuple(shapely.geometry.shape(f["geometry"]) for f in feats if not _is_union(f))
    union = [shapely.geometry.shape(f["geometry"]) for f in feats if _is_union(f)]
    poses = np.asarray(doc["poses"], dtype=float).reshape(-1, train.n_vehicles, 3)
    corridor = doc.get("corridor") or {}
    return Plan(
        status=doc["status"],
        poses=poses,
        s=np.asarray(doc["s"], dtype=float),
        train=train,
        footprints=per_vehicle,
        swept=union[0] if union else shapely.Polygon(),
        corridor_left=np.asarray(corridor.get("left_m", []), dtype=float),
        corridor_right=np.asarray(corridor.get("right_m", []), dtype=float),
        metrics=doc.get("metrics", {}),
        inputs=doc.get("inputs", {}),
        reason=doc.get("reason", ""),
        t=np.asarray(doc.get("t", []), dtype=float),
        v=np.asarray(doc.get("v", []), dtype=float),
        kappa=np.asarray(doc.get("kappa", []), dtype=float),
        zone_limit=(
            np.array([np.inf if v is None else v for v in doc["zone_limit_mps"]], dtype=float)
            if doc.get("zone_limit_mps")
            else None
        ),
        explanation=Explanation(**doc["explanation"]) if doc.get("explanation") else None,
        largest_feasible_clearance_m=doc.get("largest_feasible_clearance_m"),
        narrowest=Narrowest(**doc["narrowest"]) if doc.get("narrowest") else None,
    )


def unwrap_plan(doc: Any, source: str) -> dict[str, Any]:
    """The plan inside a document: a plain plan, or a batch record's ``plan``.

    Raises:
        InvalidRequestError: neither, or a batch record of a mission that failed.
    """
    if isinstance(doc, dict) and "input_hash" in doc and "id" in doc:
        if "plan" not in doc:
            message = (doc.get("error") or {}).get("message", "no plan")
            raise InvalidRequestError(f"batch mission {doc['id']!r} has no plan: {message}", source=source)
        doc = doc["plan"]
    if not isinstance(doc, dict) or not set(doc) >= _PLAN_KEYS:
        raise InvalidRequestError(
            "is not a trailerplan plan (status, poses, s, corridor, inputs) nor a batch plan record",
            source=source,
        )
    return doc


def read_json_file(path: str | Path) -> Any:
    """Parse a JSON file, or raise an ``InvalidRequestError`` naming the file and the problem."""
    return parse_text(read_bytes(path, InvalidRequestError), "json", InvalidRequestError, source=str(path))


def read_plan_file(path: str | Path) -> dict[str, Any]:
    """Read a plan file: ``trailerplan plan --out``'s plan or ``batch``'s ``plans/<id>.json``.

    Raises:
        InvalidRequestError: unreadable, not JSON, or not a plan.
    """
    return unwrap_plan(read_json_file(path), str(path))
