"""A plan's swept footprints: each vehicle's area from the traces of its body's cross-sections.

A body drives at its axle without side slip, so every point of it moves forwards
(or, reversing, backwards) along the body, and each cross-section sweeps a strip
whose two sides are its ends' traces. :func:`swept_footprints` unions, per
vehicle, the strips of its front, axle and rear sections with its bodies where
the strips end or the turn changes side; tests/planner/test_footprint.py holds
the result to every body at every sample and to the union of the bodies' hulls.

>>> from trailerplan.kinematics.train import train_from_mapping
>>> tractor = {"kind": "car", "min_turning_radius": 1.0, "front": 0.5, "rear": 0.5, "width": 0.6}
>>> train = train_from_mapping({"tractor": tractor, "trailers": []})
>>> poses = np.array([[[x, 0.0, 0.0]] for x in np.linspace(0.0, 2.0, 21)])  # 2 m straight ahead
>>> footprints, union = swept_footprints(poses, train)
>>> round(union.area, 2)  # 3 m by 0.6 m, and the thinning's margin round it
1.8
"""

from __future__ import annotations

import math

import numba
import numpy as np
import shapely

from trailerplan.kinematics.geometry import body_corners
from trailerplan.kinematics.rollout import wrap_angle
from trailerplan.kinematics.train import Body, Train

__all__ = ["SWEPT_TOLERANCE_M", "swept_footprints"]

# The strips' sides are thinned to this many metres (Douglas-Peucker): thousands of samples
# a few centimetres apart give the union little work where the train runs straight.
SWEPT_TOLERANCE_M = 5e-4


def swept_footprints(
    poses: np.ndarray, train: Train, corners: np.ndarray | None = None
) -> tuple[tuple[shapely.Geometry, ...], shapely.Geometry]:
    """Each vehicle's swept area, and their union.

    The outline of the swept area is traced by the corners and by the sides'
    points level with the axle (nearest the centre of a turn), and by whole sides
    only where the turn changes side: so the front, axle and rear sections' strips
    between reversals, with the body where each strip ends and where the turn
    changes side, cover every body at every sample. A strip runs on through a
    change of turn (its two halves are the strips that would end and begin there,
    side by side along the cross-section between them), so it ends only where its
    vehicle reverses, where a section's end stops moving on along the body (a pivot,
    see :func:`_runs`: that step's hull takes its place) or where the heading has
    turned half round (so that no strip winds onto itself): a score of polygons per
    vehicle in one union. Each strip's sides are thinned by
    :data:`SWEPT_TOLERANCE_M` first and the union grown by as much again, so no
    body is left outside.

    Args:
        poses: (K, N+1, 3) train poses.
        train: The train.
        corners: ``body_corners(poses, train)``, if the caller has them.
    """
    if corners is None:
        corners = body_corners(poses, train)  # (K, V, 4, 2)
    out = []
    for v, body in enumerate(train.bodies):
        sec = _sections(poses[:, v], body)
        cuts, turns, pivots = _runs(poses[:, v], sec)
        strips = _strips(sec, cuts, pivots)
        # A strip of a vehicle standing still has no area, and thinning may fold one: made
        # valid, the first is dropped and the second mended (few are either, so only those).
        bad = ~shapely.is_valid(strips)
        strips[bad] = shapely.make_valid(strips[bad], method="structure", keep_collapsed=False)
        at = np.flatnonzero(pivots)
        hulls = shapely.convex_hull(
            shapely.multipoints(np.concatenate([corners[at, v], corners[at + 1, v]], axis=1))
        )
        bodies = np.union1d(cuts, turns)
        ends = np.concatenate([shapely.polygons(corners[bodies, v]), hulls])
        # Grown by what the thinning may have cut off, so every body stays inside.
        area = shapely.union_all(np.concatenate([strips, ends]))
        area = shapely.buffer(area, SWEPT_TOLERANCE_M, quad_segs=1, join_style="mitre")
        # Only a steered trailer's axle slips sideways; every other body's outline is traced.
        steered = v > 0 and train.trailers[v - 1].hitch == "three_point"
        out.append(_with_strays(area, corners[:, v]) if steered else area)
    return tuple(out), shapely.union_all(out)


def _sections(poses: np.ndarray, body: Body) -> np.ndarray:
    """(K, 3, 2, 2): the body's front, axle and rear cross-sections' left and right ends per sample.

    The axle's section is clamped into the body (an axle ahead of or behind the body
    has the nearest end's in its place).
    """
    xs = np.array([body.front, min(max(0.0, -body.rear), body.front), -body.rear])
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    out = np.empty((len(poses), 3, 2, 2))
    for j, y in enumerate((body.width / 2, -body.width / 2)):
        out[:, :, j, 0] = poses[:, 0, None] + c * xs - s * y
        out[:, :, j, 1] = poses[:, 1, None] + s * xs + c * y
    return out


def _runs(poses: np.ndarray, sec: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where a vehicle's strips end, where its turn changes side, and which steps no strip may span.

    Returns ``(cuts, turns, pivots)``: sample indices of the strips' ends (its ends,
    each reversal, each half turn of heading, both ends of every pivot), those of the
    changes of the side it turns to, and ``(K-1,)`` flags of the steps in which some
    cross-section's end does not move on along the body the way the vehicle goes: a
    trailer swinging about its axle on a turn tighter than its half width, a tractor
    turning in place, a standstill. A strip over such a step could fold over itself;
    the step's hull covers it instead.
    """
    k = len(poses)
    step = np.diff(poses[:, :2], axis=0)
    c, s = np.cos(poses[:-1, 2]), np.sin(poses[:-1, 2])
    along = np.sign(step[:, 0] * c + step[:, 1] * s)
    dyaw = wrap_angle(np.diff(poses[:, 2]))
    turn = np.sign(dyaw) * along
    half_turns = np.floor(np.cumsum(np.abs(dyaw)) / math.pi)
    ends = np.diff(sec, axis=0)  # (K-1, 3, 2, 2): every section end's step
    advance = (ends[..., 0] * c[:, None, None] + ends[..., 1] * s[:, None, None]) * along[:, None, None]
    pivots = (advance <= 1e-9).any(axis=(1, 2))
    at = np.flatnonzero(pivots)
    turned = np.flatnonzero(np.diff(half_turns)) + 1
    changes = []
    for sign in (along, turn):
        moving = np.flatnonzero(sign)  # a standstill or a straight step changes neither
        changes.append(moving[1:][sign[moving[1:]] != sign[moving[:-1]]])
    cuts = np.unique(np.concatenate([[0, k - 1], at, at + 1, turned, changes[0]]))
    return cuts.astype(np.int64), changes[1], pivots


def _strips(sec: np.ndarray, cuts: np.ndarray, pivots: np.ndarray) -> np.ndarray:
    """The strips of every run between ``cuts``, the front, axle and rear section's each, as polygons.

    A strip's ring runs along its section's left ends and back along its right
    ends, each side thinned (:func:`_thin`): the rings of all runs are gathered by
    one compiled pass and built in one call.
    """
    a, b = cuts[:-1], cuts[1:]
    keep = ~pivots[a]  # a run holds no pivot, or is one pivot step alone
    coords, ring = _thin(np.ascontiguousarray(sec), a[keep], b[keep], SWEPT_TOLERANCE_M)
    return np.asarray(shapely.polygons(shapely.linearrings(coords, indices=ring)))


@numba.njit(cache=True)
def _thin(
    sec: np.ndarray, first: np.ndarray, last: np.ndarray, tol: float
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """The thinned rings of the strips of runs ``first[r]..last[r]``: (P, 2) coordinates and (P,) ring ids.

    Ring ``3 r + j`` is run ``r``'s section ``j``: its left ends forwards, then its
    right ends backwards, each side Douglas-Peucker thinned to ``tol`` with both
    ends kept (the cross-sections where the strip begins and ends).
    """
    size = 0
    for r in range(len(first)):
        size += 6 * (last[r] - first[r] + 1)
    coords = np.empty((size, 2))
    ring = np.empty(size, dtype=np.int64)
    n = 0
    for r in range(len(first)):
        a, b = first[r], last[r]
        keep = np.zeros(b - a + 1, dtype=np.bool_)
        for j in range(3):
            for side in range(2):
                _douglas_peucker(sec[a : b + 1, j, side], tol, keep)
                order = range(b - a + 1) if side == 0 else range(b - a, -1, -1)
                for i in order:
                    if keep[i]:
                        coords[n, 0], coords[n, 1] = sec[a + i, j, side, 0], sec[a + i, j, side, 1]
                        ring[n] = 3 * r + j
                        n += 1
    return coords[:n], ring[:n]


@numba.njit(cache=True)
def _douglas_peucker(pts: np.ndarray, tol: float, keep: np.ndarray) -> None:  # pragma: no cover - compiled
    """Mark in ``keep`` the points of the (n, 2) polyline Douglas-Peucker keeps at ``tol`` (its ends too).

    A point is kept when it lies more than ``tol`` from the segment between the
    kept points either side of it, as GEOS's simplify does.
    """
    n = pts.shape[0]
    keep[:] = False
    keep[0] = keep[n - 1] = True
    stack = [(0, n - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        ax, ay = pts[i, 0], pts[i, 1]
        abx, aby = pts[j, 0] - ax, pts[j, 1] - ay
        length2 = abx * abx + aby * aby
        far, at = -1.0, -1
        for q in range(i + 1, j):
            px, py = pts[q, 0] - ax, pts[q, 1] - ay
            t = 0.0 if length2 == 0.0 else min(max((px * abx + py * aby) / length2, 0.0), 1.0)
            dx, dy = px - t * abx, py - t * aby
            d = dx * dx + dy * dy
            if d > far:
                far, at = d, q
        if far > tol * tol:
            keep[at] = True
            stack.append((i, at))
            stack.append((at, j))


def _with_strays(area: shapely.Geometry, corners: np.ndarray) -> shapely.Geometry:
    """``area`` and the hulls of every body it does not cover with its neighbours' bodies.

    A body that slips sideways as it drives (a steered three-point trailer) sweeps an
    outline the cross-sections' traces do not quite give: its bodies that stick out
    are put back, each with the steps to and from it, so the footprint still holds
    every body at and between samples.
    """
    shapely.prepare(area)
    stray = np.flatnonzero(~shapely.covers(area, shapely.polygons(corners)))
    if not len(stray):
        return area
    k = len(corners)
    pairs = np.concatenate([np.maximum(stray - 1, 0), stray])
    hulls = shapely.convex_hull(
        shapely.multipoints(np.concatenate([corners[pairs], corners[np.minimum(pairs + 1, k - 1)]], axis=1))
    )
    return shapely.union_all(np.concatenate([[area], hulls]))
