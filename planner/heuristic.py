"""The obstacle heuristic: a geodesic distance field from the goal, as Nav2 Smac's.

The tractor's axle centre can never come closer to an obstacle than the
tractor's inscribed radius about it, ``min(front, rear, width / 2)``, so the
field is computed over the map eroded by that radius, on a grid of about
``CELL_M``. It serves three times:

* ``lower_bound_m``: no path of the tractor is shorter than the geodesic.
  Every approximation is taken on the safe side: a coarse cell counts as free
  if any point of it may be (the erosion is shrunk by half a cell diagonal),
  octile grid distances are divided by their largest excess over Euclidean
  (``OCTILE_EXCESS``), a cell diagonal is taken off at each end, and so is the
  goal's position tolerance;
* pruning: a motion whose tractor crosses a cell the field holds blocked or
  cut off is refused before any rollout;
* a corridor: the descent of a field from the start, the shortest way round
  the obstacles, along which the search samples. That one comes from a
  *guide* field (:func:`guide_field`): the map eroded by half the tractor's
  width, with no allowance, so that it never leads through a crack no body
  fits through, and with steps near obstacles costing more, so that it keeps
  to the middle of an aisle as a swinging train must. It is no lower bound.

Fields are cached per map, radius, kind and goal cell (:class:`HeuristicCache`).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Hashable
from dataclasses import dataclass

import numba
import numpy as np

from trailerplan.maps.model import GridMap, cell_half_diagonal

__all__ = ["CELL_M", "OCTILE_EXCESS", "Field", "HeuristicCache", "distance_field", "guide_field"]

# Coarse cell of the field (m); a map's own cells are used if coarser.
CELL_M = 0.2
# Largest ratio of an 8-connected grid path's length to the straight line it stands for.
OCTILE_EXCESS = math.sqrt(4 - 2 * math.sqrt(2))  # 1.0824, at 22.5 degrees
# A guide field's step costs up to 1 + GUIDE_PENALTY times its length where it passes closer
# than GUIDE_CLEARANCE_M (m) to an obstacle (quadratically less the farther off it passes).
GUIDE_PENALTY = 4.0
GUIDE_CLEARANCE_M = 1.0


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
        xy = np.ascontiguousarray(xy, dtype=float)
        return bool(_all_open(self.dist, self.origin[0], self.origin[1], self.cell, xy))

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


@numba.njit(cache=True)
def _all_open(
    dist: np.ndarray, x0: float, y0: float, cell: float, xy: np.ndarray
) -> bool:  # pragma: no cover - compiled
    h, w = dist.shape
    for k in range(xy.shape[0]):
        r = math.floor((xy[k, 1] - y0) / cell)
        c = math.floor((xy[k, 0] - x0) / cell)
        if r < 0 or r >= h or c < 0 or c >= w or not math.isfinite(dist[r, c]):
            return False
    return True


@dataclass(frozen=True, slots=True, eq=False)
class _Graph:
    """The coarse free cells of a map for one radius, and their 8-connected graph."""

    index: np.ndarray  # (h, w) node of each free cell, -1 where blocked
    graph: object  # scipy CSR matrix of edge lengths (m)
    origin: tuple[float, float]
    cell: float


def _clearance(m: GridMap) -> np.ndarray:
    """(h, w) distance (m) of every map cell from the nearest blocked one."""
    from scipy import ndimage

    return np.asarray(ndimage.distance_transform_edt(~m.blocked), dtype=float) * m.resolution


def _graph(m: GridMap, radius: float, guide: bool = False, clear: np.ndarray | None = None) -> _Graph:
    from scipy.sparse import coo_matrix

    k = max(1, round(CELL_M / m.resolution))
    h, w = m.shape
    hh, ww = math.ceil(h / k), math.ceil(w / k)
    cell = m.resolution * k
    clear = _clearance(m) if clear is None else clear
    padded = np.zeros((hh * k, ww * k))
    padded[:h, :w] = clear
    # A coarse cell is free if its clearest fine cell may hold the axle, give or take half a
    # coarse cell; a guide gives nothing, so that no crack narrower than the disc leaks through.
    best = padded.reshape(hh, k, ww, k).max(axis=(1, 3))
    free = best >= radius - (0.0 if guide else cell_half_diagonal(cell))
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
        length = np.full(int(ok.sum()), cell * math.hypot(dr, dc))
        if guide:
            near = np.minimum(best[r0:r1, c0:c1][ok], best[r0 + dr : r1 + dr, c0 + dc : c1 + dc][ok])
            length = length * (1.0 + GUIDE_PENALTY * np.clip(1.0 - near / GUIDE_CLEARANCE_M, 0.0, None) ** 2)
        weights.append(length)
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


def guide_field(m: GridMap, radius: float, goal_xy: tuple[float, float]) -> Field:
    """A field to lead the search: no lower bound, but a way a body of half-width ``radius`` (m) can go.

    Cells count as free only where the disc fits, and a step that passes
    within :data:`GUIDE_CLEARANCE_M` of an obstacle costs more, so its
    geodesic keeps to the middle of an aisle where there is room.

    Examples:
        >>> from trailerplan.maps.bundled import load_map
        >>> m = load_map("nav2-warehouse")
        >>> bound = distance_field(m, 0.2, (-13.0, 10.0)).corridor(-6.25, -10.75)
        >>> guide = guide_field(m, 0.3, (-13.0, 10.0)).corridor(-6.25, -10.75)
        >>> # The bound's geodesic slips through a 0.15 m crack at (-10.3, 17); the guide goes round.
        >>> crack = lambda way: float(np.hypot(way[:, 0] + 10.3, way[:, 1] - 17.0).min())
        >>> crack(bound) < 0.3 < 2.5 < crack(guide)
        True
        >>> 38 < len(bound) * 0.5 < 40 < 75 < len(guide) * 0.5  # corridor points every 0.5 m
        True
    """
    return _field(_graph(m, radius, guide=True), goal_xy)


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
    """Graphs by map content, radius and kind, fields by goal cell too (least recently used go first).

    A map's exact distance transform is the costly part, shared by all its
    graphs; a graph does not depend on the goal, and a field is one Dijkstra on it.
    """

    def __init__(self, capacity: int = 8):
        self.capacity = capacity
        self._graphs: OrderedDict[tuple, _Graph] = OrderedDict()
        self._clear: OrderedDict[str, np.ndarray] = OrderedDict()
        self._fields: OrderedDict[tuple, Field] = OrderedDict()

    @staticmethod
    def _keep(table: OrderedDict, key: Hashable, value: object, capacity: int) -> None:
        table[key] = value
        while len(table) > capacity:
            table.popitem(last=False)

    def get(self, m: GridMap, radius: float, goal_xy: tuple[float, float], guide: bool = False) -> Field:
        """The field (a :func:`guide_field` if ``guide``), once per (map, radius, kind, goal cell)."""
        gkey = (m.content_hash, round(radius, 4), guide)
        graph = self._graphs.get(gkey)
        if graph is None:
            # Both kinds of field, and every radius, start from one distance transform of the map.
            clear = self._clear.get(m.content_hash)
            if clear is None:
                clear = _clearance(m)
                self._keep(self._clear, m.content_hash, clear, self.capacity)
            self._clear.move_to_end(m.content_hash)
            graph = _graph(m, radius, guide, clear)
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
