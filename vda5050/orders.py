"""Plans as VDA 5050 orders: nodes and edges, each edge a NURBS with a corridor.

The tractor's path is split into edges where it changes between straight,
left and right (Dubins paths are made of exactly such pieces, so that is also
where the curvature changes sign or a straight meets a curve). Each edge
carries a cubic, clamped, non-rational NURBS (all weights 1) interpolating its
samples, within 0.02 m of the planned path; its ``length``; and a corridor
(reference point: the vehicle contour) as wide as the whole train reaches to
either side while the tractor drives that edge. Nodes carry the poses, with
the goal's tolerances at the last one.
"""

from __future__ import annotations

import datetime as dt
import itertools
import math
from collections.abc import Sequence
from importlib import resources
from typing import Any

import numpy as np
from scipy.interpolate import make_interp_spline

from trailerplan.errors import InvalidRequestError

__all__ = [
    "FIT_TOLERANCE",
    "TOPICS",
    "VERSIONS",
    "load_schema",
    "node_samples",
    "now_stamp",
    "order_from_plan",
    "progress_sample",
    "split_edges",
]

# The protocol versions orders are written in. 2.0.0 is still common in the field; its
# messages differ from 2.1.0 in field names (``allowedDeviationXy``) and lack corridors.
VERSIONS = ("2.0.0", "2.1.0", "3.0.0")
# The official schemas shipped for every version (the 2.0.0 factsheet schema too).
TOPICS = ("order", "instantActions", "state", "connection", "factsheet")
FIT_TOLERANCE = 0.02  # m, largest distance of an edge's NURBS from the planned tractor path
_MIN_EDGE = 0.3  # m: shorter pieces (the odd sample at a joint) merge into a neighbour
_STRAIGHT = 1e-3  # 1/m: curvature below this is straight


def load_schema(version: str, topic: str = "order") -> dict[str, Any]:
    """The official schema of a VDA 5050 version's topic (shipped with the package, MIT).

    Examples:
        >>> load_schema("2.0.0")["properties"]["nodes"]["items"]["properties"]["nodePosition"][
        ...     "properties"]["allowedDeviationXy"]["type"]
        'number'

    Raises:
        InvalidRequestError: an unknown version or topic.
    """
    import json

    if version not in VERSIONS:
        raise InvalidRequestError(f"must be one of {', '.join(VERSIONS)}, got {version!r}", field="version")
    if topic not in TOPICS:
        raise InvalidRequestError(f"must be one of {', '.join(TOPICS)}, got {topic!r}", field="topic")
    text = (
        resources.files("trailerplan.vda5050")
        .joinpath(f"schemas/{version}/{topic}.schema.json")
        .read_text()
    )
    schema: dict[str, Any] = json.loads(text)
    return schema


def split_edges(tractor: np.ndarray, s: np.ndarray, cuts_at: Sequence[int] = ()) -> list[tuple[int, int]]:
    """Sample ranges ``[i, j]`` (inclusive) of the edges of a tractor path.

    Args:
        tractor: (K, 3) tractor poses.
        s: (K,) arc length.
        cuts_at: Samples where an edge must end and the next begin, whatever its
            length (where a speed zone's limit starts or stops holding the train).
    """
    if len(tractor) < 2:
        return []
    ds = np.maximum(np.diff(s), 1e-12)
    dth = np.diff(np.unwrap(tractor[:, 2]))
    kind = np.sign(np.where(np.abs(dth / ds) < _STRAIGHT, 0.0, dth))
    cuts = [0, *(np.flatnonzero(np.diff(kind)) + 1).tolist(), len(kind)]
    pieces = [[a, b] for a, b in itertools.pairwise(cuts) if b > a]
    # Merge pieces too short to be an edge into their predecessor (or successor).
    merged: list[list[int]] = []
    for a, b in pieces:
        if (merged and s[b] - s[a] < _MIN_EDGE) or (
            merged and s[merged[-1][1]] - s[merged[-1][0]] < _MIN_EDGE
        ):
            merged[-1][1] = b
        else:
            merged.append([a, b])
    out = []
    for a, b in merged:
        inner = sorted({int(k) for k in cuts_at if a < k < b})
        out += list(itertools.pairwise([a, *inner, b]))
    return out


def _nurbs(xy: np.ndarray, s: np.ndarray) -> dict[str, Any]:
    """A clamped cubic (or lower, for few points) NURBS through samples of a path piece."""
    # A tour stands still at a stop: its pose is sampled twice (arrival and departure).
    moving = np.concatenate([[True], np.diff(s) > 1e-9])
    xy, s = xy[moving], s[moving]
    if len(s) < 2:  # a piece that does not move at all: a degenerate line on the spot
        xy, s = np.vstack([xy, xy]), np.array([s[0], s[0] + 1e-6])
    length = float(s[-1] - s[0])
    # Interpolation points every ~0.1 m keep the cubic within a millimetre of arcs of R >= 1 m.
    n = max(2, min(len(s), math.ceil(length / 0.1) + 1))
    pick = np.unique(np.round(np.linspace(0, len(s) - 1, n)).astype(int))
    u = (s[pick] - s[0]) / max(length, 1e-12)
    degree = int(min(3, len(pick) - 1))
    spline = make_interp_spline(u, xy[pick], k=degree)
    knots = np.clip(spline.t, 0.0, 1.0)
    return {
        "degree": degree,
        "knotVector": [round(float(k), 9) for k in knots],
        "controlPoints": [
            {"x": round(float(x), 6), "y": round(float(y), 6), "weight": 1.0} for x, y in spline.c
        ],
    }


def node_samples(plan: dict[str, Any]) -> list[int]:
    """The sample index of every node of a solved plan's order: the start, then each edge's end.

    The order's node ``{orderId}-n{i}`` stands at ``plan["poses"][node_samples(plan)[i]]``.
    """
    poses = np.asarray(plan["poses"], dtype=float)
    s = np.asarray(plan["s"], dtype=float)
    return [0] + [b for _, b in split_edges(poses[:, 0], s)]


def progress_sample(plan: dict[str, Any], last_node: int, x: float, y: float) -> tuple[int, float]:
    """Where along a plan a vehicle is: ``(sample, distance_m)``.

    The vehicle has passed node ``last_node`` of the plan's order, so it stands
    on the edge after it (or at the last node): the sample of that stretch
    nearest to its reported ``(x, y)``, and how far from it the vehicle is.
    """
    at = node_samples(plan)
    a = at[max(0, min(last_node, len(at) - 1))]
    b = at[min(last_node + 1, len(at) - 1)]
    xy = np.asarray(plan["poses"], dtype=float)[a : b + 1, 0, :2]
    d = np.hypot(xy[:, 0] - x, xy[:, 1] - y)
    k = int(np.argmin(d))
    return a + k, float(d[k])


def _tour_stops(plan: dict[str, Any]) -> dict[int, dict[str, Any]]:
    """A tour document's stops by the sample where the tractor stands at each (empty for a plan)."""
    tour = plan.get("tour")
    if not isinstance(tour, dict):
        return {}
    stops = tour.get("stops") or []
    out = {}
    for leg in tour.get("legs") or []:
        k = leg.get("to_stop")
        if isinstance(k, int) and 0 <= k < len(stops):
            out[int(leg["last"])] = stops[k]
    return out


def _stop_actions(stop: dict[str, Any], node_id: str) -> list[dict[str, Any]]:
    """A stop's actions (``pick``, ``drop``, ...) on its node: HARD, the cart's index as a parameter.

    The cart is the vehicle aligned at the station: 0 the tractor, k the k-th trailer.
    """
    align = stop.get("align", 0)
    cart = 0 if align in (None, "tractor") else int(align)
    return [
        {
            "actionType": str(action),
            "actionId": f"{node_id}-{j}-{action}",
            "blockingType": "HARD",
            "actionParameters": [
                {"key": "cart", "value": cart},
                {"key": "station", "value": str(stop["station"])},
                {"key": "dwell_s", "value": float(stop.get("dwell_s", 0.0))},
            ],
        }
        for j, action in enumerate(stop.get("actions") or [])
    ]


def order_from_plan(
    plan: dict[str, Any],
    version: str = "2.1.0",
    manufacturer: str = "trailerplan",
    serial: str = "tugger-1",
    order_id: str | None = None,
    timestamp: str | None = None,
    header_id: int = 0,
    released: int | None = None,
    first_node: int = 0,
    order_update_id: int = 0,
) -> dict[str, Any]:
    """A VDA 5050 order for a solved plan document (the JSON ``plan`` writes).

    ``header_id`` is the message counter of the vehicle's order topic (the
    sender counts up per vehicle).

    Order release: with ``released``, only the first ``released`` nodes (and
    the edges between them) are the base, the rest the horizon. An order
    update (``order_update_id`` + 1) starts at ``first_node``, the last node
    of the base the vehicle has, and releases up to the new ``released``;
    node and edge ids and sequence ids stay those of the whole order. Each version gets its own field names:
    2.0.0 spells ``allowedDeviationXy`` and has no corridors, 2.1.0 spells
    ``allowedDeviationXY`` and ``corridorRefPoint``, 3.0.0 gives the deviation
    as an ellipse, names ``corridorReferencePoint`` and drops the edges' node ids.

    Raises:
        InvalidRequestError: an unknown version, or a plan without a path.
    """
    if version not in VERSIONS:
        raise InvalidRequestError(f"must be one of {', '.join(VERSIONS)}, got {version!r}", field="version")
    if plan.get("status") != "solved" or not plan.get("poses"):
        raise InvalidRequestError("has no path to export (status is not solved)", field="plan.status")
    poses = np.asarray(plan["poses"], dtype=float)
    tractor = poses[:, 0]
    s = np.asarray(plan["s"], dtype=float)
    left = np.asarray(plan["corridor"]["left_m"], dtype=float)
    right = np.asarray(plan["corridor"]["right_m"], dtype=float)
    # A tour has no one goal: each stop's node carries its own tolerances (below).
    goal = plan["inputs"].get("goal") or {"tolerance_xy": 0.1, "tolerance_yaw": 0.1}
    map_id = str(plan["inputs"]["map"]["name"])
    order_id = order_id or str(plan.get("id") or "trailerplan-order")
    v3 = version.startswith("3.")
    v20 = version == "2.0.0"
    zone = plan.get("zone_limit_mps")
    # A speed zone's edges end where its limit starts or stops holding the train, so the
    # edges inside carry the zone's limit as their maxSpeed.
    changes: list[int] = []
    if zone:
        lim = np.array([np.inf if v is None else v for v in zone])
        for i in np.flatnonzero(lim[1:] != lim[:-1]).tolist():
            # Cut on the held side: where a tighter limit begins, or where the last held sample is.
            changes.append(i + 1 if lim[i + 1] < lim[i] else i)
    # A tour's stops are nodes of their own: the sample where each leg ends.
    stop_at = _tour_stops(plan)
    edges_idx = split_edges(tractor, s, [*changes, *stop_at])
    node_at = [0] + [b for _, b in edges_idx]
    base = len(node_at) if released is None else released
    if not 0 <= first_node < base <= len(node_at):
        raise InvalidRequestError(
            f"must release 1 to {len(node_at)} nodes from node {first_node}, got {base}", field="release"
        )
    nodes = []
    for i, k in enumerate(node_at):
        last = i == len(node_at) - 1
        stop = stop_at.get(k)
        dev = float(goal["tolerance_xy"]) if last else 0.1
        dev_theta = float(goal["tolerance_yaw"]) if last else 0.1
        if stop is not None:
            # The tractor's own tolerances at the stop, that hold the aligned cart to its station.
            dev = float(stop.get("tolerances", {}).get("xy_m", dev))
            dev_theta = float(stop.get("tolerances", {}).get("yaw_rad", dev_theta))
        # 3.0 allows an ellipse; a circle of the same radius says the same.
        dev_xy: Any = {"a": dev, "b": dev, "theta": 0.0} if v3 else dev
        nodes.append(
            {
                "nodeId": str(stop["station"]) if stop is not None else f"{order_id}-n{i}",
                "sequenceId": 2 * i,
                "released": i < base,
                "nodePosition": {
                    "x": round(float(tractor[k, 0]), 6),
                    "y": round(float(tractor[k, 1]), 6),
                    "theta": round(float(tractor[k, 2]), 6),
                    # 2.0.0's released schema spells it with a small y, and 2.0 vehicles read that.
                    "allowedDeviationXy" if v20 else "allowedDeviationXY": dev_xy,
                    "allowedDeviationTheta": dev_theta,
                    "mapId": map_id,
                },
                "actions": _stop_actions(stop, f"{order_id}-n{i}") if stop is not None else [],
            }
        )
    speed = np.asarray(plan["v"], dtype=float) if plan.get("v") else None
    edges = []
    for i, (a, b) in enumerate(edges_idx):
        edge: dict[str, Any] = {
            "edgeId": f"{order_id}-e{i}",
            "sequenceId": 2 * i + 1,
            "released": i + 1 < base,
            "orientation": 0.0,
            "orientationType": "TANGENTIAL",
            "length": round(float(s[b] - s[a]), 6),
            "trajectory": _nurbs(tractor[a : b + 1, :2], s[a : b + 1]),
            "actions": [],
        }
        if not v20:
            # Corridors came with 2.1: a 2.0 vehicle has no field for them.
            corridor: dict[str, Any] = {
                "leftWidth": round(float(left[a : b + 1].max()) + 1e-3, 4),
                "rightWidth": round(float(right[a : b + 1].max()) + 1e-3, 4),
            }
            corridor["corridorReferencePoint" if v3 else "corridorRefPoint"] = "CONTOUR"
            edge["corridor"] = corridor
        if speed is not None:
            # The speed profile's top speed on this edge: what the vehicle may drive there.
            edge["maxSpeed"] = round(float(speed[a : b + 1].max()), 3)
        if not v3:
            edge["startNodeId"] = nodes[i]["nodeId"]
            edge["endNodeId"] = nodes[i + 1]["nodeId"]
            edge["rotationAllowed"] = False
        edges.append(edge)
    stamp = timestamp or now_stamp()
    return {
        "headerId": header_id,
        "timestamp": stamp,
        "version": version,
        "manufacturer": manufacturer,
        "serialNumber": serial,
        "orderId": order_id,
        "orderUpdateId": order_update_id,
        "nodes": nodes[first_node:],
        "edges": edges[first_node:],
    }


def now_stamp() -> str:
    """Now as VDA 5050 writes time: ISO 8601 UTC to the millisecond, ``Z`` at the end."""
    return dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"


def load_factsheet_schema(version: str) -> dict[str, Any]:
    """The official factsheet schema of a VDA 5050 version."""
    return load_schema(version, "factsheet")


def _envelopes(train: Any) -> list[tuple[str, str, list[tuple[float, float]]]]:
    """Body rectangles of the straight train in the tractor's frame, then the train's outline."""
    from trailerplan.kinematics.geometry import body_corners
    from trailerplan.kinematics.rollout import chain_positions

    pose = chain_positions(np.zeros(3), np.zeros(len(train.trailers)), train)
    corners = body_corners(pose, train)
    names = ["tractor"] + [f"trailer {i}" for i in range(1, train.n_vehicles)]
    out = [
        (f"vehicle-{v}", names[v], [(round(float(x), 4), round(float(y), 4)) for x, y in corners[v]])
        for v in range(train.n_vehicles)
    ]
    xs, ys = corners[..., 0], corners[..., 1]
    x0, x1, y0, y1 = float(xs.min()), float(xs.max()), float(ys.min()), float(ys.max())
    out.append(("train", "straight train, all bodies", [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]))
    return out


def factsheet(
    train: Any,
    version: str = "2.1.0",
    manufacturer: str = "trailerplan",
    serial: str = "tugger-1",
    speed_max: float = 1.5,
    acceleration_max: float = 0.5,
    deceleration_max: float = 0.8,
    height_max: float = 1.8,
    max_load_mass: float = 1000.0,
    timestamp: str | None = None,
) -> dict[str, Any]:
    """A VDA 5050 factsheet for a train: class TUGGER, its dimensions and envelope polygons.

    The dynamic figures (speeds, accelerations, height, load) are not in a
    train spec: they are arguments with named defaults.
    """
    if version not in VERSIONS:
        raise InvalidRequestError(f"must be one of {', '.join(VERSIONS)}, got {version!r}", field="version")
    envelopes = _envelopes(train)
    outline = envelopes[-1][2]
    length = round(outline[1][0] - outline[0][0], 4)
    width = round(outline[2][1] - outline[0][1], 4)
    diff = train.tractor.kind == "differential"
    if version in ("2.0.0", "2.1.0"):
        # 2.0 and 2.1 share the factsheet's layout (2.0.0's schema has no header either).
        return {
            "version": version,
            "manufacturer": manufacturer,
            "serialNumber": serial,
            "typeSpecification": {
                "seriesName": train.name or "trailerplan train",
                "seriesDescription": f"tractor with {len(train.trailers)} passive trailers",
                "agvKinematic": "DIFF" if diff else "THREEWHEEL",
                "agvClass": "TUGGER",
                "maxLoadMass": max_load_mass,
                "localizationTypes": ["NATURAL"],
                "navigationTypes": ["AUTONOMOUS"],
            },
            "physicalParameters": {
                "speedMin": 0.0,
                "speedMax": speed_max,
                "accelerationMax": acceleration_max,
                "decelerationMax": deceleration_max,
                "heightMax": height_max,
                "width": width,
                "length": length,
            },
            "protocolLimits": {
                "maxStringLens": {},
                "maxArrayLens": {},
                "timing": {"minOrderInterval": 1.0, "minStateInterval": 1.0},
            },
            "protocolFeatures": {
                "optionalParameters": [
                    {"parameter": "order.edges.trajectory", "support": "SUPPORTED"},
                    {"parameter": "order.edges.corridor", "support": "SUPPORTED"},
                ],
                "agvActions": [],
            },
            "agvGeometry": {
                "envelopes2d": [
                    {"set": ident, "description": desc, "polygonPoints": [{"x": x, "y": y} for x, y in pts]}
                    for ident, desc, pts in envelopes
                ]
            },
            "loadSpecification": {},
        }
    kinematic = "DIFFERENTIAL" if diff else "THREE_WHEEL"
    stamp = timestamp or now_stamp()
    return {
        "headerId": 0,
        "timestamp": stamp,
        "version": version,
        "manufacturer": manufacturer,
        "serialNumber": serial,
        "typeSpecification": {
            "seriesName": train.name or "trailerplan train",
            "seriesDescription": f"tractor with {len(train.trailers)} passive trailers",
            # The published schema requires "mobileRobotKinematic" but defines
            # "mobileRobotKinematics": both are sent so either reading finds it.
            "mobileRobotKinematic": kinematic,
            "mobileRobotKinematics": kinematic,
            "mobileRobotClass": "TUGGER",
            "maximumLoadMass": max_load_mass,
            "localizationTypes": ["NATURAL"],
            "navigationTypes": ["FREELY_NAVIGATING"],
        },
        "physicalParameters": {
            "minimumSpeed": 0.0,
            "maximumSpeed": speed_max,
            "maximumAcceleration": acceleration_max,
            "maximumDeceleration": deceleration_max,
            "minimumHeight": 0.0,
            "maximumHeight": height_max,
            "width": width,
            "length": length,
        },
        "protocolLimits": {
            "maximumStringLengths": {},
            "maximumArrayLengths": {},
            "timing": {"minimumOrderInterval": 1.0, "minimumStateInterval": 1.0},
        },
        "protocolFeatures": {
            "optionalParameters": [
                {"parameter": "order.edges.trajectory", "support": "SUPPORTED"},
                {"parameter": "order.edges.corridor", "support": "SUPPORTED"},
            ],
            "mobileRobotActions": [],
        },
        "mobileRobotGeometry": {
            "envelopes2d": [
                {"envelope2dId": ident, "description": desc, "vertices": [{"x": x, "y": y} for x, y in pts]}
                for ident, desc, pts in envelopes
            ]
        },
        "loadSpecification": {},
    }
