"""A solved plan's corridor, off-tracking and clearance against brute force on a real mission."""

import math

import numpy as np
import pytest
import shapely

from tests.checks import corridor_reference
from tests.scenes import benchmark_train
from trailerplan.kinematics.geometry import body_centres
from trailerplan.maps.bundled import load_map
from trailerplan.planner.collision import CollisionWorld
from trailerplan.planner.plan import plan
from trailerplan.planner.problem import Goal, PlanOptions, Start


@pytest.fixture(scope="module")
def solved(geometry_cache):
    # nav2-warehouse: from the lower corridor up the aisle between the first two racks.
    m = load_map("nav2-warehouse")
    result = plan(
        m,
        benchmark_train(),
        Start(6.0, -23.3, 0.0),
        Goal(-5.5, -8.0, math.pi / 2),
        PlanOptions(seed=5),
        cache=geometry_cache,
    )
    assert result.solved, result.reason
    return m, result


def test_the_corridor_is_each_sides_farthest_body_point_per_station(solved):
    _, result = solved
    left, right = corridor_reference(result.poses, result.s, result.train)
    np.testing.assert_allclose(result.corridor_left, left, rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.corridor_right, right, rtol=0, atol=1e-9)
    assert result.metrics["corridor_width_m"] == round(float(left.max() + right.max()), 4)
    assert left.max() > 0.3 and right.max() > 0.3  # no less than half the train's width


def test_off_tracking_is_each_trailer_axles_farthest_distance_from_the_path(solved):
    _, result = solved
    train, tractor = result.train, result.poses[:, 0]
    back, ahead = train.length + 1.0, train.tractor.body.front + 1.0
    (x0, y0, h0), (x1, y1, h1) = tractor[0], tractor[-1]
    path = shapely.LineString(
        [
            (x0 - back * math.cos(h0), y0 - back * math.sin(h0)),
            *map(tuple, tractor[:, :2]),
            (x1 + ahead * math.cos(h1), y1 + ahead * math.sin(h1)),
        ]
    )
    axles = shapely.points(result.poses[:, 1:, :2])
    worst = shapely.distance(path, axles).max(axis=0)
    assert result.metrics["max_offtracking_m"] == [round(float(w), 4) for w in worst]
    assert min(worst) > 0.01  # the trailers do cut in on the turns


def test_min_clearance_is_fcls_least_distance_of_every_body(solved, geometry_cache):
    m, result = solved
    world = CollisionWorld(m, geometry_cache.get(m), result.train, result.inputs["options"]["clearance_m"])
    poses = result.poses
    centres = body_centres(poses, result.train)
    every = min(
        world._fcl_distance(v, centres[k, v, 0], centres[k, v, 1], poses[k, v, 2])
        for k in range(len(poses))
        for v in range(result.train.n_vehicles)
    )
    assert result.metrics["min_clearance_m"] == round(every, 4)
    assert every > 0
