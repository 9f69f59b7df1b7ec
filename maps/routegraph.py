"""Route graphs in Nav2's route-server GeoJSON: Point nodes and LineString edges between them.

A node is a ``Point`` feature with an integer ``id``; an edge is a
``LineString`` (or a one-part ``MultiLineString``) with its own ``id`` and the
``startid`` and ``endid`` of its nodes. An edge is driven from its start node
to its end node, as Nav2's route server drives it, through whatever vertices
its line has between its two ends; where the line's ends are not at its nodes
(hand-edited graphs have that), the nodes win and a warning says so. Other
features (stations, zones) and other properties are ignored. Coordinates are
the map frame's metres, whatever ``crs`` the file declares.

Everything is checked before any use, and each problem names its feature:

>>> doc = {"type": "FeatureCollection", "features": [
...     {"type": "Feature", "properties": {"id": 1}, "geometry": {"type": "Point", "coordinates": [0, 0]}},
...     {"type": "Feature", "properties": {"id": 2}, "geometry": {"type": "Point", "coordinates": [5, 0]}},
...     {"type": "Feature", "properties": {"id": 10, "startid": 1, "endid": 2},
...      "geometry": {"type": "LineString", "coordinates": [[0, 0], [5, 0]]}}]}
>>> graph = route_graph_from_doc(doc, "g.geojson")
>>> len(graph.nodes), graph.edges[0].points
(2, ((0.0, 0.0), (5.0, 0.0)))
>>> doc["features"][2]["properties"]["endid"] = 3
>>> route_graph_from_doc(doc, "g.geojson")  # doctest: +ELLIPSIS
Traceback (most recent call last):
  ...
trailerplan.errors.InvalidRequestError: g.geojson: features[2].properties.endid: edge 10 ends at node 3, ...
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from trailerplan._parse import parse_text, read_bytes
from trailerplan.errors import InvalidRequestError
from trailerplan.maps.model import as_finite

__all__ = [
    "MAX_EDGE_VERTICES",
    "MAX_GRAPH_BYTES",
    "MAX_GRAPH_EDGES",
    "MAX_GRAPH_NODES",
    "RouteEdge",
    "RouteGraph",
    "RouteNode",
    "load_route_graph",
    "route_graph_from_bytes",
    "route_graph_from_doc",
]

# Size caps, each checked before the work it bounds: edges and nodes are counted before
# any is read, and a file's bytes before it is parsed.
MAX_GRAPH_EDGES = 20_000
MAX_GRAPH_NODES = 20_000
MAX_EDGE_VERTICES = 1_000
MAX_GRAPH_BYTES = 50_000_000
# Ids are Nav2's unsigned integers; this keeps them exact in JSON and SQLite alike.
MAX_ID = 2**53
# A drawn line's end this far (m) from its node is the node.
_SNAP_M = 0.01


@dataclass(frozen=True, slots=True)
class RouteNode:
    """A graph node: its id and map-frame position (m)."""

    id: int
    x: float
    y: float


@dataclass(frozen=True, slots=True)
class RouteEdge:
    """A directed edge, driven from ``start`` to ``end`` through ``points`` (ends at the nodes' positions).

    Attributes:
        name: How the edge is named in results where the file gives its id to an edge
            before it (Nav2's own depot graph does): ``ID~K`` for the K-th; else empty.
    """

    id: int
    start: int
    end: int
    points: tuple[tuple[float, float], ...]
    name: str = ""

    @property
    def label(self) -> str:
        """The edge's name in results (its id, unless the file repeats it)."""
        return self.name or str(self.id)

    @property
    def length(self) -> float:
        """Length of the drawn line, node to node (m)."""
        return sum(math.dist(a, b) for a, b in zip(self.points, self.points[1:], strict=False))

    def heading_out(self) -> float:
        """Heading of the line as it leaves the start node (rad)."""
        (x0, y0), (x1, y1) = self.points[0], self.points[1]
        return math.atan2(y1 - y0, x1 - x0)

    def heading_in(self) -> float:
        """Heading of the line as it reaches the end node (rad)."""
        (x0, y0), (x1, y1) = self.points[-2], self.points[-1]
        return math.atan2(y1 - y0, x1 - x0)

    def reverses(self, other: RouteEdge) -> bool:
        """Whether ``other`` runs back along this edge's own line, end to start."""
        return other.start == self.end and other.end == self.start and other.points == self.points[::-1]


@dataclass(frozen=True, slots=True)
class RouteGraph:
    """A validated route graph: nodes, directed edges and what was odd about the file.

    Attributes:
        source: The file or request part it came from.
        nodes: Every node, in file order.
        edges: Every edge, in file order.
        warnings: Oddities that did not stop the graph being used (each naming its feature).
        content_hash: SHA-256 of the nodes and edges as read.
    """

    source: str
    nodes: tuple[RouteNode, ...]
    edges: tuple[RouteEdge, ...]
    warnings: tuple[str, ...] = ()
    content_hash: str = ""

    def node_index(self) -> dict[int, RouteNode]:
        """Nodes by id."""
        return {n.id: n for n in self.nodes}

    def in_edges(self) -> dict[int, list[RouteEdge]]:
        """Edges by the node they end at, in file order."""
        out: dict[int, list[RouteEdge]] = {n.id: [] for n in self.nodes}
        for e in self.edges:
            out[e.end].append(e)
        return out

    def out_edges(self) -> dict[int, list[RouteEdge]]:
        """Edges by the node they start at, in file order."""
        out: dict[int, list[RouteEdge]] = {n.id: [] for n in self.nodes}
        for e in self.edges:
            out[e.start].append(e)
        return out


def load_route_graph(path: str | Path) -> RouteGraph:
    """Read and validate a route-graph file.

    Raises:
        InvalidRequestError: unreadable, too large, or invalid (naming the feature).
    """
    src = str(path)
    try:
        size = Path(path).stat().st_size
    except OSError as exc:
        raise InvalidRequestError(f"cannot read file ({exc.strerror})", source=src) from None
    if size > MAX_GRAPH_BYTES:
        raise InvalidRequestError(f"is {size} bytes, over the limit of {MAX_GRAPH_BYTES}", source=src)
    return route_graph_from_bytes(read_bytes(path, InvalidRequestError), src)


def route_graph_from_bytes(raw: bytes, source: str) -> RouteGraph:
    """Parse and validate a route graph's GeoJSON text.

    Raises:
        InvalidRequestError: too large, not JSON, or invalid (naming the feature).
    """
    if len(raw) > MAX_GRAPH_BYTES:
        raise InvalidRequestError(f"is {len(raw)} bytes, over the limit of {MAX_GRAPH_BYTES}", source=source)
    return route_graph_from_doc(parse_text(raw, "json", InvalidRequestError, source=source), source)


def _id(props: Mapping[str, Any], key: str, where: str, source: str) -> int:
    value = props.get(key)
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_ID:
        raise InvalidRequestError(
            f"must be an integer id in 0..{MAX_ID}, got {_show(value)}",
            field=f"{where}.properties.{key}",
            source=source,
        )
    return value


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _point(value: Any, where: str, source: str) -> tuple[float, float]:
    if not isinstance(value, list | tuple) or not 2 <= len(value) <= 3:
        raise InvalidRequestError(f"must be [x, y], got {_show(value)}", field=where, source=source)
    x, y = as_finite(value[0]), as_finite(value[1])
    if x is None or y is None:
        raise InvalidRequestError(
            f"must be finite numbers within ±1e6 m, got {_show(value)}", field=where, source=source
        )
    return (x, y)


def _line(geom: Mapping[str, Any], where: str, source: str) -> list[tuple[float, float]]:
    coords = geom.get("coordinates")
    if geom.get("type") == "MultiLineString":
        if not isinstance(coords, list) or len(coords) != 1:
            raise InvalidRequestError(
                "a MultiLineString edge must have exactly one line",
                field=f"{where}.coordinates",
                source=source,
            )
        coords, where = coords[0], f"{where}.coordinates[0]"
    else:
        where = f"{where}.coordinates"
    if not isinstance(coords, list) or len(coords) < 2:
        raise InvalidRequestError("needs at least two points", field=where, source=source)
    if len(coords) > MAX_EDGE_VERTICES:
        raise InvalidRequestError(
            f"has {len(coords)} points, over the limit of {MAX_EDGE_VERTICES}", field=where, source=source
        )
    return [_point(c, f"{where}[{k}]", source) for k, c in enumerate(coords)]


def _kind(feature: Any) -> str | None:
    """``node``, ``edge`` or ``None`` (a feature the graph ignores), from the geometry's type."""
    geom = feature.get("geometry") if isinstance(feature, dict) else None
    kind = geom.get("type") if isinstance(geom, dict) else None
    return {"Point": "node", "LineString": "edge", "MultiLineString": "edge"}.get(str(kind))


def route_graph_from_doc(doc: Any, source: str) -> RouteGraph:
    """Validate a parsed route graph.

    Raises:
        InvalidRequestError: naming the feature: over the size caps, a malformed id or
            coordinate, a duplicate id, an edge to a missing node, a loop or an edge of no length.
    """
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
        raise InvalidRequestError("must be a GeoJSON FeatureCollection", source=source)
    feats = doc.get("features")
    if not isinstance(feats, list):
        raise InvalidRequestError("must be a list", field="features", source=source)
    kinds = [_kind(f) for f in feats]
    n_edges, n_nodes = kinds.count("edge"), kinds.count("node")
    if n_edges > MAX_GRAPH_EDGES:
        raise InvalidRequestError(
            f"has {n_edges} edges, over the limit of {MAX_GRAPH_EDGES}", field="features", source=source
        )
    if n_nodes > MAX_GRAPH_NODES:
        raise InvalidRequestError(
            f"has {n_nodes} nodes, over the limit of {MAX_GRAPH_NODES}", field="features", source=source
        )
    if not n_edges:
        raise InvalidRequestError("has no LineString edges", field="features", source=source)
    nodes: dict[int, RouteNode] = {}
    where_of: dict[int, str] = {}
    for i, (f, kind) in enumerate(zip(feats, kinds, strict=True)):
        if kind != "node":
            continue
        where = f"features[{i}]"
        props = _props(f, where, source)
        ident = _id(props, "id", where, source)
        if ident in where_of:
            raise InvalidRequestError(
                f"id {ident} is already used by {where_of[ident]}",
                field=f"{where}.properties.id",
                source=source,
            )
        x, y = _point(f["geometry"].get("coordinates"), f"{where}.geometry.coordinates", source)
        nodes[ident] = RouteNode(ident, x, y)
        where_of[ident] = where
    edges: list[RouteEdge] = []
    warnings: list[str] = []
    repeats: dict[int, int] = {}
    for i, (f, kind) in enumerate(zip(feats, kinds, strict=True)):
        if kind != "edge":
            continue
        where = f"features[{i}]"
        props = _props(f, where, source)
        ident = _id(props, "id", where, source)
        name = ""
        if ident in where_of:
            # Nav2 wants ids unique, but its own depot graph repeats some: an edge's id names
            # nothing else here, so the edge is kept under a name of its own, with a warning.
            repeats[ident] = repeats.get(ident, 1) + 1
            name = f"{ident}~{repeats[ident]}"
            warnings.append(
                f"{where} (edge {ident}): id {ident} is already used by {where_of[ident]}; named {name}"
            )
        else:
            where_of[ident] = where
        ends = []
        for key, what in (("startid", "starts"), ("endid", "ends")):
            node = _id(props, key, where, source)
            if node not in nodes:
                raise InvalidRequestError(
                    f"edge {ident} {what} at node {node}, which the graph does not have",
                    field=f"{where}.properties.{key}",
                    source=source,
                )
            ends.append(nodes[node])
        start, end = ends
        if start.id == end.id:
            raise InvalidRequestError(
                f"edge {ident} starts and ends at node {start.id}", field=f"{where}.properties", source=source
            )
        drawn = _line(f["geometry"], f"{where}.geometry", source)
        points = _between(start, end, drawn)
        off = max(math.dist(drawn[0], points[0]), math.dist(drawn[-1], points[-1]))
        if off > _SNAP_M:
            warnings.append(
                f"{where} (edge {ident}): its line's ends lie up to {off:.2f} m from nodes {start.id} and "
                f"{end.id}; it is driven from node to node"
            )
        if len(points) < 2:
            raise InvalidRequestError(
                f"edge {ident} has no length: nodes {start.id} and {end.id} coincide",
                field=f"{where}.geometry",
                source=source,
            )
        edges.append(RouteEdge(ident, start.id, end.id, tuple(points), name))
    canonical = json.dumps(
        [[(n.id, n.x, n.y) for n in nodes.values()], [(e.label, e.start, e.end, e.points) for e in edges]],
        separators=(",", ":"),
    )
    return RouteGraph(
        source,
        tuple(nodes.values()),
        tuple(edges),
        tuple(warnings),
        hashlib.sha256(canonical.encode()).hexdigest(),
    )


def _props(feature: Mapping[str, Any], where: str, source: str) -> Mapping[str, Any]:
    props = feature.get("properties")
    if not isinstance(props, dict):
        raise InvalidRequestError("must be an object", field=f"{where}.properties", source=source)
    return props


def _between(start: RouteNode, end: RouteNode, drawn: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The line from node to node through the drawn line's inner vertices, repeats dropped."""
    out = [(start.x, start.y)]
    for p in [*drawn[1:-1], (end.x, end.y)]:
        if math.dist(p, out[-1]) > 1e-9:
            out.append(p)
    return out
