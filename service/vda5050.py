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
import math
from importlib import resources
from typing import Any

import numpy as np
from scipy.interpolate import make_interp_spline

from kinematics.errors import InvalidRequestError

__all__ = ["FIT_TOLERANCE", "VERSIONS", "load_schema", "order_from_plan", "split_edges"]

VERSIONS = ("2.1.0", "3.0.0")
FIT_TOLERANCE = 0.02  # m, largest distance of an edge's NURBS from the planned tractor path
_MIN_EDGE = 0.3  # m: shorter pieces (the odd sample at a joint) merge into a neighbour
_STRAIGHT = 1e-3  # 1/m: curvature below this is straight


def load_schema(version: str) -> dict[str, Any]:
    """The official order schema of a VDA 5050 version (shipped with the package, MIT)."""
    import json

    text = resources.files("service").joinpath(f"vda5050_schemas/{version}/order.schema.json").read_text()
    schema: dict[str, Any] = json.loads(text)
    return schema


def split_edges(tractor: np.ndarray, s: np.ndarray) -> list[tuple[int, int]]:
    """Sample ranges ``[i, j]`` (inclusive) of the edges of a tractor path.

    Args:
        tractor: (K, 3) tractor poses.
        s: (K,) arc length.
    """
    if len(tractor) < 2:
        return []
    ds = np.maximum(np.diff(s), 1e-12)
    dth = np.diff(np.unwrap(tractor[:, 2]))
    kind = np.sign(np.where(np.abs(dth / ds) < _STRAIGHT, 0.0, dth))
    cuts = [0, *(np.flatnonzero(np.diff(kind)) + 1).tolist(), len(kind)]
    pieces = [[a, b] for a, b in zip(cuts, cuts[1:], strict=False) if b > a]
    # Merge pieces too short to be an edge into their predecessor (or successor).
    merged: list[list[int]] = []
    for a, b in pieces:
        if (merged and s[b] - s[a] < _MIN_EDGE) or (merged and s[merged[-1][1]] - s[merged[-1][0]] < _MIN_EDGE):
            merged[-1][1] = b
        else:
            merged.append([a, b])
    return [(a, b) for a, b in merged]


def _nurbs(xy: np.ndarray, s: np.ndarray) -> dict[str, Any]:
    """A clamped cubic (or lower, for few points) NURBS through samples of a path piece."""
    length = float(s[-1] - s[0])
    # Interpolation points every ~0.1 m keep the cubic within a millimetre of arcs of R >= 1 m.
    n = max(2, min(len(s), int(math.ceil(length / 0.1)) + 1))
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


def order_from_plan(
    plan: dict[str, Any],
    version: str = "2.1.0",
    manufacturer: str = "trailerplan",
    serial: str = "tugger-1",
    order_id: str | None = None,
    timestamp: str | None = None,
) -> dict[str, Any]:
    """A VDA 5050 order for a solved plan document (the JSON ``plan`` writes).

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
    goal = plan["inputs"]["goal"]
    map_id = str(plan["inputs"]["map"]["name"])
    order_id = order_id or str(plan.get("id") or "trailerplan-order")
    v3 = version.startswith("3.")
    edges_idx = split_edges(tractor, s)
    node_at = [0] + [b for _, b in edges_idx]
    nodes = []
    for i, k in enumerate(node_at):
        last = i == len(node_at) - 1
        dev = float(goal["tolerance_xy"]) if last else 0.1
        # 3.0 allows an ellipse; a circle of the same radius says the same.
        dev_xy: Any = {"a": dev, "b": dev, "theta": 0.0} if v3 else dev
        nodes.append(
            {
                "nodeId": f"{order_id}-n{i}",
                "sequenceId": 2 * i,
                "released": True,
                "nodePosition": {
                    "x": round(float(tractor[k, 0]), 6),
                    "y": round(float(tractor[k, 1]), 6),
                    "theta": round(float(tractor[k, 2]), 6),
                    "allowedDeviationXY": dev_xy,
                    "allowedDeviationTheta": float(goal["tolerance_yaw"]) if last else 0.1,
                    "mapId": map_id,
                },
                "actions": [],
            }
        )
    edges = []
    for i, (a, b) in enumerate(edges_idx):
        corridor: dict[str, Any] = {
            "leftWidth": round(float(left[a : b + 1].max()) + 1e-3, 4),
            "rightWidth": round(float(right[a : b + 1].max()) + 1e-3, 4),
        }
        corridor["corridorReferencePoint" if v3 else "corridorRefPoint"] = "CONTOUR"
        edge: dict[str, Any] = {
            "edgeId": f"{order_id}-e{i}",
            "sequenceId": 2 * i + 1,
            "released": True,
            "orientation": 0.0,
            "orientationType": "TANGENTIAL",
            "length": round(float(s[b] - s[a]), 6),
            "trajectory": _nurbs(tractor[a : b + 1, :2], s[a : b + 1]),
            "corridor": corridor,
            "actions": [],
        }
        if not v3:
            edge["startNodeId"] = nodes[i]["nodeId"]
            edge["endNodeId"] = nodes[i + 1]["nodeId"]
            edge["rotationAllowed"] = False
        edges.append(edge)
    stamp = timestamp or dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"
    return {
        "headerId": 0,
        "timestamp": stamp,
        "version": version,
        "manufacturer": manufacturer,
        "serialNumber": serial,
        "orderId": order_id,
        "orderUpdateId": 0,
        "nodes": nodes,
        "edges": edges,
    }
