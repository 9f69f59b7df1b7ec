"""Traffic rules laid over any map: zone overlays in GeoJSON, and Nav2's costmap filter masks.

A layout carries its zones itself (``one_way`` and ``speed_limit`` features,
:mod:`trailerplan.maps.layout`). For a map_server map the same rules come
beside it:

- a GeoJSON overlay of ``one_way``, ``speed_limit`` and ``keepout`` features
  (:func:`with_overlay`);
- Nav2's costmap filter masks (:func:`with_speed_mask`, :func:`with_keepout_mask`):
  a mask is a map_server map whose cells hold values 0-100. For a speed mask the
  limit is ``base + multiplier * value`` for values 1-100 (0: no limit), in percent
  of the train's top speed (filter type 1) or in m/s (type 2), as Nav2's
  ``filter_info`` gives them; a keepout mask's occupied cells block like an obstacle.

A mask's cells of one value become one polygon (their rectangles merged), so its
zones are the same :class:`~trailerplan.maps.model.Zone` values a layout gives,
and a mask and the equivalent GeoJSON zones give the same limits.

>>> from trailerplan.maps.bundled import load_map
>>> depot = load_map("nav2-depot")
>>> overlay = {"type": "FeatureCollection", "features": [{"type": "Feature",
...     "properties": {"role": "speed_limit", "max_speed_mps": 0.5, "name": "dock"},
...     "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [3, 0], [3, 3], [0, 3], [0, 0]]]}}]}
>>> [(z.kind, z.max_speed_mps) for z in with_overlay(depot, overlay).zones]
[('speed_limit', 0.5)]
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import shapely.geometry

from trailerplan._parse import parse_text, read_bytes
from trailerplan.errors import InvalidMapError, shown
from trailerplan.maps.geometry import merge_rectangles
from trailerplan.maps.layout import rasterize
from trailerplan.maps.model import COORDINATE_SYSTEM, DEFAULT_LIMITS, MAX_ZONE_SPEED, GridMap, MapLimits, Zone
from trailerplan.maps.ros import ros_map_from_bytes

__all__ = [
    "FILTER_TYPES",
    "MapRules",
    "load_filter_info",
    "mask_values",
    "with_keepout_mask",
    "with_overlay",
    "with_speed_mask",
    "zones_to_geojson",
]

# Nav2's filter_info types: 0 keepout, 1 speed limit in percent, 2 speed limit in m/s.
FILTER_TYPES = {0: "keepout", 1: "percent", 2: "absolute"}
# Most distinct values a speed mask may use (each becomes a zone).
MAX_MASK_VALUES = 100


def with_overlay(m: GridMap, doc: Any, *, source: str = "zones") -> GridMap:
    """``m`` with a GeoJSON overlay's traffic rules: ``one_way``, ``speed_limit`` and ``keepout`` features.

    Raises:
        InvalidMapError: naming the feature and the problem.
    """
    from trailerplan.maps.layout import _count_points, _polygon, _zone

    limits = DEFAULT_LIMITS
    if not isinstance(doc, dict) or not isinstance(doc.get("features"), list):
        raise InvalidMapError("must be a GeoJSON FeatureCollection", source=source)
    if len(doc["features"]) > limits.max_features:
        raise InvalidMapError(f"over {limits.max_features} features", field="features", source=source)
    zones: list[Zone] = []
    keepouts: list[shapely.Geometry] = []
    vertices = 0
    for i, f in enumerate(doc["features"]):
        where = f"features[{i}]"
        props = (f.get("properties") or {}) if isinstance(f, dict) else {}
        role = props.get("role") if isinstance(props, dict) else None
        if role not in ("one_way", "speed_limit", "keepout"):
            raise InvalidMapError(
                f"an overlay holds one_way, speed_limit and keepout features, got role {shown(role)}",
                field=f"{where}.properties.role",
                source=source,
            )
        geom = f.get("geometry")
        if not isinstance(geom, dict) or geom.get("type") != "Polygon":
            raise InvalidMapError("geometry must be a Polygon", field=f"{where}.geometry", source=source)
        vertices += _count_points(geom.get("coordinates"), 2)
        if vertices > limits.max_vertices:
            raise InvalidMapError(f"over {limits.max_vertices} vertices", field=where, source=source)
        shape = _polygon(geom.get("coordinates"), f"{where}.geometry", source)
        label = str(props.get("name") or where)[:120]
        if role == "keepout":
            keepouts.append(shape)
        else:
            zones.append(_zone(str(role), label, shape, props, where, source))
    out = _with_zones(m, tuple(zones), json.dumps(doc, sort_keys=True).encode())
    return _with_keepout(out, shapely.union_all(keepouts)) if keepouts else out


def mask_values(path: str | Path, limits: MapLimits = DEFAULT_LIMITS) -> tuple[GridMap, np.ndarray]:
    """A costmap filter mask: the map_server map it is, and its (H, W) cell values (-1 unknown, 0-100).

    Values follow map_server: with ``mode: trinary`` free cells are 0, occupied 100 and
    the rest unknown; with ``mode: scale`` cells between the thresholds scale linearly
    from 0 to 100 (Nav2's masks use ``scale``). Row 0 is the lower edge, as in every map.

    Raises:
        InvalidMapError: an unreadable or invalid mask (naming the field).
    """
    path = Path(path)
    return _mask_values(
        read_bytes(path, InvalidMapError), lambda name: (path.parent / name).read_bytes(), limits, str(path)
    )


def _mask_values(raw: bytes, image: Any, limits: MapLimits, source: str) -> tuple[GridMap, np.ndarray]:
    grey: list[tuple[np.ndarray, bool, float, float, str]] = []
    mask = ros_map_from_bytes(raw, image, limits, name="mask", source=source, grey_out=grey)
    pixels, negate, occ_th, free_th, mode = grey[0]
    shade = pixels.astype(float)[::-1] / 255.0
    occ = shade if negate else 1.0 - shade
    values = np.full(occ.shape, -1, dtype=np.int16)
    values[occ < free_th] = 0
    values[occ > occ_th] = 100
    if mode == "scale":
        between = (occ >= free_th) & (occ <= occ_th)
        values[between] = np.rint((occ[between] - free_th) / (occ_th - free_th) * 100.0).astype(np.int16)
    return mask, values


def with_speed_mask(
    m: GridMap,
    path: str | Path,
    filter_type: int,
    base: float = 0.0,
    multiplier: float = 1.0,
    limits: MapLimits = DEFAULT_LIMITS,
) -> GridMap:
    """``m`` with a Nav2 speed filter mask's limits as speed zones.

    Args:
        m: The map.
        path: The mask's map_server YAML.
        filter_type: 1 (percent of the train's top speed) or 2 (m/s), as Nav2's ``filter_info``.
        base: ``filter_info`` base.
        multiplier: ``filter_info`` multiplier; the limit is ``base + multiplier * value``.
        limits: Size limits for the mask.

    Raises:
        InvalidMapError: a bad mask, type, or a limit out of range (naming the value).
    """
    if filter_type not in (1, 2):
        raise InvalidMapError(
            f"a speed mask's filter type is 1 (percent) or 2 (m/s), got {shown(filter_type)}",
            field="filter_info.type",
            source=str(path),
        )
    for name, v in (("base", base), ("multiplier", multiplier)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
            raise InvalidMapError(f"must be a finite number, got {shown(v)}", field=f"filter_info.{name}")
    return _speed_zones(
        m,
        mask_values(path, limits),
        str(path),
        read_bytes(path, InvalidMapError),
        filter_type,
        base,
        multiplier,
    )


def _speed_zones(
    m: GridMap,
    mask_and_values: tuple[GridMap, np.ndarray],
    source: str,
    defining: bytes,
    filter_type: int,
    base: float,
    multiplier: float,
) -> GridMap:
    path = source
    mask, values = mask_and_values
    levels = sorted(int(v) for v in np.unique(values) if 1 <= v <= 100)
    if len(levels) > MAX_MASK_VALUES:
        raise InvalidMapError(f"uses {len(levels)} values, over {MAX_MASK_VALUES}", source=str(path))
    zones = []
    for level in levels:
        limit = float(base + multiplier * level)
        top = 100.0 if filter_type == 1 else MAX_ZONE_SPEED
        if not 0 < limit <= top:
            raise InvalidMapError(
                f"value {level} gives a limit of {limit:g} ({FILTER_TYPES[filter_type]}),"
                f" outside (0, {top:g}]",
                field="filter_info",
                source=str(path),
            )
        area = _cells_polygon(values == level, mask)
        name = f"{Path(path).stem} {level}"
        if filter_type == 1:
            zones.append(Zone("speed_limit", name, area, max_speed_percent=limit))
        else:
            zones.append(Zone("speed_limit", name, area, max_speed_mps=limit))
    return _with_zones(m, tuple(zones), defining + f"|{filter_type}|{base}|{multiplier}".encode())


def with_keepout_mask(m: GridMap, path: str | Path, limits: MapLimits = DEFAULT_LIMITS) -> GridMap:
    """``m`` with a Nav2 keepout filter mask: its occupied cells (value 100) block like an obstacle.

    Raises:
        InvalidMapError: a bad mask (naming the field).
    """
    return _keepout(m, mask_values(path, limits), read_bytes(path, InvalidMapError))


def _keepout(m: GridMap, mask_and_values: tuple[GridMap, np.ndarray], defining: bytes) -> GridMap:
    mask, values = mask_and_values
    out = _with_keepout(m, _cells_polygon(values == 100, mask))
    digest = hashlib.sha256(m.content_hash.encode() + defining).hexdigest()
    return replace(out, content_hash=digest)


def _cells_polygon(cells: np.ndarray, grid: GridMap) -> shapely.Geometry:
    """The union of a raster's cells as one polygon in the map frame (their rectangles merged first)."""
    rects = merge_rectangles(cells)
    res, (x0, y0) = grid.resolution, grid.origin
    x, y = x0 + rects[:, [1, 3]] * res, y0 + rects[:, [0, 2]] * res
    boxes = shapely.box(x[:, 0], y[:, 0], x[:, 1], y[:, 1])
    return shapely.union_all(boxes)


def _with_zones(m: GridMap, zones: tuple[Zone, ...], defining: bytes) -> GridMap:
    digest = hashlib.sha256(m.content_hash.encode() + b"|zones|" + defining).hexdigest()
    return replace(m, zones=(*m.zones, *zones), content_hash=digest)


def _with_keepout(m: GridMap, area: shapely.Geometry) -> GridMap:
    """``m`` with ``area`` blocked: the cells it touches, and its exact shape where the map has one."""
    if area.is_empty:
        return m
    touched, inside = rasterize(area, m.origin, m.resolution, m.shape)
    obstacles = m.obstacles
    if obstacles is not None:
        obstacles = shapely.union(obstacles, area)
    features = (*m.features, ("keepout mask", "keepout", area))
    digest = hashlib.sha256(m.content_hash.encode() + b"|keepout|" + shapely.to_wkb(area)).hexdigest()
    return replace(
        m,
        blocked=m.blocked | touched,
        blocked_inner=m.blocked_inner | inside,
        obstacles=obstacles,
        features=features,
        content_hash=digest,
    )


def load_filter_info(path: str | Path) -> tuple[int, float, float]:
    """Nav2 ``filter_info`` (``type``, ``base``, ``multiplier``) from a small YAML file."""
    raw = read_bytes(path, InvalidMapError)
    doc = parse_text(raw, "yaml", InvalidMapError, source=str(path))
    if not isinstance(doc, dict) or "type" not in doc:
        raise InvalidMapError("must be a mapping with type, base, multiplier", source=str(path))
    return doc["type"], doc.get("base", 0.0), doc.get("multiplier", 1.0)


def zones_to_geojson(zones: tuple[Zone, ...]) -> dict[str, Any]:
    """Zones as a GeoJSON FeatureCollection in the map frame, as ``GET /maps/{id}/zones`` serves them."""
    features = []
    for z in zones:
        props: dict[str, Any] = {"role": z.kind, "name": z.name}
        for key in ("yaw", "max_speed_mps", "max_speed_percent"):
            if getattr(z, key) is not None:
                props[key] = round(float(getattr(z, key)), 6)
        geometry = shapely.geometry.mapping(z.area)
        features.append({"type": "Feature", "properties": props, "geometry": geometry})
    return {"type": "FeatureCollection", "coordinate_system": COORDINATE_SYSTEM, "features": features}


@dataclass(frozen=True, slots=True)
class MapRules:
    """Traffic rules stored with a map_server map: a zone overlay and Nav2 filter masks, as sent.

    Attributes:
        zones: A GeoJSON overlay's text (one_way, speed_limit, keepout features).
        speed_mask: A speed mask's map_server YAML and image bytes.
        speed_filter: Its ``filter_info``: type (1 percent, 2 m/s), base, multiplier.
        keepout_mask: A keepout mask's map_server YAML and image bytes.
    """

    zones: str | None = None
    speed_mask: tuple[bytes, bytes] | None = None
    speed_filter: tuple[int, float, float] = (2, 0.0, 0.01)
    keepout_mask: tuple[bytes, bytes] | None = None

    def apply(self, m: GridMap, limits: MapLimits = DEFAULT_LIMITS) -> GridMap:
        """``m`` with these rules (messages name ``zones``, ``speed_mask`` or ``keepout_mask``)."""
        if self.zones is not None:
            doc = parse_text(self.zones, "json", InvalidMapError, source="zones")
            m = with_overlay(m, doc, source="zones")
        if self.speed_mask is not None:
            raw, image = self.speed_mask
            found = _mask_values(raw, lambda _: image, limits, "speed_mask")
            m = _speed_zones(m, found, "speed_mask", raw + image, *self.speed_filter)
        if self.keepout_mask is not None:
            raw, image = self.keepout_mask
            m = _keepout(m, _mask_values(raw, lambda _: image, limits, "keepout_mask"), raw + image)
        return m

    def to_files(self) -> dict[str, str]:
        """The rules as a stored map's extra files (under ``rules/``; images base64)."""
        import base64

        files: dict[str, str] = {}
        if self.zones is not None:
            files["rules/zones.geojson"] = self.zones
        for key, mask in (("speed_mask", self.speed_mask), ("keepout_mask", self.keepout_mask)):
            if mask is not None:
                files[f"rules/{key}.yaml"] = mask[0].decode("utf-8")
                files[f"rules/{key}.image"] = base64.b64encode(mask[1]).decode()
        if self.speed_mask is not None:
            files["rules/speed_filter.json"] = json.dumps(list(self.speed_filter))
        return files

    @staticmethod
    def from_files(files: Any) -> MapRules | None:
        """The rules a stored map's files hold, or ``None`` when it has none."""
        import base64

        if not any(str(k).startswith("rules/") for k in files):
            return None

        def mask(key: str) -> tuple[bytes, bytes] | None:
            if f"rules/{key}.yaml" not in files:
                return None
            return files[f"rules/{key}.yaml"].encode(), base64.b64decode(files[f"rules/{key}.image"])

        kind, base, mult = json.loads(files.get("rules/speed_filter.json", "[2, 0.0, 0.01]"))
        return MapRules(
            files.get("rules/zones.geojson"), mask("speed_mask"), (kind, base, mult), mask("keepout_mask")
        )
