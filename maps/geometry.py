"""Derived representations of a map, computed once per map and cached by content hash."""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import shapely
from scipy import ndimage

from trailerplan.maps.model import GridMap

__all__ = ["GeometryCache", "MapGeometry", "build_geometry", "merge_rectangles"]


def merge_rectangles(blocked: np.ndarray) -> np.ndarray:
    """Cover the blocked cells exactly with few axis-aligned rectangles.

    Runs of blocked cells in each row are extended upwards while the rows
    above hold the same run, so racks and walls become one box each.

    Args:
        blocked: (H, W) bool.

    Returns:
        (R, 4) int ``[row0, col0, row1, col1)`` half-open cell ranges.
    """
    h, w = blocked.shape
    padded = np.zeros((h, w + 2), dtype=np.int8)
    padded[:, 1:-1] = blocked
    edges = np.diff(padded, axis=1)
    open_runs: dict[tuple[int, int], int] = {}
    out: list[tuple[int, int, int, int]] = []
    for r in range(h):
        starts = np.flatnonzero(edges[r] == 1)
        ends = np.flatnonzero(edges[r] == -1)
        runs = set(zip(starts.tolist(), ends.tolist(), strict=True))
        for run in list(open_runs):
            if run not in runs:
                out.append((open_runs.pop(run), run[0], r, run[1]))
        for run in runs:
            open_runs.setdefault(run, r)
    for run, r0 in open_runs.items():
        out.append((r0, run[0], h, run[1]))
    return np.array(sorted(out), dtype=np.int64).reshape(-1, 4)


@dataclass(frozen=True, slots=True, eq=False)
class MapGeometry:
    """What the collision world needs of a map.

    Attributes:
        boxes: (R, 4) ``[xmin, ymin, xmax, ymax]`` metres, exactly the blocked cells
            (raster maps) or ``None`` for layouts.
        triangles: (T, 3, 2) metres, a triangulation of a layout's blocked
            geometry, or ``None`` for raster maps.
        free_distance: (H+2, W+2) metres from each cell centre to the nearest
            centre of a touched (blocked) cell, the raster padded by one blocked cell.
        hit_distance: the same to cells wholly inside obstacles.
    """

    boxes: np.ndarray | None
    triangles: np.ndarray | None
    free_distance: np.ndarray
    hit_distance: np.ndarray

    @property
    def obstacle_count(self) -> int:
        """Number of FCL obstacle shapes (boxes or triangles)."""
        if self.boxes is not None:
            return len(self.boxes)
        return 0 if self.triangles is None else len(self.triangles)


def _distance(blocked: np.ndarray, res: float) -> np.ndarray:
    padded = np.ones((blocked.shape[0] + 2, blocked.shape[1] + 2), dtype=bool)
    padded[1:-1, 1:-1] = blocked
    if padded.all():
        return np.zeros(padded.shape)
    return np.asarray(ndimage.distance_transform_edt(~padded), dtype=float) * res


def build_geometry(m: GridMap) -> MapGeometry:
    """Compute the rectangles or triangles and the distance fields of a map."""
    boxes = triangles = None
    if m.obstacles is None:
        cells = merge_rectangles(m.blocked)
        r = m.resolution
        x0, y0 = m.origin
        boxes = (
            np.stack(
                [x0 + cells[:, 1] * r, y0 + cells[:, 0] * r, x0 + cells[:, 3] * r, y0 + cells[:, 2] * r],
                axis=1,
            )
            if len(cells)
            else np.zeros((0, 4))
        )
    else:
        tris = shapely.constrained_delaunay_triangles(m.obstacles)
        parts = [
            np.asarray(shapely.get_coordinates(t.exterior))[:3]
            for t in getattr(tris, "geoms", [])
            if t.area > 0
        ]
        triangles = np.array(parts).reshape(-1, 3, 2)
    free = _distance(m.blocked, m.resolution)
    hit = free if m.blocked_inner is m.blocked else _distance(m.blocked_inner, m.resolution)
    return MapGeometry(boxes, triangles, free, hit)


class GeometryCache:
    """A bounded LRU of :class:`MapGeometry` keyed by a map's content hash.

    One instance lives with whoever holds maps for long (a planning worker,
    the service); nothing is cached at module level.
    """

    def __init__(self, capacity: int = 8):
        self._capacity = capacity
        self._items: OrderedDict[str, MapGeometry] = OrderedDict()

    def get(self, m: GridMap) -> MapGeometry:
        """The geometry of ``m``, built on first use."""
        key = m.content_hash
        if key in self._items:
            self._items.move_to_end(key)
            return self._items[key]
        geom = build_geometry(m)
        self._items[key] = geom
        while len(self._items) > self._capacity:
            self._items.popitem(last=False)
        return geom

    def __len__(self) -> int:
        return len(self._items)


