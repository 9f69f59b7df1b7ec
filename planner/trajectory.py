"""From a checked path to a drivable trajectory: continuous curvature, speeds and times.

The planner's path is Dubins pieces, whose curvature jumps at every joint.
:func:`drive` smooths the tractor's curvature to the train's steering-rate
limit (:func:`trailerplan.kinematics.profile.rate_limited_curvature`), rolls
the trailers out again behind the new path and re-checks the whole train
against the map and the goal, exactly as the planner's own final check does.
Then it fits the speed profile and the arrival times.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from trailerplan.kinematics.geometry import body_corners
from trailerplan.kinematics.profile import (
    arrival_times,
    lateral_demand,
    rate_limited_curvature,
    speed_limits,
    speed_profile,
    track_path,
    vertex_curvature,
)
from trailerplan.kinematics.rollout import wrap_angle
from trailerplan.kinematics.train import Train
from trailerplan.maps.model import Zone
from trailerplan.planner.motion import MotionModel
from trailerplan.planner.problem import Goal

__all__ = ["Smoothed", "Trajectory", "drive", "goal_reached", "smoothed", "timed", "zone_speed_caps"]


@dataclass(frozen=True, slots=True, eq=False)
class Trajectory:
    """A path with its timing.

    Attributes:
        poses: (K, N+1, 3) train poses.
        s: (K,) tractor arc length (m).
        t: (K,) time from departure (s).
        v: (K,) tractor speed (m/s).
        kappa: (K,) tractor curvature (1/m).
        continuous: Whether the curvature was smoothed to the rate limit
            (``False``: no limit is set, or the smoothed path failed its check
            and the Dubins path stands).
        lateral_accel: (K,) largest lateral acceleration of any vehicle (m/s²).
        zone_limit: (K,) the lowest limit of any speed zone a body overlaps (m/s; ``inf``
            where none), or ``None`` on a map without speed zones.
    """

    poses: np.ndarray
    s: np.ndarray
    t: np.ndarray
    v: np.ndarray
    kappa: np.ndarray
    continuous: bool
    lateral_accel: np.ndarray
    zone_limit: np.ndarray | None = None  # (K,) speed zones' limit (m/s), inf where none


def goal_reached(goal: Goal, final: np.ndarray) -> bool:
    """Whether a final state ``[x, y, yaw, trailer yaws...]`` meets the goal and its tolerances."""
    ok = math.hypot(final[0] - goal.x, final[1] - goal.y) <= goal.tolerance_xy + 1e-9
    ok &= abs(float(wrap_angle(final[2] - goal.yaw))) <= goal.tolerance_yaw + 1e-9
    if goal.straight_train and len(final) > 3:
        ok &= float(np.abs(wrap_angle(np.diff(final[2:]))).max()) <= goal.straight_tolerance + 1e-9
    return bool(ok)


# Integration step of the steering controller, as a share of the path's sample spacing.
_SUBSTEPS = 4
# Shares of the rate limit given to the feed-forward, tried in turn until the drive passes its check.
_FEEDFORWARD_SHARES = (0.85, 0.6, 0.95)
# How far past its end the controller may drive the path's final line to meet the goal (m).
_RUN_ON_M = 1.5


def _smooth(
    model: MotionModel, goal: Goal, poses: np.ndarray, rate: float, share: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The train behind a continuous-curvature drive of the tractor's path: ``(poses, s, kappa)``.

    The reference runs on past its end along the final heading, and the drive
    stops where it best meets the goal: a turn just before the end may take
    the controller a little longer to finish than the Dubins path took.
    ``share`` of the rate limit goes to the feed-forward ramps; the rest is the
    controller's to correct with.
    """
    xy = poses[:, 0, :2]
    s, kappa = vertex_curvature(xy)
    feedforward = rate_limited_curvature(s, kappa, share * rate)
    # Samples as dense as the planner's on its tightest arcs: every stretch of the drive may curve.
    spacing = model.spacing
    end = poses[-1, 0]
    run_on = np.arange(1, int(_RUN_ON_M / spacing) + 1) * spacing
    extension = np.stack(
        [
            end[0] + run_on * math.cos(end[2]),
            end[1] + run_on * math.sin(end[2]),
            np.full(len(run_on), end[2]),
        ],
        axis=1,
    )
    ref = np.concatenate([poses[:, 0], extension])
    ff = np.concatenate([feedforward, np.zeros(len(run_on))])
    driven, driven_kappa = track_path(ref, ff, rate, 1.0 / model.radius, spacing / _SUBSTEPS)
    # Stop at the sample that best meets the goal: distance over its tolerance, heading over its.
    err = np.maximum(
        np.hypot(driven[:, 0] - goal.x, driven[:, 1] - goal.y) / goal.tolerance_xy,
        np.abs(wrap_angle(driven[:, 2] - goal.yaw)) / goal.tolerance_yaw,
    )
    travelled = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(driven[:, :2], axis=0).T))])
    late = travelled >= 0.5 * s[-1]  # never stop on an early pass near the goal
    stop = int(np.flatnonzero(late)[np.argmin(err[late])]) if late.any() else len(driven) - 1
    keep = np.unique(np.concatenate([np.arange(0, stop + 1, _SUBSTEPS), [stop]]))
    tractor, tractor_kappa = driven[keep], driven_kappa[keep]
    rolled = model.roll(tractor, poses[0, 1:, 2])
    s_new, _ = vertex_curvature(rolled[:, 0, :2])
    # roll() may have subdivided the samples: the curvature goes with them.
    s_kept = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(tractor[:, :2], axis=0).T))])
    return rolled, s_new, np.interp(s_new, s_kept * (s_new[-1] / max(s_kept[-1], 1e-12)), tractor_kappa)


def zone_speed_caps(poses: np.ndarray, train: Train, zones: Sequence[Zone]) -> np.ndarray:
    """(K,) the lowest speed limit (m/s) of any speed zone any body overlaps at each sample (``inf``: none).

    Bodies are grown by the farthest any corner moves between two samples, so a body
    that enters a zone between samples is held to its limit at the sample before: the
    forward-backward speed pass then slows the train before its tractor enters, and
    lets it speed up only once its last trailer has left.
    """
    caps = np.full(len(poses), np.inf)
    rules = [z for z in zones if z.kind == "speed_limit"]
    if not rules or len(poses) == 0:
        return caps
    corners = body_corners(poses, train)  # (K, V, 4, 2)
    moved = float(np.hypot(*np.diff(corners, axis=0).reshape(-1, 2).T).max(initial=0.0))
    bodies = shapely.polygons(corners.reshape(-1, 4, 2))
    for zone in rules:
        hit = shapely.dwithin(bodies, zone.area, moved).reshape(corners.shape[:2]).any(axis=1)
        caps[hit] = np.minimum(caps[hit], zone.speed_limit(train.tractor.drive.max_speed))
    return caps


def drive(
    model: MotionModel, goal: Goal, poses: np.ndarray, s: np.ndarray, smooth: bool = True
) -> Trajectory:
    """The trajectory of a checked path: smoothed (where the train has a rate limit), with speeds.

    Args:
        model: The planner's motion model (its world holds the train and the map).
        goal: The goal the smoothed path must still meet.
        poses: (K, N+1, 3) the checked path's train poses.
        s: (K,) its tractor arc length (m).
        smooth: Smooth the curvature (``False``: keep the Dubins path, only time it).
    """
    return timed(model, smoothed(model, goal, poses, s, smooth))


@dataclass(frozen=True, slots=True, eq=False)
class Smoothed:
    """A checked path after :func:`smoothed`, not yet timed: poses, arc length, curvature.

    ``continuous`` is whether the curvature was smoothed (see :class:`Trajectory`).
    """

    poses: np.ndarray
    s: np.ndarray
    kappa: np.ndarray
    continuous: bool


def smoothed(
    model: MotionModel, goal: Goal, poses: np.ndarray, s: np.ndarray, smooth: bool = True
) -> Smoothed:
    """:func:`drive`'s first half: the path smoothed to the steering-rate limit where a share passes.

    Each share of the rate limit in turn gives the feed-forward (:func:`_smooth`); the
    first smoothed path that meets the goal and passes the planner's own final check
    (:meth:`~trailerplan.planner.motion.MotionModel.verify`) stands. If none does, or
    the train has no rate limit, the path is kept as it is.
    """
    limits = model.train.tractor.drive
    _, kappa = vertex_curvature(poses[:, 0, :2])
    if smooth and limits.max_curvature_rate is not None and len(s) > 2:
        for share in _FEEDFORWARD_SHARES:
            smooth_poses, smooth_s, smooth_kappa = _smooth(
                model, goal, poses, limits.max_curvature_rate, share
            )
            # Checked as the planner's own final check: the goal, and the whole motion.
            if goal_reached(goal, model.state_of(smooth_poses[-1])) and model.verify(smooth_poses):
                return Smoothed(smooth_poses, smooth_s, smooth_kappa, True)
    return Smoothed(poses, s, kappa, False)


def timed(model: MotionModel, path: Smoothed) -> Trajectory:
    """:func:`drive`'s second half: the speed profile and arrival times of a :func:`smoothed` path.

    A plan times only the path it answers with: another candidate's, smoothed or
    not, may still be preferred (:meth:`~trailerplan.planner.plan._Anytime.chosen`).
    """
    train = model.train
    limits = train.tractor.drive
    poses, s = path.poses, path.s
    demand, ratio = lateral_demand(poses, s)
    own = np.array([np.inf] + [t.max_speed if t.max_speed is not None else np.inf for t in train.trailers])
    limit = speed_limits(demand, ratio, limits.max_speed, limits.max_lateral_accel, own)
    zones = zone_speed_caps(poses, train, model.world.map.zones)
    limit = np.minimum(limit, zones)
    v = speed_profile(s, limit, limits.max_accel, limits.max_decel)
    t = arrival_times(s, v)
    slowed = zones if np.isfinite(zones).any() else None
    return Trajectory(poses, s, t, v, path.kappa, path.continuous, v**2 * demand.max(axis=1), slowed)
