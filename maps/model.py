"""The map every planner layer works on: an occupancy raster plus exact geometry.

Rows of ``blocked`` run from the map's lower edge (``origin[1]``) upwards,
columns from its left edge (``origin[0]``) rightwards, one cell being
``resolution`` metres square; everything outside the raster is blocked.

Two rasters bound the truth from both sides: ``blocked`` holds every cell
that any obstacle touches (what "is this surely free?" must use), and
``blocked_inner`` every cell that lies wholly inside obstacles (what "is this
surely hit?" may use). A ROS occupancy grid is its own truth, so the two are
the same array; a GeoJSON layout keeps its exact polygons in ``obstacles``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely

from trailerplan.maps.stations import Station

__all__ = [
    "COORDINATE_SYSTEM",
    "DEFAULT_LIMITS",
    "MAX_COORDINATE",
    "MAX_RESOLUTION",
    "MIN_RESOLUTION",
    "GridMap",
    "MapLimits",
    "Zone",
    "as_finite",
    "cell_half_diagonal",
]

# How every GeoJSON we write says what its numbers are (plans, footprints, zones).
COORDINATE_SYSTEM = {
    "frame": "map",
    "units": "m",
    "description": "local planar coordinates in metres in the map's frame (x east, y north), "
    "not WGS 84 longitude/latitude",
}

# Ranges every map obeys: coordinates within a kilometre-scale plant, cells of 1 mm to 10 m.
MAX_COORDINATE = 1.0e6
MIN_RESOLUTION = 0.001
MAX_RESOLUTION = 10.0


def as_finite(value: object) -> float | None:
    """``value`` as a float if it is a finite number (not a bool) within ±MAX_COORDINATE, else ``None``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        v = float(value)
    except OverflowError:  # an integer of hundreds of digits
        return None
    return v if abs(v) <= MAX_COORDINATE else None


@dataclass(frozen=True, slots=True)
class MapLimits:
    """Size limits a map must respect (they are settings of the service and CLI)."""

    # 10 million cells (a 158 m square at 5 cm) keep one upload to a few seconds of a
    # worker. Decoding, checking and building the geometry of a 3162 x 3162 PNG scan took
    # 1.8 s of CPU, 2.3 s with noise up to max_runs below, a 158 m layout 1.9 s (measured
    # 2026-12-17); the 40 million allowed before took 6.5 s for a scan, 9.6 s for a layout.
    max_cells: int = 10_000_000
    # Separate stretches of blocked cells in the rows of a raster map, each at most one
    # collision rectangle: the scans we ship have 0.2-1.1 % of their cells start one, so
    # this is 5 times the noisiest of them at max_cells. A checkerboard has 50 %, and
    # merging costs about 1.2 us a stretch (a 6000 x 6000 one: over 20 s and 3 GB).
    max_runs: int = 500_000
    # Loading costs about 2.3 ms of CPU per feature and a little per vertex (measured
    # 2026-12-15: 5,000 features of 20 vertices, 13 s; 100 of 1,000, 2.5 s), so these
    # bound a layout's worst case to roughly 15 s of one worker.
    max_features: int = 5_000
    max_vertices: int = 100_000
    geojson_resolution: float = 0.05


DEFAULT_LIMITS = MapLimits()


@dataclass(frozen=True, slots=True, eq=False)
class Zone:
    """A traffic rule on part of the floor: a one-way zone or a speed limit.

    Attributes:
        kind: ``one_way`` (the tractor's heading within ±90° of ``yaw`` wherever its axle
            centre is inside) or ``speed_limit`` (no faster than ``max_speed_mps`` while
            any body of the train overlaps it).
        name: The feature's name, for messages and pictures.
        area: The zone's polygon (map frame, m).
        yaw: A one-way zone's direction of travel (rad).
        max_speed_mps: A speed zone's limit (m/s), or
        max_speed_percent: its limit in percent of the train's top speed (a Nav2 speed
            mask of filter type 1).
    """

    kind: str
    name: str
    area: shapely.Geometry
    yaw: float | None = None
    max_speed_mps: float | None = None
    max_speed_percent: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in ZONE_KINDS:
            raise ValueError(f"unknown zone kind {self.kind!r}")
        if (self.kind == "one_way") != (self.yaw is not None):
            raise ValueError("a one-way zone, and only one, has a yaw")
        limits = (self.max_speed_mps is not None) + (self.max_speed_percent is not None)
        if limits != (self.kind == "speed_limit"):
            raise ValueError("a speed zone, and only one, has one limit")

    def speed_limit(self, top_speed: float) -> float:
        """A speed zone's limit (m/s) for a train whose top speed is ``top_speed``."""
        if self.max_speed_mps is not None:
            return self.max_speed_mps
        assert self.max_speed_percent is not None, "not a speed zone"
        return top_speed * self.max_speed_percent / 100.0


ZONE_KINDS = ("one_way", "speed_limit")
# Speed limits a zone may set (m/s): a walking pace's tenth up to well past any tugger's top speed.
MIN_ZONE_SPEED = 0.01
MAX_ZONE_SPEED = 20.0


@dataclass(frozen=True, slots=True, eq=False)
class GridMap:
    """A loaded, validated map.

    Attributes:
        name: Bundled name or file stem.
        source: Where it came from (``bundled:NAME``, a path, or ``inline``).
        kind: ``ros`` or ``geojson``.
        resolution: Cell size (m).
        origin: Map-frame coordinates of the lower-left corner of cell (0, 0).
        blocked: (H, W) bool, cells any obstacle touches (unknown cells included).
        blocked_inner: (H, W) bool, cells wholly inside obstacles.
        obstacles: Exact blocked geometry within the extent, or ``None`` for a
            raster map (whose cells are the exact geometry).
        content_hash: SHA-256 of the map's defining bytes; caches key on it.
        features: A layout's named features ``(label, role, polygon)``, for
            error messages that name what a pose hits (empty for rasters).
        unknown: (H, W) bool, a raster's unknown cells (a subset of ``blocked``),
            or ``None``; pictures draw them apart from obstacles.
        zones: Traffic rules: one-way zones and speed limits (:class:`Zone`).
        stations: The map's named stations (:mod:`trailerplan.maps.stations`); they are
            not part of ``content_hash``, which covers only what blocks.
    """

    name: str
    source: str
    kind: str
    resolution: float
    origin: tuple[float, float]
    blocked: np.ndarray
    blocked_inner: np.ndarray
    content_hash: str
    obstacles: shapely.Geometry | None = None
    feature_count: int = field(default=0)
    features: tuple[tuple[str, str, shapely.Geometry], ...] = ()
    unknown: np.ndarray | None = None
    zones: tuple[Zone, ...] = ()
    stations: tuple[Station, ...] = ()

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of the raster."""
        return (int(self.blocked.shape[0]), int(self.blocked.shape[1]))

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the raster, metres."""
        h, w = self.shape
        x0, y0 = self.origin
        return (x0, y0, x0 + w * self.resolution, y0 + h * self.resolution)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the free space (the non-blocked cells), metres."""
        free = ~self.blocked
        if not free.any():
            return self.extent
        rows = np.flatnonzero(free.any(axis=1))
        cols = np.flatnonzero(free.any(axis=0))
        x0, y0 = self.origin
        r = self.resolution
        return (
            x0 + cols[0] * r,
            y0 + rows[0] * r,
            x0 + (cols[-1] + 1) * r,
            y0 + (rows[-1] + 1) * r,
        )

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) integer ``[row, col]`` of the cells holding points (may be out of range)."""
        xy = np.asarray(xy, dtype=float)
        col = np.floor((xy[..., 0] - self.origin[0]) / self.resolution).astype(np.int64)
        row = np.floor((xy[..., 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return np.stack([row, col], axis=-1)

    def is_blocked(self, xy: np.ndarray) -> np.ndarray:
        """(...) bool: whether points fall in a blocked cell or off the map."""
        rc = self.cell_of(xy)
        h, w = self.shape
        inside = (rc[..., 0] >= 0) & (rc[..., 0] < h) & (rc[..., 1] >= 0) & (rc[..., 1] < w)
        out = np.ones(rc.shape[:-1], dtype=bool)
        out[inside] = self.blocked[rc[..., 0][inside], rc[..., 1][inside]]
        return out


def cell_half_diagonal(res: float) -> float:
    """Half the diagonal of a square cell of side ``res`` (m): how far a cell's centre is from its corners.

    >>> round(cell_half_diagonal(0.05), 5)
    0.03536
    """
    return res * math.sqrt(2) / 2
