"""The full-train collision world: every body against the map, itself and its hitches.

FCL is the checker of record. Before it, a conservative pre-check decides
what it can from the map's distance fields (see :mod:`trailerplan.maps.geometry`): a body
whose circumscribed disc is clear of every touched cell is free; a body whose
inscribed disc holds the centre of a cell wholly inside an obstacle is hit.
Only the bodies it cannot decide go to FCL. Obstacles in FCL are the map's
merged cell rectangles (raster maps) or triangle prisms of the exact layout
polygons (GeoJSON); a frame of boxes around the map's extent makes leaving
the map a collision. Obstacles are grown by ``_EPS`` so that a body touching
a blocked cell's edge counts as a collision: no overlap is ever reported free.

``clearance_m`` grows every body rectangle by that margin on each side (a
rectangle grown, not rounded: conservative).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any

import fcl
import numba
import numpy as np

from trailerplan.kinematics.geometry import body_centres, body_corners
from trailerplan.kinematics.rollout import wrap_angle
from trailerplan.kinematics.train import Train
from trailerplan.maps.geometry import MapGeometry
from trailerplan.maps.model import GridMap, cell_half_diagonal
from trailerplan.planner.clearance import RasterGrid

__all__ = ["CheckStats", "CollisionWorld"]

_EPS = 1e-6
_HEIGHT = 1.0


@dataclass(slots=True)
class CheckStats:
    """Counters of how body checks were decided (mutable, per world)."""

    bodies: int = 0
    pre_free: int = 0
    pre_hit: int = 0
    fcl: int = 0
    exact: int = 0  # bodies the compiled exact test decided in FCL's place
    poses: int = 0
    extra: dict[str, int] = field(default_factory=dict)


def _box_object(cx: float, cy: float, hx: float, hy: float) -> fcl.CollisionObject:
    tf = fcl.Transform(np.array([cx, cy, 0.0]))
    return fcl.CollisionObject(fcl.Box(2 * hx, 2 * hy, _HEIGHT), tf)


_PRISM_FACES = np.array([3, 0, 2, 1, 3, 3, 4, 5, 4, 0, 1, 4, 3, 4, 1, 2, 5, 4, 4, 2, 0, 3, 5], dtype=np.int32)


def _prism_object(tri: np.ndarray) -> fcl.CollisionObject:
    c = tri.mean(axis=0)
    grown = c + (tri - c) * (1 + _EPS / max(1e-9, float(np.abs(tri - c).max())))
    verts = np.concatenate(
        [
            np.column_stack([grown, np.full(3, -_HEIGHT / 2)]),
            np.column_stack([grown, np.full(3, _HEIGHT / 2)]),
        ]
    )
    return fcl.CollisionObject(fcl.Convex(verts, 5, _PRISM_FACES), fcl.Transform())


def _one_way_rasters(grid_map: GridMap) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Each one-way zone's name, the (H, W) cells it touches, and its direction of travel (unit)."""
    from trailerplan.maps.layout import rasterize

    out = []
    for zone in grid_map.zones:
        if zone.kind == "one_way" and zone.yaw is not None:
            touched, _ = rasterize(zone.area, grid_map.origin, grid_map.resolution, grid_map.shape)
            out.append((zone.name, touched, np.array([math.cos(zone.yaw), math.sin(zone.yaw)])))
    return out


class CollisionWorld:
    """Checks train poses against one map for one train.

    Args:
        grid_map: The map.
        geometry: Its derived geometry (from a :class:`maps.geometry.GeometryCache`).
        train: The train whose bodies are checked.
        clearance: Safety margin added around every body (m).
        use_prechecks: Decide what the distance fields can before FCL
            (``False`` only for benchmarking FCL alone).
    """

    def __init__(
        self,
        grid_map: GridMap,
        geometry: MapGeometry,
        train: Train,
        clearance: float = 0.0,
        *,
        use_prechecks: bool = True,
    ):
        self.map = grid_map
        self.train = train
        self.use_prechecks = use_prechecks
        self.stats = CheckStats()
        self._geometry = geometry
        self._manager = fcl.DynamicAABBTreeCollisionManager()
        objects = self._obstacles(grid_map, geometry, train)
        self._manager.registerObjects(objects)
        self._manager.setup()
        self._obstacle_objects = objects  # FCL keeps raw pointers: hold the Python objects
        # The same obstacles, grown as FCL's are, for the compiled exact test (_exact_hit).
        self._polygons = _obstacle_index(grid_map, geometry)
        # Whether bodies the pre-check leaves undecided go to the compiled exact test
        # (the same verdicts as FCL's) rather than to FCL; the benches' baseline sets it False.
        self.exact = use_prechecks
        self._size_bodies(float(clearance))
        self._half_diag = cell_half_diagonal(grid_map.resolution)
        self._offsets = np.array([b.centre_offset for b in train.bodies])
        n = train.n_vehicles
        self._pairs = np.array([(i, j) for i in range(n) for j in range(i + 2, n)], dtype=int).reshape(-1, 2)
        radii = np.array([b.circumradius for b in train.bodies])
        self._pair_reach = radii[self._pairs[:, 0]] + radii[self._pairs[:, 1]]
        self._limits = np.asarray(train.max_hitch_angles, dtype=float)
        # Unclearanced body rectangles for the self-overlap test: front, rear, half width.
        self._shape = np.array([[b.front, b.rear, b.width / 2] for b in train.bodies])
        self._one_way = _one_way_rasters(grid_map)
        self._grid: RasterGrid | None = None  # the compiled distance's cells, on first use

    def _size_bodies(self, clearance: float) -> None:
        """Every body grown by ``clearance`` (m): its FCL box and the discs the pre-check uses.

        The discs: each body's circumscribed and inscribed ones, and the two that
        hold its front and rear halves (their centres' offset along the body
        from its centre, and their radius).
        """
        c = self.clearance = clearance
        bodies = self.train.bodies
        self._bodies = [
            fcl.CollisionObject(fcl.Box(b.length + 2 * c, b.width + 2 * c, _HEIGHT), fcl.Transform())
            for b in bodies
        ]
        # The same boxes' half length and half width, for the compiled exact test.
        self._half_box = np.array([[(b.length + 2 * c) / 2, (b.width + 2 * c) / 2] for b in bodies])
        self._circ = np.array([b.circumradius + c * math.sqrt(2) for b in bodies])
        self._inr = np.array([b.inradius + c for b in bodies])
        length = np.array([b.length + 2 * c for b in bodies])
        width = np.array([b.width + 2 * c for b in bodies])
        self._halves = (length / 4, np.hypot(length / 4, width / 2))
        # A 3 x 3 cover: nine discs, each round a ninth of the body, reach less than
        # 5 cm past its edges, so a body that close to a wall needs no FCL call.
        self._ninths = (length / 3, width / 3, np.hypot(length / 6, width / 6))

    def grown(self, margin: float) -> CollisionWorld:
        """A copy of this world with every body grown by ``margin`` (m) more against the map.

        The map's FCL objects and the check counters are shared, so it costs a
        few body objects; self-overlap and hitch limits are checked as before.
        """
        other = copy.copy(self)
        other._size_bodies(self.clearance + float(margin))
        return other

    @staticmethod
    def _obstacles(m: GridMap, g: MapGeometry, train: Train) -> list[fcl.CollisionObject]:
        objs: list[fcl.CollisionObject] = []
        if g.boxes is not None:
            for x0, y0, x1, y1 in g.boxes:
                objs.append(
                    _box_object((x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2 + _EPS, (y1 - y0) / 2 + _EPS)
                )
        if g.triangles is not None:
            objs.extend(_prism_object(t) for t in g.triangles)
        xmin, ymin, xmax, ymax = m.extent
        # The frame: everything outside the extent blocks, however far out.
        t = 1.0e4
        objs += [
            _box_object((xmin + xmax) / 2, ymin - t / 2, (xmax - xmin) / 2 + t, t / 2 + _EPS),
            _box_object((xmin + xmax) / 2, ymax + t / 2, (xmax - xmin) / 2 + t, t / 2 + _EPS),
            _box_object(xmin - t / 2, (ymin + ymax) / 2, t / 2 + _EPS, (ymax - ymin) / 2 + t),
            _box_object(xmax + t / 2, (ymin + ymax) / 2, t / 2 + _EPS, (ymax - ymin) / 2 + t),
        ]
        return objs

    # -- distance-field look-ups -------------------------------------------------
    def _field(self, field_: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Values of a padded field at points, and whether each point is off the map."""
        r = self.map.resolution
        col = np.floor((xy[..., 0] - self.map.origin[0]) / r).astype(np.int64) + 1
        row = np.floor((xy[..., 1] - self.map.origin[1]) / r).astype(np.int64) + 1
        h, w = field_.shape
        off = (row < 1) | (row > h - 2) | (col < 1) | (col > w - 2)
        return field_[np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)], off

    # -- FCL ---------------------------------------------------------------------
    def _placed(self, vehicle: int, cx: float, cy: float, yaw: float) -> fcl.CollisionObject:
        """The vehicle's (reused) FCL body, moved to a pose."""
        obj = self._bodies[vehicle]
        obj.setTranslation(np.array([cx, cy, 0.0]))
        obj.setQuatRotation(np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]))
        return obj

    def _fcl_hit(self, vehicle: int, cx: float, cy: float, yaw: float) -> bool:
        obj = self._placed(vehicle, cx, cy, yaw)
        data = fcl.CollisionData(request=fcl.CollisionRequest())
        self._manager.collide(obj, data, fcl.defaultCollisionCallback)
        return bool(data.result.is_collision)

    def _precheck_args(self) -> tuple[Any, ...]:
        """The compiled pre-check's arguments after the poses: bodies, discs, fields, grid."""
        g = self._geometry
        along, radius = self._halves
        step_l, step_w, ninth_r = self._ninths
        return (
            self._offsets,
            self._circ,
            self._inr,
            along,
            radius,
            step_l,
            step_w,
            ninth_r,
            g.free_distance,
            g.hit_distance,
            float(self.map.origin[0]),
            float(self.map.origin[1]),
            float(self.map.resolution),
            self._half_diag,
        )

    def map_hits(self, poses: np.ndarray) -> np.ndarray:
        """(M, N+1) bool: which bodies overlap the map (or leave it).

        Args:
            poses: (M, N+1, 3) train poses.
        """
        poses = np.asarray(poses, dtype=float)
        if self.use_prechecks:
            state, centres = _classify(poses, *self._precheck_args())
            hit = state == _HIT
            todo = state == _UNDECIDED
            self.stats.pre_free += int((state == _FREE).sum())
            self.stats.pre_hit += int(hit.sum())
        else:
            centres = body_centres(poses, self.train)
            hit = np.zeros(poses.shape[:2], dtype=bool)
            todo = np.ones_like(hit)
        self.stats.bodies += hit.size
        for k, v in zip(*np.nonzero(todo), strict=True):
            hit[k, v] = self._fcl_hit(int(v), centres[k, v, 0], centres[k, v, 1], poses[k, v, 2])
        self.stats.fcl += int(todo.sum())
        return hit

    def self_hits(self, poses: np.ndarray) -> np.ndarray:
        """(M, P) bool: which non-adjacent body pairs overlap.

        Pairs whose centres are farther apart than their circumradii add up to
        are apart; the rest get the separating-axis test.
        """
        poses = np.asarray(poses, dtype=float)
        out = np.zeros((len(poses), len(self._pairs)), dtype=bool)
        if not len(self._pairs):
            return out
        centres = body_centres(poses, self.train)
        i, j = self._pairs[:, 0], self._pairs[:, 1]
        gap = np.hypot(*np.moveaxis(centres[:, i] - centres[:, j], -1, 0))
        near = gap <= self._pair_reach
        if not near.any():
            return out
        m, p = np.nonzero(near)
        corners = body_corners(poses[m], self.train)  # (C, V, 4, 2)
        rows = np.arange(len(m))
        a = corners[rows, i[p]]
        b = corners[rows, j[p]]
        separated = np.zeros(len(m), dtype=bool)
        for poly in (a, b):
            for e in (0, 1):
                edge = poly[:, e + 1] - poly[:, e]
                axis = np.stack([-edge[:, 1], edge[:, 0]], axis=-1)[:, None, :]
                pa = (a * axis).sum(-1)
                pb = (b * axis).sum(-1)
                separated |= (pa.max(1) < pb.min(1)) | (pb.max(1) < pa.min(1))
        out[m, p] = ~separated
        return out

    def hitch_violations(self, poses: np.ndarray) -> np.ndarray:
        """(M, N) bool: which hitch angles exceed their limits."""
        yaw = np.asarray(poses)[..., 2]
        return np.abs(wrap_angle(yaw[:, :-1] - yaw[:, 1:])) > self._limits

    def valid(self, poses: np.ndarray) -> np.ndarray:
        """(M,) bool: whether each train pose is free of the map, itself, and within hitch limits.

        One compiled pass screens every pose (hitch limits, then self-overlap,
        then the map pre-check), stopping at its first failure; only the bodies
        of still-valid poses that the pre-check cannot decide go to FCL. The
        same verdicts as :meth:`hitch_violations`, :meth:`self_hits` and
        :meth:`map_hits` together.
        """
        poses = np.ascontiguousarray(poses, dtype=float)
        if not self.use_prechecks:
            self.stats.poses += len(poses)
            ok: np.ndarray = np.asarray(~self.hitch_violations(poses).any(axis=1))
            if ok.any():
                idx = np.flatnonzero(ok)
                ok[idx] = ~self.self_hits(poses[idx]).any(axis=1)
            if ok.any():
                idx = np.flatnonzero(ok)
                ok[idx] = ~self.map_hits(poses[idx]).any(axis=1)
            if self._one_way:
                ok &= ~self.against_one_way(poses)
            return ok
        return self.finish(poses, *_screen(poses, *self.screen_args()))

    def screen_args(self) -> tuple[Any, ...]:
        """The compiled screen's arguments after the poses (its per-train and per-map constants)."""
        return (self._limits, self._shape, self._pairs, self._pair_reach, *self._precheck_args())

    def finish(
        self, poses: np.ndarray, ok: np.ndarray, state: np.ndarray, centres: np.ndarray, counts: np.ndarray
    ) -> np.ndarray:
        """(M,) verdicts of poses from the compiled screen's results (:meth:`valid`'s second half).

        The one-way rule, then FCL for the bodies the screen left undecided in
        still-valid poses. :class:`~trailerplan.planner.motion.MotionModel` screens
        inside its own compiled pass and finishes here.
        """
        self.stats.poses += len(poses)
        if self._one_way:
            ok &= ~self.against_one_way(poses)  # before FCL: a wrong-way pose needs no FCL call
        # The kernel counts its states itself: four array reductions per call cost more
        # than a short motion's whole screen.
        looked, free, hit, undecided = counts
        self.stats.bodies += int(looked)
        self.stats.pre_free += int(free)
        self.stats.pre_hit += int(hit)
        if not undecided:
            return ok
        if self.exact:
            self.stats.exact += int(_decide(poses, ok, state, centres, *self.exact_args()))
            return ok
        calls = 0
        for k, v in zip(*np.nonzero(state == _UNDECIDED), strict=True):
            if ok[k]:
                calls += 1
                ok[k] = not self._fcl_hit(int(v), centres[k, v, 0], centres[k, v, 1], poses[k, v, 2])
        self.stats.fcl += calls
        return ok

    def pass_args(self) -> tuple[Any, ...]:
        """What the compiled motion pass checks a pose with: tables of the bodies and the map.

        ``(cos_limits, pairs, pair_reach, bodies, free_d, hit_d, grid, verts, nverts,
        boxes, start, items, buckets, index)``: the cosines of the hitch limits, the
        non-adjacent pairs and their reach, a (V, 13) table of each body (its centre's
        offset, the pre-check's discs as in :meth:`_precheck_args`, the exact test's half
        box, and its unclearanced front, rear and half width), the distance fields, the
        grid's ``(ox, oy, 1 / resolution, half diagonal)``, and the exact test's obstacles
        (:func:`_obstacle_index`) with ``index = (bucket ox, oy, side, frame x0, y0, x1, y1)``.
        """
        *discs, free_d, hit_d, ox, oy, res, half_diag = self._precheck_args()
        bodies = np.column_stack([*discs, self._half_box, self._shape])
        grid = np.array([ox, oy, 1.0 / res, half_diag])
        return (
            np.cos(self._limits),
            self._pairs,
            self._pair_reach,
            np.ascontiguousarray(bodies),
            free_d,
            hit_d,
            grid,
            *self._polygons,
        )

    def exact_args(self) -> tuple[Any, ...]:
        """The compiled exact test's arguments after the poses' states: half boxes, obstacles, index."""
        return (self._half_box, *self._polygons)

    def exact_hits(self, poses: np.ndarray) -> np.ndarray:
        """(M, V) bool: which bodies overlap the map by the compiled exact test (FCL's verdicts).

        Every body is tested, none pre-checked: the tests hold it to FCL with this.
        """
        poses = np.ascontiguousarray(poses, dtype=float)
        centres = body_centres(poses, self.train)
        out = np.zeros(poses.shape[:2], dtype=bool)
        args = self.exact_args()
        half_box, polygons = args[0], args[1:]
        for k in range(len(poses)):
            for v in range(poses.shape[1]):
                yaw = poses[k, v, 2]
                out[k, v] = _exact_hit(
                    half_box[v, 0],
                    half_box[v, 1],
                    centres[k, v, 0],
                    centres[k, v, 1],
                    math.cos(yaw),
                    math.sin(yaw),
                    *polygons,
                )
        return out

    @property
    def has_one_way(self) -> bool:
        """Whether the map has one-way zones (:meth:`against_one_way` can refuse a pose)."""
        return bool(self._one_way)

    def against_one_way(self, poses: np.ndarray) -> np.ndarray:
        """(M,) bool: whether the tractor heads against a one-way zone its axle centre is in.

        Against means its heading is 90° or more off the zone's direction of travel (the
        tractor only drives forward, so its heading is its direction of travel). A zone
        covers every cell it touches, so a pose within half a cell's diagonal outside it
        counts as inside: the rule is never missed at an edge.
        """
        return self._against(np.asarray(poses, dtype=float), self._one_way)

    def _against(self, poses: np.ndarray, zones: list[tuple[str, np.ndarray, np.ndarray]]) -> np.ndarray:
        bad = np.zeros(len(poses), dtype=bool)
        if not zones:
            return bad
        m = self.map
        col = np.floor((poses[:, 0, 0] - m.origin[0]) / m.resolution).astype(np.int64)
        row = np.floor((poses[:, 0, 1] - m.origin[1]) / m.resolution).astype(np.int64)
        h, w = m.shape
        on = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        row, col = np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)
        heading = np.column_stack([np.cos(poses[:, 0, 2]), np.sin(poses[:, 0, 2])])
        for _name, mask, direction in zones:
            bad |= on & mask[row, col] & (heading @ direction <= 0.0)
        return bad

    def one_way_zone_against(self, pose: np.ndarray) -> str | None:
        """The name of a one-way zone the train pose (N+1, 3) heads against, if any."""
        poses = np.asarray(pose, dtype=float)[None]
        return next((z[0] for z in self._one_way if self._against(poses, [z])[0]), None)

    def explain(self, pose: np.ndarray) -> list[str]:
        """Why one train pose (N+1, 3) is invalid, vehicle by vehicle; empty if it is valid."""
        pose = np.asarray(pose, dtype=float)[None]
        reasons = []
        from trailerplan.planner.diagnose import describe_map_hit, vehicle_names

        names = vehicle_names(self.train)
        said = False  # the map's bounds, told with the first vehicle that leaves it
        for v in np.flatnonzero(self.map_hits(pose)[0]):
            what = describe_map_hit(self.map, self.train, pose[0], int(v), self.clearance, not said)
            said = said or "the map spans" in what
            reasons.append(f"vehicle {v} ({names[v]}) {what}")
        for p in np.flatnonzero(self.self_hits(pose)[0]):
            i, j = self._pairs[p]
            reasons.append(f"vehicles {i} and {j} ({names[i]}, {names[j]}) overlap each other")
        for i in np.flatnonzero(self.hitch_violations(pose)[0]):
            reasons.append(
                f"hitch angle of vehicle {i + 1} ({names[i + 1]}) exceeds its limit {self._limits[i]:.3f} rad"
            )
        zone = self.one_way_zone_against(pose[0])
        if zone is not None:
            reasons.append(f"vehicle 0 ({names[0]}) heads against the one-way zone {zone!r}")
        return reasons

    def first_bad_vehicle(self, pose: np.ndarray) -> int:
        """The first vehicle that makes a pose invalid (-1 if it is valid)."""
        pose = np.asarray(pose, dtype=float)[None]
        bad = self.map_hits(pose)[0].copy()
        bad[0] |= bool(self.against_one_way(pose)[0])
        for p in np.flatnonzero(self.self_hits(pose)[0]):
            bad[self._pairs[p, 1]] = True
        bad[1:] |= self.hitch_violations(pose)[0]
        return int(np.argmax(bad)) if bad.any() else -1

    def clearance_of(self, poses: np.ndarray) -> np.ndarray:
        """(M,) smallest distance (m) from any body (grown by the margin) to the map.

        Zero for a pose in contact. The distance fields bound every body's
        distance from above and below; FCL measures only the bodies whose
        lower bound could beat the best upper bound so far.
        """
        poses = np.asarray(poses, dtype=float)
        centres, lower, upper, off = self._distance_bounds(poses)
        return np.array(
            [
                0.0
                if off[k].any()
                else self._smallest(poses[k : k + 1], centres[k : k + 1], lower[k], upper[k])
                for k in range(len(poses))
            ]
        )

    def min_clearance(self, poses: np.ndarray) -> float:
        """The smallest of :meth:`clearance_of` over all poses, measuring far fewer bodies.

        One bound for the whole sequence: bodies are measured in order of their
        lower bounds until the next lower bound cannot beat the best distance.
        """
        poses = np.asarray(poses, dtype=float)
        centres, lower, upper, off = self._distance_bounds(poses)
        return 0.0 if off.any() else self._smallest(poses, centres, lower, upper)

    def _distance_bounds(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Body centres, lower and upper bounds (m) on each body's distance to the map, and off-map flags."""
        centres = body_centres(poses, self.train)
        d_free, off = self._field(self._geometry.free_distance, centres)
        lower = np.maximum(0.0, d_free - 2 * self._half_diag - self._circ)
        upper = np.maximum(0.0, d_free + self._half_diag - self._inr)
        return centres, lower, upper, off

    def _smallest(
        self, poses: np.ndarray, centres: np.ndarray, lower: np.ndarray, upper: np.ndarray
    ) -> float:
        """Branch and bound: bodies measured by rising lower bound until none can beat the best.

        On a raster map the compiled exact distance to its cells measures them
        (:mod:`~trailerplan.planner.clearance`, the same figures as FCL's); on a
        layout, FCL.
        """
        flat = lower.ravel()
        best = float(upper.min())
        n = self.train.n_vehicles
        order = np.argsort(flat, kind="stable")
        if self._geometry.boxes is not None:
            c = self.clearance
            halves = np.array([[b.length / 2 + c, b.width / 2 + c] for b in self.train.bodies])
            return self._raster().smallest(order, flat, centres, poses[..., 2], halves, best)
        for i in order:
            if flat[i] >= best:
                break
            k, v = divmod(int(i), n)
            best = min(best, self._fcl_distance(v, centres[k, v, 0], centres[k, v, 1], poses[k, v, 2]))
        return best

    def _raster(self) -> RasterGrid:
        """The map's blocked cells for the compiled distance, grown by ``_EPS`` as FCL's boxes are."""
        if self._grid is None:
            m = self.map
            self._grid = RasterGrid(m.blocked, (float(m.origin[0]), float(m.origin[1])), m.resolution, _EPS)
        return self._grid

    def _fcl_distance(self, vehicle: int, cx: float, cy: float, yaw: float) -> float:
        obj = self._placed(vehicle, cx, cy, yaw)
        data = fcl.DistanceData(request=fcl.DistanceRequest())
        self._manager.distance(obj, data, fcl.defaultDistanceCallback)
        return max(0.0, float(data.result.min_distance))


_FREE, _HIT, _UNDECIDED = 0, 1, 2


@numba.njit(cache=True)
def _classify(
    poses: np.ndarray,
    offsets: np.ndarray,
    circ: np.ndarray,
    inr: np.ndarray,
    along: np.ndarray,
    half_r: np.ndarray,
    step_l: np.ndarray,
    step_w: np.ndarray,
    ninth_r: np.ndarray,
    free_d: np.ndarray,
    hit_d: np.ndarray,
    ox: float,
    oy: float,
    res: float,
    half_diag: float,
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """The distance-field pre-check of every body, in one pass: (M, V) states and (M, V, 2) centres.

    A body is free when its circumscribed disc, or else both discs that hold its
    front and rear halves, or else all nine discs that hold the ninths of a 3 x 3
    split of it, are clear of every touched cell; hit when its
    inscribed disc holds the centre of a cell wholly inside an obstacle, or it
    leaves the map; otherwise undecided (FCL decides).
    """
    m, v = poses.shape[0], poses.shape[1]
    state = np.empty((m, v), dtype=np.int8)
    centres = np.empty((m, v, 2))
    for i in range(m):
        for j in range(v):
            c, s = math.cos(poses[i, j, 2]), math.sin(poses[i, j, 2])
            x = poses[i, j, 0] + offsets[j] * c
            y = poses[i, j, 1] + offsets[j] * s
            centres[i, j, 0], centres[i, j, 1] = x, y
            state[i, j] = _classify_body(
                x,
                y,
                c,
                s,
                circ[j],
                inr[j],
                along[j],
                half_r[j],
                step_l[j],
                step_w[j],
                ninth_r[j],
                free_d,
                hit_d,
                ox,
                oy,
                res,
                half_diag,
            )
    return state, centres


@numba.njit(cache=True)
def _classify_body(
    x: float,
    y: float,
    c: float,
    s: float,
    circ: float,
    inr: float,
    along: float,
    half_r: float,
    step_l: float,
    step_w: float,
    ninth_r: float,
    free_d: np.ndarray,
    hit_d: np.ndarray,
    ox: float,
    oy: float,
    res: float,
    half_diag: float,
) -> int:  # pragma: no cover - compiled
    """One body's pre-check state, its centre at ``(x, y)`` heading ``(c, s)`` (cos, sin)."""
    h, w = free_d.shape
    col = int((x - ox) // res) + 1
    row = int((y - oy) // res) + 1
    if row < 1 or row > h - 2 or col < 1 or col > w - 2:
        return _HIT
    if free_d[row, col] - 2 * half_diag > circ:
        return _FREE
    if hit_d[row, col] + half_diag < inr:
        return _HIT
    if _disc_clear(x + along * c, y + along * s, half_r, free_d, ox, oy, res, half_diag) and _disc_clear(
        x - along * c, y - along * s, half_r, free_d, ox, oy, res, half_diag
    ):
        return _FREE
    for a in (-1.0, 0.0, 1.0):
        for b in (-1.0, 0.0, 1.0):
            px = x + a * step_l * c - b * step_w * s
            py = y + a * step_l * s + b * step_w * c
            if not _disc_clear(px, py, ninth_r, free_d, ox, oy, res, half_diag):
                return _UNDECIDED
    return _FREE


@numba.njit(cache=True)
def _disc_clear(
    x: float, y: float, r: float, free_d: np.ndarray, ox: float, oy: float, res: float, half_diag: float
) -> bool:  # pragma: no cover - compiled
    """Whether a disc is clear of every touched cell, by the free-distance field at its centre's cell."""
    h, w = free_d.shape
    col = int((x - ox) // res) + 1
    row = int((y - oy) // res) + 1
    if row < 1 or row > h - 2 or col < 1 or col > w - 2:
        return False
    return bool(free_d[row, col] - 2 * half_diag > r)


_TAU = 2 * math.pi


@numba.njit(cache=True)
def _screen(
    poses: np.ndarray,
    limits: np.ndarray,
    shape: np.ndarray,
    pairs: np.ndarray,
    reach: np.ndarray,
    offsets: np.ndarray,
    circ: np.ndarray,
    inr: np.ndarray,
    along: np.ndarray,
    half_r: np.ndarray,
    step_l: np.ndarray,
    step_w: np.ndarray,
    ninth_r: np.ndarray,
    free_d: np.ndarray,
    hit_d: np.ndarray,
    ox: float,
    oy: float,
    res: float,
    half_diag: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Screen (M, V, 3) poses: verdicts, pre-check states, centres and counts.

    Returns (M,) verdicts so far, (M, V) states, (M, V, 2) body centres and (4,)
    counts of the bodies looked at, found free, found hit and left undecided.
    Per pose, in order: hitch limits, self-overlap of non-adjacent bodies
    (separating axes), then each body's map pre-check as in :func:`_classify`,
    stopping at the first failure. States are -1 for bodies not looked at.
    """
    m, v = poses.shape[0], poses.shape[1]
    counts = np.zeros(4, dtype=np.int64)
    ok = np.ones(m, dtype=np.bool_)
    state = np.full((m, v), -1, dtype=np.int8)
    centres = np.zeros((m, v, 2))
    corners = np.empty((v, 4, 2))
    cos_v, sin_v = np.empty(v), np.empty(v)
    for i in range(m):
        for j in range(v - 1):
            d = (poses[i, j, 2] - poses[i, j + 1, 2] + math.pi) % _TAU - math.pi
            if abs(d) > limits[j]:
                ok[i] = False
                break
        if not ok[i]:
            continue
        # Each body's cosine and sine once per pose, for its corners and its pre-check alike.
        for j in range(v):
            cos_v[j], sin_v[j] = math.cos(poses[i, j, 2]), math.sin(poses[i, j, 2])
        if pairs.shape[0]:
            for j in range(v):
                c, s = cos_v[j], sin_v[j]
                front, rear, hw = shape[j, 0], shape[j, 1], shape[j, 2]
                for q in range(4):
                    lx = front if q == 1 or q == 2 else -rear
                    ly = hw if q >= 2 else -hw
                    corners[j, q, 0] = poses[i, j, 0] + c * lx - s * ly
                    corners[j, q, 1] = poses[i, j, 1] + s * lx + c * ly
            for p in range(pairs.shape[0]):
                a, b = pairs[p, 0], pairs[p, 1]
                # Centres as scalars: an array per pair and pose was an allocation in the loop.
                cax = 0.5 * (corners[a, 0, 0] + corners[a, 2, 0])
                cay = 0.5 * (corners[a, 0, 1] + corners[a, 2, 1])
                cbx = 0.5 * (corners[b, 0, 0] + corners[b, 2, 0])
                cby = 0.5 * (corners[b, 0, 1] + corners[b, 2, 1])
                if math.hypot(cax - cbx, cay - cby) > reach[p]:
                    continue
                if not _apart(corners, a, b):
                    ok[i] = False
                    break
            if not ok[i]:
                continue
        for j in range(v):
            c, s = cos_v[j], sin_v[j]
            x = poses[i, j, 0] + offsets[j] * c
            y = poses[i, j, 1] + offsets[j] * s
            centres[i, j, 0], centres[i, j, 1] = x, y
            st = _classify_body(
                x,
                y,
                c,
                s,
                circ[j],
                inr[j],
                along[j],
                half_r[j],
                step_l[j],
                step_w[j],
                ninth_r[j],
                free_d,
                hit_d,
                ox,
                oy,
                res,
                half_diag,
            )
            state[i, j] = st
            counts[0] += 1
            counts[1 + st] += 1  # _FREE, _HIT, _UNDECIDED are 0, 1, 2
            if st == _HIT:
                ok[i] = False
                break
    return ok, state, centres, counts


@numba.njit(cache=True)
def _apart(corners: np.ndarray, a: int, b: int) -> bool:  # pragma: no cover - compiled
    """Whether a separating axis (an edge normal of either) parts bodies ``a`` and ``b`` of (V, 4, 2) corners.

    Indexed rather than handed slices: a slice in a compiled loop costs a reference count.
    """
    for poly in (a, b):
        for e in range(2):
            nx = -(corners[poly, e + 1, 1] - corners[poly, e, 1])
            ny = corners[poly, e + 1, 0] - corners[poly, e, 0]
            amin, amax, bmin, bmax = math.inf, -math.inf, math.inf, -math.inf
            for q in range(4):
                pa = corners[a, q, 0] * nx + corners[a, q, 1] * ny
                pb = corners[b, q, 0] * nx + corners[b, q, 1] * ny
                amin, amax = min(amin, pa), max(amax, pa)
                bmin, bmax = min(bmin, pb), max(bmax, pb)
            if amax < bmin or bmax < amin:
                return True
    return False


# The exact test's buckets: a square grid of this side (m) over the map, each listing the
# obstacles whose boxes reach into it. A body near a wall looks at a few buckets' dozens.
_BUCKET_M = 0.5


def _obstacle_index(grid_map: GridMap, geometry: MapGeometry) -> tuple[Any, ...]:
    """The map's FCL obstacles as convex polygons for :func:`_exact_hit`, grown as FCL's are.

    Returns ``(verts, nverts, boxes, start, items, shape, index)``: (P, 4, 2) vertices
    counterclockwise (``nverts`` says 3 for a triangle), (P, 4) their bounding boxes,
    the bucket grid's CSR lists (``items[start[b]:start[b + 1]]`` are bucket ``b``'s),
    its (2,) shape (columns, rows), and ``index``: the grid's origin and side, then the
    extent whose outside is blocked (the frame), every side grown by ``_EPS``.
    """
    polys: list[np.ndarray] = []
    if geometry.boxes is not None:
        for x0, y0, x1, y1 in geometry.boxes:
            x0, y0, x1, y1 = x0 - _EPS, y0 - _EPS, x1 + _EPS, y1 + _EPS
            polys.append(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]))
    if geometry.triangles is not None:
        for tri in geometry.triangles:
            c = tri.mean(axis=0)
            grown = c + (tri - c) * (1 + _EPS / max(1e-9, float(np.abs(tri - c).max())))
            # Counterclockwise, so that every edge normal below points outwards.
            if (grown[1, 0] - grown[0, 0]) * (grown[2, 1] - grown[0, 1]) - (grown[1, 1] - grown[0, 1]) * (
                grown[2, 0] - grown[0, 0]
            ) < 0:
                grown = grown[::-1]
            polys.append(np.vstack([grown, grown[:1]]))
    nverts = np.array([3 if len(p) == 4 and np.array_equal(p[0], p[3]) else 4 for p in polys], dtype=np.int64)
    verts = np.array(polys, dtype=float).reshape(-1, 4, 2)
    boxes = np.column_stack([verts.min(axis=1), verts.max(axis=1)]) if len(verts) else np.zeros((0, 4))
    xmin, ymin, xmax, ymax = grid_map.extent
    origin = np.array([xmin, ymin])
    shape = np.array(
        [max(1, math.ceil((xmax - xmin) / _BUCKET_M)), max(1, math.ceil((ymax - ymin) / _BUCKET_M))],
        dtype=np.int64,
    )
    lists: list[list[int]] = [[] for _ in range(int(shape[0] * shape[1]))]
    for i, (bx0, by0, bx1, by1) in enumerate(boxes):
        # A hair wider than the box, so a query rounding at a bucket's edge still finds it.
        c0, r0 = _bucket(bx0 - 1e-9, by0 - 1e-9, origin, shape)
        c1, r1 = _bucket(bx1 + 1e-9, by1 + 1e-9, origin, shape)
        for r in range(r0, r1 + 1):
            for c in range(c0, c1 + 1):
                lists[r * int(shape[0]) + c].append(i)
    start = np.concatenate([[0], np.cumsum([len(x) for x in lists])]).astype(np.int64)
    items = np.array([i for x in lists for i in x], dtype=np.int64)
    index = np.array([xmin, ymin, _BUCKET_M, xmin + _EPS, ymin + _EPS, xmax - _EPS, ymax - _EPS])
    return verts, nverts, boxes, start, items, shape, index


def _bucket(x: float, y: float, origin: np.ndarray, shape: np.ndarray) -> tuple[int, int]:
    """The (column, row) of the bucket holding a point, clamped into the grid."""
    c = min(max(int((x - origin[0]) // _BUCKET_M), 0), int(shape[0]) - 1)
    r = min(max(int((y - origin[1]) // _BUCKET_M), 0), int(shape[1]) - 1)
    return c, r


@numba.njit(cache=True)
def _exact_hit(
    hl: float,
    hw: float,
    x: float,
    y: float,
    c: float,
    s: float,
    verts: np.ndarray,
    nverts: np.ndarray,
    boxes: np.ndarray,
    start: np.ndarray,
    items: np.ndarray,
    shape: np.ndarray,
    index: np.ndarray,
) -> bool:  # pragma: no cover - compiled
    """Whether a body's box (half sides ``hl``, ``hw``) at ``(x, y)`` heading ``(c, s)`` overlaps the map.

    FCL's verdict, by separating axes between the box and each convex obstacle near it
    (the box's two axes, the obstacle's edge normals); touching counts as overlap.
    ``index`` is ``(bucket ox, oy, side, frame x0, y0, x1, y1)`` (see
    :func:`_obstacle_index`). The frame is the outside of the extent: FCL's frame
    boxes are so large that only their inner face can part them from a body. Arrays
    are indexed, never sliced: a slice in a compiled loop costs a reference count.
    """
    ex = abs(c) * hl + abs(s) * hw
    ey = abs(s) * hl + abs(c) * hw
    if x - ex <= index[3] or y - ey <= index[4] or x + ex >= index[5] or y + ey >= index[6]:
        return True
    inv = 1.0 / index[2]
    c0 = min(max(math.floor((x - ex - index[0]) * inv), 0), shape[0] - 1)
    c1 = min(max(math.floor((x + ex - index[0]) * inv), 0), shape[0] - 1)
    r0 = min(max(math.floor((y - ey - index[1]) * inv), 0), shape[1] - 1)
    r1 = min(max(math.floor((y + ey - index[1]) * inv), 0), shape[1] - 1)
    for r in range(r0, r1 + 1):
        for col in range(c0, c1 + 1):
            b = r * shape[0] + col
            for q in range(start[b], start[b + 1]):
                i = items[q]
                if (
                    boxes[i, 0] > x + ex
                    or boxes[i, 2] < x - ex
                    or boxes[i, 1] > y + ey
                    or boxes[i, 3] < y - ey
                ):
                    continue
                if _overlaps(x, y, c, s, hl, hw, verts, i, nverts[i]):
                    return True
    return False


@numba.njit(cache=True)
def _overlaps(
    x: float, y: float, c: float, s: float, hl: float, hw: float, verts: np.ndarray, i: int, n: int
) -> bool:  # pragma: no cover - compiled
    """Whether an oriented box and convex polygon ``verts[i]`` (``n`` vertices) overlap (separating axes)."""
    # The box's own axes.
    for ax, ay, h in ((c, s, hl), (-s, c, hw)):
        lo, hi = math.inf, -math.inf
        for k in range(n):
            p = (verts[i, k, 0] - x) * ax + (verts[i, k, 1] - y) * ay
            lo, hi = min(lo, p), max(hi, p)
        if lo > h or hi < -h:
            return False
    # The polygon's edge normals: the box's extent along each against the polygon's.
    for k in range(n):
        k1 = k + 1 if k + 1 < n else 0
        nx = verts[i, k1, 1] - verts[i, k, 1]
        ny = -(verts[i, k1, 0] - verts[i, k, 0])
        lo, hi = math.inf, -math.inf
        for q in range(n):
            p = verts[i, q, 0] * nx + verts[i, q, 1] * ny
            lo, hi = min(lo, p), max(hi, p)
        centre = x * nx + y * ny
        reach = hl * abs(c * nx + s * ny) + hw * abs(-s * nx + c * ny)
        if centre - reach > hi or centre + reach < lo:
            return False
    return True


@numba.njit(cache=True)
def _decide(
    poses: np.ndarray,
    ok: np.ndarray,
    state: np.ndarray,
    centres: np.ndarray,
    half_box: np.ndarray,
    verts: np.ndarray,
    nverts: np.ndarray,
    boxes: np.ndarray,
    start: np.ndarray,
    items: np.ndarray,
    shape: np.ndarray,
    index: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """The exact test of each undecided body of a still-valid pose, in place on ``ok``; returns tests made."""
    tests = 0
    for k in range(poses.shape[0]):
        if not ok[k]:
            continue
        for v in range(poses.shape[1]):
            if state[k, v] != _UNDECIDED:
                continue
            tests += 1
            yaw = poses[k, v, 2]
            if _exact_hit(
                half_box[v, 0],
                half_box[v, 1],
                centres[k, v, 0],
                centres[k, v, 1],
                math.cos(yaw),
                math.sin(yaw),
                verts,
                nverts,
                boxes,
                start,
                items,
                shape,
                index,
            ):
                ok[k] = False
                break
    return tests
