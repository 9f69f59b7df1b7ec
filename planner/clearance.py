"""Exact distances from body rectangles to a raster map's blocked cells, compiled.

FCL is the collision world's checker of record and measures distances on every
map. On a raster map its obstacles are the blocked cells (merged into boxes)
grown by the world's ``eps``, and a frame round the extent grown inwards by as
much; the distance from a rectangle to them is then a closed form a compiled
loop evaluates over the cells near the rectangle: no FCL call per body, and the
same figure (tests/planner/test_clearance.py holds the two to 1e-9 m).

>>> import numpy as np
>>> blocked = np.zeros((10, 10), dtype=bool); blocked[4:6, 8] = True  # cells x 0.8..0.9, y 0.4..0.6
>>> grid = RasterGrid(blocked, (0.0, 0.0), 0.1, 0.0)
>>> round(grid.distance(0.45, 0.5, 0.0, 0.1, 0.1), 6)  # a 0.2 m square at (0.45, 0.5): 0.25 m from them
0.25
>>> round(grid.distance(0.15, 0.5, 0.0, 0.1, 0.1), 6)  # nearer the map's edge than the cells
0.05
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["RasterGrid"]


@dataclass(frozen=True, slots=True, eq=False)
class RasterGrid:
    """A raster map's blocked cells as the distance kernels take them.

    Attributes:
        blocked: (H, W) bool, row 0 at ``origin``'s y.
        origin: The lower-left corner of cell (0, 0) (m).
        resolution: Cell size (m).
        eps: How much every cell, and the frame round the extent inwards, is grown (m).
    """

    blocked: np.ndarray
    origin: tuple[float, float]
    resolution: float
    eps: float

    def args(self) -> tuple[np.ndarray, float, float, float, float]:
        """The kernels' grid arguments: cells, origin x and y, resolution, growth."""
        return (
            np.ascontiguousarray(self.blocked, dtype=np.bool_),
            float(self.origin[0]),
            float(self.origin[1]),
            float(self.resolution),
            float(self.eps),
        )

    def distance(self, cx: float, cy: float, yaw: float, hx: float, hy: float) -> float:
        """Distance (m) from the rectangle at ``(cx, cy)`` heading ``yaw``, half sizes ``hx`` by ``hy``."""
        return float(_box_distance(cx, cy, math.cos(yaw), math.sin(yaw), hx, hy, *self.args(), math.inf))

    def smallest(
        self,
        order: np.ndarray,
        lower: np.ndarray,
        centres: np.ndarray,
        yaws: np.ndarray,
        halves: np.ndarray,
        best: float,
    ) -> float:
        """Branch and bound over bodies: the smallest distance, measuring bodies by rising lower bound.

        Args:
            order: Flat body indices (``pose * V + vehicle``) by rising lower bound.
            lower: (M * V,) lower bounds on each body's distance (m).
            centres: (M, V, 2) body centres (m).
            yaws: (M, V) headings (rad).
            halves: (V, 2) each vehicle's half length and half width (m).
            best: An upper bound to start from (m).
        """
        return float(
            _smallest(
                np.ascontiguousarray(order, dtype=np.int64),
                np.ascontiguousarray(lower, dtype=float),
                np.ascontiguousarray(centres, dtype=float),
                np.ascontiguousarray(yaws, dtype=float),
                np.ascontiguousarray(halves, dtype=float),
                float(best),
                *self.args(),
            )
        )


@numba.njit(cache=True)
def _smallest(
    order: np.ndarray,
    lower: np.ndarray,
    centres: np.ndarray,
    yaws: np.ndarray,
    halves: np.ndarray,
    best: float,
    blocked: np.ndarray,
    ox: float,
    oy: float,
    res: float,
    eps: float,
) -> float:  # pragma: no cover - compiled
    """:meth:`RasterGrid.smallest`: bodies measured by rising lower bound until none can beat the best."""
    n = centres.shape[1]
    for i in order:
        if lower[i] >= best:
            break
        k, v = i // n, i % n
        yaw = yaws[k, v]
        d = _box_distance(
            centres[k, v, 0],
            centres[k, v, 1],
            math.cos(yaw),
            math.sin(yaw),
            halves[v, 0],
            halves[v, 1],
            blocked,
            ox,
            oy,
            res,
            eps,
            best,
        )
        best = min(best, d)
    return best


@numba.njit(cache=True)
def _box_distance(
    cx: float,
    cy: float,
    c: float,
    s: float,
    hx: float,
    hy: float,
    blocked: np.ndarray,
    ox: float,
    oy: float,
    res: float,
    eps: float,
    cap: float,
) -> float:  # pragma: no cover - compiled
    """Distance from a rectangle to the grown blocked cells and the frame, exact below ``cap``.

    At or above ``cap`` it is some figure at least ``cap``: only cells that reach
    within ``cap`` of the rectangle's bounding box are looked at. Of those, only
    cells with an open side (or on the raster's edge): every point of the grown
    cells' outline is on one of theirs, and a rectangle that meets the cells either
    crosses that outline or lies wholly inside, its centre on a blocked cell.
    """
    h, w = blocked.shape
    xs = np.empty(4)
    ys = np.empty(4)
    for q in range(4):
        lx = hx if q == 1 or q == 2 else -hx
        ly = hy if q >= 2 else -hy
        xs[q] = cx + c * lx - s * ly
        ys[q] = cy + s * lx + c * ly
    x0, x1, y0, y1 = xs.min(), xs.max(), ys.min(), ys.max()
    # The frame: everything outside the extent, grown inwards by eps.
    fx0, fy0 = ox + eps, oy + eps
    fx1, fy1 = ox + w * res - eps, oy + h * res - eps
    best = min(x0 - fx0, fx1 - x1, y0 - fy0, fy1 - y1)
    if best <= 0.0:
        return 0.0
    # Only the cells' outline is searched below: a body wholly inside the cells crosses none of it.
    col, row = math.floor((cx - ox) / res), math.floor((cy - oy) / res)
    if 0 <= row < h and 0 <= col < w and blocked[row, col]:
        return 0.0
    reach = min(best, cap)
    col0 = max(0, math.floor((x0 - reach - eps - ox) / res))
    col1 = min(w - 1, math.floor((x1 + reach + eps - ox) / res))
    row0 = max(0, math.floor((y0 - reach - eps - oy) / res))
    row1 = min(h - 1, math.floor((y1 + reach + eps - oy) / res))
    # Far enough from the centre, a cell is farther than the best so far: circumcircles rule it out.
    outer = math.hypot(hx, hy) + (0.5 * res + eps) * math.sqrt(2.0)
    for row in range(row0, row1 + 1):
        for col in range(col0, col1 + 1):
            if not blocked[row, col]:
                continue
            if (
                0 < row < h - 1
                and 0 < col < w - 1
                and blocked[row - 1, col]
                and blocked[row + 1, col]
                and blocked[row, col - 1]
                and blocked[row, col + 1]
            ):
                continue
            bx0, by0 = ox + col * res - eps, oy + row * res - eps
            bx1, by1 = ox + (col + 1) * res + eps, oy + (row + 1) * res + eps
            gx, gy = 0.5 * (bx0 + bx1) - cx, 0.5 * (by0 + by1) - cy
            if gx * gx + gy * gy >= (best + outer) ** 2:
                continue
            d = _rect_box(cx, cy, c, s, hx, hy, xs, ys, bx0, by0, bx1, by1)
            if d < best:
                best = d
                if best <= 0.0:
                    return 0.0
    return best


@numba.njit(cache=True)
def _rect_box(
    cx: float,
    cy: float,
    c: float,
    s: float,
    hx: float,
    hy: float,
    xs: np.ndarray,
    ys: np.ndarray,
    bx0: float,
    by0: float,
    bx1: float,
    by1: float,
) -> float:  # pragma: no cover - compiled
    """Distance between a rectangle (centre, heading, half sizes, corners) and a box; 0 if they overlap.

    Overlap by separating axes (the box's two and the rectangle's two); apart,
    the nearest points of two convex polygons include a vertex of one of them,
    so the distance is the least of each one's corners to the other.
    """
    if xs.max() < bx0 or xs.min() > bx1 or ys.max() < by0 or ys.min() > by1:
        apart = True
    else:
        apart = False
        for ux, uy, half in ((c, s, hx), (-s, c, hy)):
            lo, hi = math.inf, -math.inf
            for px, py in ((bx0, by0), (bx1, by0), (bx1, by1), (bx0, by1)):
                t = (px - cx) * ux + (py - cy) * uy
                lo, hi = min(lo, t), max(hi, t)
            if hi < -half or lo > half:
                apart = True
                break
    if not apart:
        return 0.0
    best = math.inf
    for q in range(4):
        dx = max(bx0 - xs[q], 0.0, xs[q] - bx1)
        dy = max(by0 - ys[q], 0.0, ys[q] - by1)
        best = min(best, math.sqrt(dx * dx + dy * dy))
    for px, py in ((bx0, by0), (bx1, by0), (bx1, by1), (bx0, by1)):
        lx = (px - cx) * c + (py - cy) * s
        ly = -(px - cx) * s + (py - cy) * c
        dx = max(abs(lx) - hx, 0.0)
        dy = max(abs(ly) - hy, 0.0)
        best = min(best, math.sqrt(dx * dx + dy * dy))
    return best
