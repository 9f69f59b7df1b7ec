"""Why a plan is long, or why there is none: a sentence and a place.

A straight train at the goal has driven in along a straight *lane*: its last
trailer's axle stands the train's axle-to-axle length behind the tractor's,
on the goal heading, and the trailers only come straight behind a tractor
that drove straight that far. So the tractor passes the lane's *entry*
(:func:`lane_entry`) heading along the goal, and the geodesic bound to the
goal, which may arrive from any side, undercuts such a plan: the lane-aware
bound is the bound to the entry plus the lane (:func:`lane_bound`).

When a plan is over :data:`DETOUR_RATIO` times its bound, or there is no plan,
the plan carries an :class:`Explanation`: its ``kind``, a ``message`` and the
place ``(x, y)`` it speaks of, which the viewer marks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from trailerplan.kinematics.train import Train
from trailerplan.maps.model import GridMap
from trailerplan.planner.heuristic import Field

__all__ = [
    "DETOUR_RATIO",
    "KINDS",
    "Explanation",
    "compass",
    "lane_bound",
    "lane_entry",
    "lane_length",
    "nearest_obstacle",
]

# A plan longer than this many times its lower bound is explained.
DETOUR_RATIO = 1.5
# What an explanation can be about: a straight train's goal lane, a detour a long train takes
# round a turn, a goal cut off, a goal no approach can reach, the time limit, the margin, a
# cancelled plan, a path that failed the final check.
KINDS = (
    "goal_lane",
    "detour",
    "unreachable",
    "kinematic",
    "time_limit",
    "clearance",
    "cancelled",
    "final_check",
)


@dataclass(frozen=True, slots=True)
class Explanation:
    """Why a plan is long or missing, and where (map frame, m).

    >>> Explanation("goal_lane", "the goal needs 4.0 m of straight lane", 18.0, 10.0).kind
    'goal_lane'
    """

    kind: str
    message: str
    x: float
    y: float

    def to_dict(self) -> dict[str, str | float]:
        """The plan document's ``explanation`` member."""
        return {"kind": self.kind, "message": self.message, "x": round(self.x, 3), "y": round(self.y, 3)}


def lane_length(train: Train) -> float:
    """How far behind the tractor's axle the last trailer's axle stands in a straight train (m).

    >>> from trailerplan.kinematics.train import train_from_mapping
    >>> car = {"kind": "car", "min_turning_radius": 1.2, "front": 0.6, "rear": 0.2, "width": 0.6}
    >>> cart = {"hitch": "off_axle", "hitch_offset": 0.5, "link_length": 0.5, "front": 0.3, "rear": 0.35}
    >>> cart["width"] = 0.6
    >>> lane_length(train_from_mapping({"tractor": car, "trailers": [cart] * 4}))
    4.0
    """
    return float(sum(t.hitch_offset + t.link_length for t in train.trailers))


def lane_entry(goal_x: float, goal_y: float, goal_yaw: float, length: float) -> tuple[float, float]:
    """Where the tractor enters a goal lane of ``length`` (m) behind the goal.

    >>> lane_entry(22.0, 10.0, 0.0, 4.0)
    (18.0, 10.0)
    """
    return (goal_x - length * math.cos(goal_yaw), goal_y - length * math.sin(goal_yaw))


def lane_free(field: Field, goal_xy: tuple[float, float], entry: tuple[float, float]) -> bool:
    """Whether the axle may stand all along the lane (every point on an open cell of the goal's field)."""
    n = max(2, math.ceil(math.hypot(goal_xy[0] - entry[0], goal_xy[1] - entry[1]) / (field.cell / 2)) + 1)
    pts = np.linspace(entry, goal_xy, n)
    return field.all_open(pts)


def lane_bound(
    entry_field: Field,
    start_xy: tuple[float, float],
    entry: tuple[float, float],
    length: float,
    tolerance: float,
) -> float:
    """No tractor path that enters the lane and drives it to the goal is shorter (m).

    The path passes within ``tolerance`` of the entry, and ends within it of the
    goal: the part to the entry is at least the entry field's bound, the lane at
    least its length less both tolerances.
    """
    return entry_field.lower_bound(start_xy[0], start_xy[1], entry, tolerance) + max(
        0.0, length - 2 * tolerance
    )


_COMPASS = ("east", "north-east", "north", "north-west", "west", "south-west", "south", "south-east")


def compass(heading: float) -> str:
    """The map-frame direction a heading points to (x east, y north).

    >>> compass(0.0), compass(math.pi / 2), compass(-3.1)
    ('east', 'north', 'west')
    """
    return _COMPASS[round((heading % (2 * math.pi)) / (math.pi / 4)) % 8]


def nearest_obstacle(grid_map: GridMap, x: float, y: float) -> str | None:
    """The name of the layout obstacle nearest to ``(x, y)``, if the map names its obstacles."""
    point = shapely.Point(x, y)
    named = [(geom.distance(point), label) for label, role, geom in grid_map.features if role != "boundary"]
    return min(named)[1] if named else None
