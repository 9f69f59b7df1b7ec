"""Plans on the real maps, checked by re-deriving them (tests/checks.py)."""

import math
import time

import numpy as np
import pytest

from tests.checks import check_plan
from tests.scenes import (
    HOPELESS_GOAL,
    TRACTOR,
    WALLED_GOAL,
    WALLED_ROOM,
    WALLED_START,
    benchmark_train,
    make_train,
    tractor_in_hall,
)
from trailerplan.errors import GoalInCollision, InvalidRequestError, StartInCollision
from trailerplan.kinematics.train import train_from_mapping
from trailerplan.maps.bundled import load_map
from trailerplan.maps.layout import layout_from_geojson
from trailerplan.planner.plan import _Anytime, _Candidate, _path_length, plan
from trailerplan.planner.problem import Goal, PlanOptions, Start
from trailerplan.planner.search import GoalLane, SearchResult

# demo-warehouse: from the dock area, left into the cross aisle between the rack blocks.
DEMO = (Start(6.0, 4.0, 0.0), Goal(19.75, 19.5, math.pi / 2))
# nav2-warehouse: from the lower corridor up the aisle between the first two racks.
WAREHOUSE = (Start(6.0, -23.3, 0.0), Goal(-5.5, -8.0, math.pi / 2))


@pytest.mark.parametrize(
    ("hitch", "planner"),
    [
        ("off_axle", "rrt"),
        ("on_axle", "rrt"),
        ("three_point", "rrt"),
        ("off_axle", "kpiece"),
        ("on_axle", "kpiece"),
    ],
)
def test_plans_are_collision_free_and_consistent(hitch, planner, geometry_cache, truths):
    train = make_train(hitch, n=3, link=0.5, max_hitch_angle=1.3)
    m = load_map("demo-warehouse")
    start, goal = DEMO
    result = plan(
        m, train, start, goal, PlanOptions(seed=4, planner=planner, time_limit=15), cache=geometry_cache
    )
    assert result.solved, result.reason
    assert check_plan(truths("demo-warehouse"), result, goal) == []
    assert result.metrics["length_m"] >= math.hypot(goal.x - start.x, goal.y - start.y)
    assert result.poses.shape[1:] == (4, 3)


@pytest.mark.parametrize("straight", [False, True])
def test_benchmark_train_on_nav2_warehouse(straight, geometry_cache, truths):
    start, goal = WAREHOUSE
    goal = Goal(goal.x, goal.y, goal.yaw, straight_train=straight)
    result = plan(
        load_map("nav2-warehouse"), benchmark_train(), start, goal, PlanOptions(seed=5), cache=geometry_cache
    )
    assert result.solved, result.reason
    assert check_plan(truths("nav2-warehouse"), result, goal) == []
    if straight:
        final = result.poses[-1, :, 2]
        assert np.abs(np.diff(final)).max() <= goal.straight_tolerance + 1e-9
    m = result.metrics
    assert m["corridor_width_m"] >= 0.6  # at least the train's width
    assert m["min_clearance_m"] >= 0
    assert len(m["max_offtracking_m"]) == 3


def test_same_seed_same_plan(geometry_cache):
    m = load_map("demo-warehouse")
    start, goal = DEMO
    runs = [
        plan(m, benchmark_train(), start, goal, PlanOptions(seed=s), cache=geometry_cache)
        for s in (11, 11, 12)
    ]
    assert all(r.solved for r in runs)
    np.testing.assert_array_equal(runs[0].poses, runs[1].poses)
    assert runs[0].poses.shape != runs[2].poses.shape or not np.array_equal(runs[0].poses, runs[2].poses)


def test_differential_tractor_turns_in_place(geometry_cache, truths):
    train = make_train(
        "on_axle", n=2, link=0.8, tractor={"kind": "differential", "front": 0.5, "rear": 0.3, "width": 0.6}
    )
    m = load_map("demo-warehouse")
    # A U-turn in the 4.5 m main aisle.
    start, goal = Start(12.0, 8.2, 0.0), Goal(9.0, 8.2, math.pi)
    result = plan(m, train, start, goal, PlanOptions(seed=2), cache=geometry_cache)
    assert result.solved, result.reason
    assert check_plan(truths("demo-warehouse"), result, goal) == []


def test_tractor_alone_plans(geometry_cache, truths):

    train = train_from_mapping({"tractor": TRACTOR, "trailers": []})
    start, goal = DEMO
    result = plan(load_map("demo-warehouse"), train, start, goal, PlanOptions(seed=2), cache=geometry_cache)
    assert result.solved, result.reason
    assert result.poses.shape[1:] == (1, 3)
    assert result.metrics["max_offtracking_m"] == []
    assert check_plan(truths("demo-warehouse"), result, goal) == []


def test_clearance_margin_is_kept(geometry_cache, truths):
    start, goal = DEMO
    result = plan(
        load_map("demo-warehouse"),
        benchmark_train(),
        start,
        goal,
        PlanOptions(seed=4, clearance_m=0.3),
        cache=geometry_cache,
    )
    assert result.solved, result.reason
    assert check_plan(truths("demo-warehouse"), result, goal, clearance=0.3) == []


def test_start_in_collision_names_vehicle(geometry_cache):
    m = load_map("demo-warehouse")
    # Tractor in the aisle, but its train extends back into rack A's west end at x < 18.
    with pytest.raises(StartInCollision) as info:
        plan(m, benchmark_train(), Start(19.0, 11.0, 0.0), DEMO[1], cache=geometry_cache)
    assert info.value.vehicle is not None and info.value.vehicle >= 1
    assert f"vehicle {info.value.vehicle}" in str(info.value)
    with pytest.raises(StartInCollision, match="vehicle 0 \\(tractor\\)"):
        plan(m, benchmark_train(), Start(10.0, 11.0, 0.0), DEMO[1], cache=geometry_cache)
    with pytest.raises(InvalidRequestError, match="start.trailer_yaws"):
        plan(m, benchmark_train(), Start(6.0, 4.0, 0.0, (0.0,)), DEMO[1], cache=geometry_cache)


def test_a_train_off_the_map_is_told_the_maps_bounds_once(geometry_cache):
    m = load_map("demo-warehouse")  # 42 m x 26 m: a train heading east from x = 47 is all off it
    with pytest.raises(StartInCollision) as info:
        plan(m, benchmark_train(), Start(47.0, 13.0, 0.0), DEMO[1], cache=geometry_cache)
    message = str(info.value)
    n = benchmark_train().n_vehicles
    assert message.count("lies off the map at") == n, message
    assert message.count("the map spans") == 1, message


@pytest.mark.parametrize("goal", [Goal(10.0, 16.0, 0.0), Goal(60.0, 5.0, 0.0), Goal(39.0, 1.0, 0.0)])
def test_goal_in_collision_or_off_map(goal, geometry_cache):
    with pytest.raises(GoalInCollision, match="goal"):
        plan(load_map("demo-warehouse"), benchmark_train(), DEMO[0], goal, cache=geometry_cache)


def _walled_room_layout():
    return layout_from_geojson(WALLED_ROOM, name="walled-room")


def test_a_goal_cut_off_from_the_start_is_answered_at_once(geometry_cache):
    m = _walled_room_layout()
    t0 = time.perf_counter()
    result = plan(
        m,
        benchmark_train(),
        Start(*WALLED_START),
        Goal(*WALLED_GOAL),
        PlanOptions(time_limit=10, seed=1),
        cache=geometry_cache,
    )
    elapsed = time.perf_counter() - t0
    assert result.status == "no_path" and result.metrics["stop_cause"] == "unreachable"
    assert "out of reach" in result.reason
    assert elapsed < 2.0  # no search: not the 10 s limit
    assert result.poses.shape[0] == 0
    # No path at all: no length bounds it, so none is reported.
    assert "lower_bound_m" not in result.metrics


def test_unreachable_goal_returns_no_path_within_limit(geometry_cache):
    # Connected floor, but no room behind the goal to have driven in with a straight train:
    # answered before any search (issue 28: it used to wait the whole limit).
    t0 = time.perf_counter()
    result = plan(
        load_map("demo-warehouse"),
        benchmark_train(),
        Start(6.0, 4.0, 0.0),
        Goal(3.5, 13.0, 0.0, straight_train=True),
        PlanOptions(time_limit=1.5, seed=1),
        cache=geometry_cache,
    )
    elapsed = time.perf_counter() - t0
    assert result.status == "no_path" and result.metrics["stop_cause"] == "kinematic"
    assert result.explanation is not None and "drive in straight" in result.reason
    assert elapsed < 1.5  # well within the limit: no search
    assert result.poses.shape[0] == 0


def test_cancel_stops_search(geometry_cache):
    calls = {"n": 0}

    def stop():
        calls["n"] += 1
        return calls["n"] > 3

    t0 = time.perf_counter()
    result = plan(
        _walled_room_layout(),
        make_train("off_axle", 2),
        Start(*WALLED_START),
        Goal(**HOPELESS_GOAL),
        PlanOptions(time_limit=30),
        cache=geometry_cache,
        should_stop=stop,
    )
    assert result.status == "no_path" and "cancelled" in result.reason
    assert time.perf_counter() - t0 < 5


def test_bad_options_name_the_field():
    with pytest.raises(InvalidRequestError, match="options.planner"):
        PlanOptions(planner="astar")
    with pytest.raises(InvalidRequestError, match="options.time_limit"):
        PlanOptions(time_limit=-1)
    with pytest.raises(InvalidRequestError, match="goal.tolerance_xy"):
        Goal(0, 0, 0, tolerance_xy=0)
    with pytest.raises(InvalidRequestError, match="start.x"):
        Start(float("nan"), 0, 0)


def _anytime(model, goal: Goal, start: np.ndarray, options: PlanOptions) -> _Anytime:
    """The anytime stage of a plan on ``model`` that only chooses among candidates given to it."""
    lane = GoalLane(model, goal)
    return _Anytime(
        model=model,
        lane=lane,
        tight=lane,
        goal=goal,
        start_state=start,
        options=options,
        search_fn=lambda *a, **k: None,
        extra={},
        poll=lambda: False,
        should_stop=lambda: False,
        progress=None,
        t0=0.0,
        bound=0.0,
    )


def test_a_failing_shortcut_gives_way_to_the_next_shortest_path():
    # Candidate A's shortcut runs through a wall and fails the final check; its own first
    # solution swings far round. Candidate B's shortcut goes just round the wall: it wins.
    model = tractor_in_hall((0, 0, 30, 20), (10, 8, 10.3, 12))
    goal = Goal(25.0, 10.0, 0.0)
    start = np.array([2.0, 10.0, 0.0])
    end = np.array([25.0, 10.0, 0.0])

    def cand(short, first, seed):
        wps = [start, *(np.array(p) for p in short), end]
        firsts = [start, *(np.array(p) for p in first), end]
        found = SearchResult(tuple(firsts), False, 0.0, 0)
        return _Candidate(_path_length(model, wps, None), (wps, None), (firsts, None), found, seed)

    a = cand([], [(12.0, 18.5, 0.0)], 1)  # through the wall; first solution far north
    b = cand([(10.0, 13.5, 0.0)], [(10.0, 13.5, 0.0)], 2)  # just over the wall's end
    assert a.length < b.length < _path_length(model, *a.first)
    chosen = _anytime(model, goal, start, PlanOptions(smooth_curvature=False)).chosen([a, b])
    assert chosen is not None
    trajectory, found = chosen
    assert found is b.found
    assert trajectory.poses[:, 0, 1].max() < 15.0  # not the far swing north
    assert trajectory.s[-1] == pytest.approx(b.length, rel=0.02)


def test_the_default_plan_keeps_a_tenth_of_a_metre_from_every_obstacle(geometry_cache, truths):
    # The README's CLI mission, which passed 1.3 cm from a rack when the margin's default was 0.
    # Re-checked independently: every finely re-rolled body, grown by 0.10 m, is off the map's obstacles.
    assert PlanOptions().clearance_m == 0.10
    goal = Goal(-5.5, -8.0, 1.5708, straight_train=True)
    result = plan(
        load_map("nav2-warehouse"),
        benchmark_train(),
        Start(6.0, -23.3, 0.0),
        goal,
        PlanOptions(seed=3),
        cache=geometry_cache,
    )
    assert result.solved, result.reason
    assert check_plan(truths("nav2-warehouse"), result, goal, clearance=0.10) == []
    assert result.metrics["min_clearance_m"] >= 0  # measured beyond the margin


def test_when_no_path_smooths_the_shortest_checked_one_is_timed_as_it_is():
    # A goal held to a millimetre and a thousandth of a radian: the Dubins paths end on it
    # exactly, no smoothed drive does. The answer is the shortest path that passes the final
    # check, not smoothed, with the speeds and times drive() gives it.
    from trailerplan.planner.trajectory import drive

    model = tractor_in_hall((0, 0, 30, 20), (10, 8, 10.3, 12))
    goal = Goal(25.0, 10.0, 0.0, tolerance_xy=0.001, tolerance_yaw=0.001)
    start, end = np.array([2.0, 10.0, 0.0]), np.array([25.0, 10.0, 0.0])

    def cand(via, seed):
        wps = [start, *(np.array(p) for p in via), end]
        return _Candidate(_path_length(model, wps, None), (wps, None), (wps, None), None, seed)

    through, over, north = cand([], 1), cand([(10.0, 13.5, 0.0)], 2), cand([(12.0, 18.5, 0.0)], 3)
    chosen = _anytime(model, goal, start, PlanOptions(smooth_curvature=True)).chosen([north, through, over])
    assert chosen is not None
    trajectory, _ = chosen
    poses, s, _ = model.trajectory(over.short[0], start[3:])
    want = drive(model, goal, poses, s)
    assert not trajectory.continuous and not want.continuous
    assert trajectory.poses[:, 0, 1].max() < 15.0  # over the wall's end, not the swing north
    np.testing.assert_array_equal(trajectory.poses, poses)
    np.testing.assert_array_equal(trajectory.t, want.t)
    np.testing.assert_array_equal(trajectory.v, want.v)
    np.testing.assert_array_equal(trajectory.kappa, want.kappa)
