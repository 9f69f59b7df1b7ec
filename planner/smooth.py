"""Shortcutting a first solution; every change is re-rolled and re-checked."""

from __future__ import annotations

import itertools
import time

import numpy as np

from trailerplan.kinematics.rollout import wrap_angle
from trailerplan.planner.motion import MotionModel
from trailerplan.planner.search import GoalLane

__all__ = ["shortcut"]

# Below this heading difference a re-rolled chain has rejoined the old one;
# the final whole-path check in planner.plan is what makes the result exact.
_REJOINED = 1e-6


def shortcut(
    model: MotionModel,
    lane: GoalLane,
    waypoints: list[np.ndarray],
    end: np.ndarray | None,
    rng: np.random.Generator,
    iterations: int,
    time_cap: float,
    repose: bool = True,
) -> tuple[list[np.ndarray], np.ndarray | None]:
    """Replace runs of waypoints by single Dubins curves where the whole train stays clear.

    Args:
        model: Motions for this train and map.
        lane: The goal test (the last waypoint must still arrive).
        waypoints: (3+N,) states from the start to the lane state, joined by Dubins curves.
        end: The straight leg's end state, or ``None`` if the last waypoint is the goal.
        rng: Chooses the pairs to try (seeded: the same plan every time).
        iterations: Attempts, at most: they stop after :data:`_PATIENCE` in a row find nothing.
        time_cap: Seconds at most.
        repose: Then re-pose each waypoint along its neighbours' chord.

    Returns:
        The new waypoints and straight-leg end.
    """
    w = list(waypoints)
    lengths = [model.length(a, b) for a, b in itertools.pairwise(w)]
    deadline = time.perf_counter() + time_cap
    last_gain = 0
    for attempt in range(iterations):
        if len(w) < 3 or time.perf_counter() > deadline or attempt - last_gain > _PATIENCE:
            break
        if attempt == 0:
            i, j = 0, len(w) - 1
        else:
            i = int(rng.integers(0, len(w) - 2))
            j = int(rng.integers(i + 2, len(w)))
        direct = model.length(w[i], w[j])
        if direct >= sum(lengths[i:j]) - 1e-3:
            continue
        result = _try(model, lane, w, i, j)
        if result is None:
            continue
        w, end = _spliced(w, end, i + 1, result)
        lengths = [model.length(a, b) for a, b in itertools.pairwise(w)]
        last_gain = attempt
    # Then each waypoint's own pose: an RRT waypoint keeps the random heading it was sampled
    # with, which bends the curves on both sides of it. Try it along its neighbours' chord.
    for _ in range(_HEADING_PASSES if repose else 0):
        changed = False
        for k in range(1, len(w) - 1):
            if time.perf_counter() > deadline:
                break
            a, b = w[k - 1], w[k + 1]
            for pose in _heading_choices(a, w[k], b):
                if model.length(a, pose) + model.length(pose, b) >= lengths[k - 1] + lengths[k] - 1e-3:
                    continue
                result = _try_pose(model, lane, w, k, pose)
                if result is None:
                    continue
                w, end = _spliced(w, end, k, result)
                lengths = [model.length(p, q) for p, q in itertools.pairwise(w)]
                changed = True
                break
        if not changed:
            break
    return w, end


def _spliced(
    w: list[np.ndarray],
    end: np.ndarray | None,
    keep: int,
    result: tuple[list[np.ndarray], bool, np.ndarray | None],
) -> tuple[list[np.ndarray], np.ndarray | None]:
    """The path with its waypoints from ``keep`` on replaced by a re-rolled tail, and its straight leg."""
    tail, rejoined, new_end = result
    return w[:keep] + tail, (end if rejoined else new_end)


# Shortcut attempts in a row that may find nothing before the rest are given up. On 18 bench
# missions (10 warehouse, 8 depot), stopping after 30 in a row left every length as it was
# and saved a fifth of the shortcut time; after 15, one came out 0.6 m longer. 40 keeps a margin.
_PATIENCE = 40

# Passes of the waypoint-heading improvement over the whole path.
_HEADING_PASSES = 2


def _heading_choices(a: np.ndarray, p: np.ndarray, b: np.ndarray) -> list[np.ndarray]:
    """Poses for waypoint ``p`` between ``a`` and ``b``, best first.

    On its spot along their chord, or half way to it; then a third of the way
    towards the chord's midpoint, along the chord.
    """
    chord = float(np.arctan2(b[1] - a[1], b[0] - a[0]))
    half = float(p[2] + 0.5 * wrap_angle(chord - p[2]))
    mid = p[:2] + (0.5 * (a[:2] + b[:2]) - p[:2]) / 3
    return [np.array([p[0], p[1], chord]), np.array([p[0], p[1], half]), np.array([mid[0], mid[1], chord])]


def _try_pose(
    model: MotionModel, lane: GoalLane, w: list[np.ndarray], k: int, pose: np.ndarray
) -> tuple[list[np.ndarray], bool, np.ndarray | None] | None:
    """Move waypoint ``w[k]`` to ``pose`` and re-roll from ``w[k - 1]`` until the chain rejoins."""
    ok, poses = model.motion(w[k - 1], pose)
    if not ok:
        return None
    return _reroll(model, lane, w, k, model.state_of(poses[-1]))


def _try(
    model: MotionModel, lane: GoalLane, w: list[np.ndarray], i: int, j: int
) -> tuple[list[np.ndarray], bool, np.ndarray | None] | None:
    """Connect ``w[i]`` to ``w[j]`` directly and re-roll until the chain rejoins the old one.

    Returns:
        ``None`` if the shortcut fails, else ``(tail, rejoined, end)``: the
        waypoints after ``w[i]``, whether the chain rejoined the old path (the
        old straight leg stands), and otherwise the new straight leg's end.
    """
    ok, poses = model.motion(w[i], w[j])
    if not ok:
        return None
    return _reroll(model, lane, w, j, model.state_of(poses[-1]))


def _reroll(
    model: MotionModel, lane: GoalLane, w: list[np.ndarray], j: int, cur: np.ndarray
) -> tuple[list[np.ndarray], bool, np.ndarray | None] | None:
    """The path's tail after a new state ``cur`` in place of ``w[j]``: re-rolled until it rejoins."""
    tail = [cur]
    for k in range(j, len(w) - 1):
        if np.abs(wrap_angle(cur[3:] - w[k][3:])).max(initial=0.0) < _REJOINED:
            return tail + w[k + 1 :], True, None
        ok, poses = model.motion(cur, w[k + 1])
        if not ok:
            return None
        cur = model.state_of(poses[-1])
        tail.append(cur)
    arrives, ahead, end = lane.remainder(cur)
    if not arrives:
        return None
    return tail, False, (end if ahead > 1e-6 else None)
