"""trailerplan: path planning for tugger trains.

A tractor towing passive off-axle, on-axle and three-point trailers, planned
with OMPL and checked with FCL for full-train clearance. This module is the
Python API; the CLI (``trailerplan plan``) and the REST service
(``POST /plan``) call the same planning function.

>>> import trailerplan
>>> warehouse = trailerplan.load_map("demo-warehouse")
>>> train = trailerplan.load_train("examples/tugger3.yaml")  # doctest: +SKIP
>>> train = trailerplan.load_train({
...     "tractor": {"kind": "car", "min_turning_radius": 1.2, "front": 0.6, "rear": 0.2, "width": 0.6},
...     "trailers": [{"hitch": "off_axle", "hitch_offset": 0.5, "link_length": 0.5,
...                   "front": 0.3, "rear": 0.35, "width": 0.6}] * 2})
>>> result = trailerplan.plan(warehouse, train, start=(6, 4, 0), goal=(19.75, 19.5, 1.5708),
...                           straight_train=True, seed=3)
>>> result.status
'solved'
>>> result.poses.shape[1:]          # samples x (tractor + 2 trailers) x [x, y, yaw]
(3, 3)
>>> 20 < result.metrics["length_m"] < 40
True
>>> sorted(result.to_dict())[:5]    # the same JSON as `trailerplan plan --out`
['corridor', 'footprints', 'inputs', 'kappa', 'metrics']

Bad input raises from the error tree, naming the field:

>>> trailerplan.plan(warehouse, train, start=(6, 4, 0), goal=(19.75, 19.5, 90))  # doctest: +ELLIPSIS
Traceback (most recent call last):
  ...
trailerplan.errors.InvalidRequestError: goal.yaw: yaw is in radians ... (if that was degrees: 1.5708 rad)
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trailerplan.errors import (
    GoalInCollision,
    InvalidInputError,
    InvalidMapError,
    InvalidRequestError,
    InvalidTrainError,
    NoPathFound,
    PlanningError,
    PlanningTimeout,
    StartInCollision,
)

if TYPE_CHECKING:
    from trailerplan.kinematics.train import Train
    from trailerplan.maps.model import GridMap, MapLimits
    from trailerplan.planner.plan import Plan
    from trailerplan.planner.planner import Planner
    from trailerplan.planner.problem import Goal, PlanOptions, Start

__version__ = "0.2.0"

__all__ = [
    "Goal",
    "GoalInCollision",
    "GridMap",
    "InvalidInputError",
    "InvalidMapError",
    "InvalidRequestError",
    "InvalidTrainError",
    "MapLimits",
    "NoPathFound",
    "Plan",
    "PlanOptions",
    "Planner",
    "PlanningError",
    "PlanningTimeout",
    "Start",
    "StartInCollision",
    "Train",
    "__version__",
    "load_map",
    "load_train",
    "plan",
]

# The domain types, loaded on first use: `import trailerplan.kinematics` must not pay for
# OMPL, FCL, numba and shapely, and the CLI's light commands start faster without them.
_LAZY = {
    "Goal": "trailerplan.planner.problem",
    "GridMap": "trailerplan.maps.model",
    "MapLimits": "trailerplan.maps.model",
    "Plan": "trailerplan.planner.plan",
    "PlanOptions": "trailerplan.planner.problem",
    "Planner": "trailerplan.planner.planner",
    "Start": "trailerplan.planner.problem",
    "Train": "trailerplan.kinematics.train",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value  # once loaded, an ordinary attribute
        return value
    raise AttributeError(f"module 'trailerplan' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


def load_map(source: str | Path | Mapping[str, Any] | GridMap, limits: MapLimits | None = None) -> GridMap:
    """A map from a bundled name, a map_server ``.yaml``, a ``.geojson`` layout, or a GeoJSON mapping.

    >>> load_map("nav2-depot").kind
    'ros'
    >>> load_map({"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {},
    ...     "geometry": {"type": "Polygon",
    ...                  "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]]]}}]}).kind
    'geojson'
    >>> load_map("nav2-warehous")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
      ...
    trailerplan.errors.InvalidMapError: nav2-warehous: ... did you mean 'nav2-warehouse'? valid: ...

    Raises:
        InvalidMapError: an unknown name, an unreadable or invalid file, or a map over ``limits``.
    """
    from trailerplan.maps.bundled import as_map
    from trailerplan.maps.model import DEFAULT_LIMITS

    return as_map(source, DEFAULT_LIMITS if limits is None else limits)


def load_train(source: str | Path | Mapping[str, Any] | Train) -> Train:
    """A train from a YAML/JSON spec file or a spec mapping (every key: ``docs/trains.md``).

    >>> load_train({"tractor": {"kind": "differential", "front": 0.5, "rear": 0.5, "width": 0.6}}).n_vehicles
    1

    Raises:
        InvalidTrainError: naming the field and the problem.
    """
    from trailerplan.kinematics.train import as_train

    return as_train(source)


def plan(
    map: str | Path | Mapping[str, Any] | GridMap,
    train: str | Path | Mapping[str, Any] | Train,
    *,
    start: Start | Sequence[float] | Mapping[str, Any],
    goal: Goal | Sequence[float] | Mapping[str, Any],
    **options: Any,
) -> Plan:
    """Plan a path the whole train can drive; the function the CLI and the service call.

    The one-shot form: every call loads the map and train and rebuilds the map's
    geometry (its distance transform), the obstacle heuristic's graph and field and
    the collision world. For repeated plans on one map, a :class:`Planner` keeps all
    of them (a warm plan skips a few tenths of a second).

    Args:
        map: A :class:`GridMap` or anything :func:`load_map` takes.
        train: A :class:`Train` or anything :func:`load_train` takes.
        start: The tractor's start ``(x, y, yaw)`` (m, m, rad), or a :class:`Start`
            (which can also set the trailers' headings).
        goal: The tractor's goal ``(x, y, yaw)``, or a :class:`Goal`.
        **options: Goal tolerances (``tolerance_xy``, ``tolerance_yaw``,
            ``straight_train``, ``straight_tolerance``) when ``goal`` is a tuple,
            and any :class:`PlanOptions` field (``time_limit``, ``seed``,
            ``clearance_m``, ``planner``, ...).

    Returns:
        A :class:`Plan`: ``status`` is ``solved`` or ``no_path`` (with a ``reason``).

    >>> plan("demo-warehouse", {"tractor": {"kind": "car", "min_turning_radius": 1.2,
    ...      "front": 0.6, "rear": 0.2, "width": 0.6}}, start=(6, 4, 0), goal=(12, 4, 0), sed=3)
    ... # doctest: +ELLIPSIS
    Traceback (most recent call last):
      ...
    trailerplan.errors.InvalidRequestError: options: unknown option 'sed'; did you mean 'seed'? valid: ...

    Raises:
        InvalidInputError: an invalid map, train, pose or option (the message names it).
        StartInCollision, GoalInCollision: the pose is blocked (the message names what blocks it).
    """
    from trailerplan.planner.plan import plan as run
    from trailerplan.planner.problem import as_goal, as_start, split_settings

    goal_kw, opts = split_settings(options, field="options", every_option=True)
    return run(load_map(map), load_train(train), as_start(start), as_goal(goal, goal_kw), opts)
