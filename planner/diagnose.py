"""Say *what* a blocked body hits, so a user can fix the pose.

The collision world only answers "hit or not", fast. When a start or goal
pose is refused, these functions look again, slowly and in words: which
named layout feature the body overlaps, or which blocked cell of a grid and
how far the vehicle's axle is from free floor, or that it leaves the map and
where the map's bounds are.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from scipy import ndimage

from trailerplan.kinematics.geometry import body_corners
from trailerplan.kinematics.train import Train
from trailerplan.maps.model import GridMap

__all__ = ["describe_map_hit", "vehicle_names"]

# How far around the axle to look for free floor on a grid (m).
_FREE_SEARCH_M = 5.0


def vehicle_names(train: Train) -> list[str]:
    """``["tractor", "trailer 1", ...]``."""
    return ["tractor"] + [f"trailer {i}" for i in range(1, train.n_vehicles)]


def _fmt_bounds(b: tuple[float, float, float, float]) -> str:
    return f"x {b[0]:.2f}..{b[2]:.2f} m, y {b[1]:.2f}..{b[3]:.2f} m"


def describe_map_hit(
    grid_map: GridMap,
    train: Train,
    pose: np.ndarray,
    vehicle: int,
    margin: float,
    say_bounds: bool = True,
) -> str:
    """What one vehicle of a train pose (N+1, 3) overlaps, in words.

    Args:
        grid_map: The map.
        train: The train.
        pose: (N+1, 3) ``[x, y, yaw]`` of every vehicle (m, rad).
        vehicle: Index of the vehicle that hits.
        margin: The clearance margin around every body (m).
        say_bounds: Whether a vehicle off the map is told the map's bounds (once per
            message is enough: a message about several vehicles says them for the first).
    """
    corners = body_corners(np.asarray(pose, dtype=float)[None], train)[0, vehicle]
    body = shapely.Polygon(corners)
    if margin > 0:
        body = body.buffer(margin, join_style="mitre")
    extent = shapely.box(*grid_map.extent)
    axle = pose[vehicle, :2]
    if not extent.contains(body):
        where = "lies off the map" if not extent.intersects(body) else "reaches off the map"
        bounds = (
            f"; the map spans {_fmt_bounds(grid_map.extent)}, its free floor {_fmt_bounds(grid_map.bounds)}"
            if say_bounds
            else ""
        )
        return f"{where} at ({axle[0]:.2f}, {axle[1]:.2f}){bounds}"
    if grid_map.features:
        hits = []
        for label, role, geom in grid_map.features:
            if role == "boundary":
                if not geom.contains(body):
                    hits.append(f"crosses the layout boundary {label!r}")
            elif geom.intersects(body):
                hits.append(f"overlaps {role} {label!r}")
        if hits:
            return "; ".join(hits[:4]) + (f" and {len(hits) - 4} more" if len(hits) > 4 else "")
    return _grid_hit(grid_map, body, axle)


def _grid_hit(grid_map: GridMap, body: shapely.Geometry, axle: np.ndarray) -> str:
    r = grid_map.resolution
    x0, y0, x1, y1 = body.bounds
    xs = np.arange(x0, x1 + r, r / 2)
    ys = np.arange(y0, y1 + r, r / 2)
    pts = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    pts = pts[shapely.contains_xy(body.buffer(r / 2), pts[:, 0], pts[:, 1])]
    blocked = pts[grid_map.is_blocked(pts)] if len(pts) else pts
    if not len(blocked):
        return "touches a blocked cell at its edge"
    # The blocked cell nearest the axle is the one a user looks for on the map.
    near = blocked[np.argmin(np.hypot(*(blocked - axle).T))]
    row, col = (int(v) for v in grid_map.cell_of(near))
    cx = grid_map.origin[0] + (col + 0.5) * r
    cy = grid_map.origin[1] + (row + 0.5) * r
    free = _free_distance(grid_map, axle)
    return f"overlaps blocked cell (row {row}, col {col}) at ({cx:.2f}, {cy:.2f}); {free}"


def _free_distance(grid_map: GridMap, axle: np.ndarray) -> str:
    r = grid_map.resolution
    h, w = grid_map.shape
    row, col = (int(v) for v in grid_map.cell_of(axle))
    k = math.ceil(_FREE_SEARCH_M / r)
    r0, r1, c0, c1 = max(0, row - k), min(h, row + k + 1), max(0, col - k), min(w, col + k + 1)
    if not (0 <= row < h and 0 <= col < w):
        return "its axle is off the map"
    window = grid_map.blocked[r0:r1, c0:c1]
    if not window[row - r0, col - c0]:
        return "its axle itself is on free floor"
    if window.all():
        return f"no free floor within {_FREE_SEARCH_M:g} m of its axle"
    dist = ndimage.distance_transform_edt(window) * r
    return f"free floor is {float(dist[row - r0, col - c0]):.2f} m from its axle"
