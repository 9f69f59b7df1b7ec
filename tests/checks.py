"""Independent re-checks of plans: share nothing with the collision world but the map loader.

A plan is re-derived: its trailers are rolled out again from its tractor path
at a fine step and compared with its poses; every body at 2 cm of tractor
travel is tested against the map's blocked cells (or exact layout polygons)
with shapely; hitch angles, non-adjacent body overlaps and the goal are
checked against the request.
"""

from __future__ import annotations

import math

import numpy as np
import shapely

from trailerplan.kinematics.geometry import body_corners
from trailerplan.kinematics.rollout import rollout, subdivide, wrap_angle


class MapTruth:
    """The blocked region of a map as shapely geometry, with an STRtree for queries."""

    def __init__(self, m):
        self.map = m
        self.frame = shapely.box(*m.extent)
        if m.obstacles is not None:
            self.geoms = np.array([m.obstacles])
        else:
            rows, cols = np.nonzero(m.blocked)
            r = m.resolution
            x = m.origin[0] + cols * r
            y = m.origin[1] + rows * r
            self.geoms = shapely.box(x, y, x + r, y + r)
        self.tree = shapely.STRtree(self.geoms)

    def overlapping(self, polys: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Bool per polygon: positive-area overlap with blocked space (or leaving the map)."""
        if margin:
            polys = shapely.buffer(polys, margin, join_style="mitre")
        out = ~shapely.contains(self.frame, polys)
        pi, gi = self.tree.query(polys, predicate="intersects")
        if len(pi):
            area = shapely.area(shapely.intersection(polys[pi], self.geoms[gi]))
            hit = pi[area > 1e-10]
            out[hit] = True
        return out


def check_plan(truth: MapTruth, plan, goal=None, clearance: float = 0.0, step: float = 0.02) -> list[str]:
    """Everything wrong with a plan, re-derived independently; an empty list means it is right."""
    train = plan.train
    problems = []
    poses = plan.poses
    tractor = poses[:, 0]
    gaps = np.hypot(*np.diff(tractor[:, :2], axis=0).T)
    if gaps.max(initial=0) > 0.05 + 1e-9:
        problems.append(f"samples up to {gaps.max():.3f} m apart (limit 0.05)")
    if np.abs(wrap_angle(np.diff(tractor[:, 2]))).max(initial=0) > 0.2:
        problems.append("tractor heading jumps between samples")
    again = rollout(tractor, train, poses[0, 1:, 2], max_step=0.002)
    drift = float(np.hypot(*np.moveaxis(again[..., :2] - poses[..., :2], -1, 0)).max())
    if drift > 0.01:
        problems.append(f"trailers re-rolled from the tractor path differ by {drift:.4f} m")
    factor = max(1, math.ceil(float(gaps.max(initial=0)) / step))
    fine = rollout(subdivide(tractor, factor), train, poses[0, 1:, 2], max_step=0.002)
    found, polys = check_bodies(truth, fine, train, goal, clearance)
    problems += found
    # The footprint must hold every body the plan drives: its own samples exactly, the
    # finely re-rolled ones (between samples) within the 1 cm the drift check allows.
    own = shapely.polygons(body_corners(poses, train).reshape(-1, 4, 2))
    outside = ~shapely.covers(shapely.buffer(plan.swept, 1e-6), own)
    if outside.any():
        problems.append(f"{int(outside.sum())} plan bodies lie outside the swept footprint")
    outside = ~shapely.covers(shapely.buffer(plan.swept, 0.01), polys.ravel())
    if outside.any():
        problems.append(f"{int(outside.sum())} bodies between samples lie outside the footprint")
    return problems


def check_bodies(truth: MapTruth, fine: np.ndarray, train, goal=None, clearance: float = 0.0):
    """Problems of a finely sampled (K, N+1, 3) train motion: map, hitch limits, self-overlap, goal.

    Returns the problems and the (K, N+1) body polygons, so a caller can test them further.
    """
    problems = []
    corners = body_corners(fine, train)
    polys = shapely.polygons(corners.reshape(-1, 4, 2))
    hits = truth.overlapping(polys, clearance).reshape(corners.shape[:2])
    if hits.any():
        k, v = np.argwhere(hits)[0]
        problems.append(f"{int(hits.sum())} bodies overlap the map, first vehicle {v} at {fine[k, v]}")
    hitch = np.abs(wrap_angle(fine[:, :-1, 2] - fine[:, 1:, 2]))
    over = hitch > train.max_hitch_angles + 1e-9
    if over.any():
        problems.append(f"hitch angle {hitch.max():.3f} rad over its limit")
    polys = polys.reshape(corners.shape[:2])
    for i in range(train.n_vehicles):
        for j in range(i + 2, train.n_vehicles):
            area = shapely.area(shapely.intersection(polys[:, i], polys[:, j]))
            if (area > 1e-10).any():
                problems.append(f"vehicles {i} and {j} overlap")
    if goal is not None:
        end = fine[-1]
        if math.hypot(end[0, 0] - goal.x, end[0, 1] - goal.y) > goal.tolerance_xy + 1e-6:
            problems.append("tractor ends outside the goal tolerance")
        if abs(wrap_angle(end[0, 2] - goal.yaw)) > goal.tolerance_yaw + 1e-6:
            problems.append("tractor heading at the end outside tolerance")
        if (
            goal.straight_train
            and np.abs(wrap_angle(np.diff(end[:, 2]))).max() > goal.straight_tolerance + 1e-6
        ):
            problems.append("train not straight at the goal")
    return problems, polys


def fillet_route(points, radius: float, step: float = 0.005):
    """A polyline driven with its corners rounded, built here from tangent points and arc centres.

    Shares nothing with the package's ``fillet_polyline``. Returns ``(poses, s, arcs)``: (K, 3)
    tractor poses, (K,) arc length, and per interior vertex ``(s_start, s_end)`` of its arc;
    or ``None`` for ``poses`` when some corner's arc does not fit on the lines beside it
    (then ``arcs`` lists, per vertex, the tangent it needs and the room it has).
    """
    p = np.asarray(points, dtype=float)
    seg = p[1:] - p[:-1]
    length = np.linalg.norm(seg, axis=1)
    unit = seg / length[:, None]
    turn = [
        math.atan2(
            unit[i, 0] * unit[i + 1, 1] - unit[i, 1] * unit[i + 1, 0], float(np.dot(unit[i], unit[i + 1]))
        )
        for i in range(len(unit) - 1)
    ]
    need = [radius * math.tan(abs(t) / 2) for t in turn]
    before = [0.0, *need]
    after = [*need, 0.0]
    room = [(need[i], min(length[i] - before[i], length[i + 1] - after[i + 1])) for i in range(len(turn))]
    if any(before[i] + after[i] > length[i] + 1e-9 for i in range(len(length))):
        return None, None, room
    xy, yaw, s, arcs = [], [], [], []
    done = 0.0

    def line(a, b, h):
        nonlocal done
        n = max(1, math.ceil(np.linalg.norm(b - a) / step))
        for k in range(1, n + 1):
            xy.append(a + (b - a) * k / n)
            yaw.append(h)
            s.append(done + np.linalg.norm(b - a) * k / n)
        done += float(np.linalg.norm(b - a))

    xy.append(p[0].copy())
    yaw.append(math.atan2(unit[0, 1], unit[0, 0]))
    s.append(0.0)
    cur = p[0]
    for i in range(len(unit)):
        h = math.atan2(unit[i, 1], unit[i, 0])
        end = p[i + 1] - unit[i] * after[i]
        line(cur, end, h)
        cur = end
        if i == len(turn):
            break
        t = turn[i]
        if abs(t) < 1e-12:
            arcs.append((done, done))
            continue
        side = math.copysign(1.0, t)
        normal = np.array([-unit[i, 1], unit[i, 0]]) * side
        centre = end + normal * radius
        start_angle = math.atan2(end[1] - centre[1], end[0] - centre[0])
        arc_len = radius * abs(t)
        n = max(1, math.ceil(arc_len / step))
        s0 = done
        for k in range(1, n + 1):
            a = start_angle + t * k / n
            xy.append(centre + radius * np.array([math.cos(a), math.sin(a)]))
            yaw.append(h + t * k / n)
            s.append(s0 + arc_len * k / n)
        done += arc_len
        arcs.append((s0, done))
        cur = p[i + 1] + unit[i + 1] * need[i]
    poses = np.column_stack([np.array(xy), wrap_angle(np.array(yaw))])
    return poses, np.array(s), arcs


def corridor_reference(poses, s, train) -> tuple[np.ndarray, np.ndarray]:
    """A plan's corridor profile by brute force: shapely's nearest point on the tractor path of every
    body corner and edge midpoint, each point's offset kept at the first sample at or past its station.

    The path runs on straight back from the start by the train's length plus a metre (where the
    trailers lie) and ahead of the end by the tractor's front plus a metre. A point nearest a
    path vertex counts at that vertex's sample, whose station it is.
    """
    tractor = poses[:, 0]
    back, ahead = train.length + 1.0, train.tractor.body.front + 1.0
    (x0, y0, h0), (x1, y1, h1) = tractor[0], tractor[-1]
    path = np.vstack(
        [
            [x0 - back * math.cos(h0), y0 - back * math.sin(h0)],
            tractor[:, :2],
            [x1 + ahead * math.cos(h1), y1 + ahead * math.sin(h1)],
        ]
    )
    sample = np.arange(-1, len(tractor) + 1)  # the sample of each vertex (-1, K: the extensions' ends)
    keep = np.concatenate([[True], np.hypot(*np.diff(path, axis=0).T) > 1e-12])
    path, sample = path[keep], sample[keep]
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    corners = body_corners(poses, train)
    pts = np.concatenate([corners, 0.5 * (corners + np.roll(corners, -1, axis=-2))], axis=-2).reshape(-1, 2)
    line, points = shapely.LineString(path), shapely.points(pts)
    dist = shapely.distance(line, points)
    at = shapely.line_locate_point(line, points)
    near = shapely.get_coordinates(shapely.line_interpolate_point(line, at))
    j = np.clip(np.searchsorted(cum, at, side="right") - 1, 0, len(path) - 2)
    tangent = path[j + 1] - path[j]
    rel = pts - near
    offset = np.sign(tangent[:, 0] * rel[:, 1] - tangent[:, 1] * rel[:, 0]) * dist
    station = np.clip(at - back, 0.0, None)
    for v in (j, j + 1):
        on = (np.abs(cum[v] - at) < 1e-12) & (sample[v] >= 0) & (sample[v] < len(s))
        station[on] = s[sample[v][on]]
    k = np.clip(np.searchsorted(s, station), 0, len(s) - 1)
    left, right = np.zeros(len(s)), np.zeros(len(s))
    np.maximum.at(left, k, np.maximum(offset, 0.0))
    np.maximum.at(right, k, np.maximum(-offset, 0.0))
    return left, right
