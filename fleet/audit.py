"""``trailerplan audit``: whether a train can drive every lane and every turn of a route network.

Two kinds of move are checked on a Nav2 route graph (:mod:`trailerplan.maps.routegraph`):

- every **edge**, driven as the graph draws it: the tractor follows the edge's
  line, corners rounded by arcs of the train's tightest radius
  (:attr:`~trailerplan.kinematics.train.Train.planning_radius`), the trailers
  rolled out behind it. The train enters in the state its gentlest in-edge
  leaves it in (the in-edge that turns least into it, none that doubles
  back), or straight behind where it has none;
- every **turn** at every node, from an in-edge into an out-edge, driven the
  same way through the node. Doubling back at a node (half a turn, back along
  the lane one came: an edge into its own reverse) is no turn a route takes
  with a forward-only train; those pairs are counted, and audited only with
  ``reversals``.

The trailers' state at a move's start comes from a *lead-in*: the way back
along the gentlest in-edges, at least twice the train's length, driven but not
checked (the trailers forget where they started within a few link lengths).
A move is checked from where it begins, the middle of its entry arc for an
edge and the start of the turn's arc for a turn, to its last node. Each gets a
verdict: ``drivable``; ``blocked`` (a body meets the map); or ``limit``, beyond
the hitch limits (a hitch angle over its limit, or two bodies folding onto
each other) or the steering limit (a corner whose arc has no room at the
train's radius between the corners beside it). A failing move names its
first contact, and the planner (the same worker function as ``trailerplan
plan``) says whether it can still drive from the move's start to its end and
how much longer that is. Drivable moves report their clearance, the swept
corridor's width, and the trailers' largest off-tracking.

Moves are checked in parallel by a top-level worker function
(:func:`check_move`) over frozen values, on a local pool, a Dask cluster or
the server's pool, as batches are.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from trailerplan.errors import InvalidRequestError
from trailerplan.fleet.batch import atomic_write
from trailerplan.fleet.jobs import PlanJob, dask_map, local_map, run_plan_job, worker_state
from trailerplan.kinematics.analysis import corridor, extended_path, tracking_errors
from trailerplan.kinematics.path import DEFAULT_SAMPLE_SPACING, FilletedPath, fillet_polyline
from trailerplan.kinematics.rollout import rollout, wrap_angle
from trailerplan.kinematics.train import Train, train_to_mapping
from trailerplan.maps.model import GridMap, MapLimits
from trailerplan.maps.refs import MapRef, load_map_ref, ref_to_dict
from trailerplan.maps.routegraph import RouteEdge, RouteGraph
from trailerplan.planner.collision import CollisionWorld
from trailerplan.planner.diagnose import describe_map_hit, vehicle_names
from trailerplan.planner.document import COORDINATE_SYSTEM
from trailerplan.planner.problem import MAX_CLEARANCE, Goal, PlanOptions, Start

__all__ = [
    "MAX_AUDIT_MOVES",
    "MAX_FALLBACK_TIME_S",
    "Audit",
    "AuditOptions",
    "Contact",
    "Fallback",
    "Move",
    "MoveResult",
    "MoveRunner",
    "MoveTask",
    "build_moves",
    "check_move",
    "count_moves",
    "dask_runner",
    "local_runner",
    "run_audit",
    "serial_runner",
    "write_audit",
]

# Moves one audit may check (edges plus turns), counted before any is built: at about
# 10 ms of a worker each, the cap bounds an audit to minutes on a few cores.
MAX_AUDIT_MOVES = 60_000
MAX_FALLBACK_TIME_S = 60.0
MAX_SEED = 2**31 - 1
# The lead-in is at least this many train lengths (plus a metre) of the way back.
_LEAD_TRAINS = 2.0
# How much a body is grown (m) to name what it touches.
_NAMING_MARGIN_M = 1e-4
# Tractor samples kept per move for pictures and GeoJSON (the checks use every 2 cm).
_SHOWN_SAMPLES = 80
Verdict = Literal["drivable", "blocked", "limit"]
MoveKind = Literal["edge", "turn"]


@dataclass(frozen=True, slots=True)
class AuditOptions:
    """How to audit.

    Attributes:
        clearance_m: Safety margin around every body (m), as in planning.
        fallback_time_s: Planning time (s) for each move that fails as drawn, to learn
            whether the planner can still drive it (0: do not ask the planner).
        seed: The planner's seed for those plans.
        reversals: Also audit turning back onto one's own lane at a node.
    """

    clearance_m: float = 0.0
    fallback_time_s: float = 2.0
    seed: int = 1
    reversals: bool = False

    def __post_init__(self) -> None:
        for name, top in (("clearance_m", MAX_CLEARANCE), ("fallback_time_s", MAX_FALLBACK_TIME_S)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not 0 <= v <= top:
                raise InvalidRequestError(f"must be a number in [0, {top:g}], got {v!r}", field=name)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 1 <= self.seed <= MAX_SEED:
            raise InvalidRequestError(f"must be an integer in 1..{MAX_SEED}, got {self.seed!r}", field="seed")
        if not isinstance(self.reversals, bool):
            raise InvalidRequestError("must be true or false", field="reversals")


@dataclass(frozen=True, slots=True)
class Move:
    """One move to check: an edge, or a turn from one edge into another.

    Attributes:
        id: ``edge:ID`` or ``turn:IN>OUT`` (edge ids, or a repeated id's ``ID~K``).
        kind: ``edge`` or ``turn``.
        edges: The edge, or the in-edge and the out-edge.
        node: The node the move enters through (an edge's start, a turn's node).
        entry: The in-edge the train comes from (``None``: straight behind the start).
        points: The tractor's polyline: the lead-in, then the move's own edges.
        vertex: Index in ``points`` of the node the move enters through.
        turn_rad: Heading change at that node (rad, left positive).
        length_m: Length of the move's own edges (m).
    """

    id: str
    kind: MoveKind
    edges: tuple[int, ...]
    node: int
    entry: int | None
    points: tuple[tuple[float, float], ...]
    vertex: int
    turn_rad: float
    length_m: float


@dataclass(frozen=True, slots=True)
class Contact:
    """Where a move first fails: the vehicle, what it meets, and where.

    Attributes:
        s_m: Tractor travel from the move's start (m).
        vehicle: 0 the tractor, 1..N the trailers.
        vehicle_name: ``tractor``, ``trailer 2``, ...
        kind: ``map`` (a body meets the map or leaves it), ``self`` (two bodies
            overlap) or ``hitch`` (a hitch angle over its limit).
        what: The finding in words, naming the obstacle.
        axle: The vehicle's axle centre then (m).
        point: Where it meets the obstacle (m): the blocked floor nearest the
            axle, for the others the axle.
    """

    s_m: float
    vehicle: int
    vehicle_name: str
    kind: Literal["map", "self", "hitch"]
    what: str
    axle: tuple[float, float]
    point: tuple[float, float]


@dataclass(frozen=True, slots=True)
class Fallback:
    """What the planner made of a move that fails as drawn.

    Attributes:
        status: ``solved``, ``no_path``, ``start_blocked`` (the train cannot stand at the
            move's start, so nothing drives it), or ``invalid`` (the planner refused the
            start or goal; ``reason`` says why).
        length_m: The planned route's length (m), when solved.
        extra_m: How much longer than the drawn move (m), when solved.
        reason: Why not, otherwise.
    """

    status: Literal["solved", "no_path", "start_blocked", "invalid"]
    length_m: float | None = None
    extra_m: float | None = None
    reason: str = ""


@dataclass(frozen=True, slots=True)
class MoveResult:
    """How one move went.

    Attributes:
        verdict: ``drivable``, ``blocked`` or ``limit``.
        limit: For ``limit``: ``steering``, ``hitch_angle`` or ``self_overlap``.
        reason: Why it is not drivable, in words (empty when it is).
        contact: The first failing pose's finding, if a pose failed.
        min_clearance_m: Smallest distance of any body from the map along the move (m; 0 on contact).
        corridor_left_m, corridor_right_m: Reach of the train to each side of the tractor's path (m).
        max_offtracking_m: Largest distance of a trailer's axle from the tractor's path (m).
        max_hitch_angle_rad: Largest hitch angle along the move (rad).
        radius_m: Tightest arc the tractor drives in the move (m; ``inf`` on straight moves).
        length_m: The tractor's travel over the checked move (m).
        path: The tractor's path over the move, thinned, for pictures (m).
        fallback: The planner's answer, for a move not drivable as drawn.
    """

    id: str
    verdict: Verdict
    limit: str | None
    reason: str
    contact: Contact | None
    min_clearance_m: float
    corridor_left_m: float
    corridor_right_m: float
    max_offtracking_m: float
    max_hitch_angle_rad: float
    radius_m: float
    length_m: float
    path: tuple[tuple[float, float], ...]
    fallback: Fallback | None = None

    @property
    def corridor_width_m(self) -> float:
        """Width of the swept corridor (m)."""
        return self.corridor_left_m + self.corridor_right_m

    @property
    def drivable(self) -> bool:
        """Whether the move is drivable as drawn."""
        return self.verdict == "drivable"


@dataclass(frozen=True, slots=True)
class MoveTask:
    """What a worker needs to check one move: the map by reference, the train, the move, the options."""

    map: MapRef
    map_hash: str
    train: Train
    radius: float
    move: Move
    options: AuditOptions


# -- moves ---------------------------------------------------------------------------------


def _turn(into: RouteEdge, out: RouteEdge) -> float:
    """Heading change from the end of ``into`` to the start of ``out`` (rad, left positive)."""
    return float(wrap_angle(out.heading_out() - into.heading_in()))


def _doubles_back(into: RouteEdge, out: RouteEdge) -> bool:
    """Whether going from ``into`` to ``out`` turns by half a turn: back along the lane one came."""
    return abs(_turn(into, out)) > math.pi - 1e-6


def _gentlest(out: RouteEdge, candidates: Sequence[RouteEdge]) -> RouteEdge | None:
    """The in-edge turning least into ``out`` (none doubling back); longer, then lower id, wins ties."""
    real = [p for p in candidates if not _doubles_back(p, out)]
    return min(real, key=lambda p: (round(abs(_turn(p, out)), 9), -p.length, p.id, p.label), default=None)


def _lead_in(
    first: RouteEdge, ins: dict[int, list[RouteEdge]], lead: float, radius: float, end_turn: float
) -> list[tuple[float, float]]:
    """The way to ``first``'s start: back along the gentlest in-edges, then straight; ``lead`` m at least.

    ``end_turn`` is the turn the move makes where ``first`` ends. The way back
    takes an in-edge only where the corner it makes has room for the train's
    radius, so that the lead-in never tightens the move's own corner, and
    never starts the train in a state no drive leaves it in.
    """
    chain: list[RouteEdge] = []
    total, cur, seen = 0.0, first, {first.label}
    room = first.length - _tangent(radius, end_turn)
    while total < lead:
        prev = _gentlest(cur, ins[cur.start])
        if prev is None or prev.label in seen:
            break
        need = _tangent(radius, _turn(prev, cur))
        if need > room + 1e-9 or need > prev.length + 1e-9:
            break
        chain.append(prev)
        seen.add(prev.label)
        total += prev.length
        room = prev.length - need
        cur = prev
    chain.reverse()
    points: list[tuple[float, float]] = [p for e in chain for p in e.points[:-1]]
    head = chain[0] if chain else first
    if total < lead:
        (x, y), yaw = head.points[0], head.heading_out()
        back = lead - total
        points.insert(0, (x - back * math.cos(yaw), y - back * math.sin(yaw)))
    return points


def _tangent(radius: float, turn: float) -> float:
    """How far from a corner an arc of ``radius`` round it begins (m; infinite for a reversal)."""
    half = abs(turn) / 2
    return math.inf if half > math.pi / 2 - 1e-6 else radius * math.tan(half)


def count_moves(graph: RouteGraph, reversals: bool = False) -> tuple[int, int, int]:
    """``(edges, turns, reversals)`` the audit of ``graph`` checks (reversals skipped unless asked)."""
    outs = graph.out_edges()
    turns = skipped = 0
    for e in graph.edges:
        for out in outs[e.end]:
            if _doubles_back(e, out):
                skipped += 1
            else:
                turns += 1
    return len(graph.edges), turns + (skipped if reversals else 0), 0 if reversals else skipped


def build_moves(graph: RouteGraph, train: Train, options: AuditOptions = AuditOptions()) -> tuple[Move, ...]:
    """Every edge and every turn of the graph, edges first, in file order.

    Raises:
        InvalidRequestError: more moves than :data:`MAX_AUDIT_MOVES` (counted before any is built).
    """
    edges, turns, _ = count_moves(graph, options.reversals)
    if edges + turns > MAX_AUDIT_MOVES:
        raise InvalidRequestError(
            f"the graph has {edges} edges and {turns} turns, over the limit of {MAX_AUDIT_MOVES} moves",
            field="graph",
        )
    ins, outs = graph.in_edges(), graph.out_edges()
    lead = _LEAD_TRAINS * train.length + 1.0
    radius = train.planning_radius
    moves: list[Move] = []
    for e in graph.edges:
        entry = _gentlest(e, ins[e.start])
        if entry is None:
            back = lead
            x, y = e.points[0]
            yaw = e.heading_out()
            points = [(x - back * math.cos(yaw), y - back * math.sin(yaw)), *e.points]
            turn = 0.0
        else:
            turn = _turn(entry, e)
            points = [*_lead_in(entry, ins, lead, radius, turn), *entry.points[:-1], *e.points]
        vertex = len(points) - len(e.points)
        moves.append(
            Move(
                f"edge:{e.label}",
                "edge",
                (e.id,),
                e.start,
                entry.id if entry else None,
                tuple(points),
                vertex,
                turn,
                e.length,
            )
        )
    for into in graph.edges:
        for out in outs[into.end]:
            if _doubles_back(into, out) and not options.reversals:
                continue
            turn = _turn(into, out)
            points = [*_lead_in(into, ins, lead, radius, turn), *into.points[:-1], *out.points]
            moves.append(
                Move(
                    f"turn:{into.label}>{out.label}",
                    "turn",
                    (into.id, out.id),
                    into.end,
                    into.id,
                    tuple(points),
                    len(points) - len(out.points),
                    turn,
                    into.length + out.length,
                )
            )
    return tuple(moves)


# -- the worker ------------------------------------------------------------------------------


def _world(task: MoveTask) -> tuple[GridMap, CollisionWorld]:
    """The worker's map and collision world for the task's map, train and margin (kept for later moves)."""
    state = worker_state()
    key = (task.map_hash, task.train, task.options.clearance_m)
    if key in state.worlds:
        state.worlds.move_to_end(key)
        return state.worlds[key]
    grid_map = load_map_ref(task.map, state.limits)
    world = CollisionWorld(
        grid_map, state.caches.geometry.get(grid_map), task.train, task.options.clearance_m
    )
    state.worlds[key] = (grid_map, world)
    while len(state.worlds) > 2:
        state.worlds.popitem(last=False)
    return grid_map, world


def _check_start(move: Move, path: FilletedPath) -> float:
    """Arc length where checking begins: the entry arc's middle (edges) or its start (turns)."""
    corner = next((c for c in path.corners if c.vertex == move.vertex), None)
    if corner is None:  # the move's node is the path's first point: nothing before it
        return 0.0
    return corner.s_mid if move.kind == "edge" else corner.s_start


def _shown(move: Move, path: FilletedPath) -> np.ndarray:
    """The tractor's path a picture shows for a move: an edge whole, a turn only round its node.

    A turn's whole path runs on along its out-edge, which the edge's own line shows.
    """
    corner = next((c for c in path.corners if c.vertex == move.vertex), None)
    if move.kind == "edge" or corner is None:
        return path.poses[path.index_at(_check_start(move, path)) :, :2]
    lo, hi = path.index_at(corner.s_start - 0.6), path.index_at(corner.s_end + 0.6)
    return path.poses[lo : hi + 1, :2]


def _thin(xy: np.ndarray, count: int = _SHOWN_SAMPLES) -> tuple[tuple[float, float], ...]:
    keep = np.unique(np.linspace(0, len(xy) - 1, min(len(xy), count)).round().astype(int))
    return tuple((round(float(x), 3), round(float(y), 3)) for x, y in xy[keep])


def _contact_point(
    grid_map: GridMap, corners: np.ndarray, axle: np.ndarray, margin: float
) -> tuple[float, float]:
    """The blocked floor under a body (grown by ``margin``) nearest its axle, else the axle."""
    import shapely

    body = shapely.Polygon(corners).buffer(margin, join_style="mitre")
    if grid_map.obstacles is not None:
        hit = shapely.intersection(body, grid_map.obstacles)
        if not hit.is_empty:
            c = hit.centroid
            return (round(float(c.x), 3), round(float(c.y), 3))
    r = grid_map.resolution
    x0, y0, x1, y1 = body.bounds
    xs, ys = np.arange(x0, x1 + r, r / 2), np.arange(y0, y1 + r, r / 2)
    pts = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    pts = pts[shapely.contains_xy(body, pts[:, 0], pts[:, 1])]
    blocked = pts[grid_map.is_blocked(pts)] if len(pts) else pts
    if not len(blocked):
        return (round(float(axle[0]), 3), round(float(axle[1]), 3))
    near = blocked[np.argmin(np.hypot(*(blocked - axle).T))]
    return (round(float(near[0]), 3), round(float(near[1]), 3))


def _contact(grid_map: GridMap, world: CollisionWorld, train: Train, pose: np.ndarray, s_m: float) -> Contact:
    """The finding at a failing pose: a hitch over its limit first, then bodies folding, then the map."""
    from trailerplan.kinematics.geometry import body_corners

    names = vehicle_names(train)
    one = pose[None]
    hitch = np.flatnonzero(world.hitch_violations(one)[0])
    if len(hitch):
        v = int(hitch[0]) + 1
        angle = abs(float(wrap_angle(pose[v - 1, 2] - pose[v, 2])))
        limit = float(train.max_hitch_angles[v - 1])
        what = f"hitch angle of {names[v]} reaches {angle:.3f} rad, over its limit {limit:.3f} rad"
        axle = (round(float(pose[v, 0]), 3), round(float(pose[v, 1]), 3))
        return Contact(round(s_m, 3), v, names[v], "hitch", what, axle, axle)
    folded = np.flatnonzero(world.self_hits(one)[0])
    if len(folded):
        # The world's pairs: every two vehicles not hitched to each other, in this order.
        n = train.n_vehicles
        i, j = [(a, b) for a in range(n) for b in range(a + 2, n)][int(folded[0])]
        axle = (round(float(pose[j, 0]), 3), round(float(pose[j, 1]), 3))
        return Contact(round(s_m, 3), j, names[j], "self", f"{names[i]} and {names[j]} overlap", axle, axle)
    hits = np.flatnonzero(world.map_hits(one)[0])
    v = int(hits[0]) if len(hits) else 0
    # The world counts touching as a hit (it grows the map by a micrometre): the words and the
    # place are found with the body grown a little more. The map's extent, which the message
    # goes on to give, is in the report already.
    margin = world.clearance + _NAMING_MARGIN_M
    what = describe_map_hit(grid_map, train, pose, v, margin).split("; the map spans")[0]
    axle = (round(float(pose[v, 0]), 3), round(float(pose[v, 1]), 3))
    point = _contact_point(grid_map, body_corners(pose, train)[v], pose[v, :2], margin)
    return Contact(round(s_m, 3), v, names[v], "map", f"{names[v]} {what}", axle, point)


def _fallback(task: MoveTask, start: np.ndarray, end: np.ndarray, drawn_m: float) -> Fallback:
    """Ask the planner (``trailerplan plan``'s worker function) to drive from the move's start to its end."""
    options = task.options
    job = PlanJob(
        task.map,
        task.train,
        Start(
            float(start[0, 0]), float(start[0, 1]), float(start[0, 2]), tuple(float(v) for v in start[1:, 2])
        ),
        Goal(float(end[0]), float(end[1]), float(end[2])),
        PlanOptions(time_limit=options.fallback_time_s, seed=options.seed, clearance_m=options.clearance_m),
    )
    outcome = run_plan_job(job)
    if outcome.document is None:
        assert outcome.error is not None
        return Fallback("invalid", reason=outcome.error.message)
    doc = outcome.document
    if doc["status"] != "solved":
        return Fallback("no_path", reason=str(doc.get("reason", "")))
    length = float(doc["metrics"]["length_m"])
    return Fallback("solved", round(length, 3), round(length - drawn_m, 3))


def check_move(task: MoveTask) -> MoveResult:
    """Drive one move as drawn and judge it (runs in a worker: top level, frozen arguments).

    The whole path (lead-in and move) is rolled out from a straight train; the
    move's own part is checked against the map, the train itself and the hitch
    limits, and measured.
    """
    move, train = task.move, task.train
    grid_map, world = _world(task)
    path = fillet_polyline(move.points, task.radius, DEFAULT_SAMPLE_SPACING)
    poses = rollout(path.poses, train)
    s0 = _check_start(move, path)
    k0 = path.index_at(s0)
    part, s_part = poses[k0:], path.s[k0:] - path.s[k0]
    ok = world.valid(part)
    tight = [c for c in path.tight if c.vertex >= move.vertex]
    contact = None
    if not ok.all():
        k = int(np.argmin(ok))
        contact = _contact(grid_map, world, train, part[k], float(s_part[k]))
    verdict: Verdict = "drivable"
    limit: str | None = None
    reason = ""
    if tight:
        c = min(tight, key=lambda c: c.radius)
        x, y = move.points[c.vertex]
        verdict, limit = "limit", "steering"
        reason = (
            f"the corner at ({x:.2f}, {y:.2f}) turns {math.degrees(abs(c.turn)):.0f}°: between the corners "
            f"beside it its arc has room for a radius of {c.radius:.2f} m, "
            f"the train needs {task.radius:.2f} m"
        )
    elif contact is not None:
        verdict = "blocked" if contact.kind == "map" else "limit"
        limit = {"map": None, "hitch": "hitch_angle", "self": "self_overlap"}[contact.kind]
        reason = f"after {contact.s_m:.2f} m: {contact.what}"
    line = extended_path(path.poses, train)
    reach = corridor(part, train, line)
    offtrack = float(tracking_errors(part, line).max()) if train.trailers else 0.0
    hitch = np.abs(wrap_angle(part[:, :-1, 2] - part[:, 1:, 2]))
    arcs = [c.radius for c in path.corners if c.turn != 0 and c.s_end > s0 + 1e-9]
    drawn = float(path.s[-1] - s0)
    result = MoveResult(
        id=move.id,
        verdict=verdict,
        limit=limit,
        reason=reason,
        contact=contact,
        min_clearance_m=round(world.min_clearance(part), 4)
        if contact is None or contact.kind != "map"
        else 0.0,
        corridor_left_m=round(reach.left, 4),
        corridor_right_m=round(reach.right, 4),
        max_offtracking_m=round(offtrack, 4),
        max_hitch_angle_rad=round(float(hitch.max()) if hitch.size else 0.0, 4),
        radius_m=round(min(arcs), 4) if arcs else math.inf,
        length_m=round(drawn, 3),
        path=_thin(_shown(move, path)),
    )
    if verdict == "drivable" or task.options.fallback_time_s <= 0:
        return result
    if contact is not None and contact.s_m == 0.0 and contact.kind == "map":
        fallback = Fallback(
            "start_blocked", reason=f"the train cannot stand at the move's start: {contact.what}"
        )
    else:
        fallback = _fallback(task, part[0], path.poses[-1], drawn)
    return replace(result, fallback=fallback)


# -- runners -----------------------------------------------------------------------------------

# A runner checks tasks and yields ``(index, result)`` as each finishes, in any order: a local
# process pool, a Dask cluster, or (in the server) the server's own pool.
MoveRunner = Callable[[Sequence[MoveTask]], Iterator[tuple[int, MoveResult]]]


def local_runner(workers: int) -> MoveRunner:
    """Check moves on a pool of ``workers`` local processes."""
    return lambda tasks: local_map(check_move, list(enumerate(tasks)), workers)


def serial_runner(tasks: Sequence[MoveTask]) -> Iterator[tuple[int, MoveResult]]:
    """Check moves one by one in this process (tests, and audits of a handful of moves)."""
    for k, t in enumerate(tasks):
        yield k, check_move(t)


def dask_runner(address: str) -> MoveRunner:
    """Check moves on the Dask cluster whose scheduler is at ``address``."""
    return lambda tasks: dask_map(check_move, list(enumerate(tasks)), address, "trailerplan-audit")


# -- the audit -----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Audit:
    """A finished audit: the inputs, every move, and every move's result (in the same order)."""

    map_name: str
    map_ref: MapRef
    graph: RouteGraph
    train: Train
    options: AuditOptions
    radius: float
    moves: tuple[Move, ...]
    results: tuple[MoveResult, ...]
    reversals_skipped: int
    elapsed_s: float
    nodes: dict[int, tuple[float, float]] = field(default_factory=dict)

    def tightest_turn(self) -> int | None:
        """Index of the network's tightest turn: the smallest arc, then the largest heading change.

        Only turns whose arc keeps the train's radius count (a corner with no room
        for it is a steering failure, not a turn the train drives).
        """
        best: tuple[float, float, str] | None = None
        pick = None
        for k, (m, r) in enumerate(zip(self.moves, self.results, strict=True)):
            if m.kind != "turn" or abs(m.turn_rad) < 1e-6 or r.limit == "steering":
                continue
            key = (r.radius_m, -abs(m.turn_rad), m.id)
            if best is None or key < best:
                best, pick = key, k
        return pick

    def summary(self) -> dict[str, Any]:
        """Counts, shares drivable, the worst figures and the failures, worst first."""
        counts: dict[str, dict[str, int]] = {}
        for m, r in zip(self.moves, self.results, strict=True):
            row = counts.setdefault(m.kind, {"drivable": 0, "blocked": 0, "limit": 0})
            row[r.verdict] += 1
        total = len(self.results)
        drivable = sum(r.drivable for r in self.results)

        def share(kind: str | None) -> float | None:
            rows = [r for m, r in zip(self.moves, self.results, strict=True) if kind in (None, m.kind)]
            return round(sum(r.drivable for r in rows) / len(rows), 4) if rows else None

        # Of the moves the train drives: a failing move's figures are of a drive that does not happen.
        good = [r for r in self.results if r.drivable]
        worst = min(good, key=lambda r: r.min_clearance_m, default=None)
        widest = max(good, key=lambda r: r.corridor_width_m, default=None)
        at_start = sum(1 for r in self.results if r.contact is not None and r.contact.s_m == 0.0)
        tight = self.tightest_turn()
        return {
            "moves": total,
            "drivable": drivable,
            "share_drivable": round(drivable / total, 4) if total else None,
            "share_drivable_edges": share("edge"),
            "share_drivable_turns": share("turn"),
            "counts": counts,
            "reversals_skipped": self.reversals_skipped,
            "failing_at_start": at_start,
            "worst_clearance_m": worst.min_clearance_m if worst else None,
            "worst_clearance_move": worst.id if worst else None,
            "widest_corridor_m": round(widest.corridor_width_m, 4) if widest else None,
            "widest_corridor_move": widest.id if widest else None,
            "tightest_turn": self.moves[tight].id if tight is not None else None,
            "fillet_radius_m": self.radius,
            "failures": [r.id for r in _worst_first(self.results)],
            "elapsed_s": round(self.elapsed_s, 2),
        }

    def to_dict(self) -> dict[str, Any]:
        """The audit's JSON document (``audit.json``)."""
        return {
            "map": {
                "name": self.map_name,
                "ref": ref_to_dict(self.map_ref) if _small(self.map_ref) else None,
            },
            "graph": {
                "source": self.graph.source,
                "content_hash": self.graph.content_hash,
                "nodes": len(self.graph.nodes),
                "edges": len(self.graph.edges),
                "warnings": list(self.graph.warnings),
            },
            "train": train_to_mapping(self.train),
            "options": asdict(self.options),
            "coordinate_system": COORDINATE_SYSTEM,
            "summary": self.summary(),
            "moves": [_move_record(m, r) for m, r in zip(self.moves, self.results, strict=True)],
        }


def _small(ref: MapRef) -> bool:
    from trailerplan.maps.refs import InlineLayout, StoredMap

    return not isinstance(ref, InlineLayout | StoredMap)


def _severity(r: MoveResult) -> tuple[int, float, str]:
    """Failures sort worst first: nothing drives them, then the longest detours, then the rest."""
    fb = r.fallback
    if fb is None:
        return (2, 0.0, r.id)
    if fb.status != "solved":
        return (0, 0.0, r.id)
    return (1, -(fb.extra_m or 0.0), r.id)


def _worst_first(results: Sequence[MoveResult]) -> list[MoveResult]:
    return sorted((r for r in results if not r.drivable), key=_severity)


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def _move_record(m: Move, r: MoveResult) -> dict[str, Any]:
    return {
        "id": m.id,
        "kind": m.kind,
        "edges": list(m.edges),
        "node": m.node,
        "entry": m.entry,
        "turn_rad": round(m.turn_rad, 4),
        "verdict": r.verdict,
        "limit": r.limit,
        "reason": r.reason,
        "contact": asdict(r.contact) if r.contact else None,
        "min_clearance_m": r.min_clearance_m,
        "corridor_width_m": round(r.corridor_width_m, 4),
        "corridor_left_m": r.corridor_left_m,
        "corridor_right_m": r.corridor_right_m,
        "max_offtracking_m": r.max_offtracking_m,
        "max_hitch_angle_rad": r.max_hitch_angle_rad,
        "radius_m": _finite(r.radius_m),
        "length_m": r.length_m,
        "fallback": asdict(r.fallback) if r.fallback else None,
        "path": [list(p) for p in r.path],
    }


def run_audit(
    map_ref: MapRef,
    train: Train,
    graph: RouteGraph,
    options: AuditOptions = AuditOptions(),
    runner: MoveRunner | None = None,
    *,
    workers: int | None = None,
    cluster: str | None = None,
    progress: Callable[[int, int], None] = lambda done, total: None,
    limits: MapLimits = MapLimits(),  # noqa: B008 - frozen value
) -> Audit:
    """Audit every edge and turn of ``graph`` for ``train`` on the map: the one audit, for CLI and HTTP.

    Args:
        map_ref: The map, by reference (workers load it themselves).
        train: The train.
        graph: The validated route graph.
        options: Margin, the planner's fallback and whether reversals count.
        runner: Where moves are checked; default a Dask cluster at ``cluster`` if given,
            else ``workers`` local processes (one per core).
        workers: Local processes for the default runner.
        cluster: Dask scheduler address for the default runner.
        progress: Called with ``(done, total)`` after every move.
        limits: Map limits for loading the map here.

    Raises:
        InvalidInputError: the map is invalid, or the graph has too many moves.
    """
    t0 = time.monotonic()
    grid_map = load_map_ref(map_ref, limits)
    moves = build_moves(graph, train, options)
    _, _, skipped = count_moves(graph, options.reversals)
    radius = train.planning_radius
    tasks = [MoveTask(map_ref, grid_map.content_hash, train, radius, m, options) for m in moves]
    if runner is None:
        runner = dask_runner(cluster) if cluster else local_runner(workers or os.cpu_count() or 1)
    results: list[MoveResult | None] = [None] * len(tasks)
    for done, (k, result) in enumerate(runner(tasks), start=1):
        results[k] = result
        progress(done, len(tasks))
    missing = [moves[k].id for k, r in enumerate(results) if r is None]
    if missing:
        raise InvalidRequestError(
            f"{len(missing)} moves were not checked (first {missing[0]})", field="audit"
        )
    return Audit(
        grid_map.name,
        map_ref,
        graph,
        train,
        options,
        radius,
        moves,
        tuple(r for r in results if r is not None),
        skipped,
        time.monotonic() - t0,
        {n.id: (n.x, n.y) for n in graph.nodes},
    )


# -- outputs ---------------------------------------------------------------------------------------

_CSV_FIELDS = (
    "id",
    "kind",
    "edges",
    "node",
    "entry",
    "turn_deg",
    "verdict",
    "limit",
    "min_clearance_m",
    "corridor_width_m",
    "max_offtracking_m",
    "max_hitch_angle_rad",
    "length_m",
    "contact_vehicle",
    "contact_x",
    "contact_y",
    "contact_s_m",
    "fallback",
    "fallback_length_m",
    "fallback_extra_m",
    "reason",
)


def audit_csv(doc: dict[str, Any]) -> str:
    """One row per move of an audit document."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, _CSV_FIELDS)
    w.writeheader()
    for m in doc["moves"]:
        c, fb = m["contact"] or {}, m["fallback"] or {}
        w.writerow(
            {
                "id": m["id"],
                "kind": m["kind"],
                "edges": " ".join(str(e) for e in m["edges"]),
                "node": m["node"],
                "entry": "" if m["entry"] is None else m["entry"],
                "turn_deg": round(math.degrees(m["turn_rad"]), 1),
                "verdict": m["verdict"],
                "limit": m["limit"] or "",
                "min_clearance_m": m["min_clearance_m"],
                "corridor_width_m": m["corridor_width_m"],
                "max_offtracking_m": m["max_offtracking_m"],
                "max_hitch_angle_rad": m["max_hitch_angle_rad"],
                "length_m": m["length_m"],
                "contact_vehicle": c.get("vehicle_name", ""),
                "contact_x": c["point"][0] if c else "",
                "contact_y": c["point"][1] if c else "",
                "contact_s_m": c.get("s_m", ""),
                "fallback": fb.get("status", ""),
                "fallback_length_m": "" if fb.get("length_m") is None else fb["length_m"],
                "fallback_extra_m": "" if fb.get("extra_m") is None else fb["extra_m"],
                "reason": m["reason"],
            }
        )
    return buf.getvalue()


def audit_geojson(doc: dict[str, Any], graph: RouteGraph) -> dict[str, Any]:
    """Every edge (its drawn line) and turn (the tractor's path round the node), with verdict and clearance.

    First contacts are Point features of their own (``"feature": "contact"``).
    """
    # Edge moves come first, one per edge in the graph's order: each is drawn as its edge's line.
    lines = [e.points for e in graph.edges]
    feats = []
    for k, m in enumerate(doc["moves"]):
        coords = [list(p) for p in lines[k]] if m["kind"] == "edge" else m["path"]
        props = {
            "feature": m["kind"],
            "id": m["id"],
            "edges": m["edges"],
            "node": m["node"],
            "verdict": m["verdict"],
            "limit": m["limit"],
            "min_clearance_m": m["min_clearance_m"],
            "corridor_width_m": m["corridor_width_m"],
            "max_offtracking_m": m["max_offtracking_m"],
            "fallback": (m["fallback"] or {}).get("status"),
            "reason": m["reason"],
        }
        feats.append(
            {
                "type": "Feature",
                "properties": props,
                "geometry": {"type": "LineString", "coordinates": coords},
            }
        )
        if m["contact"]:
            c = m["contact"]
            feats.append(
                {
                    "type": "Feature",
                    "properties": {
                        "feature": "contact",
                        "id": m["id"],
                        "vehicle": c["vehicle_name"],
                        "what": c["what"],
                    },
                    "geometry": {"type": "Point", "coordinates": list(c["point"])},
                }
            )
    return {"type": "FeatureCollection", "coordinate_system": COORDINATE_SYSTEM, "features": feats}


def write_audit(
    audit: Audit, out: Path, grid_map: GridMap | None = None, *, png: bool = False, stamp: str = ""
) -> dict[str, Any]:
    """Write ``audit.json``, ``audit.csv``, ``audit.geojson``, ``report.html`` (and ``audit.png``) to ``out``.

    Args:
        audit: The finished audit.
        out: The folder (made if need be).
        grid_map: The audited map, if loaded already (else it is loaded from the audit's reference).
        png: Also draw the map coloured by clearance.
        stamp: Small print for the picture.

    Returns:
        The audit document.
    """
    from trailerplan.render.audit_report import audit_report

    if grid_map is None:
        grid_map = load_map_ref(audit.map_ref, MapLimits())
    out.mkdir(parents=True, exist_ok=True)
    doc = audit.to_dict()
    atomic_write(out / "audit.json", json.dumps(doc, allow_nan=False))
    atomic_write(out / "audit.csv", audit_csv(doc))
    atomic_write(out / "audit.geojson", json.dumps(audit_geojson(doc, audit.graph), allow_nan=False))
    atomic_write(out / "report.html", audit_report(grid_map, doc, audit.nodes))
    if png:
        from trailerplan.render.audit_plot import render_audit

        render_audit(grid_map, doc, out / "audit.png", stamp)
    return doc
