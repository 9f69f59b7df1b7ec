"""The baseline: OMPL control planners driving the tractor with random curvature controls.

What DESIGN §4 measured as the way to beat: the tractor drives forward at a
constant speed with a random curvature within its limit for a random number
of propagation steps; the trailers are rolled out along every propagated arc
and each step's end state is checked for the whole train. The path it finds
is then rolled out densely and checked again like any other plan.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import ompl.base as ob
import ompl.control as oc
import ompl.util as ou

from trailerplan.errors import NoPathFound
from trailerplan.kinematics.path import Arc, Line, sample_segments
from trailerplan.kinematics.rollout import chain_positions, rollout
from trailerplan.planner.motion import MotionModel
from trailerplan.planner.problem import Goal, PlanOptions
from trailerplan.planner.search import (
    GoalLane,
    SearchResult,
    _goal_region,
    build_space,
    run_solve,
    xy_projection,
)

__all__ = ["PROPAGATION_STEP", "control_search"]

PROPAGATION_STEP = 0.2  # metres of tractor travel per propagation step


def _arc(state: np.ndarray, curvature: float, length: float, spacing: float) -> np.ndarray:
    seg = (
        Line(length)
        if abs(curvature) < 1e-9
        else Arc(1.0 / abs(curvature), math.copysign(length * abs(curvature), curvature))
    )
    poses, _ = sample_segments([seg], tuple(float(v) for v in state[:3]), spacing)
    return poses


def control_search(
    model: MotionModel,
    start: np.ndarray,
    goal: Goal,
    options: PlanOptions,
    should_stop: Callable[[], bool] = lambda: False,
) -> SearchResult:
    """Search with ``control-rrt`` or ``control-kpiece`` (random controls).

    Raises:
        PlanningTimeout: no solution within the time limit.
        NoPathFound: cancelled.
    """
    n = len(start) - 3
    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(options.seed)
    rng = np.random.default_rng(options.seed)
    space = build_space(model, n)
    kmax = 1.0 / model.radius
    cspace = oc.RealVectorControlSpace(space, 1)
    cb = ob.RealVectorBounds(1)
    cb.setLow(-kmax)
    cb.setHigh(kmax)
    cspace.setBounds(cb)
    si = oc.SpaceInformation(space, cspace)
    get = space.getValueAddressAtIndex
    dim = 3 + n

    def read(state: ob.State) -> np.ndarray:
        return np.array([get(state, i) for i in range(dim)])

    def propagate(s: ob.State, control: oc.Control, duration: float, out: ob.State) -> None:
        # Only the step's end state matters here; rollout() sub-steps for accuracy.
        vec = read(s)
        tractor = _arc(vec, cspace.getValueAddressAtIndex(control, 0), duration, duration)
        poses = rollout(tractor, model.train, vec[3:], model.rollout_step)
        space.copyFromReals(out, model.state_of(poses[-1]).tolist())

    class Validity(ob.StateValidityChecker):
        def isValid(self, state: ob.State) -> bool:
            vec = read(state)
            return bool(model.world.valid(chain_positions(vec[:3], vec[3:], model.train)[None])[0])

    si.setStatePropagator(propagate)
    si.setStateValidityChecker(Validity(si))
    si.setPropagationStepSize(PROPAGATION_STEP)
    si.setMinMaxControlDuration(1, 10)
    si.setup()
    lane = GoalLane(model, goal)
    arrivals: dict[tuple[float, ...], tuple[float, np.ndarray]] = {}
    pdef = ob.ProblemDefinition(si)
    st = si.allocState()
    space.copyFromReals(st, [float(v) for v in start])
    pdef.addStartState(st)
    pdef.setGoal(_goal_region(si, space, lane, read, rng, n, arrivals))
    if options.planner == "control-rrt":
        planner = oc.RRT(si)
        planner.setGoalBias(options.goal_bias)
    else:
        planner = oc.KPIECE1(si)
        space.registerDefaultProjection(xy_projection(space))
    planner.setProblemDefinition(pdef)
    planner.setup()
    elapsed = run_solve(planner, pdef, options, should_stop, lambda: 0)
    path = pdef.getSolutionPath()
    # Re-drive the controls densely from the start, then the lane's straight remainder.
    pieces = [start[None, :3]]
    for i in range(path.getControlCount()):
        k = cspace.getValueAddressAtIndex(path.getControl(i), 0)
        pieces.append(_arc(np.r_[pieces[-1][-1]], k, path.getControlDuration(i), model.spacing)[1:])
    tractor = np.concatenate(pieces)
    poses = model.roll(tractor, start[3:])
    last = model.state_of(poses[-1])
    arrives, ahead, _ = lane.remainder(last)
    if not arrives:
        raise NoPathFound("the control path does not reach the goal when driven densely")
    if ahead > 1e-6:
        leg = model.roll(model.straight(last[:3], ahead), last[3:])
        poses = np.concatenate([poses, leg[1:]])
    step = np.hypot(*np.diff(poses[:, 0, :2], axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(step)])
    return SearchResult((start, last), False, elapsed, 0, trajectory=(poses, s))
