"""The search: OMPL over the tractor's pose and the trailer headings.

The state space is Dubins (the tractor, forward only, at the train's planning
radius) times one SO2 per trailer. The trailer angles of a sampled state mean
nothing: the motion validator rolls the chain out along the Dubins curve from
the tree state and *writes* the headings it arrives with into the new state,
so every tree state holds headings the train can really have there. Only
planners that grow one tree from the start and never rewire it are offered
(RRT, KPIECE1): a goal tree or a rewired parent would hold headings no rollout
produced.

The goal is an approach lane: a state counts as arrived when driving straight
on from it reaches the goal pose within tolerance, that straight remainder is
collision-free and, for ``straight_train``, leaves every hitch angle within
tolerance. The remainder becomes the path's last leg.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import ompl.base as ob
import ompl.geometric as og
import ompl.util as ou

from trailerplan.errors import NoPathFound, PlanningTimeout
from trailerplan.kinematics.rollout import chain_positions, wrap_angle
from trailerplan.planner.motion import MotionModel
from trailerplan.planner.problem import Goal, PlanOptions

__all__ = ["GoalLane", "SearchResult", "build_space", "run_solve", "search", "xy_projection"]

_TRAILER_WEIGHT = 0.1
SHOT_EVERY = 2  # every other candidate state tries a shot


@dataclass(frozen=True, slots=True)
class SearchResult:
    """Waypoints (each (3+N,) tractor pose + trailer headings) from start to goal.

    ``straight_last`` says the last waypoint is reached by driving straight
    (the goal lane's remainder). Control planners, whose paths are not Dubins
    curves, hand over their rolled-out ``trajectory`` (poses, s) instead.
    """

    waypoints: tuple[np.ndarray, ...]
    straight_last: bool
    time_s: float
    motions: int
    trajectory: tuple[np.ndarray, np.ndarray] | None = None


class GoalLane:
    """The goal test shared by the search, the shortcutting and the final check."""

    def __init__(self, model: MotionModel, goal: Goal):
        self.model = model
        self.goal = goal
        train = model.train
        self.lane = (2.0 if goal.straight_train else 1.0) * train.length
        self._u = np.array([math.cos(goal.yaw), math.sin(goal.yaw)])
        self._u_xy = (float(self._u[0]), float(self._u[1]))
        self._g = np.array([goal.x, goal.y])
        self.closest_m = math.inf
        self.lane_tries = 0

    def note(self, state: np.ndarray) -> None:
        """Remember how close a reached tractor pose came to the goal (for the no-path reason)."""
        g = self.goal
        self.closest_m = min(self.closest_m, math.hypot(g.x - float(state[0]), g.y - float(state[1])))

    def coarse_distance(self, state: np.ndarray) -> float:
        """Distance of a state from the lane (0 on it within tolerance), cheap.

        In Python floats: it runs for every state the search adds, and numpy's per-call
        cost on two-element arrays was most of its time.
        """
        g = self.goal
        rx, ry = g.x - float(state[0]), g.y - float(state[1])
        ux, uy = self._u_xy
        along = rx * ux + ry * uy
        lateral = abs(rx * uy - ry * ux)
        out_of_lane = max(0.0, -along, along - self.lane)
        yaw_err = abs((float(state[2]) - g.yaw + math.pi) % (2 * math.pi) - math.pi)
        return max(0.0, math.hypot(lateral, out_of_lane) - g.tolerance_xy) + max(
            0.0, yaw_err - g.tolerance_yaw
        )

    def remainder(self, state: np.ndarray) -> tuple[bool, float, np.ndarray]:
        """Whether the state arrives, the straight distance still to drive, and the end state.

        Returns:
            ``(arrives, distance, end_state)``.
        """
        g = self.goal
        if self.coarse_distance(state) > 0:
            return False, 0.0, state
        self.lane_tries += 1
        heading = np.array([math.cos(state[2]), math.sin(state[2])])
        rel = self._g - state[:2]
        ahead = float(rel @ heading)
        miss = abs(float(rel[0] * heading[1] - rel[1] * heading[0]))
        if miss > g.tolerance_xy:
            return False, 0.0, state
        # Stop where the axle passes nearest the goal, but never drive backwards.
        ahead = max(0.0, ahead)
        if ahead > 1e-6:
            poses = self.model.roll(self.model.straight(state[:3], ahead), state[3:])
            if not self.model.valid(poses):
                return False, ahead, state
            end = self.model.state_of(poses[-1])
        else:
            end = state
        if math.hypot(*(end[:2] - self._g)) > g.tolerance_xy:
            return False, ahead, end
        if g.straight_train and len(end) > 3:
            hitch = np.abs(wrap_angle(np.diff(end[2:])))
            if hitch.max() > g.straight_tolerance:
                return False, ahead, end
        return True, ahead, end


def build_space(model: MotionModel, n: int) -> ob.CompoundStateSpace:
    """Dubins (tractor, the map's extent) times one SO2 per trailer."""
    space = ob.CompoundStateSpace()
    dubins = ob.DubinsStateSpace(model.radius)
    xmin, ymin, xmax, ymax = model.world.map.extent
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0, xmin)
    bounds.setLow(1, ymin)
    bounds.setHigh(0, xmax)
    bounds.setHigh(1, ymax)
    dubins.setBounds(bounds)
    space.addSubspace(dubins, 1.0)
    for _ in range(n):
        space.addSubspace(ob.SO2StateSpace(), _TRAILER_WEIGHT)
    space.setup()
    return space


def search(
    model: MotionModel,
    start: np.ndarray,
    goal: Goal,
    options: PlanOptions,
    should_stop: Callable[[], bool] = lambda: False,
    corridor: np.ndarray | None = None,
) -> SearchResult:
    """Find a first path from a full start state to the goal lane.

    Args:
        model: Motions for this train on this map.
        start: (3+N,) tractor pose and trailer headings, already checked valid.
        goal: The goal (already checked).
        options: Planner name, seed, limits.
        should_stop: Polled during the search; ``True`` cancels it.
        corridor: (M, 3) ``[x, y, heading]`` along the obstacle heuristic's
            geodesic; ``options.corridor_bias`` of the samples are drawn near it.

    Raises:
        PlanningTimeout: the time limit passed without a solution.
        NoPathFound: the search was cancelled or gave up.
    """
    n = len(start) - 3
    ou.setLogLevel(ou.LOG_NONE)
    # Re-seeding OMPL's generator before anything allocates a sampler makes runs repeatable.
    ou.RNG.setSeed(options.seed)
    rng = np.random.default_rng(options.seed)
    space = build_space(model, n)
    si = ob.SpaceInformation(space)
    dim = 3 + n
    get = space.getValueAddressAtIndex
    lane = GoalLane(model, goal)

    def read(state: ob.State) -> np.ndarray:
        return np.array([get(state, i) for i in range(dim)])

    class Validity(ob.StateValidityChecker):
        def isValid(self, state: ob.State) -> bool:
            vec = read(state)
            return bool(model.world.valid(chain_positions(vec[:3], vec[3:], model.train)[None])[0])

    shooter = _GoalShot(model, lane, options.goal_shot_range)

    class Motions(ob.MotionValidator):
        def checkMotion(self, s1: ob.State, s2: ob.State) -> bool:
            a, b = read(s1), read(s2)
            ok, poses = model.motion(a, b)
            if ok:
                reached = model.state_of(poses[-1])
                lane.note(reached)
                arrived = shooter.shoot(reached)
                space.copyFromReals(s2, (reached if arrived is None else arrived).tolist())
            return ok

    arrivals: dict[tuple[float, ...], tuple[float, np.ndarray]] = {}
    guide = corridor if corridor is not None and len(corridor) and options.corridor_bias > 0 else None
    share = options.corridor_bias / (options.corridor_bias + options.goal_bias) if guide is not None else 0.0
    target = _goal_region(si, space, lane, read, rng, n, arrivals, guide, share)
    si.setStateValidityChecker(Validity(si))
    si.setMotionValidator(Motions(si))
    si.setup()
    pdef = ob.ProblemDefinition(si)
    st = si.allocState()
    space.copyFromReals(st, [float(v) for v in start])
    pdef.addStartState(st)
    pdef.setGoal(target)
    result = _solve_geometric(model, si, space, pdef, options, should_stop, lane, read, arrivals)
    return shooter.expand(result)


class _GoalShot:
    """Analytic expansion: from a new tree state near the goal, try one Dubins curve to the lane.

    When it works, the tree state is replaced by the arrived state (so OMPL's
    goal test ends the search) and the state it passed through is remembered,
    to be put back into the path.
    """

    def __init__(self, model: MotionModel, lane: GoalLane, reach: float):
        self.model = model
        self.lane = lane
        self.reach = reach
        g = lane.goal
        # A straight train needs room to straighten: aim at the lane, not its end.
        back = min(lane.lane, 1.5 * model.train.length) if g.straight_train else 0.0
        self.target = np.array([g.x - back * math.cos(g.yaw), g.y - back * math.sin(g.yaw), g.yaw])
        self.via: dict[tuple[float, ...], np.ndarray] = {}
        self._count = 0

    @staticmethod
    def key(state: np.ndarray) -> tuple[float, ...]:
        return tuple(np.round(state, 9).tolist())

    def shoot(self, state: np.ndarray) -> np.ndarray | None:
        if self.reach <= 0:
            return None
        # A Dubins curve is never shorter than the straight line: most states are out of
        # reach by that alone, without the curve's length.
        t = self.target
        if math.hypot(float(state[0]) - t[0], float(state[1]) - t[1]) > self.reach:
            return None
        if self.model.length(state, self.target) > self.reach:
            return None
        self._count += 1
        if self._count % SHOT_EVERY:  # shots are long motions: not from every state
            return None
        ok, poses = self.model.motion(state, self.target)
        if not ok:
            return None
        end = self.model.state_of(poses[-1])
        if not self.lane.remainder(end)[0]:
            return None
        self.via[self.key(end)] = state
        return end

    def expand(self, result: SearchResult) -> SearchResult:
        states: list[np.ndarray] = []
        for st in result.waypoints:
            via = self.via.get(self.key(st))
            if via is not None:
                states.append(via)
            states.append(st)
        return SearchResult(
            tuple(states), result.straight_last, result.time_s, result.motions, result.trajectory
        )


def _goal_region(
    si: ob.SpaceInformation,
    space: ob.StateSpace,
    lane: GoalLane,
    read: Callable[[ob.State], np.ndarray],
    rng: np.random.Generator,
    n: int,
    arrivals: dict[tuple[float, ...], tuple[float, np.ndarray]],
    guide: np.ndarray | None = None,
    share: float = 0.0,
) -> ob.GoalSampleableRegion:
    """OMPL goal over the lane; remembers each arriving state's straight remainder.

    Its samples steer RRT's goal-biased extensions: ``share`` of them are points
    of the ``guide`` corridor (scattered by about half a metre and 0.3 rad), the
    rest lie on the goal's lane. The binding exposes no state-sampler hook, and
    this is the same bias through the door RRT already opens.
    """
    goal = lane.goal

    class Target(ob.GoalSampleableRegion):
        def distanceGoal(self, state: ob.State) -> float:
            vec = read(state)
            coarse = lane.coarse_distance(vec)
            if coarse > 0:
                return coarse + 1e-3
            arrives, ahead, end = lane.remainder(vec)
            if arrives:
                arrivals[tuple(vec.tolist())] = (ahead, end)
                return 0.0
            return 1e-3

        def sampleGoal(self, state: ob.State) -> None:
            if guide is not None and rng.random() < share:
                p = guide[rng.integers(len(guide))]
                yaw = float(p[2] + rng.normal(0.0, 0.3))
                pose = [float(p[0] + rng.normal(0.0, 0.5)), float(p[1] + rng.normal(0.0, 0.5)), yaw]
                space.copyFromReals(state, pose + [yaw] * n)
                space.enforceBounds(state)
                return
            back = rng.uniform(0.0, lane.lane)
            pose = [
                goal.x - back * math.cos(goal.yaw),
                goal.y - back * math.sin(goal.yaw),
                goal.yaw,
            ]
            space.copyFromReals(state, pose + [goal.yaw] * n)

        def maxSampleCount(self) -> int:
            return 1 << 30

    target = Target(si)
    target.setThreshold(1e-9)
    return target


def _solve_geometric(
    model: MotionModel,
    si: ob.SpaceInformation,
    space: ob.StateSpace,
    pdef: ob.ProblemDefinition,
    options: PlanOptions,
    should_stop: Callable[[], bool],
    lane: GoalLane,
    read: Callable[[ob.State], np.ndarray],
    arrivals: dict[tuple[float, ...], tuple[float, np.ndarray]],
) -> SearchResult:
    if options.planner == "rrt":
        planner = og.RRT(si)
        planner.setRange(options.motion_range)
        planner.setGoalBias(min(1.0, options.goal_bias + options.corridor_bias))
    elif options.planner == "kpiece":
        planner = og.KPIECE1(si)
        planner.setRange(options.motion_range)
        planner.setGoalBias(min(1.0, options.goal_bias + options.corridor_bias))
        space.registerDefaultProjection(xy_projection(space))
    else:  # pragma: no cover - control planners go through planner.baseline
        raise ValueError(options.planner)
    planner.setProblemDefinition(pdef)
    planner.setup()

    motions_before = model.motions_checked
    elapsed = run_solve(
        planner, pdef, options, should_stop, lambda: model.motions_checked - motions_before, lane
    )
    motions = model.motions_checked - motions_before
    path = pdef.getSolutionPath()
    states = [read(path.getState(i)) for i in range(path.getStateCount())]
    key = tuple(states[-1].tolist())
    if key not in arrivals:
        arrives, ahead, end = lane.remainder(states[-1])
        if not arrives:  # pragma: no cover - OMPL only reports states the goal accepted
            raise NoPathFound("the search ended on a state the goal does not accept")
        arrivals[key] = (ahead, end)
    ahead, end = arrivals[key]
    straight_leg = ahead > 1e-6
    if straight_leg:
        states.append(end)
    return SearchResult(tuple(states), straight_leg, elapsed, motions)


def run_solve(
    planner: ob.Planner,
    pdef: ob.ProblemDefinition,
    options: PlanOptions,
    should_stop: Callable[[], bool],
    tried: Callable[[], int],
    lane: GoalLane | None = None,
) -> float:
    """Solve until an exact solution, the time limit or a cancel; returns the seconds taken.

    Raises:
        PlanningTimeout: the time limit passed without a solution.
        NoPathFound: ``should_stop`` cancelled the search.
    """
    t0 = time.perf_counter()
    deadline = t0 + options.time_limit
    stopped = {"cancel": False}

    def done() -> bool:
        if should_stop():
            stopped["cancel"] = True
            return True
        return time.perf_counter() > deadline

    # Polled by the planner's own loop: the periodic form evaluates the callable on
    # another thread, which deadlocks on the GIL when the solve ends.
    planner.solve(ob.PlannerTerminationCondition(done))
    elapsed = time.perf_counter() - t0
    if not pdef.hasExactSolution():
        motions = tried()
        closest = lane.closest_m if lane is not None and math.isfinite(lane.closest_m) else None
        if stopped["cancel"]:
            raise NoPathFound(
                f"planning was cancelled after {elapsed:.2f} s",
                cause="cancelled",
                motions=motions,
                closest_m=closest,
            )
        parts = [f"no path within the time limit of {options.time_limit:g} s", f"{motions} motions tried"]
        if closest is not None:
            parts.append(f"closest approach {closest:.2f} m from the goal")
        if lane is not None and lane.lane_tries:
            parts.append(
                f"{lane.lane_tries} states reached the goal's approach lane but its straight "
                "remainder was blocked or left the train bent"
            )
        elif closest is not None and lane is not None and closest <= lane.lane:
            parts.append("no state lined up with the goal's approach lane")
        raise PlanningTimeout("; ".join(parts), cause="time_limit", motions=motions, closest_m=closest)
    return elapsed


def xy_projection(space: ob.CompoundStateSpace) -> ob.ProjectionEvaluator:
    """KPIECE's grid: the Dubins subspace's own (x, y) projection.

    OMPL's evaluator, not a Python subclass: a Python projection held by the
    space it reads would be a reference cycle through C++ that never frees.
    """
    return ob.SubspaceProjectionEvaluator(space, 0)
