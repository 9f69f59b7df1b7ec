"""Conflicts in time between a fleet's missions, and the least delays that remove them.

A mission occupies the floor from its departure to its arrival: every plan is
cut into pieces of about a second of driving, each piece the union of every
vehicle's swept hull over it, with the time window its samples span. Two
missions conflict where a piece of one overlaps a piece of the other in
space *and* their windows, widened by the safety margin, overlap in time.
A tour's dwells are counted: the train stands at its stop, its footprint
held from arrival to departure. Where a train waits before it departs, or
stands after it arrives, is the dispatcher's to reserve; it is not counted here.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from trailerplan.kinematics.geometry import body_corners
from trailerplan.kinematics.train import train_from_mapping

__all__ = ["Occupancy", "TimeConflict", "least_delay", "occupancy", "resolve", "time_conflicts"]

# Longest piece of a plan, in time (s) and in tractor travel (m).
PIECE_S = 1.0
PIECE_M = 1.5


@dataclass(frozen=True, slots=True, eq=False)
class Occupancy:
    """Where a mission's train is when, relative to its departure.

    Attributes:
        mission: The mission's id.
        pieces: (P,) shapely polygons, each the floor swept over one piece.
        start: (P,) time each piece begins (s after departure).
        end: (P,) time each piece ends (s after departure).
    """

    mission: str
    pieces: np.ndarray
    start: np.ndarray
    end: np.ndarray

    @property
    def duration(self) -> float:
        """Departure to arrival (s)."""
        return float(self.end[-1]) if len(self.end) else 0.0


@dataclass(frozen=True, slots=True)
class TimeConflict:
    """Two missions on the same floor at overlapping times.

    Attributes:
        missions: The two ids, in fleet order.
        place: ``(x, y)`` centroid of the contested floor (m).
        overlap_m2: Area of the contested floor (m²).
        window: ``(from, to)``: the times (s from the fleet's clock zero) the
            two trains' contested pieces span.
    """

    missions: tuple[str, str]
    place: tuple[float, float]
    overlap_m2: float
    window: tuple[float, float]


def occupancy(mission: str, plan: dict[str, Any]) -> Occupancy:
    """Cut a solved plan document (with ``t``) into pieces of floor and time."""
    train = train_from_mapping(plan["inputs"]["train"])
    poses = np.asarray(plan["poses"], dtype=float)
    t = np.asarray(plan["t"], dtype=float)
    s = np.asarray(plan["s"], dtype=float)
    corners = body_corners(poses, train)  # (K, V, 4, 2)
    # A standstill (a tour's dwell: the same pose twice, the clock on) is a piece of its own:
    # the train's footprint at the stop, held from its arrival to its departure.
    stand_at = set(np.flatnonzero((np.diff(t) > 0) & (np.abs(np.diff(s)) <= 1e-9)).tolist())
    cuts = [0]
    for k in range(1, len(t)):
        if (
            t[k] - t[cuts[-1]] >= PIECE_S
            or s[k] - s[cuts[-1]] >= PIECE_M
            or k == len(t) - 1
            or k in stand_at
            or k - 1 in stand_at
        ):
            cuts.append(k)
    if len(cuts) == 1:
        cuts.append(0)
    pieces, start, end = [], [], []
    for a, b in itertools.pairwise(cuts):
        # Each piece shares its end sample with the next, so the hulls cover the motion between.
        pts = corners[a : b + 1].transpose(1, 0, 2, 3).reshape(train.n_vehicles, -1, 2)
        hulls = shapely.convex_hull(shapely.multipoints(pts))
        pieces.append(shapely.union_all(hulls))
        start.append(t[a])
        end.append(t[b])
    tour = plan.get("tour") or {}
    for stop, leg in zip(tour.get("stops", []), tour.get("legs", []), strict=False):
        # Each dwell on its own, the last stop's too (the plan's clock ends at its arrival).
        if stop["depart_s"] > stop["arrive_s"]:
            pts = corners[leg["last"]]
            pieces.append(shapely.union_all(shapely.convex_hull(shapely.multipoints(pts))))
            start.append(stop["arrive_s"])
            end.append(stop["depart_s"])
    order = np.argsort(end, kind="stable")  # ``duration`` is the last end: the last departure
    pieces = [pieces[k] for k in order]
    start = [start[k] for k in order]
    end = [end[k] for k in order]
    return Occupancy(mission, np.array(pieces, dtype=object), np.array(start), np.array(end))


def _pairs(a: Occupancy, b: Occupancy) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the pieces of ``a`` and ``b`` that overlap in space (positive area)."""
    tree = shapely.STRtree(b.pieces)
    ia, ib = tree.query(a.pieces, predicate="intersects")
    if len(ia):
        area = shapely.area(shapely.intersection(a.pieces[ia], b.pieces[ib]))
        keep = area > 1e-6
        ia, ib = ia[keep], ib[keep]
    return ia, ib


def time_conflicts(missions: list[tuple[Occupancy, float]], margin: float) -> list[TimeConflict]:
    """Every pair of missions that shares floor at overlapping times.

    Args:
        missions: ``(occupancy, departure)`` per mission, departure in seconds
            on the fleet's clock.
        margin: Safety margin (s): windows closer than this count as overlapping.
    """
    out = []
    for i, (a, da) in enumerate(missions):
        for b, db in missions[i + 1 :]:
            ia, ib = _pairs(a, b)
            if not len(ia):
                continue
            a0, a1 = a.start[ia] + da, a.end[ia] + da
            b0, b1 = b.start[ib] + db, b.end[ib] + db
            hit = (a0 < b1 + margin) & (b0 < a1 + margin)
            if not hit.any():
                continue
            floor = shapely.union_all(shapely.intersection(a.pieces[ia[hit]], b.pieces[ib[hit]]))
            c = floor.centroid
            window = (float(np.minimum(a0, b0)[hit].min()), float(np.maximum(a1, b1)[hit].max()))
            out.append(
                TimeConflict(
                    (a.mission, b.mission),
                    (round(float(c.x), 3), round(float(c.y), 3)),
                    round(float(floor.area), 4),
                    (round(window[0], 2), round(window[1], 2)),
                )
            )
    return out


def least_delay(
    mine: Occupancy, others: list[tuple[Occupancy, float]], margin: float, earliest: float
) -> float:
    """The earliest departure at or after ``earliest`` at which ``mine`` conflicts with none of ``others``.

    Each pair of pieces that share floor forbids the open interval of
    departures ``(b0 - margin - a1, b1 + margin - a0)``; the answer is the
    least departure outside all of them.
    """
    lo, hi = [], []
    for other, d in others:
        ia, ib = _pairs(mine, other)
        if len(ia):
            lo.append(other.start[ib] + d - margin - mine.end[ia])
            hi.append(other.end[ib] + d + margin - mine.start[ia])
    if not lo:
        return earliest
    low, high = np.concatenate(lo), np.concatenate(hi)
    depart = earliest
    while True:
        inside = (low < depart) & (depart < high)
        if not inside.any():
            return float(depart)
        depart = float(high[inside].max())


def resolve(missions: list[tuple[Occupancy, float]], order: list[int], margin: float) -> list[float]:
    """New departures, one per mission: each, in ``order``, delayed the least past the ones before it."""
    placed: list[tuple[Occupancy, float]] = []
    departures = [d for _, d in missions]
    for k in order:
        occ, wanted = missions[k]
        departures[k] = least_delay(occ, placed, margin, wanted)
        placed.append((occ, departures[k]))
    return departures
