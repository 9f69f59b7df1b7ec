"""``plan()``: the one planning function the CLI, the service and the batch runner call."""

from __future__ import annotations

import itertools
import math
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
import shapely

from trailerplan.errors import GoalInCollision, InvalidRequestError, NoPathFound, StartInCollision
from trailerplan.kinematics.analysis import corridor_profile, extended_path, tracking_errors
from trailerplan.kinematics.geometry import body_corners
from trailerplan.kinematics.rollout import chain_positions, wrap_angle
from trailerplan.kinematics.train import Train, train_to_mapping
from trailerplan.maps.geometry import GeometryCache, build_geometry
from trailerplan.maps.model import GridMap
from trailerplan.planner.collision import CollisionWorld
from trailerplan.planner.explain import (
    DETOUR_RATIO,
    Explanation,
    compass,
    lane_bound,
    lane_entry,
    lane_free,
    lane_length,
    nearest_obstacle,
)
from trailerplan.planner.footprint import swept_footprints
from trailerplan.planner.forked import Forked, Split
from trailerplan.planner.heuristic import Field, HeuristicCache
from trailerplan.planner.motion import MotionModel
from trailerplan.planner.problem import Goal, PlanOptions, Start
from trailerplan.planner.search import GoalLane, search
from trailerplan.planner.smooth import shortcut
from trailerplan.planner.trajectory import Smoothed, Trajectory, goal_reached, smoothed, timed

__all__ = ["STAGES", "Narrowest", "Plan", "PlanCaches", "Progress", "WorldCache", "plan", "warm_up"]

# The stages of a plan, as metrics["timings_s"] reports them (s): building or fetching the
# collision world and checking the poses; the obstacle heuristic and the corridor; the first
# search; the restarts' searches; every shortcut; the final whole-train check of the chosen
# paths; the continuous-curvature drive; and the answer's footprints, corridor and figures.
STAGES = ("setup", "heuristic", "search", "restarts", "shortcut", "verify", "drive", "assemble")


class _Clock:
    """Seconds spent per stage (:data:`STAGES`), summed over every entry into each."""

    def __init__(self) -> None:
        self.spent = dict.fromkeys(STAGES, 0.0)

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        t = time.perf_counter()
        try:
            yield
        finally:
            self.spent[name] += time.perf_counter() - t

    def report(self) -> dict[str, float]:
        return {k: round(v, 4) for k, v in self.spent.items()}


class WorldCache:
    """Collision worlds by map content, train and clearance (least recently used go first).

    A world's FCL tree of the map's obstacles is built once per map and train, not per plan.
    """

    def __init__(self, capacity: int = 4):
        self.capacity = capacity
        self._items: OrderedDict[tuple[str, Train, float], CollisionWorld] = OrderedDict()

    def get(self, grid_map: GridMap, geometry: Any, train: Train, clearance: float) -> CollisionWorld:
        """The world for ``grid_map``, ``train`` and ``clearance``, built on first use."""
        key = (grid_map.content_hash, train, float(clearance))
        world = self._items.get(key)
        if world is None:
            world = CollisionWorld(grid_map, geometry, train, clearance)
            self._items[key] = world
            while len(self._items) > self.capacity:
                self._items.popitem(last=False)
        self._items.move_to_end(key)
        return world


@dataclass(frozen=True, slots=True, eq=False)
class PlanCaches:
    """Everything a plan can reuse from the last on the same map and train: all bounded LRUs.

    Map geometry (the distance transform) and collision worlds by content hash, heuristic
    graphs and fields by map, radius and goal cell. One set lives with whoever plans
    repeatedly (a :class:`~trailerplan.planner.planner.Planner`, a worker process), never
    at module level.
    """

    geometry: GeometryCache = field(default_factory=lambda: GeometryCache(capacity=6))
    heuristics: HeuristicCache = field(default_factory=lambda: HeuristicCache(capacity=6))
    worlds: WorldCache = field(default_factory=WorldCache)


@dataclass(frozen=True, slots=True)
class Progress:
    """How a plan is getting on.

    Attributes:
        stage: ``search``, ``optimize`` (a first path was found and is being
            shortened) or ``drive`` (the path is being timed and smoothed).
        elapsed_s: Seconds since planning began.
        motions_tried: Motions rolled out and checked so far.
        best_length_m: The best path's length so far (m), once there is one.
        lower_bound_m: No path is shorter (m): the obstacle heuristic's bound.
    """

    stage: str
    elapsed_s: float
    motions_tried: int
    best_length_m: float | None = None
    lower_bound_m: float | None = None


@dataclass(frozen=True, slots=True)
class Narrowest:
    """The narrowest place of a path: where its train passes closest to the map, and how close.

    Attributes:
        x, y: The tractor's axle there (map frame, m).
        clearance_m: The train's distance from the map there (m): the largest margin the path keeps.
    """

    x: float
    y: float
    clearance_m: float

    def to_dict(self) -> dict[str, float]:
        """The plan document's ``narrowest`` member."""
        return {"x": round(self.x, 3), "y": round(self.y, 3), "clearance_m": round(self.clearance_m, 4)}


@dataclass(frozen=True, slots=True, eq=False)
class Plan:
    """A planning result.

    Attributes:
        status: ``solved`` or ``no_path``.
        poses: (K, N+1, 3) every vehicle's ``[x, y, yaw]`` at every sample (empty if no path).
        s: (K,) tractor arc length (m).
        footprints: Swept polygon of each vehicle, 0..N.
        swept: Union of all vehicles' footprints.
        corridor_left, corridor_right: (K,) reach of the train to each side of
            the tractor path at each sample's station (m).
        metrics: Figures of the plan and of the search.
        inputs: The inputs echoed back (map, train, start, goal, options).
        reason: Why there is no path (empty when solved).
        t: (K,) time from departure (s), ``v`` (K,) tractor speed (m/s) and
            ``kappa`` (K,) tractor curvature (1/m); empty if no path.
        zone_limit: (K,) the speed zones' limit at each sample (m/s, ``inf`` where no
            zone holds the train), or ``None`` where the map has no speed zone on the path.
        explanation: Why the plan is over :data:`~trailerplan.planner.explain.DETOUR_RATIO`
            times its lower bound, or why there is none (``None`` otherwise).
        largest_feasible_clearance_m: When no path keeps the asked margin: the largest
            smaller margin (of the asked one halved down to 0) with which a search found one,
            or ``None`` if none was found in time.
        narrowest: That path's narrowest place and the margin it allows.
    """

    status: str
    poses: np.ndarray
    s: np.ndarray
    train: Train
    footprints: tuple[shapely.Geometry, ...] = ()
    swept: shapely.Geometry = field(default_factory=shapely.Polygon)
    corridor_left: np.ndarray = field(default_factory=lambda: np.zeros(0))
    corridor_right: np.ndarray = field(default_factory=lambda: np.zeros(0))
    metrics: dict[str, Any] = field(default_factory=dict)
    inputs: dict[str, Any] = field(default_factory=dict)
    reason: str = ""
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    v: np.ndarray = field(default_factory=lambda: np.zeros(0))
    kappa: np.ndarray = field(default_factory=lambda: np.zeros(0))
    zone_limit: np.ndarray | None = None
    explanation: Explanation | None = None
    largest_feasible_clearance_m: float | None = None
    narrowest: Narrowest | None = None

    @property
    def solved(self) -> bool:
        """Whether a path was found."""
        return self.status == "solved"

    def to_dict(self) -> dict[str, Any]:
        """The plan JSON: the document ``trailerplan plan --out`` writes and ``POST /plan`` returns."""
        from trailerplan.planner.document import plan_to_dict

        return plan_to_dict(self)


def _start_state(start: Start, train: Train) -> np.ndarray:
    n = len(train.trailers)
    if start.trailer_yaws is None:
        trailers = np.full(n, start.yaw)
    else:
        if len(start.trailer_yaws) != n:
            raise InvalidRequestError(
                f"has {len(start.trailer_yaws)} headings, the train has {n} trailers",
                field="start.trailer_yaws",
            )
        trailers = np.asarray(start.trailer_yaws, dtype=float)
    return np.concatenate([[start.x, start.y, float(wrap_angle(start.yaw))], wrap_angle(trailers)])


# How far outside the map's extent a start or goal may lie before it is refused as a
# field out of range rather than diagnosed as "off the map".
_REACH_MARGIN_M = 100.0


def _check_in_reach(grid_map: GridMap, start: Start, goal: Goal) -> None:
    xmin, ymin, xmax, ymax = grid_map.extent
    m = _REACH_MARGIN_M
    for name, x, y in (("start", start.x, start.y), ("goal", goal.x, goal.y)):
        for axis, v, lo, hi in (("x", x, xmin, xmax), ("y", y, ymin, ymax)):
            if not lo - m <= v <= hi + m:
                raise InvalidRequestError(
                    f"must lie within the map's extent {lo:.2f}..{hi:.2f} m plus {m:g} m, got {v:g}",
                    field=f"{name}.{axis}",
                )


def _pose(state: np.ndarray, train: Train) -> np.ndarray:
    return chain_positions(state[:3], state[3:], train)


def _check_start_goal(world: CollisionWorld, start: np.ndarray, goal: Goal) -> None:
    train = world.train
    pose = _pose(start, train)
    reasons = world.explain(pose)
    if reasons:
        raise StartInCollision(
            "not a valid train pose: " + "; ".join(reasons),
            vehicle=world.first_bad_vehicle(pose),
        )
    straight = _pose(np.array([goal.x, goal.y, goal.yaw] + [goal.yaw] * len(train.trailers)), train)
    if goal.straight_train:
        bad = world.explain(straight)
        if bad:
            raise GoalInCollision(
                "the straight train does not fit there: " + "; ".join(bad),
                vehicle=world.first_bad_vehicle(straight),
            )
    elif world.map_hits(straight[None])[0, 0]:
        from trailerplan.planner.diagnose import describe_map_hit

        what = describe_map_hit(world.map, train, straight, 0, world.clearance)
        raise GoalInCollision(f"the tractor {what}", vehicle=0)
    else:
        zone = world.one_way_zone_against(straight)
        if zone is not None:
            raise GoalInCollision(f"the tractor heads against the one-way zone {zone!r}", vehicle=0)


def _inputs(grid_map: GridMap, train: Train, start: Start, goal: Goal, options: PlanOptions) -> dict:
    return {
        "map": {"name": grid_map.name, "source": grid_map.source, "content_hash": grid_map.content_hash},
        "train": train_to_mapping(train),
        "start": asdict(start),
        "goal": asdict(goal),
        "options": asdict(options),
    }


def plan(
    grid_map: GridMap,
    train: Train,
    start: Start,
    goal: Goal,
    options: PlanOptions = PlanOptions(),  # noqa: B008 - frozen value
    *,
    cache: GeometryCache | None = None,
    should_stop: Callable[[], bool] = lambda: False,
    progress: Callable[[Progress], None] | None = None,
    heuristics: HeuristicCache | None = None,
    caches: PlanCaches | None = None,
    restart_processes: int = 1,
) -> Plan:
    """Plan a path the whole train can drive from ``start`` to ``goal``.

    Returns a :class:`Plan` whose status is ``solved`` or ``no_path`` (no path
    within the time limit, or cancelled through ``should_stop``). ``progress``,
    if given, hears how the work goes: as often as the search polls
    ``should_stop`` while searching, then once per later stage.

    Every per-map and per-train precomputation (the map's geometry, the heuristic's
    graphs, the collision world) comes from ``caches`` when given (``cache`` and
    ``heuristics`` are the older way to pass two of them); without them each call
    builds its own, as a one-shot plan must. ``metrics["timings_s"]`` says where
    the time went, by :data:`STAGES`.

    ``restart_processes=2`` runs a long mission's first restarts in a forked copy of
    this process while this one searches (:class:`~trailerplan.planner.forked.Forked`):
    the same plan, sooner, where a second core is free. It changes how, not what: the
    candidates are taken in the order one process takes them.

    Raises:
        InvalidRequestError: malformed start (e.g. wrong number of trailer headings).
        StartInCollision: the start pose is not valid (the message names the vehicle).
        GoalInCollision: the goal pose is blocked or off the map.
    """
    t0 = time.perf_counter()
    clock = _Clock()
    with clock.stage("setup"):
        if caches is not None:
            cache, heuristics = caches.geometry, caches.heuristics
        geometry = cache.get(grid_map) if cache is not None else build_geometry(grid_map)
        world = _world(caches, grid_map, geometry, train, options.clearance_m)
        model = MotionModel(world, options.collision_resolution)
        _check_in_reach(grid_map, start, goal)
        start_state = _start_state(start, train)
        _check_start_goal(world, start_state, goal)
        inputs = _inputs(grid_map, train, start, goal, options)
        blocked_lane = _blocked_lane(world, goal) if goal.straight_train and train.trailers else None
    if blocked_lane is not None:
        # No approach leaves the train straight there: answered at once, not after the time limit.
        return _no_path(
            train,
            inputs,
            blocked_lane.message,
            t0,
            NoPathFound("kinematic", cause="kinematic", motions=0),
            None,
            blocked_lane,
        )
    with clock.stage("heuristic"):
        # One cache for the fields below: the map's distance transform is the costly part, built once.
        heuristics = heuristics or HeuristicCache(2)
        radius = _inscribed(train, options)
        field = heuristics.get(grid_map, radius, (goal.x, goal.y))
        # The search steers by the geodesic bound; the plan reports the lane-aware one too.
        bound = round(field.lower_bound(start.x, start.y, (goal.x, goal.y), goal.tolerance_xy), 4)
        lane = _goal_lane(heuristics, grid_map, radius, train, start, goal, field)
        lower = max(bound, lane.bound) if lane is not None else bound
        reachable = math.isfinite(field.at(start.x, start.y))
        cut_off = not reachable and _cut_off(heuristics, grid_map, radius, start, goal)
    if reachable:
        model.field = field
    elif cut_off:
        reason = (
            "the goal is out of reach: on the map eroded by the tractor's inscribed radius, no way "
            "leads from the start to within the goal's tolerance"
        )
        exc = NoPathFound("out of reach", cause="unreachable", motions=0)
        return _fallback(
            _Attempt(grid_map, geometry, train, start, goal, options, heuristics, caches, should_stop),
            exc,
            reason,
            inputs,
            t0,
            None,  # no path at all: no length bounds it
            Explanation("unreachable", reason, goal.x, goal.y),
        )
    if options.geometric:
        search_fn: Callable[..., Any] = search
    else:
        from trailerplan.planner.baseline import control_search

        search_fn = control_search
    try:
        if progress is None:
            poll = should_stop
        else:
            report = progress

            def poll() -> bool:
                report(Progress("search", time.perf_counter() - t0, model.all_motions, None, lower))
                return should_stop()

        with clock.stage("heuristic"):
            extra = (
                {"corridor": _corridor(heuristics, grid_map, train, options, start, goal, field)}
                if options.geometric
                else {}
            )
        anytime = _Anytime(
            model=model,
            lane=GoalLane(model, goal),
            # Shortcuts keep off the map by what the final check grows bodies by (MotionModel.strict).
            tight=GoalLane(model.strict(), goal),
            goal=goal,
            start_state=start_state,
            options=options,
            search_fn=search_fn,
            extra=extra,
            poll=poll,
            should_stop=should_stop,
            progress=progress,
            t0=t0,
            bound=bound,
            clock=clock,
            reported=lower,
        )
        with clock.stage("search"):
            model.warm_up(start_state)
            helper = anytime.helper(restart_processes)
            # The first search leans on the corridor less than the restarts below: the corridor
            # may still be too tight for the train somewhere, and the search must not hang on it.
            first = replace(options, corridor_bias=options.corridor_bias * FIRST_GUIDANCE)
            try:
                found = search_fn(model, start_state, goal, first, poll, **extra)
            except NoPathFound:
                if helper is not None:
                    helper.close()
                raise
    except NoPathFound as exc:
        return _fallback(
            _Attempt(grid_map, geometry, train, start, goal, options, heuristics, caches, should_stop),
            exc,
            str(exc),
            inputs,
            t0,
            lower,
            _search_failed(exc, goal, options, lane),
        )
    chosen, candidates, optimize_time = anytime.run(found, helper)
    if chosen is None:
        reason = "the path failed its final whole-train check"
        return _no_path(
            train, inputs, reason, t0, None, lower, Explanation("final_check", reason, goal.x, goal.y)
        )
    trajectory, found = chosen
    with clock.stage("assemble"):
        plan_ = _assemble(world, trajectory, inputs, found.time_s, optimize_time, t0, model.all_motions)
    plan_.metrics["timings_s"] = clock.report()
    plan_.metrics["lower_bound_m"] = lower
    plan_.metrics["candidates"] = len(candidates)
    plan_.metrics["restarts"] = options.restarts
    if helper is not None:
        # How many of the restarts taken a forked helper made (restart_processes=2).
        plan_.metrics["restarts_forked"] = len(helper.taken)
    if lower > 0:
        plan_.metrics["length_over_lower_bound"] = round(plan_.metrics["length_m"] / lower, 4)
        if plan_.metrics["length_m"] > DETOUR_RATIO * lower:
            why = _detour(grid_map, train, goal, lane, field, start, plan_, lower)
            return replace(plan_, explanation=why)
    return plan_


# The first search's share of the corridor bias the restarts take.
FIRST_GUIDANCE = 0.5


def warm_up() -> float:
    """Plan one small mission so that every compiled kernel a plan uses is built; returns seconds taken.

    numba compiles the kernels on first use in the first process after an
    install (about 9 s; the search's own clock starts after the kernels it
    needs, but the shortcut, the final check and the drive pay on the first
    plan), then loads them from its on-disk cache (well under a second). A
    planning worker calls this at start, so no request pays either.

    >>> 0 < warm_up() < 60
    True
    """
    from trailerplan.kinematics.train import train_from_mapping
    from trailerplan.maps.layout import layout_from_geojson

    t0 = time.perf_counter()
    hall = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {"role": role},
                "geometry": {"type": "Polygon", "coordinates": [ring]},
            }
            for role, ring in (
                ("boundary", [[0, 0], [14, 0], [14, 8], [0, 8], [0, 0]]),
                ("obstacle", [[6, 3], [7, 3], [7, 5], [6, 5], [6, 3]]),
            )
        ],
    }
    body = {"front": 0.3, "rear": 0.35, "width": 0.6}
    train = train_from_mapping(
        {
            "tractor": {"kind": "car", "min_turning_radius": 1.2, "front": 0.6, "rear": 0.2, "width": 0.6},
            "trailers": [{"hitch": "off_axle", "hitch_offset": 0.5, "link_length": 0.5, **body}],
        }
    )
    plan(layout_from_geojson(hall), train, Start(2.0, 4.0, 0.0), Goal(11.5, 4.0, 0.0), PlanOptions(seed=1))
    return time.perf_counter() - t0


# Anytime search: each restart's search limit (s), and no more once a route is this close to the bound.
RESTART_TIME_S = 1.0
EARLY_STOP = 0.05
# Candidates whose lengths differ by more than this factor are a sign that some ways round
# (or places to turn about) are still unexplored: then up to EXTRA_RESTARTS more restarts.
SPREAD = 1.15
EXTRA_RESTARTS = 8


def _disagree(candidates: list[_Candidate]) -> bool:
    """Whether the candidates so far disagree: two at least, and their lengths more than SPREAD apart."""
    lengths = [c.length for c in candidates]
    return len(lengths) > 1 and max(lengths) > SPREAD * min(lengths)


def _never() -> bool:
    return False


@dataclass(frozen=True, slots=True, eq=False)
class _Helper:
    """A forked process making a plan's restarts, and the split of the restarts it shares with its parent."""

    forked: Forked
    split: Split
    taken: list[int] = field(default_factory=list)  # the restarts whose candidates came from it

    def close(self) -> None:
        """End the helper if it still runs, and release the split."""
        self.forked.kill()
        self.split.close()


# Restarts of a mission whose lower bound is at most SHORT_MISSION_M (m) take these planners
# by turns ("" is the plan's own), with this corridor bias (None: the plan's own). KPIECE finds
# the short turn-abouts among pillars that RRT misses.
SHORT_MISSION_M = 15.0
RESTART_PLANNERS: tuple[tuple[str, float | None], ...] = (("kpiece", 0.0), ("", None))
# Shortcut attempts every candidate gets, and how many of the shortest get the rest.
QUICK_ITERATIONS = 30
FINALISTS = 3


@dataclass(frozen=True, slots=True, eq=False)
class _Candidate:
    """One search's path: shortcut and as found, with its tractor length (m) and seed."""

    length: float
    short: tuple[list[np.ndarray], np.ndarray | None]
    first: tuple[list[np.ndarray], np.ndarray | None]
    found: Any
    seed: int


@dataclass(frozen=True, slots=True)
class _Anytime:
    """The anytime search after its first solution: restarts, shortcuts, the final check and the drive.

    One plan's fixed parts, named, so that each step takes only what varies.
    """

    model: MotionModel
    lane: GoalLane
    tight: GoalLane  # the lane on the strict model, which shortcuts use
    goal: Goal
    start_state: np.ndarray
    options: PlanOptions
    search_fn: Callable[..., Any]
    extra: dict[str, Any]
    poll: Callable[[], bool]
    should_stop: Callable[[], bool]
    progress: Callable[[Progress], None] | None
    t0: float
    bound: float
    clock: _Clock = field(default_factory=_Clock)
    reported: float | None = None  # the bound progress reports (the lane-aware one)

    def run(
        self, found: Any, helper: _Helper | None = None
    ) -> tuple[tuple[Trajectory, Any] | None, list[_Candidate], float]:
        """``(chosen, candidates, optimize_time)`` from the first search's result ``found``.

        ``helper``, if given, is making restarts from the first on; this process takes
        them from the last back until the two meet, then every restart's candidate in
        order, as it would have made them one by one.
        """
        options, bound = self.options, self.bound
        t_opt = time.perf_counter()
        # Every search's path gets a quick shortcut, enough to tell which way round it goes;
        # the best FINALISTS of them get the rest of the shortcut budget.
        quick = min(QUICK_ITERATIONS, options.optimize_iterations)
        with self.clock.stage("shortcut"):
            candidates = [self.candidate(found, options.seed, quick)]
        self._report("optimize", t_opt, round(candidates[0].length, 3))
        # Anytime: new trees from new seeds, RRT along the heuristic's corridor. A new tree often
        # finds another way round the racks, which no shortcut of the first could. A short
        # mission may need a turn-about that only a freely exploring KPIECE finds, so there the
        # two take turns; on a long one KPIECE seldom reaches the goal within a restart's limit.
        short = 0 < bound <= SHORT_MISSION_M
        ahead: dict[int, tuple[_Candidate | None, tuple[int, int]]] = {}
        if helper is not None and not self._enough(candidates):
            # This process's share of the restarts, from the last back, while the helper
            # makes its own from the first on.
            while not self.should_stop() and (k := helper.split.back()) is not None:
                with self.clock.stage("restarts"):
                    before = self._motions()
                    cand = self._candidate_of(self.restart(k, short=short), quick)
                    ahead[k] = cand, self._since(before)
        restart = 0
        while options.geometric and restart < options.restarts + (
            EXTRA_RESTARTS if short and _disagree(candidates) else 0
        ):
            restart += 1
            if self.should_stop() or self._enough(candidates):
                break
            if restart in ahead:
                cand, _ = ahead.pop(restart)
            elif helper is not None and restart <= options.restarts:
                with self.clock.stage("restarts"):
                    cand = self._helped(helper, restart, short, quick)
            else:
                with self.clock.stage("restarts"):
                    again = self.restart(restart, short=short)
                with self.clock.stage("shortcut"):
                    cand = self._candidate_of(again, quick)
            if cand is None:
                continue
            candidates.append(cand)
            self._report("optimize", time.perf_counter(), round(min(c.length for c in candidates), 3))
        if helper is not None:
            helper.close()  # stopped early, or done: its work is taken or not wanted
        for _, (a, b) in ahead.values():  # made ahead, but one process would have stopped before
            self.model.motions_checked -= a
            self.model.strict().motions_checked -= b
        candidates.sort(key=lambda c: c.length)
        if options.geometric and options.optimize_iterations > quick:
            with self.clock.stage("shortcut"):
                candidates[:FINALISTS] = sorted(
                    (self.polished(c, options.optimize_iterations - quick) for c in candidates[:FINALISTS]),
                    key=lambda c: c.length,
                )
        optimize_time = time.perf_counter() - t_opt
        chosen = self.chosen(candidates)
        # Rarely, every path grazes the map between its samples and fails the final check;
        # one more search, with the plan's whole time limit, then finds another.
        if chosen is None and options.geometric and not self.should_stop():
            with self.clock.stage("restarts"):
                again = self.restart(restart + 1, options.time_limit)
            if again is not None:
                with self.clock.stage("shortcut"):
                    last = self.candidate(*again, quick)
                chosen = self.chosen([last])
        return chosen, candidates, optimize_time

    def _enough(self, candidates: list[_Candidate]) -> bool:
        """Whether the best candidate is already within :data:`EARLY_STOP` of the bound: no more restarts."""
        return self.bound > 0 and min(c.length for c in candidates) <= (1 + EARLY_STOP) * self.bound

    def _candidate_of(self, again: tuple[Any, int] | None, quick: int) -> _Candidate | None:
        """A restart's result as a quickly shortcut candidate, ``None`` if it found nothing."""
        return None if again is None else self.candidate(*again, quick)

    def _motions(self) -> tuple[int, int]:
        """Motions checked so far on the plan's model and on its strict twin (the shortcuts')."""
        return self.model.motions_checked, self.model.strict().motions_checked

    def _since(self, before: tuple[int, int]) -> tuple[int, int]:
        """Motions checked (model, strict twin) since :meth:`_motions` gave ``before``."""
        now = self._motions()
        return now[0] - before[0], now[1] - before[1]

    def helper(self, processes: int) -> _Helper | None:
        """A forked process making this plan's restarts from the first on; ``None`` if not worth one.

        Only a long mission's restarts go there: a short one's stop early or add more
        as the candidates disagree, so which ones run depends on the ones before.
        """
        options = self.options
        if processes < 2 or not options.geometric or options.restarts < 1 or not self.bound > SHORT_MISSION_M:
            return None
        quick = min(QUICK_ITERATIONS, options.optimize_iterations)
        # The child neither reports progress nor reads the cancel flag (the parent's pipe):
        # the parent kills it when it is cancelled.
        alone = replace(self, poll=_never, should_stop=_never, progress=None)
        split = Split.of(options.restarts)

        def work() -> dict[int, tuple[_Candidate | None, tuple[int, int]]]:
            out = {}
            while (k := split.front()) is not None:
                before = alone._motions()
                cand = alone._candidate_of(alone.restart(k), quick)
                out[k] = cand, alone._since(before)
            return out

        forked = Forked.start(work)
        if forked is None:
            split.close()
            return None
        return _Helper(forked, split)

    def _helped(self, helper: _Helper, k: int, short: bool, quick: int) -> _Candidate | None:
        """Restart ``k``'s candidate from the helper (made here if the helper failed)."""
        ok, value = helper.forked.result(self.should_stop)
        if not ok or k not in value:
            return None if self.should_stop() else self._candidate_of(self.restart(k, short=short), quick)
        cand: _Candidate | None
        cand, (motions, strict_motions) = value[k]
        helper.taken.append(k)
        # Its motions count as if made here (those of the restarts taken).
        self.model.motions_checked += motions
        self.model.strict().motions_checked += strict_motions
        return cand

    def _report(self, stage: str, now: float, best: float | None) -> None:
        if self.progress is not None:
            bound = self.bound if self.reported is None else self.reported
            self.progress(Progress(stage, now - self.t0, self.model.all_motions, best, bound))

    def restart(
        self, k: int, time_limit: float = RESTART_TIME_S, *, short: bool = False
    ) -> tuple[Any, int] | None:
        """The ``k``-th restart's search result and seed, or ``None`` if it found nothing.

        Restarts of a ``short`` mission take :data:`RESTART_PLANNERS` by turns; the
        others are the plan's own planner along the corridor.
        """
        options = self.options
        seed = _derived_seed(options.seed, k)
        name, bias = RESTART_PLANNERS[(k - 1) % len(RESTART_PLANNERS)] if short else ("", None)
        opts = replace(
            options,
            seed=seed,
            time_limit=min(options.time_limit, time_limit),
            planner=name or options.planner,
            corridor_bias=options.corridor_bias if bias is None else bias,
        )
        try:
            found = self.search_fn(self.model, self.start_state, self.goal, opts, self.poll, **self.extra)
        except NoPathFound:
            return None
        return found, seed

    def candidate(self, found: Any, seed: int, iterations: int) -> _Candidate:
        """A search's result as a candidate, quickly shortcut on the tight lane's model."""
        tight = self.tight
        waypoints = list(found.waypoints)
        end = waypoints.pop() if found.straight_last else None
        first = (list(waypoints), end)
        if self.options.geometric and iterations:
            waypoints, end = shortcut(
                tight.model,
                tight,
                waypoints,
                end,
                np.random.default_rng(seed),
                iterations,
                self.options.optimize_time,
                repose=False,
            )
        return _Candidate(_path_length(tight.model, waypoints, end), (waypoints, end), first, found, seed)

    def polished(self, cand: _Candidate, iterations: int) -> _Candidate:
        """A candidate shortcut further on the tight lane's model, then its waypoints re-posed."""
        tight = self.tight
        waypoints, end = shortcut(
            tight.model,
            tight,
            list(cand.short[0]),
            cand.short[1],
            np.random.default_rng(_derived_seed(cand.seed, 0)),
            iterations,
            self.options.optimize_time,
        )
        return _Candidate(
            _path_length(tight.model, waypoints, end), (waypoints, end), cand.first, cand.found, cand.seed
        )

    def chosen(self, candidates: list[_Candidate]) -> tuple[Trajectory, Any] | None:
        """The shortest candidate path that passes the final check, driven; ``None`` if none passes.

        Each candidate offers two paths, its shortcut one and its own first
        solution, tried shortest first whichever candidate they come from. Each is
        re-rolled and re-checked whole, and driven. A shortcut can leave a turn too
        tight for a steering-rate-limited drive, or graze the map between samples;
        a drive that is not curvature-continuous is kept only if no path gives one.
        """
        model, options = self.model, self.options
        smooth = options.smooth_curvature and model.train.tractor.drive.max_curvature_rate is not None
        fallback: tuple[Smoothed, Any] | None = None
        # Shortest first, a candidate's own first solution among the others' shortcut paths:
        # when one shortcut path fails, the next shortest may be another candidate's.
        paths = [(c.length, 0, i, c.short) for i, c in enumerate(candidates)]
        paths += [(_path_length(model, *c.first), 1, i, c.first) for i, c in enumerate(candidates)]
        paths.sort(key=lambda p: p[:3])
        for _, _, i, (wps, end) in paths:
            cand = candidates[i]
            with self.clock.stage("verify"):
                poses, s, verified = _final(model, self.lane, wps, end, self.start_state, cand.found)
            if not verified:
                continue
            self._report("drive", time.perf_counter(), round(float(s[-1]), 3))
            with self.clock.stage("drive"):
                path = smoothed(model, self.goal, poses, s, options.smooth_curvature)
                if path.continuous or not smooth:
                    return timed(model, path), cand.found
            fallback = fallback or (path, cand.found)
        if fallback is None:
            return None
        with self.clock.stage("drive"):
            # Timed only now: a later path smoothed would have been preferred to it.
            return timed(model, fallback[0]), fallback[1]


def _path_length(model: MotionModel, waypoints: list[np.ndarray], end: np.ndarray | None) -> float:
    """Tractor length (m) of Dubins-joined waypoints and a straight leg to ``end``."""
    length = sum(model.length(a, b) for a, b in itertools.pairwise(waypoints))
    if end is not None:
        length += math.hypot(end[0] - waypoints[-1][0], end[1] - waypoints[-1][1])
    return length


def _cut_off(heuristics: HeuristicCache, grid_map: GridMap, radius: float, start: Start, goal: Goal) -> bool:
    """Whether no open cell within the goal's tolerance can be reached from the start's cell.

    Every valid axle position lies on an open cell of the eroded grid, so a
    start cut off from the whole goal disc cannot reach it, whatever the search.
    """
    from_start = heuristics.get(grid_map, radius, (start.x, start.y))
    reach = goal.tolerance_xy + from_start.cell * math.sqrt(2)
    span = np.linspace(-reach, reach, max(3, math.ceil(2 * reach / from_start.cell) + 1))
    gx, gy = np.meshgrid(goal.x + span, goal.y + span)
    near = np.hypot(gx - goal.x, gy - goal.y) <= reach
    return not any(math.isfinite(from_start.at(x, y)) for x, y in zip(gx[near], gy[near], strict=True))


def _corridor(
    heuristics: HeuristicCache,
    grid_map: GridMap,
    train: Train,
    options: PlanOptions,
    start: Start,
    goal: Goal,
    field: Field,
) -> np.ndarray:
    """The way round the obstacles the searches follow: (M, 3) ``[x, y, heading]``.

    The bound's ``field`` lets the axle's disc through cracks a little narrower
    than itself (its safe-side allowance), and its geodesic hugs the obstacles:
    on ``nav2-warehouse`` it ran through a 0.15 m crack between a wall and a
    rack, so the search was led to a place no body fits through. The guide is
    a field over the map eroded by half the tractor's width with no allowance,
    which keeps off obstacles where there is room (:func:`guide_field`). Where
    it cuts the start or the goal off (a goal close by a wall), the bound's
    field leads.
    """
    radius = max(_inscribed(train, options), train.tractor.body.width / 2 + options.clearance_m)
    way = heuristics.get(grid_map, radius, (goal.x, goal.y), guide=True).corridor(start.x, start.y)
    return way if len(way) else field.corridor(start.x, start.y)


def _derived_seed(seed: int, k: int) -> int:
    """The ``k``-th restart's seed: fixed by the plan's seed, so a seed still gives one plan."""
    return (seed * 1_000_003 + k * 7_919) % (2**31 - 2) + 1


def _inscribed(train: Train, options: PlanOptions) -> float:
    """Closest the tractor's axle centre can come to an obstacle (m): its body's inscribed radius."""
    body = train.tractor.body
    return min(body.front, body.rear, body.width / 2) + options.clearance_m


def _no_path(
    train: Train,
    inputs: dict,
    reason: str,
    t0: float,
    exc: NoPathFound | None = None,
    bound: float | None = None,
    explanation: Explanation | None = None,
    largest: float | None = None,
    narrowest: Narrowest | None = None,
) -> Plan:
    metrics: dict[str, Any] = {"planning_time_s": round(time.perf_counter() - t0, 4)}
    if bound is not None:
        metrics["lower_bound_m"] = bound
    metrics["stop_cause"] = exc.cause if exc is not None else "final_check_failed"
    if exc is not None and exc.motions is not None:
        metrics["motions_checked"] = exc.motions
    if exc is not None and exc.closest_m is not None:
        metrics["closest_approach_m"] = round(exc.closest_m, 4)
    return Plan(
        status="no_path",
        poses=np.zeros((0, train.n_vehicles, 3)),
        s=np.zeros(0),
        train=train,
        metrics=metrics,
        inputs=inputs,
        reason=reason,
        explanation=explanation,
        largest_feasible_clearance_m=largest,
        narrowest=narrowest,
    )


def _final(
    model: MotionModel,
    lane: GoalLane,
    waypoints: list[np.ndarray],
    end: np.ndarray | None,
    start_state: np.ndarray,
    found: Any,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Roll the whole path out from the start in one piece and check all of it once more."""
    if getattr(found, "trajectory", None) is not None:
        poses, s = found.trajectory
    else:
        points = [w[:3] for w in waypoints]
        if end is not None:
            points.append(np.concatenate([end[:3], [1.0]]))
        poses, s, _ = model.trajectory(points, start_state[3:])
    ok = goal_reached(lane.goal, model.state_of(poses[-1])) and model.verify(poses)
    return poses, s, ok


def _assemble(
    world: CollisionWorld,
    trajectory: Trajectory,
    inputs: dict,
    search_time: float,
    optimize_time: float,
    t0: float,
    motions: int,
) -> Plan:
    train = world.train
    poses, s = trajectory.poses, trajectory.s
    corners = body_corners(poses, train)  # the footprints' and the corridor's, computed once
    footprints, swept = swept_footprints(poses, train, corners)
    path_xy = extended_path(poses[:, 0], train)
    left, right = corridor_profile(poses, s, train, path_xy, corners)
    hitch = np.abs(wrap_angle(poses[:, :-1, 2] - poses[:, 1:, 2]))
    offtracking = tracking_errors(poses, path_xy).max(axis=0) if train.trailers else np.zeros(0)
    clearance = world.min_clearance(poses)
    metrics = {
        "length_m": round(float(s[-1]), 4),
        "planning_time_s": round(search_time, 4),
        "optimize_time_s": round(optimize_time, 4),
        "total_time_s": round(time.perf_counter() - t0, 4),
        "min_clearance_m": round(clearance, 4),
        "max_hitch_angle_rad": round(float(hitch.max(initial=0.0)), 4),
        "max_offtracking_m": [round(float(v), 4) for v in offtracking],
        "corridor_width_m": round(float(left.max() + right.max()), 4),
        "samples": len(s),
        "motions_checked": motions,
        "duration_s": round(float(trajectory.t[-1]), 3),
        "max_speed_mps": round(float(trajectory.v.max()), 4),
        "max_lateral_accel_mps2": round(float(trajectory.lateral_accel.max()), 4),
        "curvature_continuous": trajectory.continuous,
        "max_curvature_rate_per_m2": round(_steepest(trajectory.kappa, s), 4),
        **turning_metrics(poses[:, 0], s),
    }
    if trajectory.zone_limit is not None:
        # How much of the path a speed zone held the train below what it could do there.
        held = np.isfinite(trajectory.zone_limit)
        metrics["zone_slowed_m"] = round(float(np.diff(s)[held[1:] | held[:-1]].sum()), 3)
    return Plan(
        "solved",
        poses,
        s,
        train,
        footprints,
        swept,
        left,
        right,
        metrics,
        inputs,
        t=trajectory.t,
        v=trajectory.v,
        kappa=trajectory.kappa,
        zone_limit=trajectory.zone_limit,
    )


# Curvature (1/m) below which the tractor counts as driving straight, neither left nor right.
TURNING_CURVATURE = 0.05


def turning_metrics(tractor: np.ndarray, s: np.ndarray) -> dict[str, float]:
    """How much a path winds: turning-direction changes per 10 m, and the total heading change.

    Args:
        tractor: (K, 3) tractor poses (m, rad).
        s: (K,) arc length (m).

    Returns:
        ``turn_changes_per_10m``: left-to-right or right-to-left changes (a
        straight between two turns the same way is none) per 10 m of path;
        ``total_turning_rad``: the sum of absolute heading changes.

    >>> import numpy as np
    >>> a = np.linspace(0, np.pi / 2, 50)
    >>> left = np.column_stack([np.sin(a), 1 - np.cos(a), a])  # a quarter turn left ...
    >>> right = np.column_stack([2 - np.cos(a), 1 + np.sin(a), np.pi / 2 - a])  # ... then right
    >>> path = np.vstack([left, right[1:]])
    >>> s = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(path[:, :2], axis=0).T))])
    >>> m = turning_metrics(path, s)
    >>> round(m["total_turning_rad"], 3), round(float(m["turn_changes_per_10m"] * s[-1] / 10), 3)
    (3.142, 1.0)
    """
    dyaw = wrap_angle(np.diff(tractor[:, 2]))
    ds = np.diff(s)
    moving = ds > 1e-9
    side = np.sign(dyaw[moving]) * (np.abs(dyaw[moving]) > TURNING_CURVATURE * ds[moving])
    turns = side[side != 0]
    changes = int(np.count_nonzero(np.diff(turns))) if len(turns) > 1 else 0
    length = float(s[-1]) if len(s) else 0.0
    return {
        "turn_changes_per_10m": round(10.0 * changes / length, 4) if length > 0 else 0.0,
        "total_turning_rad": round(float(np.abs(dyaw).sum()), 4),
    }


def _steepest(kappa: np.ndarray, s: np.ndarray) -> float:
    """Largest ``|dkappa/ds|`` between samples (1/m²)."""
    ds = np.diff(s)
    real = ds > 1e-6  # a repeated sample says nothing about the rate
    if not real.any():
        return 0.0
    return float(np.max(np.abs(np.diff(kappa))[real] / ds[real]))


def _world(
    caches: PlanCaches | None, grid_map: GridMap, geometry: Any, train: Train, clearance: float
) -> CollisionWorld:
    if caches is not None:
        return caches.worlds.get(grid_map, geometry, train, clearance)
    return CollisionWorld(grid_map, geometry, train, clearance)


@dataclass(frozen=True, slots=True)
class _Lane:
    """A straight-train goal's lane: where the tractor enters it, its length and the bound through it (m)."""

    entry: tuple[float, float]
    length: float
    bound: float


def _goal_lane(
    heuristics: HeuristicCache,
    grid_map: GridMap,
    radius: float,
    train: Train,
    start: Start,
    goal: Goal,
    field: Field,
) -> _Lane | None:
    """A straight train's goal lane, if the goal needs one and the axle fits all along it."""
    length = lane_length(train)
    if not goal.straight_train or length <= 0:
        return None
    entry = lane_entry(goal.x, goal.y, goal.yaw, length)
    if not lane_free(field, (goal.x, goal.y), entry):
        return None
    to_entry = heuristics.get(grid_map, radius, entry)
    bound = lane_bound(to_entry, (start.x, start.y), entry, length, goal.tolerance_xy)
    return _Lane(entry, length, round(bound, 4))


def _lane_words(goal: Goal, lane: _Lane) -> str:
    heading = compass(goal.yaw)
    behind = compass(goal.yaw + math.pi)
    return (
        f"the goal needs {lane.length:.1f} m of straight lane heading {goal.yaw:.2f} rad ({heading}) "
        f"behind it; its entry at ({lane.entry[0]:.1f}, {lane.entry[1]:.1f}) can be entered only "
        f"heading {heading}, from the {behind}"
    )


def _detour(
    grid_map: GridMap,
    train: Train,
    goal: Goal,
    lane: _Lane | None,
    field: Field,
    start: Start,
    result: Plan,
    lower: float,
) -> Explanation:
    """Why a solved plan is over DETOUR_RATIO times its bound: the goal's lane, or a turn too tight."""
    ratio = result.metrics["length_m"] / lower
    tractor = result.poses[:, 0, :2]
    if lane is not None:
        near = nearest_obstacle(grid_map, *lane.entry)
        by = f", by {near!r}" if near else ""
        return Explanation(
            "goal_lane",
            f"{_lane_words(goal, lane)}, so the train loops to enter it{by} ({ratio:.2f}x the lower bound)",
            lane.entry[0],
            lane.entry[1],
        )
    # Where the path strays farthest from the shortest way round the obstacles: the place a
    # train too long for the short way's turn leaves it.
    way = field.corridor(start.x, start.y)
    if len(way):
        gap = np.min(
            np.hypot(tractor[:, None, 0] - way[None, :, 0], tractor[:, None, 1] - way[None, :, 1]), axis=1
        )
        x, y = (float(v) for v in tractor[int(np.argmax(gap))])
    else:
        x, y = goal.x, goal.y
    near = nearest_obstacle(grid_map, x, y)
    what = f" by {near!r}" if near else ""
    return Explanation(
        "detour",
        f"the path is {ratio:.2f}x the lower bound: the shortest way round the obstacles has a turn{what} "
        f"too tight for the {train.length:.1f} m train, which goes another way, farthest from it at "
        f"({x:.1f}, {y:.1f})",
        x,
        y,
    )


def _search_failed(exc: NoPathFound, goal: Goal, options: PlanOptions, lane: _Lane | None) -> Explanation:
    """Why the search found nothing: cancelled, or the time limit (with the goal's lane, if it has one)."""
    if exc.cause == "cancelled":
        return Explanation("cancelled", "the plan was cancelled before a path was found", goal.x, goal.y)
    closest = (
        f"; the tractor came within {exc.closest_m:.2f} m of the goal" if exc.closest_m is not None else ""
    )
    if lane is not None:
        return Explanation(
            "goal_lane",
            f"{_lane_words(goal, lane)}; no way into it was found within {options.time_limit:g} s{closest}",
            lane.entry[0],
            lane.entry[1],
        )
    return Explanation(
        "time_limit", f"no path was found within {options.time_limit:g} s{closest}", goal.x, goal.y
    )


def _blocked_lane(world: CollisionWorld, goal: Goal) -> Explanation | None:
    """Why no approach can leave the train straight at the goal, if none can.

    A straight train has driven in: its last trailer's axle moves only along its
    heading, so it came from behind, and a train turns no tighter than its
    planning radius, so the last turn ended at least that far back. If for every
    pose within the goal's tolerances (the tractor on the goal, ahead, behind and
    to each side of it, the heading turned either way) the straight train set
    back by the planning radius hits the map, no forward drive reaches the goal,
    and the search need not run its time limit to find that out.
    """
    train = world.train
    tol, turn, room = goal.tolerance_xy, goal.tolerance_yaw, train.planning_radius
    u = np.array([math.cos(goal.yaw), math.sin(goal.yaw)])
    n = np.array([-u[1], u[0]])
    poses = []
    for along, side in ((0.0, 0.0), (tol, 0.0), (-tol, 0.0), (0.0, tol), (0.0, -tol)):
        for dyaw in (0.0, -turn, turn):
            yaw = goal.yaw + dyaw
            at = np.array([goal.x, goal.y]) + along * u + side * n
            back = at - room * np.array([math.cos(yaw), math.sin(yaw)])
            poses.append(_pose(np.array([back[0], back[1], yaw] + [yaw] * len(train.trailers)), train))
    stack = np.stack(poses)
    if not world.map_hits(stack).any(axis=1).all():
        return None
    from trailerplan.planner.diagnose import describe_map_hit

    back_pose = stack[0]  # the goal pose itself, set back
    vehicle = world.first_bad_vehicle(back_pose)
    name = "the tractor" if vehicle == 0 else f"trailer {vehicle}"
    what = describe_map_hit(world.map, train, back_pose, vehicle, world.clearance, say_bounds=False)
    x, y = (float(v) for v in back_pose[vehicle, :2])
    return Explanation(
        "kinematic",
        f"no forward approach leaves the train straight at the goal: it must drive in straight for at "
        f"least its turning radius ({room:.2f} m), but set back that far {name} {what} (margin "
        f"{world.clearance:g} m), from every pose within the goal's tolerances",
        x,
        y,
    )


@dataclass(frozen=True, slots=True, eq=False)
class _Attempt:
    """What a search at a smaller margin needs of the plan that failed."""

    grid_map: GridMap
    geometry: Any
    train: Train
    start: Start
    goal: Goal
    options: PlanOptions
    heuristics: HeuristicCache
    caches: PlanCaches | None
    should_stop: Callable[[], bool]


# The share of a plan's time limit the searches at smaller margins may take after it failed.
FALLBACK_SHARE = 0.5
# Margins below this (m) are not tried apart from 0: the next halving would be it.
SMALLEST_MARGIN_M = 0.01


def _margins(asked: float) -> list[float]:
    """The margins to try after ``asked`` failed: halved down to :data:`SMALLEST_MARGIN_M`, then 0.

    >>> _margins(0.1)
    [0.05, 0.025, 0.0125, 0.0]
    """
    out = []
    m = asked / 2
    while m >= SMALLEST_MARGIN_M:
        out.append(round(m, 4))
        m /= 2
    return [*out, 0.0] if asked > 0 else []


def _fallback(
    attempt: _Attempt,
    exc: NoPathFound,
    reason: str,
    inputs: dict,
    t0: float,
    bound: float | None,
    explanation: Explanation,
) -> Plan:
    """The no-path answer, with the largest smaller margin a search finds a path with.

    Tried only after the asked margin failed, largest first, the first found wins;
    the tries share :data:`FALLBACK_SHARE` of the plan's time limit, so a hopeless
    plan answers within about 1.5 times its limit. A cancelled plan tries nothing.
    """
    train, options = attempt.train, attempt.options
    if exc.cause not in ("time_limit", "search_failed", "unreachable") or attempt.should_stop():
        return _no_path(train, inputs, reason, t0, exc, bound, explanation)
    deadline = time.perf_counter() + FALLBACK_SHARE * options.time_limit
    for margin in _margins(options.clearance_m):
        left = deadline - time.perf_counter()
        if left <= 0 or attempt.should_stop():
            break
        found = _try_margin(attempt, margin, left)
        if found is None:
            continue
        narrowest = found
        explanation = Explanation(
            "clearance",
            f"no path keeps {options.clearance_m:g} m from every obstacle; one keeps {margin:g} m "
            f"(clearance_m {margin:g}); its narrowest place is at ({narrowest.x:.1f}, {narrowest.y:.1f}), "
            f"{narrowest.clearance_m:.3f} m from the map",
            narrowest.x,
            narrowest.y,
        )
        return _no_path(train, inputs, reason, t0, exc, bound, explanation, margin, narrowest)
    return _no_path(train, inputs, reason, t0, exc, bound, explanation)


def _try_margin(attempt: _Attempt, margin: float, budget: float) -> Narrowest | None:
    """A first search at ``margin`` within ``budget`` s: the narrowest place of its path, or ``None``."""
    grid_map, train, start, goal = attempt.grid_map, attempt.train, attempt.start, attempt.goal
    options = replace(attempt.options, clearance_m=margin, time_limit=budget)
    world = _world(attempt.caches, grid_map, attempt.geometry, train, margin)
    model = MotionModel(world, options.collision_resolution)
    start_state = _start_state(start, train)
    radius = _inscribed(train, options)
    field = attempt.heuristics.get(grid_map, radius, (goal.x, goal.y))
    if not math.isfinite(field.at(start.x, start.y)):
        return None
    model.field = field
    if options.geometric:
        search_fn: Callable[..., Any] = search
        extra = {"corridor": _corridor(attempt.heuristics, grid_map, train, options, start, goal, field)}
    else:
        from trailerplan.planner.baseline import control_search

        search_fn, extra = control_search, {}
    model.warm_up(start_state)
    first = replace(options, corridor_bias=options.corridor_bias * FIRST_GUIDANCE)
    try:
        found = search_fn(model, start_state, goal, first, attempt.should_stop, **extra)
    except NoPathFound:
        return None
    poses, _, ok = _final(
        model,
        GoalLane(model, goal),
        list(found.waypoints[:-1] if found.straight_last else found.waypoints),
        found.waypoints[-1] if found.straight_last else None,
        start_state,
        found,
    )
    if not ok:
        return None
    # Measured against the bare map: the margin this path allows where it is narrowest.
    bare = _world(attempt.caches, grid_map, attempt.geometry, train, 0.0)
    gaps = bare.clearance_of(poses[::4])
    k = int(np.argmin(gaps))
    x, y = (float(v) for v in poses[::4][k, 0, :2])
    return Narrowest(x, y, float(gaps[k]))
