"""Explained detours, the goal lane in the bound, the largest margin that works, goals no approach reaches.

Issue 28 items 2, the margin fallback of item 1, and item 10's impossible goal.
"""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys

import numpy as np
import pytest
import shapely

from tests.checks import MapTruth, check_plan
from tests.scenes import (
    GAP_GOAL,
    GAP_HALL,
    GAP_START,
    GAP_WALLS,
    LANE_GOAL,
    LANE_RACK,
    LANE_START,
    WALLED_GOAL_X,
    boxes_layout,
    lane_hall,
    make_train,
)
from trailerplan.maps.bundled import load_map
from trailerplan.maps.layout import layout_from_geojson
from trailerplan.planner.document import plan_from_dict
from trailerplan.planner.explain import KINDS
from trailerplan.planner.plan import plan
from trailerplan.planner.problem import Goal, PlanOptions, Start
from trailerplan.service.schemas import ExplanationOut, PlanOut

# The tractor's axle keeps its inscribed radius, min(front 0.6, rear 0.2, width / 2 0.3), plus
# the default 0.10 m margin off every obstacle: the floor the bound's geodesic may use.
AXLE_OFF_M = 0.3


Point = tuple[float, float]


def _geodesic(a: Point, b: Point, box: tuple[float, float, float, float]) -> float:
    """Shortest way from a to b round one box grown by AXLE_OFF_M: a visibility graph on its corners."""
    grown = shapely.box(*box).buffer(AXLE_OFF_M, join_style="mitre")
    inner = grown.buffer(-1e-6)
    from scipy.sparse.csgraph import dijkstra

    points = [a, b, *list(grown.exterior.coords)[:-1]]
    weights = np.zeros((len(points), len(points)))
    for i, j in itertools.combinations(range(len(points)), 2):
        if not shapely.LineString([points[i], points[j]]).intersects(inner):
            weights[i, j] = weights[j, i] = math.dist(points[i], points[j])
    return float(dijkstra(weights, indices=0)[1])


def _lane_plan(trailers: int, **goal_kw):
    m = layout_from_geojson(lane_hall())
    goal = Goal(*LANE_GOAL, straight_train=True, **goal_kw)
    return m, goal, plan(m, make_train("off_axle", trailers), Start(*LANE_START), goal, PlanOptions(seed=1))


def test_issue_hall_explains_the_goal_lane_and_bounds_it():
    m, goal, long_train = _lane_plan(4)
    assert long_train.solved and check_plan(MapTruth(m), long_train, goal, clearance=0.1) == []
    lane = 4 * (0.5 + 0.5)  # four carts, each 0.5 m hitch offset and 0.5 m link, axle to axle
    entry = (LANE_GOAL[0] - lane, LANE_GOAL[1])
    to_entry = _geodesic(LANE_START[:2], entry, LANE_RACK)
    to_goal = _geodesic(LANE_START[:2], LANE_GOAL[:2], LANE_RACK)
    bound = long_train.metrics["lower_bound_m"]
    # The bound's safe-side allowances (octile grid, a cell at each end, the position tolerance at
    # the entry and at both ends of the lane) come to under 2.5 m here.
    assert lane + to_entry - 2.5 <= bound <= long_train.metrics["length_m"]
    # A bound blind to the lane is at most the geodesic to the goal's tolerance disc: this one is above.
    assert bound > to_goal - goal.tolerance_xy
    why = long_train.explanation
    assert long_train.metrics["length_m"] > 1.5 * bound and why is not None and why.kind == "goal_lane"
    assert "4.0 m of straight lane heading 0.00 rad" in why.message and "'R3'" in why.message
    assert "(18.0, 10.0)" in why.message and "from the west" in why.message
    assert math.dist((why.x, why.y), entry) < 0.01
    # The short train's 2 m lane starts past R3: it drives there directly, unexplained.
    _, _, short_train = _lane_plan(2)
    assert short_train.solved and short_train.explanation is None
    assert short_train.metrics["length_m"] < 0.7 * long_train.metrics["length_m"]


def test_explanation_reaches_the_document_and_the_response_model():
    _, _, result = _lane_plan(4)
    doc = json.loads(json.dumps(result.to_dict()))
    assert doc["explanation"]["kind"] == "goal_lane" and doc["explanation"]["x"] == 18.0
    assert plan_from_dict(doc).explanation == result.explanation
    out = PlanOut.model_validate({**doc, "id": "p"})
    assert out.explanation is not None and out.explanation.message == result.explanation.message
    kinds = ExplanationOut.model_json_schema()["properties"]["kind"]["enum"]
    assert tuple(kinds) == KINDS


def test_cli_summary_line_carries_the_explanation(tmp_path):
    hall, train, out = tmp_path / "hall.geojson", tmp_path / "train.json", tmp_path / "plan.json"
    hall.write_text(json.dumps(lane_hall()))
    cart = {"hitch": "off_axle", "hitch_offset": 0.5, "link_length": 0.5, "front": 0.3, "rear": 0.35}
    car = {"kind": "car", "min_turning_radius": 1.2, "front": 0.6, "rear": 0.2, "width": 0.6}
    train.write_text(json.dumps({"tractor": car, "trailers": [{**cart, "width": 0.6}] * 4}))
    proc = subprocess.run(
        [sys.executable, "-m", "trailerplan.cli", "plan", "--map", str(hall), "--train", str(train),
         "--start", "10,3,0", "--goal", "22,10,0", "--straight-train", "--seed", "1", "--out", str(out)],
        capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    why = summary["explanation"]
    assert why["kind"] == "goal_lane" and "straight lane" in why["message"]


# Straight-train missions on several floors and trains: the bound, lane and all, never exceeds
# the plan found, and the plan re-checks.
BOUND_CASES = [
    ("lane", 4, LANE_START, LANE_GOAL),
    ("lane", 2, LANE_START, LANE_GOAL),
    ("lane", 3, (4.0, 12.0, 0.0), (26.0, 3.0, -math.pi / 2)),
    ("demo-warehouse", 3, (6.0, 4.0, 0.0), (19.75, 19.5, 1.5708)),
    ("lane", 4, (8.0, 12.0, 0.0), (12.0, 3.0, math.pi)),
]


@pytest.mark.parametrize(("floor", "trailers", "start", "goal"), BOUND_CASES)
def test_lane_bound_never_exceeds_a_found_plan(floor, trailers, start, goal, truths):
    m = layout_from_geojson(lane_hall()) if floor == "lane" else load_map(floor)
    g = Goal(*goal, straight_train=True)
    result = plan(m, make_train("off_axle", trailers), Start(*start), g, PlanOptions(seed=2))
    assert result.solved
    truth = MapTruth(m) if floor == "lane" else truths(floor)
    assert check_plan(truth, result, g, clearance=0.1) == []
    assert 0 < result.metrics["lower_bound_m"] <= result.metrics["length_m"]


def test_no_path_at_the_margin_names_a_smaller_one_that_solves():
    m = layout_from_geojson(boxes_layout(GAP_HALL, **GAP_WALLS))
    train, start, goal = make_train("off_axle", 2), Start(*GAP_START), Goal(*GAP_GOAL)
    refused = plan(m, train, start, goal, PlanOptions(time_limit=2.0, seed=1))
    assert refused.status == "no_path"
    margin = refused.largest_feasible_clearance_m
    assert margin is not None and 0 < margin < 0.1
    # The gap is 0.75 m and the train 0.6 m wide: a path through it keeps under 0.075 m.
    where = refused.narrowest
    assert where is not None and margin <= where.clearance_m < 0.075 + 1e-3
    # The tractor's axle there: the train is in the gap (x 7.5..8.5), the tractor up to 3 m past it.
    assert 7.0 < where.x < 11.5 and abs(where.y - 5.0) < 0.5
    assert refused.explanation is not None and refused.explanation.kind == "clearance"
    assert f"keeps {margin:g} m" in refused.explanation.message
    doc = refused.to_dict()
    assert doc["largest_feasible_clearance_m"] == margin and doc["narrowest"]["clearance_m"] > 0
    assert PlanOut.model_validate({**doc, "id": "p"}).narrowest is not None
    solved = plan(m, train, start, goal, PlanOptions(time_limit=5.0, seed=1, clearance_m=margin))
    assert solved.solved and check_plan(MapTruth(m), solved, goal, clearance=margin) == []


def test_a_straight_goal_backed_onto_a_wall_fails_fast_with_the_reason():
    m = layout_from_geojson(boxes_layout((0.0, 0.0, 20.0, 12.0)))
    train = make_train("off_axle", 3)
    goal = Goal(WALLED_GOAL_X + 0.05, 6.0, 0.0, straight_train=True)
    result = plan(m, train, Start(12.0, 6.0, math.pi), goal, PlanOptions(time_limit=20.0))
    assert result.status == "no_path" and result.metrics["stop_cause"] == "kinematic"
    assert result.metrics["planning_time_s"] < 2.0  # of a 20 s limit
    why = result.explanation
    assert why is not None and why.kind == "kinematic" and "drive in straight" in why.message
    assert "reaches off the map" in why.message or "boundary" in why.message
    assert why.x < 3.0 and abs(why.y - 6.0) < 0.5
    # Turned round, the same spot is fine: the lane behind it is the open hall.
    turned = Goal(WALLED_GOAL_X + 0.05, 6.0, math.pi, straight_train=True)
    assert _blocked(m, train, turned) is None


def _blocked(m, train, goal):
    from trailerplan.maps.geometry import build_geometry
    from trailerplan.planner.collision import CollisionWorld
    from trailerplan.planner.plan import _blocked_lane

    return _blocked_lane(CollisionWorld(m, build_geometry(m), train, 0.1), goal)
