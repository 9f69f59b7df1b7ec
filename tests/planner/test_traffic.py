"""Traffic rules: one-way zones hold in every stage of a plan, speed zones slow the train."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import shapely

import trailerplan
from tests.checks import MapTruth, check_plan
from tests.scenes import make_train
from trailerplan.errors import GoalInCollision, InvalidMapError, StartInCollision
from trailerplan.kinematics.geometry import body_corners
from trailerplan.maps.layout import layout_from_geojson
from trailerplan.maps.zones import with_keepout_mask, with_overlay, with_speed_mask
from trailerplan.planner.planner import Planner
from trailerplan.planner.problem import Goal, Start


def _box(x0, y0, x1, y1, **props):
    ring = [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]
    return {"type": "Feature", "properties": props, "geometry": {"type": "Polygon", "coordinates": [ring]}}


# A hall with one long rack block: a lower aisle (y 2-8) and an upper one (y 12-18).
HALL = [_box(0, 0, 44, 20, role="boundary"), _box(8, 8, 36, 12, name="rack")]
LOWER_WESTBOUND = _box(10, 2, 34, 8, role="one_way", yaw=math.pi, name="lower aisle")
START, GOAL = Start(4.0, 5.0, 0.0), Goal(40.0, 5.0, 0.0)


def _layout(*extra):
    return layout_from_geojson({"type": "FeatureCollection", "features": [*HALL, *extra]})


def _wrong_way_samples(poses: np.ndarray, zone: dict) -> int:
    # Independent of the planner: shapely's own test of the tractor's axle centre, and its heading.
    area = shapely.geometry.shape(zone["geometry"])
    yaw = zone["properties"]["yaw"]
    inside = shapely.contains_xy(area, poses[:, 0, 0], poses[:, 0, 1])
    return int((inside & (np.cos(poses[:, 0, 2] - yaw) <= 0)).sum())


@pytest.mark.parametrize("hitch", ["off_axle", "on_axle"])
def test_a_plan_goes_round_a_one_way_aisle_and_takes_it_without_the_rule(hitch):
    train = make_train(hitch, n=2, link=0.5)
    free = Planner(_layout(), train, seed=2, time_limit=10).plan(START, GOAL)
    assert free.solved
    assert _wrong_way_samples(free.poses, LOWER_WESTBOUND) > 50  # the direct way runs through the aisle
    ruled_map = _layout(LOWER_WESTBOUND)
    ruled = Planner(ruled_map, train, seed=2, time_limit=10).plan(START, GOAL)
    assert ruled.solved
    assert _wrong_way_samples(ruled.poses, LOWER_WESTBOUND) == 0
    assert ruled.poses[:, 0, 1].max() > 12.0  # round by the upper aisle
    assert ruled.metrics["length_m"] > free.metrics["length_m"] + 8
    # Still a valid plan, and the bound is still a lower bound (the rule only removes paths).
    assert check_plan(MapTruth(ruled_map), ruled, GOAL) == []
    assert ruled.metrics["lower_bound_m"] <= free.metrics["length_m"] <= ruled.metrics["length_m"]


def test_with_the_flow_the_aisle_is_open():
    eastbound = {**LOWER_WESTBOUND, "properties": {**LOWER_WESTBOUND["properties"], "yaw": 0.0}}
    plan = Planner(_layout(eastbound), make_train("off_axle", n=2), seed=2, time_limit=10).plan(START, GOAL)
    assert plan.solved and plan.poses[:, 0, 1].max() < 8.0


def test_a_start_or_goal_facing_against_the_zone_is_refused_by_name():
    planner = Planner(_layout(LOWER_WESTBOUND), make_train("off_axle", n=1), seed=1)
    with pytest.raises(StartInCollision, match="one-way zone 'lower aisle'"):
        planner.plan(Start(20.0, 5.0, 0.0), Goal(40.0, 15.0, 0.0))
    with pytest.raises(GoalInCollision, match="one-way zone 'lower aisle'"):
        planner.plan(START, Goal(20.0, 5.0, 0.0))
    with pytest.raises(GoalInCollision, match="one-way zone 'lower aisle'"):
        planner.plan(START, Goal(20.0, 5.0, 0.0, straight_train=True))


@pytest.mark.parametrize(
    ("props", "field"),
    [
        ({"role": "one_way"}, "properties.yaw"),
        ({"role": "one_way", "yaw": "north"}, "properties.yaw"),
        ({"role": "one_way", "yaw": 180}, "properties.yaw"),
        ({"role": "speed_limit"}, "properties.max_speed_mps"),
        ({"role": "speed_limit", "max_speed_mps": 0}, "properties.max_speed_mps"),
        ({"role": "speed_limit", "max_speed_mps": -1}, "properties.max_speed_mps"),
        ({"role": "speed_limit", "max_speed_mps": 1e308 * 10}, "properties.max_speed_mps"),
    ],
)
def test_bad_zones_are_named(props, field):
    with pytest.raises(InvalidMapError, match=rf"features\[2\]\.{field}"):
        _layout(_box(10, 2, 34, 8, **props))


SLOW = _box(18, 2, 26, 8, role="speed_limit", max_speed_mps=0.3, name="crossing")


def _overlaps(poses: np.ndarray, train, zone: dict, grow: float = 0.0) -> np.ndarray:
    area = shapely.geometry.shape(zone["geometry"]).buffer(grow)
    corners = body_corners(poses, train)  # (K, V, 4, 2)
    bodies = shapely.polygons(corners.reshape(-1, 4, 2)).reshape(corners.shape[:2])
    return shapely.intersects(bodies, area).any(axis=1)


def test_a_speed_zone_slows_every_body_inside_it():
    train = make_train("off_axle", n=2)
    free = Planner(_layout(), train, seed=2, time_limit=10).plan(START, GOAL)
    slow = Planner(_layout(SLOW), train, seed=2, time_limit=10).plan(START, GOAL)
    assert free.solved and slow.solved
    assert np.array_equal(free.poses, slow.poses)  # the rule changes the speeds, not the path
    inside = _overlaps(slow.poses, train, SLOW)
    assert inside.sum() > 50
    assert slow.v[inside].max() <= 0.3 + 1e-9
    assert free.v[inside].max() > 0.6  # without the zone the train is faster there
    # The slow stretch starts when the tractor's front reaches the zone, ends when the last trailer leaves.
    first, last = np.flatnonzero(inside)[[0, -1]]
    assert slow.v[first] <= 0.3 + 1e-9 and slow.v[last] <= 0.3 + 1e-9
    limits = train.tractor.drive
    dv2 = np.diff(slow.v**2) / np.maximum(np.diff(slow.s), 1e-12)
    assert dv2.max() <= 2 * limits.max_accel + 1e-6 and dv2.min() >= -2 * limits.max_decel - 1e-6
    assert slow.metrics["duration_s"] > free.metrics["duration_s"] + 10
    assert slow.t[-1] == pytest.approx(slow.metrics["duration_s"], abs=1e-3)


# -- the same rules on a map_server map: a GeoJSON overlay, and Nav2's costmap filter masks ------
RES = 0.1


def _pgm(path, pixels: np.ndarray) -> None:
    h, w = pixels.shape
    path.write_bytes(f"P5 {w} {h} 255\n".encode() + pixels.astype(np.uint8)[::-1].tobytes())


def _ros(tmp_path, name: str, pixels: np.ndarray, **yaml) -> str:
    _pgm(tmp_path / f"{name}.pgm", pixels)
    doc = {
        "image": f"{name}.pgm",
        "resolution": RES,
        "origin": [0.0, 0.0, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
        "mode": "trinary",
        **yaml,
    }
    (tmp_path / f"{name}.yaml").write_text(json.dumps(doc))
    return str(tmp_path / f"{name}.yaml")


def _cells(x0, y0, x1, y1):
    return slice(round(y0 / RES), round(y1 / RES)), slice(round(x0 / RES), round(x1 / RES))


@pytest.fixture
def hall(tmp_path):
    # The hall above as a scan: free floor (254), the walls and the rack occupied (0).
    px = np.full((200, 440), 254)
    px[:2], px[-2:], px[:, :2], px[:, -2:] = 0, 0, 0, 0
    px[_cells(8, 8, 36, 12)] = 0
    return trailerplan.load_map(_ros(tmp_path, "hall", px))


def test_a_one_way_overlay_on_a_scan_sends_the_plan_round(hall):
    ruled = with_overlay(hall, {"type": "FeatureCollection", "features": [LOWER_WESTBOUND]})
    plan = Planner(ruled, make_train("off_axle", n=2), seed=2, time_limit=10).plan(START, GOAL)
    assert plan.solved and _wrong_way_samples(plan.poses, LOWER_WESTBOUND) == 0
    assert plan.poses[:, 0, 1].max() > 12.0


@pytest.mark.parametrize(("filter_type", "pixel", "expected"), [(2, 77, 0.30), (1, 64, 25.0)])
def test_a_nav2_speed_mask_gives_the_limits_of_the_same_geojson_zone(
    tmp_path, hall, filter_type, pixel, expected
):
    # negate 1, thresholds 0 and 1, mode scale: a pixel p holds the value rint(100 p / 255)
    # (map_server's rule): 77 -> 30, 64 -> 25. With base 0 and multiplier 0.01 (m/s) or 1 (%):
    px = np.zeros((200, 440))
    px[_cells(18, 2, 26, 8)] = pixel
    mask = _ros(tmp_path, "speed", px, negate=1, occupied_thresh=1.0, free_thresh=0.0, mode="scale")
    multiplier = 0.01 if filter_type == 2 else 1.0
    from_mask = with_speed_mask(hall, mask, filter_type, 0.0, multiplier)
    train = make_train("off_axle", n=2)
    top = train.tractor.drive.max_speed
    limit = expected if filter_type == 2 else top * expected / 100
    from_zone = with_overlay(
        hall,
        {
            "type": "FeatureCollection",
            "features": [_box(18, 2, 26, 8, role="speed_limit", max_speed_mps=limit)],
        },
    )
    (zone,) = from_mask.zones
    assert zone.speed_limit(top) == pytest.approx(limit)
    assert zone.area.equals(shapely.box(18, 2, 26, 8))
    a = Planner(from_mask, train, seed=2, time_limit=10).plan(START, GOAL)
    b = Planner(from_zone, train, seed=2, time_limit=10).plan(START, GOAL)
    assert a.solved and np.array_equal(a.poses, b.poses) and np.allclose(a.v, b.v)
    assert a.v[_overlaps(a.poses, train, _box(18, 2, 26, 8))].max() <= limit + 1e-9


def test_a_nav2_keepout_mask_blocks_like_an_obstacle(tmp_path, hall):
    px = np.full((200, 440), 254)
    px[_cells(10, 0, 34, 8)] = 0  # the lower aisle kept out, wall to rack
    blocked = with_keepout_mask(hall, _ros(tmp_path, "keepout", px))
    as_obstacle = with_overlay(
        hall, {"type": "FeatureCollection", "features": [_box(10, 0, 34, 8, role="keepout")]}
    )
    assert np.array_equal(blocked.blocked, as_obstacle.blocked)
    plan = Planner(blocked, make_train("off_axle", n=2), seed=2, time_limit=10).plan(START, GOAL)
    assert plan.solved and plan.poses[:, 0, 1].max() > 12.0
    assert check_plan(MapTruth(blocked), plan, GOAL) == []


def test_on_demo_warehouse_a_southbound_cross_aisle_entry_sends_the_train_round():
    entry = _box(18, 10.5, 21.5, 11.7, role="one_way", yaw=-math.pi / 2, name="cross aisle south")
    warehouse = trailerplan.load_map("demo-warehouse")
    ruled = with_overlay(warehouse, {"type": "FeatureCollection", "features": [entry]})
    train = make_train("off_axle", n=2)
    start, goal = Start(6.0, 4.0, 0.0), Goal(30.0, 13.45, 0.0)
    free = Planner(warehouse, train, seed=2, time_limit=10).plan(start, goal)
    plan = Planner(ruled, train, seed=2, time_limit=10).plan(start, goal)
    assert free.solved and plan.solved
    assert _wrong_way_samples(free.poses, entry) > 20  # the direct way turns north through the entry
    assert _wrong_way_samples(plan.poses, entry) == 0
    assert plan.metrics["length_m"] > free.metrics["length_m"]
    assert check_plan(MapTruth(ruled), plan, goal) == []


def test_vda5050_edges_inside_a_speed_zone_carry_its_limit():
    import jsonschema

    from trailerplan.planner.document import plan_to_dict
    from trailerplan.vda5050.orders import load_schema, order_from_plan

    long_slow = _box(12, 2, 32, 8, role="speed_limit", max_speed_mps=0.4, name="line side")
    train = make_train("off_axle", n=2)
    plan = Planner(_layout(long_slow), train, seed=2, time_limit=10).plan(START, GOAL)
    doc = plan_to_dict(plan)
    inside = _overlaps(plan.poses, train, long_slow)
    tractor = plan.poses[:, 0, :2]
    for version in ("2.1.0", "3.0.0"):
        order = order_from_plan(doc, version)
        jsonschema.validate(order, load_schema(version))
        held = 0
        for i, e in enumerate(order["edges"]):
            ends = [order["nodes"][i]["nodePosition"], order["nodes"][i + 1]["nodePosition"]]
            a, b = sorted(int(np.argmin(np.hypot(*(tractor - [p["x"], p["y"]]).T))) for p in ends)
            if b - a > 2 and inside[a + 1 : b].all():
                held += 1
                assert e["maxSpeed"] <= 0.4 + 1e-3
            else:
                assert e["maxSpeed"] <= train.tractor.drive.max_speed + 1e-9
        assert held >= 1  # at least one edge lies wholly in the zone
