"""The obstacle heuristic: a geodesic distance field from the goal, as Nav2 Smac's.

The tractor's axle centre can never come closer to an obstacle than the
tractor's inscribed radius about it, ``min(front, rear, width / 2)``, so the
field is computed over the map eroded by that radius, on a grid of about
``CELL_M``. It serves twice:

* ``lower_bound_m``: no path of the tractor is shorter than the geodesic.
  Every approximation is taken on the safe side: a coarse cell counts as free
  if any point of it may be (the erosion is shrunk by half a cell diagonal),
  octile grid distances are divided by their largest excess over Euclidean
  (``OCTILE_EXCESS``), a cell diagonal is taken off at each end, and so is the
  goal's position tolerance;
* a corridor: the descent of the field from the start, the shortest way
  round the obstacles, along which the search samples.

Fields are cached per map, radius and goal cell (:class:`HeuristicCache`).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from trailerplan.maps.model import GridMap

__all__ = ["CELL_M", "OCTILE_EXCESS", "Field", "HeuristicCache", "distance_field"]

# Coarse cell of the field (m); a map's own cells are used if coarser.
CELL_M = 0.2
# Largest ratio of an 8-connected grid path's length to the straight line it stands for.
OCTILE_EXCESS = math.sqrt(4 - 2 * math.sqrt(2))  # 1.0824, at 22.5 degrees


@dataclass(frozen=True, slots=True, eq=False)
class Field:
    """A geodesic distance field to one goal.

    Attributes:
        dist: (h, w) octile distance (m) from each coarse cell to the goal's
            cell; ``inf`` where blocked or cut off.
        origin: Map coordinates of cell (0, 0)'s lower-left corner.
        cell: Coarse cell size (m).
    """

    dist: np.ndarray
    origin: tuple[float, float]
    cell: float

    def _rc(self, x: float, y: float) -> tuple[int, int]:
        return int((y - self.origin[1]) // self.cell), int((x - self.origin[0]) // self.cell)

    def at(self, x: float, y: float) -> float:
        """Octile distance (m) from the cell holding ``(x, y)`` (``inf`` off the field)."""
        r, c = self._rc(x, y)
        h, w = self.dist.shape
        return float(self.dist[r, c]) if 0 <= r < h and 0 <= c < w else math.inf

    def all_open(self, xy: np.ndarray) -> bool:
        """Whether every point may hold the axle on a way to the goal (a finite cell of the field).

        A point on an infinite cell is surely blocked for the axle, or cut off
        from the goal, on the eroded map: no valid path to the goal passes it.

        Args:
            xy: (K, 2) points (m).
        """
        xy = np.asarray(xy, dtype=float)
        r = np.floor((xy[:, 1] - self.origin[1]) / self.cell).astype(np.int64)
        c = np.floor((xy[:, 0] - self.origin[0]) / self.cell).astype(np.int64)
        h, w = self.dist.shape
        inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        if not inside.all():
            return False
        return bool(np.isfinite(self.dist[r, c]).all())

    def lower_bound(self, x: float, y: float, goal_xy: tuple[float, float], tolerance: float) -> float:
        """A length (m) no tractor path from ``(x, y)`` to within ``tolerance`` of the goal can undercut."""
        straight = math.hypot(x - goal_xy[0], y - goal_xy[1]) - tolerance
        geodesic = self.at(x, y) / OCTILE_EXCESS - 2 * self.cell * math.sqrt(2) - tolerance
        if not math.isfinite(geodesic):
            return max(0.0, straight)
        return max(0.0, straight, geodesic)

    def corridor(self, x: float, y: float, spacing: float = 0.5) -> np.ndarray:
        """(M, 3) points ``[x, y, heading]`` down the field from ``(x, y)`` to the goal, every ``spacing`` m.

        Empty if ``(x, y)`` cannot reach the goal on the field.
        """
        h, w = self.dist.shape
        r, c = self._rc(x, y)
        if not (0 <= r < h and 0 <= c < w) or not math.isfinite(self.dist[r, c]):
            return np.zeros((0, 3))
        cells = [(r, c)]
        steps = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]
        for _ in range(h * w):
            here = self.dist[r, c]
            if here <= 0:
                break
            best, nxt = here, None
            for dr, dc in steps:
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and self.dist[rr, cc] < best:
                    best, nxt = self.dist[rr, cc], (rr, cc)
            if nxt is None:
                break
            r, c = nxt
            cells.append(nxt)
        pts = np.array(
            [
                [self.origin[0] + (cc + 0.5) * self.cell, self.origin[1] + (rr + 0.5) * self.cell]
                for rr, cc in cells
            ]
        )
        step = np.hypot(*np.diff(pts, axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(step)])
        if s[-1] <= 0:
            return np.zeros((0, 3))
        at = np.arange(0.0, s[-1], spacing)
        xy = np.stack([np.interp(at, s, pts[:, 0]), np.interp(at, s, pts[:, 1])], axis=1)
        ahead = np.stack(
            [
                np.interp(np.minimum(at + 1.0, s[-1]), s, pts[:, 0]),
                np.interp(np.minimum(at + 1.0, s[-1]), s, pts[:, 1]),
            ],
            axis=1,
        )
        heading = np.arctan2(ahead[:, 1] - xy[:, 1], ahead[:, 0] - xy[:, 0])
        return np.column_stack([xy, heading])


@dataclass(frozen=True, slots=True, eq=False)
class _Graph:
    """The coarse free cells of a map for one radius, and their 8-connected graph."""

    index: np.ndarray  # (h, w) node of each free cell, -1 where blocked
    graph: object  # scipy CSR matrix of edge lengths (m)
    origin: tuple[float, float]
    cell: float


def _graph(m: GridMap, radius: float) -> _Graph:
    from scipy import ndimage
    from scipy.sparse import coo_matrix

    k = max(1, round(CELL_M / m.resolution))
    h, w = m.shape
    hh, ww = math.ceil(h / k), math.ceil(w / k)
    cell = m.resolution * k
    # Distance of every fine cell from the nearest blocked one (m).
    clear = ndimage.distance_transform_edt(~m.blocked) * m.resolution
    padded = np.zeros((hh * k, ww * k))
    padded[:h, :w] = clear
    # A coarse cell is free if its clearest fine cell may hold the axle, give or take half a coarse cell.
    best = padded.reshape(hh, k, ww, k).max(axis=(1, 3))
    free = best >= radius - cell * math.sqrt(2) / 2
    idx = -np.ones((hh, ww), dtype=np.int64)
    idx[free] = np.arange(int(free.sum()))
    rows, cols, weights = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r0, r1 = max(0, -dr), hh - max(0, dr)
        c0, c1 = max(0, -dc), ww - max(0, dc)
        a = idx[r0:r1, c0:c1]
        b = idx[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
        ok = (a >= 0) & (b >= 0)
        rows.append(a[ok])
        cols.append(b[ok])
        weights.append(np.full(int(ok.sum()), cell * math.hypot(dr, dc)))
    n = int(free.sum())
    graph = coo_matrix(
        (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    ).tocsr()
    return _Graph(idx, graph, m.origin, cell)


def _field(g: _Graph, goal_xy: tuple[float, float]) -> Field:
    from scipy.sparse.csgraph import dijkstra

    hh, ww = g.index.shape
    gr = int((goal_xy[1] - g.origin[1]) // g.cell)
    gc = int((goal_xy[0] - g.origin[0]) // g.cell)
    dist = np.full((hh, ww), np.inf)
    if 0 <= gr < hh and 0 <= gc < ww and g.index[gr, gc] >= 0:
        dist[g.index >= 0] = dijkstra(g.graph, directed=False, indices=int(g.index[gr, gc]))
    return Field(dist, g.origin, g.cell)


def distance_field(m: GridMap, radius: float, goal_xy: tuple[float, float]) -> Field:
    """The geodesic distance field to ``goal_xy`` over ``m`` eroded by ``radius`` (m).

    Examples:
        >>> from trailerplan.maps.bundled import load_map
        >>> f = distance_field(load_map("demo-warehouse"), 0.2, (19.75, 19.5))
        >>> 20 < f.lower_bound(6.0, 4.0, (19.75, 19.5), 0.3) < 26
        True
    """
    return _field(_graph(m, radius), goal_xy)


class HeuristicCache:
    """Graphs by map content and radius, fields by goal cell too (least recently used go first).

    The graph (an exact distance transform of the whole map) is the costly
    part and does not depend on the goal; a field is one Dijkstra on it.
    """

    def __init__(self, capacity: int = 8):
        self.capacity = capacity
        self._graphs: OrderedDict[tuple, _Graph] = OrderedDict()
        self._fields: OrderedDict[tuple, Field] = OrderedDict()

    @staticmethod
    def _keep(table: OrderedDict, key: tuple, value: object, capacity: int) -> None:
        table[key] = value
        while len(table) > capacity:
            table.popitem(last=False)

    def get(self, m: GridMap, radius: float, goal_xy: tuple[float, float]) -> Field:
        """The field, computed once per (map, radius, goal cell)."""
        gkey = (m.content_hash, round(radius, 4))
        graph = self._graphs.get(gkey)
        if graph is None:
            graph = _graph(m, radius)
            self._keep(self._graphs, gkey, graph, self.capacity)
        self._graphs.move_to_end(gkey)
        fkey = (
            *gkey,
            int((goal_xy[0] - graph.origin[0]) // graph.cell),
            int((goal_xy[1] - graph.origin[1]) // graph.cell),
        )
        field = self._fields.get(fkey)
        if field is None:
            field = _field(graph, goal_xy)
            self._keep(self._fields, fkey, field, 4 * self.capacity)
        self._fields.move_to_end(fkey)
        return field
