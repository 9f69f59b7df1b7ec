"""Steady states on a circle, tracking errors and corridors.

Sign conventions: a positive turn is to the left; ``offtracking`` is positive
when a trailer runs inside the tractor's circle; a corridor's ``left`` and
``right`` are reaches (non-negative metres) to either side of the tractor's
path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from trailerplan.errors import InvalidRequestError
from trailerplan.kinematics.geometry import body_corners
from trailerplan.kinematics.path import Arc, sample_segments
from trailerplan.kinematics.rollout import rollout
from trailerplan.kinematics.train import Train

__all__ = [
    "Corridor",
    "Equilibrium",
    "SteadyState",
    "corridor",
    "corridor_profile",
    "extended_path",
    "lateral_offsets",
    "path_coordinates",
    "steady_state",
    "tracking_errors",
]


@dataclass(frozen=True, slots=True)
class Equilibrium:
    """One equilibrium hitch angle (front heading minus trailer heading, rad)."""

    hitch_angle: float
    stable: bool


@dataclass(frozen=True, slots=True)
class SteadyState:
    """A trailer's steady state when the tractor's axle runs on a circle."""

    hitch_angle: float
    radius: float
    offtracking: float
    stable: bool
    equilibria: tuple[Equilibrium, ...]


@dataclass(frozen=True, slots=True)
class Corridor:
    """Reach of the train's bodies to each side of the tractor path (m)."""

    left: float
    right: float

    @property
    def width(self) -> float:
        """The corridor width the train needs, ``left + right`` (m)."""
        return self.left + self.right


def steady_state(train: Train, radius: float) -> tuple[SteadyState, ...]:
    """Every trailer's steady state on a left circle of ``radius`` metres.

    Unsteered trailers use the closed forms (paper eqs. 10-16): the hitch point
    runs at ``sqrt(R_{i-1}^2 + D^2)`` and the trailer axle at
    ``R_i^2 = R_{i-1}^2 + D^2 - L^2``; the hitch angle solves
    ``D cos(phi) - R sin(phi) + L = 0``, whose root with
    ``d(phi')/d(phi) < 0`` is the stable (pulled) one and the other the
    pushed one. Chains with a three_point trailer have no closed form here:
    they are simulated to convergence (the stable equilibrium only).

    Raises:
        InvalidRequestError: the radius is not positive, or too small for a
            steady state of some trailer.
    """
    if not (math.isfinite(radius) and radius > 0):
        raise InvalidRequestError(f"must be a positive number, got {radius}", field="radius")
    if train.steered:
        return _simulated_steady_state(train, radius)
    out = []
    r_prev = radius
    for i, t in enumerate(train.trailers):
        L, D = t.link_length, t.hitch_offset
        disc = r_prev**2 - L**2 + D**2
        if disc <= 0:
            raise InvalidRequestError(
                f"radius {radius} m is too small for a steady state: trailer {i + 1} "
                f"(link {L} m) would need its front vehicle on a radius above "
                f"{math.sqrt(L**2 - D**2):.3f} m, "
                f"it runs at {r_prev:.3f} m",
                field="radius",
            )
        root = math.sqrt(disc)
        stable_angle = 2 * math.atan((L + D) / (r_prev + root))
        pushed = math.pi if L == D else 2 * math.atan((r_prev + root) / (L - D))
        pushed = (pushed + math.pi) % (2 * math.pi) - math.pi

        def slope(phi: float, r: float = r_prev, d: float = D) -> float:
            return -d * math.sin(phi) - r * math.cos(phi)

        eq = (
            Equilibrium(stable_angle, slope(stable_angle) < 0),
            Equilibrium(pushed, slope(pushed) < 0),
        )
        out.append(
            SteadyState(
                hitch_angle=stable_angle,
                radius=root,
                offtracking=radius - root,
                stable=eq[0].stable,
                equilibria=eq,
            )
        )
        r_prev = root
    return tuple(out)


def _simulated_steady_state(train: Train, radius: float) -> tuple[SteadyState, ...]:
    # Drive many train lengths on the circle; the chain converges exponentially.
    turns = max(4.0, 20 * train.length / (2 * math.pi * radius))
    poses, _ = sample_segments([Arc(radius, 2 * math.pi * turns)], spacing=0.01)
    out = rollout(poses, train)
    last, before = out[-1], out[-200]
    centre = np.array([0.0, radius])
    result = []
    for i in range(1, train.n_vehicles):
        r = float(np.hypot(*(last[i, :2] - centre)))
        r_before = float(np.hypot(*(before[i, :2] - centre)))
        if abs(r - r_before) > 1e-4 or r < 1e-6:
            raise InvalidRequestError(
                f"no steady state on radius {radius} m: trailer {i} does not settle",
                field="radius",
            )
        phi = float((last[i - 1, 2] - last[i, 2] + np.pi) % (2 * np.pi) - np.pi)
        result.append(SteadyState(phi, r, radius - r, True, (Equilibrium(phi, True),)))
    return tuple(result)


# Segments per block, and blocks per superblock, of the bounding circles that let the nearest
# point search skip every part of the path too far away to hold a nearer point.
_BLOCK = 4
_SUPER = 32


def _nearest_on_path(
    points: np.ndarray, path_xy: np.ndarray, stride: int = 1, group: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest point on a polyline, the polyline's direction there, and its arc length.

    Exact: each point's nearest segment is found by a walk from a first guess (the
    nearest segment of the point ``stride`` places before it, which for
    ``(K, ..., 2)`` samples of bodies is the same body point one sample before),
    then checked against every part of the path, skipping the blocks of segments
    whose bounding circles lie farther than the best distance so far.

    >>> import numpy as np
    >>> path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    >>> near, tangent, along = _nearest_on_path(np.array([[1.0, 0.5], [2.5, 1.5]]), path)
    >>> near.tolist(), along.tolist()
    ([[1.0, 0.0], [2.0, 1.5]], [1.0, 3.5])
    """
    near, tangent, along, _, _ = _nearest_vertices(points, path_xy, stride, group)
    return near, tangent, along


def _nearest_vertices(
    points: np.ndarray, path_xy: np.ndarray, stride: int = 1, group: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_nearest_on_path`; and where on ``path_xy`` each nearest point is.

    That is (P,) indices into ``path_xy``: of the vertex itself where the nearest
    point is one, else of its segment's first vertex; and (P,) its share of the way
    along its segment (exactly 0 or 1 at a vertex).
    """
    path = np.asarray(path_xy, dtype=float).reshape(-1, 2)
    flat = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 2))
    seg = np.hypot(*np.diff(path, axis=0).T)
    # A repeated point makes a segment of no length and no direction: it is dropped.
    kept = np.flatnonzero(np.concatenate([[True], seg > 1e-12]))
    path = np.ascontiguousarray(path[kept])
    if len(path) < 2 or not len(flat):
        near = np.repeat(path[:1], len(flat), axis=0) if len(path) else np.zeros_like(flat)
        none = np.zeros(len(flat))
        return near, np.zeros_like(flat), none, np.zeros(len(flat), dtype=np.int64), none
    near, tangent, along, chosen, share = _nearest_kernel(
        flat, path, max(1, int(stride)), max(1, int(group)), _BLOCK, _SUPER
    )
    # The next kept vertex after a segment's first is its second (repeats are dropped between).
    nxt = np.append(kept[1:], len(path_xy))
    return near, tangent, along, np.where(share == 1.0, nxt[chosen], kept[chosen]), share


@numba.njit(cache=True)
def _segment_gap(px: float, py: float, seg: np.ndarray, j: int) -> tuple[float, float]:  # pragma: no cover
    """Squared distance from ``(px, py)`` to segment ``j``, and the nearest point's share along it.

    ``seg`` rows are ``[ax, ay, bx - ax, by - ay, 1 / |b - a|^2]``: the reciprocal is
    taken once per segment, not once per point.
    """
    ax, ay, abx, aby = seg[j, 0], seg[j, 1], seg[j, 2], seg[j, 3]
    t = min(max(((px - ax) * abx + (py - ay) * aby) * seg[j, 4], 0.0), 1.0)
    dx, dy = px - (ax + t * abx), py - (ay + t * aby)
    return dx * dx + dy * dy, t


@numba.njit(cache=True)
def _circles(path: np.ndarray, first: np.ndarray, last: np.ndarray) -> np.ndarray:  # pragma: no cover
    """(B, 3) ``[x, y, r]``: a circle round the vertices ``first[b]..last[b]`` of each block."""
    out = np.empty((len(first), 3))
    for b in range(len(first)):
        lo_x, lo_y, hi_x, hi_y = np.inf, np.inf, -np.inf, -np.inf
        for i in range(first[b], last[b] + 1):
            lo_x, hi_x = min(lo_x, path[i, 0]), max(hi_x, path[i, 0])
            lo_y, hi_y = min(lo_y, path[i, 1]), max(hi_y, path[i, 1])
        cx, cy, r = 0.5 * (lo_x + hi_x), 0.5 * (lo_y + hi_y), 0.0
        for i in range(first[b], last[b] + 1):
            r = max(r, math.hypot(path[i, 0] - cx, path[i, 1] - cy))
        out[b, 0], out[b, 1], out[b, 2] = cx, cy, r * (1 + 1e-12) + 1e-12  # never short by a rounding
    return out


@numba.njit(cache=True)
def _nearest_kernel(
    points: np.ndarray, path: np.ndarray, stride: int, group: int, block: int, sup: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """:func:`_nearest_on_path` over (P, 2) points and an (M, 2) path without repeats; where on it.

    Points go in groups of ``group`` (a body's corners and edge midpoints): one
    circle round a group rules a block out for all its points at once.
    """
    n_seg = path.shape[0] - 1
    cum = np.zeros(n_seg + 1)
    seg = np.empty((n_seg, 5))
    for j in range(n_seg):
        abx, aby = path[j + 1, 0] - path[j, 0], path[j + 1, 1] - path[j, 1]
        seg[j, 0], seg[j, 1], seg[j, 2], seg[j, 3] = path[j, 0], path[j, 1], abx, aby
        seg[j, 4] = 1.0 / max(abx * abx + aby * aby, 1e-18)
        cum[j + 1] = cum[j] + math.hypot(abx, aby)
    n_blocks = (n_seg + block - 1) // block
    first = np.arange(n_blocks) * block
    blocks = _circles(path, first, np.minimum(first + block, n_seg))
    n_sup = (n_blocks + sup - 1) // sup
    s_first = np.arange(n_sup) * sup * block
    supers = _circles(path, s_first, np.minimum(s_first + sup * block, n_seg))
    n = points.shape[0]
    near = np.empty((n, 2))
    tangent = np.empty((n, 2))
    along = np.empty(n)
    out_share = np.empty(n)
    chosen = np.zeros(n, dtype=np.int64)
    best = np.empty(group)
    share = np.empty(group)
    reach = np.empty(group)
    for g0 in range(0, n, group):
        g1 = min(g0 + group, n)
        for i in range(g0, g1):
            px, py = points[i, 0], points[i, 1]
            j = chosen[i - stride] if i >= stride else 0
            d, t = _segment_gap(px, py, seg, j)
            # Downhill along the path from the first guess: a local nearest segment.
            while True:
                moved = False
                for k in (j - 1, j + 1):
                    if 0 <= k < n_seg:
                        dk, tk = _segment_gap(px, py, seg, k)
                        if dk < d:
                            d, t, j, moved = dk, tk, k, True
                            break
                if not moved:
                    break
            chosen[i], best[i - g0], share[i - g0], reach[i - g0] = j, d, t, math.sqrt(d)
        # Then every block whose circle comes nearer than a point's best so far is searched:
        # first against a circle round the whole group, then point by point.
        cx, cy, far = 0.0, 0.0, 0.0
        for i in range(g0, g1):
            cx += points[i, 0] / (g1 - g0)
            cy += points[i, 1] / (g1 - g0)
        for i in range(g0, g1):
            far = max(far, math.hypot(points[i, 0] - cx, points[i, 1] - cy) + reach[i - g0])
        far = far * (1 + 1e-12) + 1e-12
        for q in range(n_sup):
            gx, gy = cx - supers[q, 0], cy - supers[q, 1]
            if gx * gx + gy * gy >= (far + supers[q, 2]) ** 2:
                continue
            for b in range(q * sup, min((q + 1) * sup, n_blocks)):
                bx, by, br = blocks[b, 0], blocks[b, 1], blocks[b, 2]
                if (cx - bx) ** 2 + (cy - by) ** 2 >= (far + br) ** 2:
                    continue
                for i in range(g0, g1):
                    px, py = points[i, 0], points[i, 1]
                    if (px - bx) ** 2 + (py - by) ** 2 >= (reach[i - g0] + br) ** 2:
                        continue
                    for k in range(b * block, min((b + 1) * block, n_seg)):
                        dk, tk = _segment_gap(px, py, seg, k)
                        if dk < best[i - g0]:
                            best[i - g0], share[i - g0], chosen[i] = dk, tk, k
                            reach[i - g0] = math.sqrt(dk)
        for i in range(g0, g1):
            j, t = chosen[i], share[i - g0]
            out_share[i] = t
            abx, aby = path[j + 1, 0] - path[j, 0], path[j + 1, 1] - path[j, 1]
            near[i, 0], near[i, 1] = path[j, 0] + t * abx, path[j, 1] + t * aby
            tangent[i, 0], tangent[i, 1] = abx, aby
            along[i] = cum[j] + t * (cum[j + 1] - cum[j])
    return near, tangent, along, chosen, out_share


def corridor_profile(
    poses: np.ndarray,
    s: np.ndarray,
    train: Train,
    path_xy: np.ndarray,
    corners: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Reach of the bodies to each side of the tractor path, per sample's station: ``(left, right)``.

    Every body's corners and edge midpoints at every sample are measured against
    ``path_xy`` (:func:`path_coordinates`); each reaches at the sample whose
    station is the first at or past its nearest path point's (points on the
    backward extension, trailers behind the start, count at the start).

    Args:
        poses: (K, N+1, 3) train poses.
        s: (K,) tractor arc length (m).
        train: The train.
        path_xy: (M, 2) the tractor path, :func:`extended_path` of ``poses``.
        corners: ``body_corners(poses, train)``, if the caller has them.

    Returns:
        (K,) left and (K,) right reaches, metres (non-negative).

    >>> from trailerplan.kinematics.train import train_from_mapping
    >>> tractor = {"kind": "car", "min_turning_radius": 1.0, "front": 0.5, "rear": 0.5, "width": 0.6}
    >>> train = train_from_mapping({"tractor": tractor, "trailers": []})
    >>> poses = np.array([[[x, 0.0, 0.0]] for x in (0.0, 1.0, 2.0)])
    >>> path = extended_path(poses[:, 0], train)
    >>> left, right = corridor_profile(poses, np.array([0.0, 1.0, 2.0]), train, path)
    >>> left.round(6).tolist(), right.round(6).tolist()
    ([0.3, 0.3, 0.3], [0.3, 0.3, 0.3])
    """
    if corners is None:
        corners = body_corners(poses, train)
    pts = np.concatenate([corners, 0.5 * (corners + np.roll(corners, -1, axis=-2))], axis=-2)
    flat = np.ascontiguousarray(pts.reshape(-1, 2))
    # Each point's first guess is its own one sample before; a body's eight points are a group.
    near, tangent, along, vertex, share = _nearest_vertices(flat, path_xy, math.prod(pts.shape[1:-1]), 8)
    path = np.asarray(path_xy, dtype=float)
    back = float(np.hypot(*(path[0] - path[1]))) if len(path) > 1 else 0.0
    return _reaches(flat, near, tangent, along, vertex, share, np.ascontiguousarray(s, dtype=float), back)


@numba.njit(cache=True)
def _reaches(
    points: np.ndarray,
    near: np.ndarray,
    tangent: np.ndarray,
    along: np.ndarray,
    vertex: np.ndarray,
    share: np.ndarray,
    s: np.ndarray,
    back: float,
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Each point's signed offset (as :func:`path_coordinates`), the largest per sample's station.

    Path vertex ``j`` is sample ``j - 1`` (the backward extension's end comes first), so
    the first sample at or past a station (numpy's ``searchsorted``, side left) is a step
    or two from the sample at the nearest segment. A point nearest a vertex itself (on the
    outside of a turn, often) is at that sample's own station, ``s`` exactly: summed
    again along the path, its station could fall a rounding either side of it.
    """
    k_count = s.shape[0]
    left = np.zeros(k_count)
    right = np.zeros(k_count)
    for i in range(points.shape[0]):
        rx, ry = points[i, 0] - near[i, 0], points[i, 1] - near[i, 1]
        cross = tangent[i, 0] * ry - tangent[i, 1] * rx
        offset = np.sign(cross) * np.hypot(rx, ry)
        k = min(max(vertex[i] - 1, 0), k_count - 1)
        if (share[i] == 0.0 or share[i] == 1.0) and 1 <= vertex[i] <= k_count:
            station = s[k]
        else:
            station = max(along[i] - back, 0.0)
        while k > 0 and s[k - 1] >= station:
            k -= 1
        while k < k_count and s[k] < station:
            k += 1
        k = min(k, k_count - 1)
        if offset > left[k]:
            left[k] = offset
        if -offset > right[k]:
            right[k] = -offset
    return left, right


def tracking_errors(poses: np.ndarray, path_xy: np.ndarray) -> np.ndarray:
    """Distance of every trailer's axle centre from the tractor path.

    Args:
        poses: (K, N+1, 3) train poses.
        path_xy: (M, 2) the tractor's path as a polyline (include any backward
            extension the trailers start on).

    Returns:
        (K, N) distances, metres.
    """
    pts = np.asarray(poses)[:, 1:, :2]
    near, _, _ = _nearest_on_path(pts, path_xy, stride=pts.shape[1])
    return np.hypot(*(pts.reshape(-1, 2) - near).T).reshape(pts.shape[:-1])


def lateral_offsets(points: np.ndarray, path_xy: np.ndarray) -> np.ndarray:
    """Signed distance of points from a polyline, positive to its left.

    Args:
        points: (..., 2) points.
        path_xy: (M, 2) polyline.

    Returns:
        (...) signed distances, metres.
    """
    return path_coordinates(points, path_xy)[1]


def path_coordinates(points: np.ndarray, path_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arc length of the nearest path point and signed offset (left positive) of points.

    Args:
        points: (..., 2) points.
        path_xy: (M, 2) polyline.

    Returns:
        ``(station, offset)``, each shaped like ``points[..., 0]``, metres.
    """
    points = np.asarray(points, dtype=float)
    flat = points.reshape(-1, 2)
    # Samples of several points each ((K, ..., 2)): each point's guess is its own one sample before.
    stride = math.prod(points.shape[1:-1]) if points.ndim > 2 else 1
    group = points.shape[-2] if points.ndim > 2 else 1
    near, tangent, along = _nearest_on_path(flat, path_xy, stride, group)
    rel = flat - near
    cross = tangent[:, 0] * rel[:, 1] - tangent[:, 1] * rel[:, 0]
    offset = np.sign(cross) * np.hypot(rel[:, 0], rel[:, 1])
    return along.reshape(points.shape[:-1]), offset.reshape(points.shape[:-1])


def extended_path(tractor: np.ndarray, train: Train) -> np.ndarray:
    """The tractor's path as a polyline, extended straight back from its start and ahead of its end.

    The trailers start on the backward extension (a train lying straight
    behind), and the tractor's front reaches past its last pose: without the
    extensions their distances would be measured to the path's end points.

    Args:
        tractor: (K, 3) tractor poses.
        train: The train (its length sets the extensions).

    Returns:
        (K+2, 2) polyline, metres.
    """
    tractor = np.asarray(tractor, dtype=float)
    back = train.length + 1.0
    ahead = train.tractor.body.front + 1.0
    x0, y0, yaw0 = tractor[0]
    x1, y1, yaw1 = tractor[-1]
    return np.vstack(
        [
            [x0 - back * np.cos(yaw0), y0 - back * np.sin(yaw0)],
            tractor[:, :2],
            [x1 + ahead * np.cos(yaw1), y1 + ahead * np.sin(yaw1)],
        ]
    )


def corridor(poses: np.ndarray, train: Train, path_xy: np.ndarray) -> Corridor:
    """How far the bodies reach to the left and right of the tractor path.

    Corners and edge midpoints of every body at every sample are measured
    against the path; dense samples make this the swept reach.

    Args:
        poses: (K, N+1, 3) train poses.
        train: The train.
        path_xy: (M, 2) tractor path polyline.
    """
    corners = body_corners(poses, train)
    mids = 0.5 * (corners + np.roll(corners, -1, axis=-2))
    offsets = lateral_offsets(np.concatenate([corners, mids], axis=-2), path_xy)
    return Corridor(left=max(0.0, float(offsets.max())), right=max(0.0, float(-offsets.min())))
