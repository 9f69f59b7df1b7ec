"""Planning inputs: start, goal and options as small frozen values with named defaults."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any, Literal

from trailerplan.errors import InvalidRequestError, shown, unknown

__all__ = [
    "DEFAULT_GOAL_TOLERANCE_XY",
    "DEFAULT_GOAL_TOLERANCE_YAW",
    "OPTION_RANGES",
    "PLANNERS",
    "SETTINGS",
    "Goal",
    "PlanOptions",
    "Setting",
    "Start",
    "as_goal",
    "as_start",
    "split_settings",
]

DEFAULT_GOAL_TOLERANCE_XY = 0.3
DEFAULT_GOAL_TOLERANCE_YAW = 0.2
DEFAULT_STRAIGHT_TOLERANCE = 0.1
# Upper ends of the ranges (the HTTP edge's schema reads these too: one source of truth).
MAX_TOLERANCE_XY = 10.0
MAX_TOLERANCE_YAW = math.pi
MAX_CLEARANCE = 2.0
MAX_TIME_LIMIT = 3600.0
# Every numeric option's range: (lowest, highest, whether the lowest itself is allowed).
OPTION_RANGES: dict[str, tuple[float, float, bool]] = {
    "time_limit": (0.0, MAX_TIME_LIMIT, False),
    "seed": (1, 2**31 - 1, True),
    "clearance_m": (0.0, MAX_CLEARANCE, True),
    "optimize_iterations": (0, 100_000, True),
    "optimize_time": (0.0, 1000.0, True),
    "collision_resolution": (0.0, 0.2, False),
    "motion_range": (0.0, 1000.0, False),
    "goal_bias": (0.0, 1.0, True),
    "corridor_bias": (0.0, 1.0, True),
    "restarts": (0, 100, True),
    "goal_shot_range": (0.0, 1000.0, True),
}
_INTEGER_OPTIONS = ("seed", "optimize_iterations", "restarts")
# Geometric planners search Dubins x SO2^N with trailer-writing motions; the
# control planners propagate random controls (the baseline).
PLANNERS = ("rrt", "kpiece", "control-rrt", "control-kpiece")


def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InvalidRequestError(f"must be a finite number, got {shown(value)}", field=name)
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
        clearance_m: Safety margin around every body (m); 0.10 unless chosen, so that a
            train does not pass a rack by a centimetre (why that much: docs/clearance.md).
        planner: One of :data:`PLANNERS`.
        optimize_iterations: Shortcut attempts after the first solution.
        optimize_time: Cap (s) on that optimisation.
        collision_resolution: Largest move of any body point between checks (m).
        motion_range: Longest single tree extension (m of Dubins path).
        goal_bias: Probability of extending towards the goal.
        restarts: New searches after the first solution (new seeds, new trees,
            following the obstacle heuristic's corridor; on a short mission
            KPIECE exploring freely by turns, and up to eight more while the
            candidates' lengths differ by over 15 %), whose shortcut routes may
            be shorter. The shortest that passes every check wins (0: the first
            solution only). A count, not a time budget, so that one seed gives
            one plan.
        corridor_bias: Probability of extending towards a point of the obstacle
            heuristic's corridor (the guide field's geodesic from the start to
            the goal, with its heading, a little scattered) instead of a uniform
            sample, in the restarts; the first search takes half of it.
        goal_shot_range: From new tree states within this Dubins distance (m) of the
            goal, try one direct curve to it (0 turns it off).
        smooth_curvature: Drive the path with continuous curvature within the
            tractor's ``max_curvature_rate`` (``False`` keeps the Dubins path,
            whose curvature jumps at every joint; the bench's baseline).
    """

    time_limit: float = 5.0
    seed: int = 1
    clearance_m: float = 0.10
    planner: str = "rrt"
    optimize_iterations: int = 150
    optimize_time: float = 1.0
    collision_resolution: float = 0.05
    motion_range: float = 4.0
    goal_bias: float = 0.15
    corridor_bias: float = 0.6
    restarts: int = 3
    goal_shot_range: float = 25.0
    smooth_curvature: bool = True

    @property
    def geometric(self) -> bool:
        """Whether the planner searches Dubins curves (``rrt``, ``kpiece``), not random controls."""
        return not self.planner.startswith("control-")

    def __post_init__(self) -> None:
        if not isinstance(self.smooth_curvature, bool):
            raise InvalidRequestError(
                f"must be true or false, got {shown(self.smooth_curvature)}", field="options.smooth_curvature"
            )
        if self.planner not in PLANNERS:
            raise InvalidRequestError(unknown("planner", self.planner, PLANNERS), field="options.planner")
        for name, (low, high, low_allowed) in OPTION_RANGES.items():
            where = f"options.{name}"
            v = getattr(self, name)
            if name in _INTEGER_OPTIONS:
                if isinstance(v, bool) or not isinstance(v, int) or v < low:
                    kind = "a positive" if low == 1 else "a non-negative"
                    raise InvalidRequestError(f"must be {kind} integer, got {shown(v)}", field=where)
            else:
                v = _finite(where, v)
                if v < low or (v == low and not low_allowed):
                    raise InvalidRequestError(
                        "must not be negative" if low_allowed else "must be positive", field=where
                    )
            if v > high:
                raise InvalidRequestError(f"must be at most {high:g}", field=where)


@dataclass(frozen=True, slots=True)
class Setting:
    """One option a user can set: the same name in the Python API, fleet files and HTTP.

    Attributes:
        name: The key (a :class:`PlanOptions` or :class:`Goal` field of that name).
        owner: ``options`` (a :class:`PlanOptions` field) or ``goal`` (a :class:`Goal` field).
        help: One line for ``--help`` and the schema.
        flag: The CLI's flag, or ``None`` where another flag carries it
            (``--goal-tolerance XY,YAW`` sets both tolerances).
        inverted: The flag is a switch that sets the option to ``False`` (``--dubins``).
    """

    name: str
    owner: Literal["options", "goal"]
    help: str
    flag: str | None
    inverted: bool = False

    @property
    def default(self) -> Any:
        """The option's default: the owning value's field default."""
        owner = PlanOptions if self.owner == "options" else Goal
        return next(f.default for f in fields(owner) if f.name == self.name)


# The one table of settable options, read by the CLI's flags, fleet files (``defaults``
# and each mission's ``options``), the HTTP models (tests check them against it) and
# the Python API. Ranges live in the domain values' checks, never here.
SETTINGS: tuple[Setting, ...] = (
    Setting("time_limit", "options", "search time limit (s)", "--time-limit"),
    Setting("seed", "options", "the same seed gives the same plan", "--seed"),
    Setting("clearance_m", "options", "safety margin around every body (m)", "--clearance"),
    Setting("planner", "options", "search algorithm", "--planner"),
    Setting(
        "smooth_curvature",
        "options",
        "keep the planner's Dubins path (curvature jumps at joints), not a continuous-curvature drive",
        "--dubins",
        inverted=True,
    ),
    Setting(
        "restarts", "options", "new searches after the first solution, for a shorter route", "--restarts"
    ),
    Setting("straight_train", "goal", "every hitch straight at the goal", "--straight-train"),
    Setting("tolerance_xy", "goal", "goal position tolerance (m)", None),
    Setting("tolerance_yaw", "goal", "goal heading tolerance (rad)", None),
    Setting(
        "straight_tolerance",
        "goal",
        "largest hitch angle that counts as straight at the goal (rad)",
        "--straight-tolerance",
    ),
)
_SETTING_NAMES = tuple(s.name for s in SETTINGS)
_GOAL_SETTINGS = frozenset(s.name for s in SETTINGS if s.owner == "goal")


def split_settings(
    values: Mapping[str, Any], *, field: str = "options", every_option: bool = False
) -> tuple[dict[str, Any], PlanOptions]:
    """Settings by name into the goal's keywords and the :class:`PlanOptions` they make.

    Args:
        values: Settings by name (any of :data:`SETTINGS`).
        field: Named in the error for an unknown key.
        every_option: Also take every other :class:`PlanOptions` field (the Python API's
            tuning knobs), not only the table's.

    >>> goal_kw, opts = split_settings({"seed": 3, "straight_train": True})
    >>> goal_kw, opts.seed
    ({'straight_train': True}, 3)
    >>> split_settings({"sed": 3})  # doctest: +ELLIPSIS
    Traceback (most recent call last):
      ...
    trailerplan.errors.InvalidRequestError: options: unknown option 'sed'; did you mean 'seed'? ...

    Raises:
        InvalidRequestError: an unknown key (with the closest), or a value out of range.
    """
    known = _SETTING_NAMES + (tuple(f.name for f in fields(PlanOptions)) if every_option else ())
    for key in values:
        if key not in known:
            raise InvalidRequestError(unknown("option", key, sorted(set(known))), field=field)
    goal_kw = {k: v for k, v in values.items() if k in _GOAL_SETTINGS}
    return goal_kw, PlanOptions(**{k: v for k, v in values.items() if k not in _GOAL_SETTINGS})


def as_start(value: Start | Sequence[float] | Mapping[str, Any]) -> Start:
    """A :class:`Start` from itself, ``(x, y, yaw)`` or a mapping of its fields.

    >>> as_start((1, 2, 0.5))
    Start(x=1, y=2, yaw=0.5, trailer_yaws=None)
    """
    if isinstance(value, Start):
        return value
    if isinstance(value, Mapping):
        return Start(**value)
    if isinstance(value, Sequence) and len(value) == 3:
        x, y, yaw = value
        return Start(x, y, yaw)
    raise InvalidRequestError("must be a Start, (x, y, yaw) or a mapping", field="start")


def as_goal(
    value: Goal | Sequence[float] | Mapping[str, Any], extra: Mapping[str, Any] | None = None
) -> Goal:
    """A :class:`Goal` from itself, ``(x, y, yaw)`` or a mapping, with ``extra`` tolerances for those two.

    >>> as_goal((1, 2, 0.5), {"straight_train": True}).straight_train
    True
    """
    extra = dict(extra or {})
    if isinstance(value, Goal):
        if extra:
            raise InvalidRequestError(
                f"{', '.join(extra)} belong in the Goal when a Goal is given", field="goal"
            )
        return value
    if isinstance(value, Mapping):
        return Goal(**{**value, **extra})
    if isinstance(value, Sequence) and len(value) == 3:
        x, y, yaw = value
        return Goal(x, y, yaw, **extra)
    raise InvalidRequestError("must be a Goal, (x, y, yaw) or a mapping", field="goal")
