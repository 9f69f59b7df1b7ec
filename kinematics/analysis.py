"""Steady states on a circle, tracking errors and corridors.

Sign conventions: a positive turn is to the left; ``offtracking`` is positive
when a trailer runs inside the tractor's circle; a corridor's ``left`` and
``right`` are reaches (non-negative metres) to either side of the tractor's
path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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


def _resample(path_xy: np.ndarray, spacing: float = 0.01) -> np.ndarray:
    path = np.asarray(path_xy, dtype=float)
    seg = np.hypot(*np.diff(path, axis=0).T)
    keep = np.concatenate([[True], seg > 1e-12])
    path, seg = path[keep], seg[seg > 1e-12]
    if len(path) < 2:
        return path
    s = np.concatenate([[0.0], np.cumsum(seg)])
    fine = np.linspace(0.0, s[-1], max(2, int(np.ceil(s[-1] / spacing)) + 1))
    fine = np.union1d(fine, s)
    return np.stack([np.interp(fine, s, path[:, 0]), np.interp(fine, s, path[:, 1])], axis=1)


def _nearest_on_path(points: np.ndarray, path_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest point on a polyline, the polyline's direction there, and its arc length.

    The polyline is resampled at 1 cm, and each point projected onto the two
    segments around its nearest vertex; the result is within a fraction of a
    millimetre of the exact nearest point for paths of radius > 0.1 m.
    """
    from scipy.spatial import cKDTree

    path = _resample(path_xy)
    station = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    flat = np.asarray(points, dtype=float).reshape(-1, 2)
    _, j = cKDTree(path).query(flat)
    best = np.full(len(flat), np.inf)
    near = np.zeros_like(flat)
    tangent = np.zeros_like(flat)
    along = np.zeros(len(flat))
    for lo in (j - 1, j):
        lo = np.clip(lo, 0, len(path) - 2)
        a, b = path[lo], path[lo + 1]
        ab = b - a
        # A zero-length segment (a repeated point) projects everything onto its start.
        t = np.clip(
            np.einsum("ij,ij->i", flat - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18), 0, 1
        )
        q = a + t[:, None] * ab
        d = np.hypot(*(flat - q).T)
        better = d < best
        best[better], near[better], tangent[better] = d[better], q[better], ab[better]
        along[better] = (station[lo] + t * np.hypot(ab[:, 0], ab[:, 1]))[better]
    return near, tangent, along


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
    near, _, _ = _nearest_on_path(pts, path_xy)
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
    near, tangent, along = _nearest_on_path(flat, path_xy)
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
