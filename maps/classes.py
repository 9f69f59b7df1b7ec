"""What each cell of a map is, for pictures: free, obstacle, unknown, keepout or outside.

Planning only needs ``blocked``; people reading a picture need to tell a rack
from a keepout zone or from floor the scan never saw. The codes are shared by
the PNG renderers and the viewer's map image.
"""

from __future__ import annotations

import numpy as np
import shapely

from trailerplan.maps.model import GridMap

__all__ = ["CLASS_NAMES", "FREE", "KEEPOUT", "OBSTACLE", "OUTSIDE", "UNKNOWN", "cell_classes"]

FREE, OBSTACLE, UNKNOWN, KEEPOUT, OUTSIDE = 0, 1, 2, 3, 4
CLASS_NAMES = ("free", "obstacle", "unknown", "keepout", "outside")


def _centres_in(geom: shapely.Geometry, m: GridMap) -> np.ndarray:
    h, w = m.shape
    xs = m.origin[0] + (np.arange(w) + 0.5) * m.resolution
    ys = m.origin[1] + (np.arange(h) + 0.5) * m.resolution
    shapely.prepare(geom)
    X, Y = np.meshgrid(xs, ys)
    return np.asarray(shapely.intersects_xy(geom, X, Y))


def cell_classes(m: GridMap) -> np.ndarray:
    """(H, W) uint8 class code of every cell, row 0 at the map's lower edge.

    A blocked cell is ``OBSTACLE`` unless it is a raster's unknown cell, or
    its centre lies in a layout's keepout zone or outside the layout's boundary.

    Examples:
        >>> from trailerplan.maps.bundled import load_map
        >>> c = cell_classes(load_map("demo-warehouse"))
        >>> sorted({CLASS_NAMES[k] for k in np.unique(c)})
        ['free', 'keepout', 'obstacle']
    """
    out = np.where(m.blocked, OBSTACLE, FREE).astype(np.uint8)
    if m.unknown is not None:
        out[m.unknown & m.blocked] = UNKNOWN
    keepouts = [g for _, role, g in m.features if role == "keepout"]
    boundaries = [g for _, role, g in m.features if role == "boundary"]
    if boundaries:
        out[m.blocked & ~_centres_in(shapely.union_all(boundaries), m)] = OUTSIDE
    if keepouts:
        # Grown by a cell, so the cells the zone's edge only touches are keepout too.
        zone = shapely.buffer(shapely.union_all(keepouts), m.resolution)
        out[m.blocked & _centres_in(zone, m)] = KEEPOUT
    return out
