"""Stations: named line-side handover points of a map, where a milk run's train stops.

A station is a point and a direction of travel past it (``yaw``, radians), and
optionally the ``side`` of the aisle its handover lies on. They come from

- a GeoJSON layout: ``Point`` features with ``"role": "station"``, a ``name``,
  a ``yaw`` and an optional ``side`` (:func:`station_from_feature`);
- a stations YAML next to a ROS map (``<map>.stations.yaml``:
  ``stations: [{name, x, y, yaw, side}]``, :func:`stations_from_doc`);
- a Nav2 route-server graph: its ``Point`` features, each heading along its
  first outgoing edge (:func:`stations_from_route_graph`).

>>> s = stations_from_doc({"stations": [{"name": "line-1", "x": 3, "y": 4, "yaw": 0, "side": "left"}]}, "x")
>>> s[0].name, s[0].side
('line-1', 'left')
>>> stations_from_doc({"stations": [{"name": "a", "x": 0, "y": 0}]}, "x")  # doctest: +ELLIPSIS
Traceback (most recent call last):
  ...
trailerplan.errors.InvalidMapError: x: stations[0].yaw: is required ...
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from trailerplan._parse import parse_text, read_bytes
from trailerplan.errors import InvalidMapError, shown, suggest

__all__ = [
    "MAX_STATIONS",
    "SIDES",
    "Station",
    "check_unique",
    "find_station",
    "load_stations_file",
    "station_from_feature",
    "stations_file",
    "stations_from_doc",
    "stations_from_route_graph",
    "stations_to_list",
]

# A plant has tens of stations; a thousand bounds what a map may declare (and a matrix's rows).
MAX_STATIONS = 1000
MAX_STATION_NAME = 100
SIDES = ("left", "right")
_KEYS = {"name", "x", "y", "yaw", "side", "role"}


@dataclass(frozen=True, slots=True)
class Station:
    """A named handover point: ``(x, y)`` in the map frame (m), ``yaw`` the direction of travel (rad)."""

    name: str
    x: float
    y: float
    yaw: float
    side: Literal["left", "right"] | None = None

    def as_dict(self) -> dict[str, Any]:
        """``{"name", "x", "y", "yaw", "side"}`` (the JSON shape of a station)."""
        return {"name": self.name, "x": self.x, "y": self.y, "yaw": self.yaw, "side": self.side}


def _number(value: Any, where: str, src: str, bound: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InvalidMapError(f"must be a finite number, got {shown(value)}", field=where, source=src)
    if abs(value) > bound:
        raise InvalidMapError(f"must lie within ±{bound:g}, got {value:g}", field=where, source=src)
    return float(value)


def _station(values: Mapping[str, Any], x: Any, y: Any, where: str, src: str) -> Station:
    name = values.get("name")
    if not isinstance(name, str) or not 0 < len(name) <= MAX_STATION_NAME or not name.isprintable():
        raise InvalidMapError(
            f"must be a printable name of 1 to {MAX_STATION_NAME} characters, got {shown(name)}",
            field=f"{where}.name",
            source=src,
        )
    if "yaw" not in values:
        raise InvalidMapError(
            "is required (radians, the direction of travel past the station)",
            field=f"{where}.yaw",
            source=src,
        )
    side = values.get("side")
    if side is not None and side not in SIDES:
        raise InvalidMapError(f"must be left or right, got {shown(side)}", field=f"{where}.side", source=src)
    return Station(
        name,
        _number(x, f"{where}.x", src, 1e6),
        _number(y, f"{where}.y", src, 1e6),
        _number(values["yaw"], f"{where}.yaw", src, 2 * math.pi),
        side,
    )


def station_from_feature(props: Mapping[str, Any], geom: Any, where: str, src: str) -> Station:
    """A station from a layout's ``Point`` feature (its ``properties`` and ``geometry``).

    Raises:
        InvalidMapError: naming the feature's field.
    """
    coords = geom.get("coordinates") if isinstance(geom, dict) else None
    if not isinstance(coords, list) or len(coords) < 2:
        raise InvalidMapError("a station's Point needs [x, y]", field=f"{where}.geometry", source=src)
    return _station(props, coords[0], coords[1], f"{where}.properties", src)


def _unique(stations: list[Station], field: str, src: str) -> tuple[Station, ...]:
    if len(stations) > MAX_STATIONS:
        raise InvalidMapError(
            f"has {len(stations)} stations, over the limit of {MAX_STATIONS}", field=field, source=src
        )
    seen: set[str] = set()
    for s in stations:
        if s.name in seen:
            raise InvalidMapError(f"two stations are named {s.name!r}", field=field, source=src)
        seen.add(s.name)
    return tuple(stations)


def check_unique(stations: list[Station], src: str) -> tuple[Station, ...]:
    """The stations as a tuple, once their count and names are checked."""
    return _unique(stations, "stations", src)


def stations_from_doc(doc: Any, src: str) -> tuple[Station, ...]:
    """Stations of a stations YAML/JSON document ``{"stations": [{name, x, y, yaw, side}]}``.

    Raises:
        InvalidMapError: naming the station's field.
    """
    if not isinstance(doc, dict) or not isinstance(doc.get("stations"), list):
        raise InvalidMapError("must be a mapping with a list 'stations'", source=src)
    items = doc["stations"]
    if len(items) > MAX_STATIONS:
        raise InvalidMapError(
            f"has {len(items)} stations, over the limit of {MAX_STATIONS}", field="stations", source=src
        )
    out = []
    for i, item in enumerate(items):
        where = f"stations[{i}]"
        if not isinstance(item, dict):
            raise InvalidMapError("must be a mapping", field=where, source=src)
        unknown = sorted(map(str, set(item) - _KEYS))
        if unknown:
            raise InvalidMapError(
                f"unknown key {unknown[0]!r}{suggest(unknown[0], _KEYS)}", field=where, source=src
            )
        for key in ("x", "y"):
            if key not in item:
                raise InvalidMapError("is required", field=f"{where}.{key}", source=src)
        out.append(_station(item, item["x"], item["y"], where, src))
    return _unique(out, "stations", src)


def stations_file(map_path: Path) -> Path:
    """Where a ROS map's stations live: ``<map stem>.stations.yaml`` beside its YAML."""
    return map_path.with_name(f"{map_path.stem}.stations.yaml")


def load_stations_file(path: Path) -> tuple[Station, ...]:
    """Read a stations YAML file.

    Raises:
        InvalidMapError: unreadable, not YAML, or a bad station (named).
    """
    doc = parse_text(read_bytes(path, InvalidMapError), "yaml", InvalidMapError, source=str(path))
    return stations_from_doc(doc, str(path))


def stations_from_route_graph(
    doc: Any, src: str, ids: Sequence[int] | None = None, prefix: str = "node-"
) -> tuple[Station, ...]:
    """Stations from a Nav2 route-server graph (GeoJSON): one per ``Point`` node.

    A node is named ``properties.name`` if it has one, else ``prefix`` + its ``id``; it
    heads along ``properties.yaw`` if given, else along its first outgoing edge
    (a ``LineString`` whose ``startid`` is the node), else 0.

    Args:
        doc: The graph's GeoJSON.
        src: Named in errors.
        ids: Only these node ids, in this order (default: every node).
        prefix: Of the generated names.

    Raises:
        InvalidMapError: not a graph, or an id it lacks.
    """
    if not isinstance(doc, dict) or not isinstance(doc.get("features"), list):
        raise InvalidMapError("must be a GeoJSON FeatureCollection", source=src)
    nodes: dict[int, tuple[dict[str, Any], list[float]]] = {}
    heading: dict[int, float] = {}
    for i, f in enumerate(doc["features"]):
        geom = f.get("geometry") if isinstance(f, dict) else None
        props = (f.get("properties") if isinstance(f, dict) else None) or {}
        if not isinstance(geom, dict) or not isinstance(props, dict):
            continue
        coords = geom.get("coordinates")
        if geom.get("type") == "Point" and isinstance(props.get("id"), int):
            if not isinstance(coords, list) or len(coords) < 2:
                raise InvalidMapError("a node's Point needs [x, y]", field=f"features[{i}]", source=src)
            nodes[props["id"]] = (props, coords)
        elif geom.get("type") == "LineString" and isinstance(props.get("startid"), int):
            start = props["startid"]
            if start not in heading and isinstance(coords, list) and len(coords) >= 2:
                (x0, y0, *_), (x1, y1, *_) = coords[0], coords[1]
                heading[start] = math.atan2(y1 - y0, x1 - x0)
    chosen = list(nodes) if ids is None else list(ids)
    out = []
    for k, ident in enumerate(chosen):
        if ident not in nodes:
            raise InvalidMapError(
                f"the graph has no node {ident}{suggest(str(ident), map(str, nodes))}",
                field=f"ids[{k}]",
                source=src,
            )
        props, coords = nodes[ident]
        name = props.get("name") if isinstance(props.get("name"), str) else f"{prefix}{ident}"
        yaw = props.get("yaw", heading.get(ident, 0.0))
        out.append(_station({"name": name, "yaw": yaw}, coords[0], coords[1], f"nodes[{ident}]", src))
    return _unique(out, "nodes", src)


def find_station(stations: Sequence[Station], name: Any, field: str) -> Station:
    """The station of that name, or an error listing the closest names.

    Raises:
        InvalidRequestError: no station has that name.
    """
    import difflib

    from trailerplan.errors import InvalidRequestError

    for s in stations:
        if s.name == name:
            return s
    names = [s.name for s in stations]
    if not names:
        raise InvalidRequestError(f"no station {shown(name)}: the map has no stations", field=field)
    near = difflib.get_close_matches(name, names, n=3, cutoff=0.5) if isinstance(name, str) else []
    hint = f"; closest: {', '.join(near)}" if near else ""
    listed = ", ".join(names[:8]) + (f" and {len(names) - 8} more" if len(names) > 8 else "")
    raise InvalidRequestError(f"no station {shown(name)}{hint} (the map's stations: {listed})", field=field)


def stations_to_list(stations: Sequence[Station]) -> list[dict[str, Any]]:
    """The JSON list of stations (``GET /maps/{id}/stations``, ``trailerplan maps stations``)."""
    return [s.as_dict() for s in stations]
