"""Planning inputs: start, goal and options as small frozen values with named defaults."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from trailerplan.errors import InvalidRequestError, suggest

__all__ = [
    "DEFAULT_GOAL_TOLERANCE_XY",
    "DEFAULT_GOAL_TOLERANCE_YAW",
    "PLANNERS",
    "Goal",
    "PlanOptions",
    "Start",
]

DEFAULT_GOAL_TOLERANCE_XY = 0.3
DEFAULT_GOAL_TOLERANCE_YAW = 0.2
DEFAULT_STRAIGHT_TOLERANCE = 0.1
# Upper ends of the ranges (the HTTP edge's schema reads these too: one source of truth).
MAX_TOLERANCE_XY = 10.0
MAX_TOLERANCE_YAW = math.pi
MAX_CLEARANCE = 2.0
MAX_TIME_LIMIT = 3600.0
# Geometric planners search Dubins x SO2^N with trailer-writing motions; the
# control planners propagate random controls (the baseline).
PLANNERS = ("rrt", "kpiece", "control-rrt", "control-kpiece")


def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InvalidRequestError(f"must be a finite number, got {value!r}", field=name)
    return float(value)


def _yaw(name: str, value: Any) -> float:
    v = _finite(name, value)
    if abs(v) > 2 * math.pi:
        raise InvalidRequestError(
            f"yaw is in radians and must lie within [-2π, 2π], got {v:g}"
            f" (if that was degrees: {math.radians(v):.4f} rad)",
            field=name,
        )
    return v


@dataclass(frozen=True, slots=True)
class Start:
    """Tractor pose (m, m, rad) and optional trailer headings (rad; default straight behind)."""

    x: float
    y: float
    yaw: float
    trailer_yaws: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        for f in ("x", "y"):
            _finite(f"start.{f}", getattr(self, f))
        _yaw("start.yaw", self.yaw)
        if self.trailer_yaws is not None:
            for i, v in enumerate(self.trailer_yaws):
                _yaw(f"start.trailer_yaws[{i}]", v)


@dataclass(frozen=True, slots=True)
class Goal:
    """Tractor goal pose and tolerances.

    Attributes:
        tolerance_xy: Largest distance of the tractor's axle centre from the goal (m).
        tolerance_yaw: Largest heading error (rad).
        straight_train: Every hitch angle within ``straight_tolerance`` at the goal.
    """

    x: float
    y: float
    yaw: float
    tolerance_xy: float = DEFAULT_GOAL_TOLERANCE_XY
    tolerance_yaw: float = DEFAULT_GOAL_TOLERANCE_YAW
    straight_train: bool = False
    straight_tolerance: float = DEFAULT_STRAIGHT_TOLERANCE

    def __post_init__(self) -> None:
        for f in ("x", "y"):
            _finite(f"goal.{f}", getattr(self, f))
        _yaw("goal.yaw", self.yaw)
        caps = {
            "tolerance_xy": MAX_TOLERANCE_XY,
            "tolerance_yaw": MAX_TOLERANCE_YAW,
            "straight_tolerance": math.pi,
        }
        for f, cap in caps.items():
            v = _finite(f"goal.{f}", getattr(self, f))
            if v <= 0:
                raise InvalidRequestError("must be positive", field=f"goal.{f}")
            if v > cap:
                raise InvalidRequestError(f"must be at most {cap:g}, got {v:g}", field=f"goal.{f}")
        if not isinstance(self.straight_train, bool):
            raise InvalidRequestError("must be true or false", field="goal.straight_train")


@dataclass(frozen=True, slots=True)
class PlanOptions:
    """How to plan.

    Attributes:
        time_limit: Seconds the search may take to a first solution.
        seed: Seeds OMPL's and our random numbers: the same seed, the same plan.
        clearance_m: Safety margin around every body (m).
        planner: One of :data:`PLANNERS`.
        optimize_iterations: Shortcut attempts after the first solution.
        optimize_time: Cap (s) on that optimisation.
        collision_resolution: Largest move of any body point between checks (m).
        motion_range: Longest single tree extension (m of Dubins path).
        goal_bias: Probability of extending towards the goal.
        goal_shot_range: From new tree states within this Dubins distance (m) of the
            goal, try one direct curve to it (0 turns it off).
    """

    time_limit: float = 5.0
    seed: int = 1
    clearance_m: float = 0.0
    planner: str = "rrt"
    optimize_iterations: int = 150
    optimize_time: float = 1.0
    collision_resolution: float = 0.05
    motion_range: float = 4.0
    goal_bias: float = 0.15
    goal_shot_range: float = 25.0

    def __post_init__(self) -> None:
        positive = ("time_limit", "collision_resolution", "motion_range")
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "planner":
                if v not in PLANNERS:
                    raise InvalidRequestError(
                        f"unknown planner {v!r}{suggest(v, PLANNERS)}", field="options.planner"
                    )
            elif f.name in ("seed", "optimize_iterations"):
                if isinstance(v, bool) or not isinstance(v, int) or v < (1 if f.name == "seed" else 0):
                    low = "a positive" if f.name == "seed" else "a non-negative"
                    raise InvalidRequestError(f"must be {low} integer, got {v!r}", field=f"options.{f.name}")
            else:
                x = _finite(f"options.{f.name}", v)
                if x < 0 or (f.name in positive and x == 0):
                    raise InvalidRequestError(
                        "must be positive" if f.name in positive else "must not be negative",
                        field=f"options.{f.name}",
                    )
        if not 0 <= self.goal_bias <= 1:
            raise InvalidRequestError("must lie in [0, 1]", field="options.goal_bias")
        if self.clearance_m > MAX_CLEARANCE:
            raise InvalidRequestError(f"must be at most {MAX_CLEARANCE:g} m", field="options.clearance_m")
        if self.time_limit > MAX_TIME_LIMIT:
            raise InvalidRequestError(f"must be at most {MAX_TIME_LIMIT:g} s", field="options.time_limit")
        for name in ("optimize_time", "motion_range", "goal_shot_range"):
            if getattr(self, name) > 1000:
                raise InvalidRequestError("must be at most 1000", field=f"options.{name}")
        if self.seed > 2**31 - 1 or self.optimize_iterations > 100_000:
            raise InvalidRequestError(
                "is too large",
                field="options.seed" if self.seed > 2**31 - 1 else "options.optimize_iterations",
            )
        if self.collision_resolution > 0.2:
            raise InvalidRequestError("must be at most 0.2 m", field="options.collision_resolution")
