"""GeoJSON obstacle layouts in metres.

A FeatureCollection of Polygon/MultiPolygon features. ``properties.role`` is
``obstacle`` (the default), ``keepout`` (blocks like an obstacle),
``boundary`` (at most one: the free space lies inside it), or a traffic rule
that blocks nothing: ``one_way`` (with ``yaw``, the direction of travel in
radians: inside it the tractor heads within ±90° of it) or ``speed_limit``
(with ``max_speed_mps``: no faster while any body overlaps it). ``Point``
features with ``"role": "station"`` are the map's stations
(:mod:`trailerplan.maps.stations`): they block nothing and are left out of the
content hash, so adding stations to a layout changes neither its cells nor the
hash its plans and caches key on. Without a boundary the free space is the features' bounding box grown by
``LAYOUT_MARGIN``. Rings must be closed, have four or more points and not
cross themselves: a self-intersecting ring is rejected, not repaired, since a
guessed repair could open floor that is not there.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from trailerplan._parse import parse_text, read_bytes
from trailerplan.errors import InvalidMapError, shown
from trailerplan.maps.model import (
    DEFAULT_LIMITS,
    MAX_COORDINATE,
    MAX_ZONE_SPEED,
    MIN_ZONE_SPEED,
    ZONE_KINDS,
    GridMap,
    MapLimits,
    Zone,
    as_finite,
    cell_half_diagonal,
)
from trailerplan.maps.stations import Station, check_unique, station_from_feature

__all__ = ["LAYOUT_MARGIN", "layout_from_bytes", "layout_from_geojson", "load_layout", "rasterize"]

LAYOUT_MARGIN = 2.0
# Smallest longer side of a boundary, and of the obstacles of a layout without one (m):
# below these the coordinates were not metres (longitude/latitude degrees, most likely).
MIN_BOUNDARY_SIDE_M = 1.0
MIN_OBSTACLES_SIDE_M = 0.1
# Longest side of a plausible plant floor (m): a layout over the size limit and longer
# than this was likely drawn in millimetres.
MAX_PLAUSIBLE_SIDE_M = 2000.0
_ROLES = ("obstacle", "keepout", "boundary", "one_way", "speed_limit")


def load_layout(path: str | Path, limits: MapLimits = DEFAULT_LIMITS, name: str | None = None) -> GridMap:
    """Load a GeoJSON layout file.

    Raises:
        InvalidMapError: naming the file, the feature and the problem.
    """
    path = Path(path)
    raw = read_bytes(path, InvalidMapError)
    return layout_from_bytes(raw, limits, name=name or path.stem, source=str(path))


def layout_from_bytes(
    raw: bytes | str,
    limits: MapLimits = DEFAULT_LIMITS,
    *,
    name: str | None,
    source: str,
    field: str | None = None,
) -> GridMap:
    """Parse and validate a GeoJSON layout's text (a file's bytes or an upload's body).

    Args:
        raw: The JSON text, or its UTF-8 bytes.
        limits: Size limits.
        name: The map's name; ``None`` takes the document's own ``name`` (default ``layout``).
        source: Where it came from (a path, ``upload``, ...).
        field: Named in a syntax error's message (``body`` for an upload).

    Raises:
        InvalidMapError: naming the feature and the problem.
    """
    doc = parse_text(raw, "json", InvalidMapError, source=source, field=field)
    if name is None:
        own = doc.get("name") if isinstance(doc, dict) else None
        name = own if isinstance(own, str) and 0 < len(own) <= 200 and own.isprintable() else "layout"
    return layout_from_geojson(doc, limits, name=name, source=source)


def _count_points(coords: Any, depth: int) -> int:
    """Points in a GeoJSON coordinates array of this nesting (2 Polygon, 3 MultiPolygon); 0 if malformed."""
    if not isinstance(coords, list):
        return 0
    if depth == 1:
        return len(coords)
    return sum(_count_points(c, depth - 1) for c in coords)


def _ring(coords: Any, where: str, src: str) -> list[tuple[float, float]]:
    if not isinstance(coords, list):
        raise InvalidMapError("ring must be a list of [x, y] points", field=where, source=src)
    pts = []
    for j, p in enumerate(coords):
        if (
            not isinstance(p, list | tuple)
            or len(p) < 2
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in p[:2])
        ):
            raise InvalidMapError(f"point {j} must be [x, y] numbers", field=where, source=src)
        x, y = as_finite(p[0]), as_finite(p[1])
        if x is None or y is None:
            raise InvalidMapError(
                f"point {j} must be finite and within ±{MAX_COORDINATE:g} m", field=where, source=src
            )
        pts.append((x, y))
    if len(pts) < 4:
        raise InvalidMapError(
            f"ring has {len(pts)} points, a closed polygon needs at least 4", field=where, source=src
        )
    if pts[0] != pts[-1]:
        raise InvalidMapError(
            f"ring is not closed: first point {pts[0]} differs from last {pts[-1]}",
            field=where,
            source=src,
        )
    return pts


def _polygon(coords: Any, where: str, src: str) -> shapely.Polygon:
    if not isinstance(coords, list) or not coords:
        raise InvalidMapError("polygon needs at least one ring", field=where, source=src)
    rings = [_ring(r, f"{where}.rings[{k}]", src) for k, r in enumerate(coords)]
    poly = shapely.Polygon(rings[0], rings[1:])
    if not poly.is_valid:
        reason = shapely.is_valid_reason(poly)
        raise InvalidMapError(
            f"polygon is invalid ({reason}); rejected, not repaired: fix the ring",
            field=where,
            source=src,
        )
    if poly.area <= 0:
        raise InvalidMapError("polygon has no area", field=where, source=src)
    return poly


def _zone(role: str, label: str, shape: shapely.Geometry, props: dict, where: str, src: str) -> Zone:
    """A ``one_way`` or ``speed_limit`` feature's rule, its value checked."""
    if role == "one_way":
        yaw = props.get("yaw")
        v = as_finite(yaw)
        problem = (
            f"a one-way zone needs a finite yaw (rad, the direction of travel), got {shown(yaw)}"
            if v is None
            else f"yaw is in radians and must lie within [-2π, 2π], got {v:g}"
            f" (if that was degrees: {math.radians(v):.4f} rad)"
            if abs(v) > 2 * math.pi
            else None
        )
        if problem is not None or v is None:
            raise InvalidMapError(str(problem), field=f"{where}.properties.yaw", source=src)
        return Zone("one_way", label, shape, yaw=v)
    limit = props.get("max_speed_mps")
    v = as_finite(limit)
    if v is None or not MIN_ZONE_SPEED <= v <= MAX_ZONE_SPEED:
        raise InvalidMapError(
            f"a speed zone needs max_speed_mps, a speed in [{MIN_ZONE_SPEED:g}, {MAX_ZONE_SPEED:g}] m/s,"
            f" got {shown(limit)}",
            field=f"{where}.properties.max_speed_mps",
            source=src,
        )
    return Zone("speed_limit", label, shape, max_speed_mps=v)


def layout_from_geojson(
    doc: Any, limits: MapLimits = DEFAULT_LIMITS, *, name: str = "inline", source: str = "inline"
) -> GridMap:
    """Validate a GeoJSON FeatureCollection and build its map.

    Raises:
        InvalidMapError: naming the feature and the problem.
    """
    src = source
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
        raise InvalidMapError("must be a GeoJSON FeatureCollection", source=src)
    feats = doc.get("features")
    if not isinstance(feats, list):
        raise InvalidMapError("must be a list", field="features", source=src)
    if len(feats) > limits.max_features:
        raise InvalidMapError(
            f"has {len(feats)} features, over the limit of {limits.max_features}",
            field="features",
            source=src,
        )
    blocking: list[shapely.Geometry] = []
    named: list[tuple[str, str, shapely.Geometry]] = []
    zones: list[Zone] = []
    boundary: shapely.Geometry | None = None
    vertices = 0
    stations: list[Station] = []
    station_index: list[int] = []
    for i, f in enumerate(feats):
        where = f"features[{i}]"
        if not isinstance(f, dict) or f.get("type") != "Feature":
            raise InvalidMapError("must be a GeoJSON Feature", field=where, source=src)
        props = f.get("properties") or {}
        if not isinstance(props, dict):
            raise InvalidMapError("properties must be an object", field=where, source=src)
        role = props.get("role", "obstacle")
        if role == "station":
            stations.append(station_from_feature(props, f.get("geometry"), where, src))
            station_index.append(i)
            continue
        if role not in _ROLES:
            raise InvalidMapError(
                f"role must be one of {', '.join(_ROLES)} or station, got {shown(role)}",
                field=f"{where}.properties.role",
                source=src,
            )
        geom = f.get("geometry")
        if not isinstance(geom, dict) or geom.get("type") not in ("Polygon", "MultiPolygon"):
            got = geom.get("type") if isinstance(geom, dict) else geom
            raise InvalidMapError(
                f"geometry must be a Polygon or MultiPolygon, got {shown(got)}",
                field=f"{where}.geometry",
                source=src,
            )
        coords = geom.get("coordinates")
        # Counted from the raw lists, before any polygon is built or checked: the count
        # bounds the work those steps would cost.
        vertices += _count_points(coords, 2 if geom["type"] == "Polygon" else 3)
        if vertices > limits.max_vertices:
            raise InvalidMapError(
                f"layout has over {limits.max_vertices} vertices (the limit)", field=where, source=src
            )
        if geom["type"] == "Polygon":
            shape: shapely.Geometry = _polygon(coords, f"{where}.geometry", src)
        else:
            if not isinstance(coords, list) or not coords:
                raise InvalidMapError(
                    "MultiPolygon needs at least one polygon", field=f"{where}.geometry", source=src
                )
            shape = shapely.MultiPolygon(
                [_polygon(c, f"{where}.geometry.polygons[{k}]", src) for k, c in enumerate(coords)]
            )
        label = props.get("name") or props.get("id") or f.get("id") or where
        if role in ZONE_KINDS:
            zones.append(_zone(str(role), str(label)[:120], shape, props, where, src))
            continue
        named.append((str(label)[:120], str(role), shape))
        if role == "boundary":
            if boundary is not None:
                raise InvalidMapError(
                    "a second boundary feature; a layout has at most one", field=where, source=src
                )
            boundary = shape
        else:
            blocking.append(shape)
    if boundary is None and not blocking:
        raise InvalidMapError("has no polygon features", field="features", source=src)

    res = limits.geojson_resolution
    drawn = (boundary if boundary is not None else shapely.union_all(blocking)).bounds
    # A boundary under a metre has room for no train; obstacles alone (the map is their
    # box grown by LAYOUT_MARGIN) may be small, but not two cells across.
    _check_units(drawn, MIN_BOUNDARY_SIDE_M if boundary is not None else MIN_OBSTACLES_SIDE_M, src)
    if boundary is not None:
        xmin, ymin, xmax, ymax = boundary.bounds
    else:
        xmin, ymin, xmax, ymax = drawn
        xmin, ymin, xmax, ymax = (
            xmin - LAYOUT_MARGIN,
            ymin - LAYOUT_MARGIN,
            xmax + LAYOUT_MARGIN,
            ymax + LAYOUT_MARGIN,
        )
    # Snap the raster to whole cells around the extent.
    x0, y0 = math.floor(xmin / res) * res, math.floor(ymin / res) * res
    w = math.ceil((xmax - x0) / res - 1e-9)
    h = math.ceil((ymax - y0) / res - 1e-9)
    if w * h > limits.max_cells:
        width_m, height_m = w * res, h * res
        hint = ""
        if max(width_m, height_m) > MAX_PLAUSIBLE_SIDE_M:
            hint = (
                f"; coordinates are metres: if these were millimetres, the layout is"
                f" {width_m / 1000:.4g} x {height_m / 1000:.4g} m"
            )
        raise InvalidMapError(
            f"layout spans {w} x {h} cells at {res} m ({width_m:.6g} x {height_m:.6g} m),"
            f" over the limit of {limits.max_cells}{hint}",
            source=src,
        )
    frame = shapely.box(x0, y0, x0 + w * res, y0 + h * res)
    blocked_geom = shapely.union_all(blocking) if blocking else shapely.Polygon()
    if boundary is not None:
        blocked_geom = shapely.union(blocked_geom, shapely.difference(frame, boundary))
    blocked_geom = shapely.intersection(blocked_geom, frame)
    outer, inner = rasterize(blocked_geom, (x0, y0), res, (h, w))
    # Stations block nothing: the hash covers the rest of the document, so that the
    # caches, plans and batch records keyed on it stay valid when stations change.
    skip = set(station_index)
    blocking_doc = {**doc, "features": [f for i, f in enumerate(feats) if i not in skip]} if skip else doc
    canonical = json.dumps(blocking_doc, sort_keys=True, separators=(",", ":")).encode()
    return GridMap(
        name=name,
        source=src,
        kind="geojson",
        resolution=res,
        origin=(x0, y0),
        blocked=outer,
        blocked_inner=inner,
        content_hash=hashlib.sha256(canonical + f"|{res}".encode()).hexdigest(),
        obstacles=blocked_geom,
        feature_count=len(feats) - len(stations),
        features=tuple(named),
        zones=tuple(zones),
        stations=check_unique(stations, src),
    )


def _check_units(bounds: tuple[float, float, float, float], minimum: float, src: str) -> None:
    """Refuse a layout too small to be metres: it was drawn in degrees (or another unit).

    GeoJSON from a GIS tool is in longitude/latitude degrees, where a whole plant spans
    a few thousandths: read as metres that is a map of one cell, with no room for any
    train. A layout is in metres, in the plant's own frame.

    >>> _check_units((11.57, 48.13, 11.58, 48.14), 1.0, "s.json")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
      ...
    trailerplan.errors.InvalidMapError: s.json: features: layout spans only 0.01 x 0.01 m; ...degrees...
    """
    xmin, ymin, xmax, ymax = bounds
    if max(xmax - xmin, ymax - ymin) >= minimum:
        return
    degrees = xmin >= -180 and xmax <= 180 and ymin >= -90 and ymax <= 90
    hint = (
        "; these look like longitude/latitude degrees: give the layout in metres, in the plant's own frame"
        if degrees
        else "; coordinates are metres"
    )
    raise InvalidMapError(
        f"layout spans only {xmax - xmin:.3g} x {ymax - ymin:.3g} m{hint}", field="features", source=src
    )


def rasterize(
    geom: shapely.Geometry, origin: tuple[float, float], res: float, shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """Cells a geometry touches and cells wholly inside it.

    A cell is touched when its centre is inside or the boundary passes within
    half a cell diagonal of its centre; wholly inside when its centre is
    inside and the boundary is farther than that.

    Returns:
        ``(touched, inside)``, each (H, W) bool with row 0 at ``origin[1]``.
    """
    h, w = shape
    xs = origin[0] + (np.arange(w) + 0.5) * res
    ys = origin[1] + (np.arange(h) + 0.5) * res
    if geom.is_empty:
        empty = np.zeros(shape, dtype=bool)
        return empty, empty.copy()
    shapely.prepare(geom)
    edge = shapely.boundary(geom)
    shapely.prepare(edge)
    half_diag = cell_half_diagonal(res) * (1 + 1e-9)
    # Only cells whose box meets the boundary's buffered outline need the distance test.
    band = shapely.buffer(edge, half_diag, quad_segs=2)
    shapely.prepare(band)
    touched = np.empty(shape, dtype=bool)
    inside = np.empty(shape, dtype=bool)
    # A block of rows at a time: one GEOS call over a whole 10-million-cell raster runs
    # for seconds, and an upload's CPU budget (a signal, seen between calls) must be
    # able to stop it; the coordinate arrays stay small too.
    step = max(1, _BLOCK_CELLS // w)
    for r0 in range(0, h, step):
        X, Y = np.meshgrid(xs, ys[r0 : r0 + step])
        centre_in = shapely.intersects_xy(geom, X, Y)  # inside or on the boundary
        near = np.zeros(X.shape, dtype=bool)
        cand = shapely.intersects_xy(band, X, Y)
        if cand.any():
            near[cand] = shapely.dwithin(edge, shapely.points(X[cand], Y[cand]), half_diag)
        touched[r0 : r0 + step] = centre_in | near
        inside[r0 : r0 + step] = centre_in & ~near
    return touched, inside


# Cells tested per block of rows in rasterize (tens of milliseconds of GEOS each).
_BLOCK_CELLS = 1 << 18
