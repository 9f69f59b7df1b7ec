"""The compiled distance to a raster map's cells against FCL's, body by body and over whole plans."""

import numpy as np
import pytest

from tests.planner.test_collision import sample_poses
from tests.scenes import benchmark_train
from trailerplan.kinematics.geometry import body_centres
from trailerplan.maps.bundled import load_map
from trailerplan.maps.geometry import GeometryCache
from trailerplan.planner.collision import CollisionWorld

CACHE = GeometryCache()


@pytest.mark.parametrize("name", ["nav2-warehouse", "aws-small-warehouse"])
@pytest.mark.parametrize("clearance", [0.0, 0.1])
def test_every_body_is_as_far_from_the_cells_as_fcl_measures(name, clearance):
    m = load_map(name)
    train = benchmark_train()
    world = CollisionWorld(m, CACHE.get(m), train, clearance)
    rng = np.random.default_rng(7)
    # Near the cells' edges and anywhere (off the map too: the frame), bodies clear and touching.
    poses = np.concatenate([sample_poses(m, train, 300, rng, near=True), sample_poses(m, train, 100, rng)])
    x0, _, x1, _ = m.extent
    poses[-20:, :, :2] += np.array([x1 - x0, 0.0]) * rng.choice([-1, 1], (20, 1, 1)) * 0.51
    centres = body_centres(poses, train)
    grid = world._raster()
    ours, fcl = [], []
    for k in range(len(poses)):
        for v, body in enumerate(train.bodies):
            cx, cy, yaw = centres[k, v, 0], centres[k, v, 1], poses[k, v, 2]
            ours.append(grid.distance(cx, cy, yaw, body.length / 2 + clearance, body.width / 2 + clearance))
            fcl.append(world._fcl_distance(v, cx, cy, yaw))
    ours_a, fcl_a = np.array(ours), np.array(fcl)
    np.testing.assert_allclose(ours_a, fcl_a, rtol=0, atol=1e-9)
    # Both kinds were there: bodies on or over the cells, and bodies clear of them by up to metres.
    assert (fcl_a == 0).sum() > 100 and (fcl_a > 0.05).sum() > 200 and fcl_a.max() > 1.0


@pytest.mark.parametrize("name", ["nav2-warehouse", "nav2-depot"])
def test_min_clearance_is_the_least_fcl_distance_of_every_body(name):
    m = load_map(name)
    train = benchmark_train()
    world = CollisionWorld(m, CACHE.get(m), train)
    rng = np.random.default_rng(3)
    poses = sample_poses(m, train, 3000, rng, near=True)
    poses = poses[world.valid(poses)][:80]
    assert len(poses) > 40
    centres = body_centres(poses, train)
    every = [
        world._fcl_distance(v, centres[k, v, 0], centres[k, v, 1], poses[k, v, 2])
        for k in range(len(poses))
        for v in range(train.n_vehicles)
    ]
    assert world.min_clearance(poses) == pytest.approx(min(every), abs=1e-9)
    per_pose = np.array(every).reshape(len(poses), -1).min(axis=1)
    np.testing.assert_allclose(world.clearance_of(poses), per_pose, rtol=0, atol=1e-9)
