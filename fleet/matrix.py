"""A train-aware distance matrix: drivable length, duration and lower bound between stations.

Entry ``(i, j)`` is a plan from a straight train standing at station ``i`` to a
straight train standing at station ``j`` (the vehicle ``align`` at each, default
the tractor), for the train that will drive it: what a road router's table
service gives for a point-sized car. Pairs are planned in parallel by a runner
(:mod:`trailerplan.fleet.batch`'s local pool or Dask, or the server's pool), each
through :func:`trailerplan.fleet.jobs.run_plan_job`. A pair with no path is
``None`` with its reason. Matrices are cached by map content hash, train,
points and options (:class:`MatrixCache`).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from trailerplan.errors import InvalidRequestError
from trailerplan.fleet.batch import MissionRunner, atomic_write
from trailerplan.fleet.jobs import PlanJob
from trailerplan.fleet.order import best_order, route_length
from trailerplan.fleet.tours import Stop, Tour, stop_goal, vehicle_offsets
from trailerplan.kinematics.train import Train, train_to_mapping
from trailerplan.maps.refs import MapRef
from trailerplan.maps.stations import Station
from trailerplan.planner.problem import Goal, PlanOptions, Start

__all__ = [
    "MAX_MATRIX_PAIRS",
    "MAX_MATRIX_POINTS",
    "Matrix",
    "MatrixCache",
    "MatrixPoint",
    "compute_matrix",
    "optimise_tour",
    "station_points",
    "tour_points",
]

# 40 points are 1,560 plans: minutes on a small pool. More belongs in a batch of its own.
MAX_MATRIX_POINTS = 40
MAX_MATRIX_PAIRS = MAX_MATRIX_POINTS * (MAX_MATRIX_POINTS - 1)


@dataclass(frozen=True, slots=True)
class MatrixPoint:
    """Where the train stands at one row and column: the tractor's pose, and the goal that stands it there."""

    name: str
    start: Start
    goal: Goal


def station_points(
    train: Train, stations: Sequence[Station], align: int = 0, tolerance: float = 0.1, straight: float = 0.1
) -> tuple[MatrixPoint, ...]:
    """One point per station, vehicle ``align`` standing at it, the train straight.

    Raises:
        InvalidRequestError: too many stations, or a vehicle that cannot be aligned.
    """
    if len(stations) > MAX_MATRIX_POINTS:
        raise InvalidRequestError(
            f"has {len(stations)} stations, over the limit of {MAX_MATRIX_POINTS} per matrix",
            field="stations",
        )
    if len(stations) < 2:
        raise InvalidRequestError("a matrix needs at least two stations", field="stations")
    off = float(vehicle_offsets(train)[align])
    out = []
    for s in stations:
        goal = stop_goal(train, Stop(s, align), tolerance, straight)
        out.append(
            MatrixPoint(s.name, Start(s.x + off * math.cos(s.yaw), s.y + off * math.sin(s.yaw), s.yaw), goal)
        )
    return tuple(out)


@dataclass(frozen=True, slots=True)
class Matrix:
    """Lengths (m), durations (s) and lower bounds (m) by ``[from][to]``; ``None`` where there is no path.

    ``reasons[i][j]`` says why an entry is ``None`` (empty otherwise; the diagonal is 0).
    """

    names: tuple[str, ...]
    length_m: tuple[tuple[float | None, ...], ...]
    duration_s: tuple[tuple[float | None, ...], ...]
    lower_bound_m: tuple[tuple[float | None, ...], ...]
    reasons: tuple[tuple[str, ...], ...]
    key: str
    elapsed_s: float
    cached: bool = False

    def costs(self) -> list[list[float]]:
        """Lengths with ``inf`` for no path (the optimiser's input)."""
        return [[math.inf if v is None else v for v in row] for row in self.length_m]

    def to_dict(self) -> dict[str, Any]:
        """The matrix's JSON (``POST /matrix``, ``trailerplan matrix --out x.json``)."""
        return {
            "stations": list(self.names),
            "length_m": [list(r) for r in self.length_m],
            "duration_s": [list(r) for r in self.duration_s],
            "lower_bound_m": [list(r) for r in self.lower_bound_m],
            "reasons": [list(r) for r in self.reasons],
            "key": self.key,
            "elapsed_s": self.elapsed_s,
            "cached": self.cached,
        }

    @classmethod
    def from_dict(cls, doc: dict[str, Any], cached: bool = True) -> Matrix:
        """Back from :meth:`to_dict` (a cache file)."""

        def grid(name: str) -> tuple[tuple[Any, ...], ...]:
            return tuple(tuple(r) for r in doc[name])

        return cls(
            tuple(doc["stations"]),
            grid("length_m"),
            grid("duration_s"),
            grid("lower_bound_m"),
            grid("reasons"),
            doc["key"],
            doc["elapsed_s"],
            cached,
        )

    def to_csv(self) -> str:
        """One row per ordered pair: ``from,to,length_m,duration_s,lower_bound_m,reason``."""
        out = io.StringIO()
        w = csv.writer(out, lineterminator="\n")
        w.writerow(["from", "to", "length_m", "duration_s", "lower_bound_m", "reason"])
        for i, a in enumerate(self.names):
            for j, b in enumerate(self.names):
                if i != j:
                    row = (self.length_m[i][j], self.duration_s[i][j], self.lower_bound_m[i][j])
                    w.writerow([a, b, *("" if v is None else v for v in row), self.reasons[i][j]])
        return out.getvalue()


def matrix_key(map_hash: str, train: Train, points: Sequence[MatrixPoint], options: PlanOptions) -> str:
    """SHA-256 of everything an entry depends on: the map's content, the train, the points, the options."""
    canonical = {
        "map": map_hash,
        "train": train_to_mapping(train),
        "points": [{"name": p.name, "start": asdict(p.start), "goal": asdict(p.goal)} for p in points],
        "options": asdict(options),
    }
    return hashlib.sha256(json.dumps(canonical, sort_keys=True).encode()).hexdigest()


class MatrixCache:
    """Matrices by key: the last ``capacity`` in memory and, with ``folder``, every one on disk."""

    def __init__(self, folder: Path | None = None, capacity: int = 16):
        self.folder = folder
        self.capacity = capacity
        self._items: OrderedDict[str, Matrix] = OrderedDict()

    def get(self, key: str) -> Matrix | None:
        """The cached matrix, marked ``cached``, or ``None``."""
        found = self._items.get(key)
        if found is None and self.folder is not None:
            path = self.folder / f"{key}.json"
            if path.exists():
                try:
                    found = Matrix.from_dict(json.loads(path.read_text()))
                except (ValueError, KeyError, TypeError):
                    found = None  # a damaged cache file is recomputed, never trusted
        if found is None:
            return None
        self.put(found)
        return replace(found, cached=True)

    def put(self, matrix: Matrix) -> None:
        """Keep a matrix."""
        self._items[matrix.key] = matrix
        self._items.move_to_end(matrix.key)
        while len(self._items) > self.capacity:
            self._items.popitem(last=False)
        if self.folder is not None:
            self.folder.mkdir(parents=True, exist_ok=True)
            atomic_write(self.folder / f"{matrix.key}.json", json.dumps(matrix.to_dict()))


def compute_matrix(
    map_ref: MapRef,
    map_hash: str,
    train: Train,
    points: Sequence[MatrixPoint],
    options: PlanOptions,
    runner: MissionRunner,
    *,
    cache: MatrixCache | None = None,
    progress: Callable[[int, int], None] = lambda done, total: None,
) -> Matrix:
    """Plan every ordered pair of ``points`` on ``runner`` (or take the matrix from ``cache``).

    ``progress(done, total)`` is called after every pair. A runner stopped before it
    planned every pair (a cancelled job) gives a matrix that is never cached.
    """
    key = matrix_key(map_hash, train, points, options)
    if cache is not None:
        hit = cache.get(key)
        if hit is not None:
            return hit
    t0 = time.perf_counter()
    n = len(points)
    jobs = [
        (f"{i}:{j}", PlanJob(map_ref, train, points[i].start, points[j].goal, options))
        for i in range(n)
        for j in range(n)
        if i != j
    ]
    length: list[list[float | None]] = [[0.0 if i == j else None for j in range(n)] for i in range(n)]
    duration: list[list[float | None]] = [[0.0 if i == j else None for j in range(n)] for i in range(n)]
    bound: list[list[float | None]] = [[0.0 if i == j else None for j in range(n)] for i in range(n)]
    reasons = [["" for _ in range(n)] for _ in range(n)]
    done = 0
    for done, (ident, outcome) in enumerate(runner(jobs), start=1):
        i, j = map(int, ident.split(":"))
        doc = outcome.document
        if doc is not None:
            bound[i][j] = doc["metrics"].get("lower_bound_m")
        if outcome.solved and doc is not None:
            length[i][j] = doc["metrics"]["length_m"]
            duration[i][j] = doc["metrics"]["duration_s"]
        elif doc is not None:
            reasons[i][j] = doc.get("reason") or "no path"
        elif outcome.error is not None:
            reasons[i][j] = outcome.error.message
        else:
            reasons[i][j] = outcome.status
        progress(done, len(jobs))
    matrix = Matrix(
        tuple(p.name for p in points),
        tuple(map(tuple, length)),
        tuple(map(tuple, duration)),
        tuple(map(tuple, bound)),
        tuple(map(tuple, reasons)),
        key,
        round(time.perf_counter() - t0, 3),
    )
    if cache is not None and done == len(jobs):
        cache.put(matrix)
    return matrix


def tour_points(train: Train, tour: Tour) -> tuple[MatrixPoint, ...]:
    """The start, then each stop (its own vehicle aligned): the optimiser's rows and columns."""
    if len(tour.stops) + 1 > MAX_MATRIX_POINTS:
        raise InvalidRequestError(
            f"optimising the order of {len(tour.stops)} stops is over the limit of {MAX_MATRIX_POINTS - 1}",
            field="stops",
        )
    start = MatrixPoint(
        tour.start_station.name if tour.start_station else "start",
        tour.start,
        stop_goal(train, tour.targets()[-1], tour.align_tolerance, tour.straight_tolerance)
        if tour.return_to_start
        else Goal(tour.start.x, tour.start.y, tour.start.yaw),
    )
    out = [start]
    for stop in tour.stops:
        goal = stop_goal(train, stop, tour.align_tolerance, tour.straight_tolerance)
        # A leg leaving a stop starts from a straight train at that stop's tractor goal.
        out.append(MatrixPoint(stop.station.name, Start(goal.x, goal.y, goal.yaw), goal))
    return tuple(out)


def optimise_tour(tour: Tour, matrix: Matrix) -> tuple[Tour, dict[str, Any]]:
    """The tour in the shortest order the matrix (over :func:`tour_points`) allows, and a report.

    The report has the given and chosen orders (station names) and their lengths by the matrix.

    Raises:
        InvalidRequestError: no order has a path between every two stops in turn.
    """
    cost = matrix.costs()
    back = tour.return_to_start
    given = tuple(range(len(tour.stops)))
    order, total = best_order(cost, back)
    given_m = route_length(cost, given, back)
    if given_m <= total:  # never worse than what was asked
        order, total = given, given_m
    report = {
        "mode": "optimise",
        "solver": "exact" if len(tour.stops) <= 10 else "ortools",
        "given": [tour.stops[i].station.name for i in given],
        "chosen": [tour.stops[i].station.name for i in order],
        "chosen_indices": list(order),
        "given_length_m": None if math.isinf(given_m) else round(given_m, 4),
        "optimised_length_m": round(total, 4),
        "matrix_key": matrix.key,
    }
    return tour.reordered(order), report
