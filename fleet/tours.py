"""Milk runs: a tour of stops, each with one vehicle of the train aligned at its station, as one drive.

A :class:`Stop` is a station, the vehicle that must stand at it (``align``: 0 the
tractor, ``k`` the k-th trailer) and how long the train stays (``dwell_s``). At a
stop the train is straight and the aligned vehicle's body centre lies within
``align_tolerance`` of the station, heading along its ``yaw``.

With every hitch straight, each vehicle's centre lies on the line through the
tractor's axle along its heading, a fixed distance behind it
(:func:`vehicle_offsets`). So "trailer k at S" is a tractor goal: S moved
forward along the station's yaw by that distance, with a straight train. Its
tolerances are split from the alignment budget so the aligned vehicle's error
is provably within it (:func:`stop_tolerances`); the real position is checked
again after planning.

A tour is planned leg by leg, each leg starting in exactly the state the last
one ended in (every trailer heading included), and assembled into one plan
document with ``tour.legs`` (index ranges into ``poses`` and ``t``) and
``tour.stops`` (arrival and departure times; the train stands still through a
dwell, shown by the same pose twice, at arrival and at departure).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Literal

import numpy as np
import shapely

from trailerplan.errors import (
    GoalInCollision,
    InvalidInputError,
    InvalidRequestError,
    StartInCollision,
    shown,
)
from trailerplan.kinematics.rollout import chain_positions, wrap_angle
from trailerplan.kinematics.train import Train, train_to_mapping
from trailerplan.maps.model import GridMap
from trailerplan.maps.stations import Station, find_station
from trailerplan.planner.document import plan_to_dict
from trailerplan.planner.plan import Plan, PlanCaches, plan
from trailerplan.planner.problem import Goal, PlanOptions, Start, split_settings

__all__ = [
    "DEFAULT_ALIGN_TOLERANCE",
    "MAX_STOPS",
    "ORDERS",
    "Stop",
    "Tour",
    "TourResult",
    "aligned_error",
    "plan_tour",
    "stop_goal",
    "stop_tolerances",
    "tour_from_doc",
    "vehicle_offsets",
]

DEFAULT_ALIGN_TOLERANCE = 0.1
DEFAULT_STOP_STRAIGHT = 0.1
# A milk run has a handful to a few tens of stops; every stop is a plan of seconds.
MAX_STOPS = 100
MAX_DWELL_S = 24 * 3600.0
MAX_ACTIONS = 20
MAX_ACTION_NAME = 60
ORDERS = ("given", "optimise")
# The share of the alignment budget given to the tractor's position; the rest covers the
# heading and hitch errors, which grow with the aligned vehicle's distance behind the tractor.
_XY_SHARE = 0.4
# Below this (rad) a heading tolerance is more than the planner can be asked to meet.
_MIN_ANGLE_TOLERANCE = 0.002


@dataclass(frozen=True, slots=True)
class Stop:
    """A station, the vehicle aligned at it (0 the tractor, k the k-th trailer), the dwell (s), actions."""

    station: Station
    align: int = 0
    dwell_s: float = 0.0
    actions: tuple[str, ...] = ()

    @property
    def vehicle_name(self) -> str:
        """``tractor`` or ``trailer k``."""
        return "tractor" if self.align == 0 else f"trailer {self.align}"


@dataclass(frozen=True, slots=True)
class Tour:
    """A start pose, stops in order, and whether the train comes back to the start.

    Attributes:
        start: The tractor's pose and the trailers' headings at departure.
        stops: In the order to drive them (``order="optimise"`` lets the optimiser reorder them).
        return_to_start: A last leg back to the start's pose, the tractor aligned, the train straight.
        order: ``given`` or ``optimise``.
        align_tolerance: Largest distance of the aligned vehicle's centre from its station (m).
        straight_tolerance: Largest hitch angle at a stop (rad).
        start_station: The station the tour starts at, if it was given by name.
    """

    start: Start
    stops: tuple[Stop, ...]
    return_to_start: bool = True
    order: Literal["given", "optimise"] = "given"
    align_tolerance: float = DEFAULT_ALIGN_TOLERANCE
    straight_tolerance: float = DEFAULT_STOP_STRAIGHT
    start_station: Station | None = None

    def __post_init__(self) -> None:
        if not self.stops:
            raise InvalidRequestError("a tour needs at least one stop", field="stops")
        if len(self.stops) > MAX_STOPS:
            raise InvalidRequestError(
                f"has {len(self.stops)} stops, over the limit of {MAX_STOPS}", field="stops"
            )
        if self.order not in ORDERS:
            raise InvalidRequestError(f"must be given or optimise, got {shown(self.order)}", field="order")
        for name, cap in (("align_tolerance", 1.0), ("straight_tolerance", 0.5)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not 0 < v <= cap:
                raise InvalidRequestError(f"must be a number in (0, {cap:g}], got {shown(v)}", field=name)

    def targets(self) -> tuple[Stop, ...]:
        """The stops, then the return to the start (a stop of the tractor at the start) if asked."""
        if not self.return_to_start:
            return self.stops
        home = self.start_station or Station("start", self.start.x, self.start.y, self.start.yaw)
        return (*self.stops, Stop(home, 0, 0.0))

    def reordered(self, order: Sequence[int]) -> Tour:
        """The same tour with its stops in ``order`` (indices into ``stops``) and the order fixed."""
        return replace(self, stops=tuple(self.stops[i] for i in order), order="given")


def vehicle_offsets(train: Train) -> np.ndarray:
    """(N+1,) how far each vehicle's body centre lies behind the tractor's axle in a straight train (m).

    >>> from trailerplan.kinematics.train import train_from_mapping
    >>> t = train_from_mapping({"tractor": {"kind": "car", "min_turning_radius": 1, "front": 0.6,
    ...     "rear": 0.2, "width": 0.6}, "trailers": [{"hitch": "off_axle", "hitch_offset": 0.5,
    ...     "link_length": 0.5, "front": 0.3, "rear": 0.35, "width": 0.6}]})
    >>> [round(float(v), 3) for v in vehicle_offsets(t)]
    [-0.2, 1.025]
    """
    n = len(train.trailers)
    poses = chain_positions(np.zeros(3), np.zeros(n), train)
    centres = poses[:, 0] + np.array([b.centre_offset for b in train.bodies])
    return -centres


def stop_tolerances(train: Train, align: int, budget: float, straight: float) -> tuple[float, float, float]:
    """Goal tolerances ``(xy, yaw, straight)`` under which vehicle ``align``'s centre is within ``budget``.

    With the tractor's axle within ``e`` of its goal, its heading within ``a`` of the
    station's and every hitch within ``d``, the i-th vehicle heads within ``a + i d`` of
    the station's yaw, and since a unit vector turned by an angle moves by at most that
    angle, vehicle k's centre is off by at most
    ``e + sum_i (D_i (a + (i-1) d) + L_i (a + i d)) + |c_k| (a + k d)``.
    ``e`` takes :data:`_XY_SHARE` of the budget and ``a = d`` the rest.

    >>> from trailerplan.kinematics.train import train_from_mapping
    >>> t = train_from_mapping({"tractor": {"kind": "car", "min_turning_radius": 1, "front": 0.6,
    ...     "rear": 0.2, "width": 0.6}, "trailers": [{"hitch": "off_axle", "hitch_offset": 0.5,
    ...     "link_length": 0.5, "front": 0.3, "rear": 0.35, "width": 0.6}] * 3})
    >>> [round(v, 4) for v in stop_tolerances(t, 3, 0.1, 0.1)]
    [0.04, 0.0079, 0.0079]

    Raises:
        InvalidRequestError: no such vehicle, or one too far back to align within the budget.
    """
    n = len(train.trailers)
    if not 0 <= align <= n:
        raise InvalidRequestError(f"the train has trailers 1 to {n}, got {align}", field="align")
    D, L = train.hitch_offsets, train.link_lengths
    c = abs(train.bodies[align].centre_offset)
    a_yaw = float(sum(D[:align]) + sum(L[:align])) + c
    a_hitch = float(sum(D[i - 1] * (i - 1) + L[i - 1] * i for i in range(1, align + 1))) + c * align
    xy = _XY_SHARE * budget
    angle = (budget - xy) / (a_yaw + a_hitch) if a_yaw + a_hitch > 0 else straight
    angle = min(angle, straight)
    if angle < _MIN_ANGLE_TOLERANCE:
        raise InvalidRequestError(
            f"vehicle {align} lies {a_yaw:.2f} m behind the tractor: aligning it within {budget:g} m "
            f"needs headings within {angle:.4f} rad; allow a larger align_tolerance",
            field="align",
        )
    return xy, angle, angle


def stop_goal(train: Train, stop: Stop, align_tolerance: float, straight: float) -> Goal:
    """The tractor's goal that stands vehicle ``stop.align`` at the station, the train straight."""
    off = float(vehicle_offsets(train)[stop.align])
    s = stop.station
    xy, yaw_tol, hitch_tol = stop_tolerances(train, stop.align, align_tolerance, straight)
    return Goal(
        s.x + off * math.cos(s.yaw),
        s.y + off * math.sin(s.yaw),
        float(wrap_angle(s.yaw)),
        tolerance_xy=xy,
        tolerance_yaw=yaw_tol,
        straight_train=True,
        straight_tolerance=hitch_tol,
    )


def aligned_error(train: Train, pose: np.ndarray, stop: Stop) -> tuple[float, float]:
    """``(distance m, heading error rad)`` of the aligned vehicle's centre from its station, pose (N+1, 3)."""
    k = stop.align
    body = train.bodies[k]
    x, y, yaw = pose[k]
    cx, cy = x + body.centre_offset * math.cos(yaw), y + body.centre_offset * math.sin(yaw)
    s = stop.station
    return math.hypot(cx - s.x, cy - s.y), abs(float(wrap_angle(yaw - s.yaw)))


@dataclass(frozen=True, slots=True, eq=False)
class TourResult:
    """A planned tour: ``solved`` with its document, or ``no_path`` naming the stop that failed."""

    status: Literal["solved", "no_path"]
    document: dict[str, Any] = field(default_factory=dict)
    failed_stop: int | None = None
    reason: str = ""


def _where(i: int, stop: Stop, n_stops: int) -> str:
    what = "the return to the start" if i >= n_stops else f"stop {i} ({stop.station.name!r})"
    return f"{what}, {stop.vehicle_name} aligned"


def plan_tour(
    grid_map: GridMap,
    train: Train,
    tour: Tour,
    options: PlanOptions = PlanOptions(),  # noqa: B008 - frozen value
    *,
    caches: PlanCaches | None = None,
    should_stop: Callable[[], bool] = lambda: False,
) -> TourResult:
    """Plan a tour as one forward drive: each leg starts in the state the last one ended in.

    Raises:
        InvalidInputError: the start does not fit, or a stop cannot be stood at (the
            message and ``field`` name the stop).
    """
    t0 = time.perf_counter()
    caches = caches or PlanCaches()
    targets = tour.targets()
    n_stops = len(tour.stops)
    start = tour.start
    legs: list[Plan] = []
    goals: list[Goal] = []
    # Every stop's goal first: a stop that cannot be stood at is named before any leg is planned.
    for i, stop in enumerate(targets):
        try:
            goals.append(stop_goal(train, stop, tour.align_tolerance, tour.straight_tolerance))
        except InvalidInputError as exc:
            where = f"stops[{i}]" if i < n_stops else "return_to_start"
            raise InvalidRequestError(f"{_where(i, stop, n_stops)}: {exc.problem}", field=where) from None
    for i, (stop, goal) in enumerate(zip(targets, goals, strict=True)):
        where = f"stops[{i}]" if i < n_stops else "return_to_start"
        try:
            leg = plan(grid_map, train, start, goal, options, caches=caches, should_stop=should_stop)
        except GoalInCollision as exc:
            raise GoalInCollision(
                f"{_where(i, stop, n_stops)}: {exc.problem}", vehicle=exc.vehicle, field=where
            ) from None
        except StartInCollision as exc:
            if i == 0:
                raise
            raise StartInCollision(f"{_where(i, stop, n_stops)}: {exc.problem}", field=where) from None
        except InvalidInputError as exc:
            raise InvalidRequestError(f"{_where(i, stop, n_stops)}: {exc.problem}", field=where) from None
        if not leg.solved:
            return TourResult(
                "no_path",
                failed_stop=i,
                reason=f"no path to {_where(i, stop, n_stops)}: {leg.reason}",
            )
        err, _ = aligned_error(train, leg.poses[-1], stop)
        if err > tour.align_tolerance + 1e-9:  # the bound of stop_tolerances makes this unreachable
            return TourResult(
                "no_path",
                failed_stop=i,
                reason=f"{_where(i, stop, n_stops)}: the vehicle ends {err:.3f} m from the station",
            )
        legs.append(leg)
        end = leg.poses[-1]
        # The next leg starts exactly where this one ended: the tractor's pose and every
        # trailer's heading, so nothing is reset between legs.
        start = Start(
            float(end[0, 0]),
            float(end[0, 1]),
            float(end[0, 2]),
            tuple(float(v) for v in end[1:, 2]),
        )
    doc = _tour_document(grid_map, train, tour, options, legs, targets, goals, time.perf_counter() - t0)
    return TourResult("solved", doc)


def _tour_document(
    grid_map: GridMap,
    train: Train,
    tour: Tour,
    options: PlanOptions,
    legs: list[Plan],
    targets: tuple[Stop, ...],
    goals: list[Goal],
    elapsed: float,
) -> dict[str, Any]:
    """One plan document for the whole tour, its legs and stops under ``tour``."""
    poses, s, t, v, kappa, left, right = [], [], [], [], [], [], []
    leg_rows: list[dict[str, Any]] = []
    stop_rows: list[dict[str, Any]] = []
    s_off = 0.0
    clock = 0.0
    first = 0
    for i, (leg, stop) in enumerate(zip(legs, targets, strict=True)):
        k = len(leg.s)
        poses.append(leg.poses)
        s.append(leg.s + s_off)
        t.append(leg.t + clock)
        v.append(leg.v)
        kappa.append(leg.kappa)
        left.append(leg.corridor_left)
        right.append(leg.corridor_right)
        drive = float(leg.t[-1])
        arrive = clock + drive
        depart = arrive + stop.dwell_s
        err, yaw_err = aligned_error(train, leg.poses[-1], stop)
        hitch = np.abs(wrap_angle(np.diff(leg.poses[-1][:, 2])))
        leg_rows.append(
            {
                "index": i,
                "first": first,
                "last": first + k - 1,
                "to_stop": i,
                "length_m": leg.metrics["length_m"],
                "drive_s": round(drive, 4),
                "lower_bound_m": leg.metrics.get("lower_bound_m"),
                "min_clearance_m": leg.metrics.get("min_clearance_m"),
                "planning_time_s": leg.metrics.get("total_time_s"),
            }
        )
        stop_rows.append(
            {
                "index": i,
                "station": stop.station.name,
                "x": stop.station.x,
                "y": stop.station.y,
                "yaw": stop.station.yaw,
                "side": stop.station.side,
                "align": stop.align,
                "vehicle": stop.vehicle_name,
                "dwell_s": stop.dwell_s,
                "actions": list(stop.actions),
                "return": i >= len(tour.stops),
                "arrive_s": round(arrive, 4),
                "depart_s": round(depart, 4),
                "align_error_m": round(err, 4),
                "heading_error_rad": round(yaw_err, 5),
                "max_hitch_rad": round(float(hitch.max(initial=0.0)), 5),
                "tractor_goal": [round(goals[i].x, 5), round(goals[i].y, 5), round(goals[i].yaw, 5)],
                "tolerances": {
                    "xy_m": round(goals[i].tolerance_xy, 5),
                    "yaw_rad": round(goals[i].tolerance_yaw, 5),
                    "straight_rad": round(goals[i].straight_tolerance, 5),
                },
            }
        )
        s_off = float(s[-1][-1])
        clock = depart
        first += k
    all_poses = np.concatenate(poses)
    footprints = tuple(
        shapely.union_all([leg.footprints[j] for leg in legs]) for j in range(train.n_vehicles)
    )
    hitch_all = np.abs(wrap_angle(all_poses[:, :-1, 2] - all_poses[:, 1:, 2]))
    left_all, right_all = np.concatenate(left), np.concatenate(right)
    metrics = {
        "length_m": round(s_off, 4),
        "duration_s": round(clock, 3),
        "drive_s": round(sum(float(leg.t[-1]) for leg in legs), 3),
        "dwell_s": round(sum(st.dwell_s for st in targets), 3),
        "lower_bound_m": round(sum(float(leg.metrics.get("lower_bound_m") or 0.0) for leg in legs), 4),
        "min_clearance_m": min(leg.metrics["min_clearance_m"] for leg in legs),
        "max_hitch_angle_rad": round(float(hitch_all.max(initial=0.0)), 4),
        "corridor_width_m": round(float(left_all.max() + right_all.max()), 4),
        "samples": len(all_poses),
        "legs": len(legs),
        "total_time_s": round(elapsed, 4),
        "max_align_error_m": max(float(r["align_error_m"]) for r in stop_rows),
    }
    whole = Plan(
        "solved",
        all_poses,
        np.concatenate(s),
        train,
        footprints,
        shapely.union_all(footprints),
        left_all,
        right_all,
        metrics,
        {
            "map": {"name": grid_map.name, "source": grid_map.source, "content_hash": grid_map.content_hash},
            "train": train_to_mapping(train),
            "start": asdict(tour.start),
            "tour": tour_to_dict(tour),
            "options": asdict(options),
        },
        t=np.concatenate(t),
        v=np.concatenate(v),
        kappa=np.concatenate(kappa),
    )
    doc = plan_to_dict(whole)
    doc["tour"] = {"legs": leg_rows, "stops": stop_rows}
    return doc


def tour_to_dict(tour: Tour) -> dict[str, Any]:
    """The tour as it was asked (the document's ``inputs.tour``)."""
    return {
        "start_station": tour.start_station.name if tour.start_station else None,
        "stops": [
            {"station": s.station.name, "align": s.align, "dwell_s": s.dwell_s, "actions": list(s.actions)}
            for s in tour.stops
        ],
        "return_to_start": tour.return_to_start,
        "order": tour.order,
        "align_tolerance": tour.align_tolerance,
        "straight_tolerance": tour.straight_tolerance,
    }


# A tour file's own keys (a fleet file's tour entries take these and a mission's own).
TOUR_KEYS = {
    "start",
    "stops",
    "return_to_start",
    "order",
    "align_tolerance",
    "straight_tolerance",
    "options",
}
_STOP_KEYS = {"station", "align", "dwell_s", "actions"}


def _align(value: Any, n_trailers: int, where: str) -> int:
    if value is None or value == "tractor":
        return 0
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= n_trailers:
        raise InvalidRequestError(
            f"must be 'tractor' or a trailer's number 1 to {n_trailers}, got {shown(value)}", field=where
        )
    return value


def _stop(item: Any, stations: Sequence[Station], n_trailers: int, where: str) -> Stop:
    if isinstance(item, str):
        item = {"station": item}
    if not isinstance(item, dict):
        raise InvalidRequestError("must be a station name or a mapping", field=where)
    unknown = sorted(map(str, set(item) - _STOP_KEYS))
    if unknown:
        from trailerplan.errors import suggest

        raise InvalidRequestError(f"unknown key {unknown[0]!r}{suggest(unknown[0], _STOP_KEYS)}", field=where)
    if "station" not in item:
        raise InvalidRequestError("is required", field=f"{where}.station")
    station = find_station(stations, item["station"], f"{where}.station")
    dwell = item.get("dwell_s", 0.0)
    if isinstance(dwell, bool) or not isinstance(dwell, int | float) or not 0 <= dwell <= MAX_DWELL_S:
        raise InvalidRequestError(
            f"must be a number of seconds in [0, {MAX_DWELL_S:g}], got {shown(dwell)}",
            field=f"{where}.dwell_s",
        )
    actions = item.get("actions", [])
    if (
        not isinstance(actions, list)
        or len(actions) > MAX_ACTIONS
        or not all(isinstance(a, str) and 0 < len(a) <= MAX_ACTION_NAME and a.isprintable() for a in actions)
    ):
        raise InvalidRequestError(
            f"must be a list of at most {MAX_ACTIONS} action names of 1 to {MAX_ACTION_NAME} characters",
            field=f"{where}.actions",
        )
    return Stop(
        station, _align(item.get("align"), n_trailers, f"{where}.align"), float(dwell), tuple(actions)
    )


def tour_from_doc(
    doc: Mapping[str, Any], stations: Sequence[Station], train: Train
) -> tuple[Tour, dict[str, Any]]:
    """A :class:`Tour` and its plan settings from a tour document (a tour file's or a request's).

    ``start`` is a station's name (the tractor aligned there, the train straight),
    ``[x, y, yaw]``, or ``{x, y, yaw, trailer_yaws}``; ``stops`` a list of station names
    or ``{station, align, dwell_s, actions}``.

    >>> from trailerplan.kinematics.train import train_from_mapping
    >>> t = train_from_mapping({"tractor": {"kind": "differential", "front": 0.5, "rear": 0.5, "width": 0.6}})
    >>> here = [Station("a", 1, 1, 0), Station("b", 5, 1, 0)]
    >>> tour, _ = tour_from_doc({"start": "a", "stops": ["b"]}, here, t)
    >>> tour.targets()[-1].station.name
    'a'
    >>> tour_from_doc({"start": "a", "stops": ["c"]}, here, t)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
      ...
    trailerplan.errors.InvalidRequestError: stops[0].station: no station 'c' ...

    Raises:
        InvalidRequestError: naming the field (unknown station names list the closest).
    """
    if not isinstance(doc, Mapping):
        raise InvalidRequestError("must be a mapping", field="tour")
    unknown = sorted(map(str, set(doc) - TOUR_KEYS - {"map", "train", "id"}))
    if unknown:
        from trailerplan.errors import suggest

        raise InvalidRequestError(
            f"unknown key {unknown[0]!r}{suggest(unknown[0], TOUR_KEYS)}", field="tour"
        )
    if "start" not in doc:
        raise InvalidRequestError("is required: a station's name or [x, y, yaw]", field="start")
    raw_start = doc["start"]
    start_station = None
    if isinstance(raw_start, str):
        start_station = find_station(stations, raw_start, "start")
        # The tractor's body centre stands at the start station, the train straight behind it.
        off = float(vehicle_offsets(train)[0])
        start = Start(
            start_station.x + off * math.cos(start_station.yaw),
            start_station.y + off * math.sin(start_station.yaw),
            start_station.yaw,
        )
    elif isinstance(raw_start, list) and len(raw_start) == 3:
        start = Start(*raw_start)
    elif isinstance(raw_start, dict):
        extra = set(raw_start) - {"x", "y", "yaw", "trailer_yaws"}
        if extra or not {"x", "y", "yaw"} <= set(raw_start):
            raise InvalidRequestError("must have x, y, yaw and optional trailer_yaws", field="start")
        yaws = raw_start.get("trailer_yaws")
        if yaws is not None and (not isinstance(yaws, list) or len(yaws) != len(train.trailers)):
            raise InvalidRequestError(
                f"must list {len(train.trailers)} headings, one per trailer", field="start.trailer_yaws"
            )
        start = Start(raw_start["x"], raw_start["y"], raw_start["yaw"], tuple(yaws) if yaws else None)
    else:
        raise InvalidRequestError(
            f"must be a station's name or [x, y, yaw], got {shown(raw_start)}", field="start"
        )
    raw_stops = doc.get("stops")
    if not isinstance(raw_stops, list):
        raise InvalidRequestError("must be a list of stops", field="stops")
    if len(raw_stops) > MAX_STOPS:
        # Checked before any stop is read: the count bounds the work that follows.
        raise InvalidRequestError(f"has {len(raw_stops)} stops, over the limit of {MAX_STOPS}", field="stops")
    stops = tuple(
        _stop(item, stations, len(train.trailers), f"stops[{i}]") for i, item in enumerate(raw_stops)
    )
    ret = doc.get("return_to_start", True)
    if not isinstance(ret, bool):
        raise InvalidRequestError(f"must be true or false, got {shown(ret)}", field="return_to_start")
    settings = doc.get("options") or {}
    if not isinstance(settings, dict):
        raise InvalidRequestError("must be a mapping of plan options", field="options")
    goal_kw, _ = split_settings(settings, field="options")
    if goal_kw:
        raise InvalidRequestError(
            f"{', '.join(sorted(goal_kw))}: a stop's tolerances come from align_tolerance and "
            "straight_tolerance",
            field="options",
        )
    tour = Tour(
        start,
        stops,
        ret,
        doc.get("order", "given"),
        doc.get("align_tolerance", DEFAULT_ALIGN_TOLERANCE),
        doc.get("straight_tolerance", DEFAULT_STOP_STRAIGHT),
        start_station,
    )
    return tour, dict(settings)
