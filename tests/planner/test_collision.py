"""The collision world against an independent brute-force check on the real maps."""

import numpy as np
import pytest
import shapely

from tests.scenes import benchmark_train, make_train
from trailerplan.kinematics.geometry import body_corners
from trailerplan.kinematics.rollout import chain_positions
from trailerplan.maps.bundled import load_map
from trailerplan.maps.geometry import GeometryCache
from trailerplan.planner.collision import CollisionWorld

CACHE = GeometryCache()


def brute_force_map_hits(m, polys):
    """Overlap (positive area) of each body polygon with blocked cells, polygons, or off-map."""
    frame = shapely.box(*m.extent)
    out = np.zeros(len(polys), dtype=bool)
    for i, poly in enumerate(polys):
        if not frame.contains(poly):
            out[i] = True
            continue
        if m.obstacles is None:
            # A vertex or the centroid strictly inside a blocked cell means positive overlap.
            pts = np.vstack([np.asarray(poly.exterior.coords)[:4], [poly.centroid.x, poly.centroid.y]])
            rc = m.cell_of(pts)
            frac = (pts - np.asarray(m.origin)) / m.resolution - rc[:, ::-1]
            interior = ((frac > 1e-6) & (frac < 1 - 1e-6)).all(axis=1)
            if (m.blocked[rc[:, 0], rc[:, 1]] & interior).any():
                out[i] = True
                continue
        if m.obstacles is not None:
            out[i] = poly.intersection(m.obstacles).area > 1e-10
            continue
        xmin, ymin, xmax, ymax = poly.bounds
        (r0, c0), (r1, c1) = m.cell_of(np.array([[xmin, ymin], [xmax, ymax]]))
        rows, cols = np.nonzero(m.blocked[r0 : r1 + 1, c0 : c1 + 1])
        if len(rows):
            r = m.resolution
            x = m.origin[0] + (cols + c0) * r
            y = m.origin[1] + (rows + r0) * r
            cells = shapely.box(x, y, x + r, y + r)
            out[i] = bool((shapely.area(shapely.intersection(poly, cells)) > 1e-10).any())
    return out


def sample_poses(m, train, n, rng, near=False):
    x0, y0, x1, y1 = m.bounds
    if near:
        # Around blocked cells that border free ones: where mistakes would hide.
        edge = m.blocked & ~np.roll(m.blocked, 1, axis=0)
        rows, cols = np.nonzero(edge)
        pick = rng.integers(0, len(rows), n)
        xy = np.stack([m.origin[0] + cols[pick] * m.resolution, m.origin[1] + rows[pick] * m.resolution], 1)
        xy += rng.normal(0, 0.5, xy.shape)
    else:
        xy = np.stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)], 1)
    yaw = rng.uniform(-np.pi, np.pi, n)
    tractor = np.column_stack([xy, yaw])
    return chain_positions(tractor, yaw[:, None] + rng.uniform(-0.6, 0.6, (n, train.n_vehicles - 1)), train)


@pytest.mark.parametrize("name", ["nav2-warehouse", "nav2-depot", "aws-small-warehouse", "demo-warehouse"])
@pytest.mark.parametrize("near", [False, True])
def test_no_overlap_is_ever_reported_free(name, near):
    m = load_map(name)
    train = benchmark_train()
    world = CollisionWorld(m, CACHE.get(m), train)
    poses = sample_poses(m, train, 1500, np.random.default_rng(hash((name, near)) % 2**32), near)
    hits = world.map_hits(poses)
    corners = body_corners(poses, train).reshape(-1, 4, 2)
    polys = shapely.polygons(corners)
    truth = brute_force_map_hits(m, polys).reshape(hits.shape)
    missed = truth & ~hits
    assert not missed.any(), f"{missed.sum()} overlapping bodies reported free"
    # ... and not grossly conservative: every reported hit is within 1 cm of a real one.
    grown = shapely.buffer(polys, 0.01, join_style="mitre").reshape(hits.shape)
    flagged = np.flatnonzero((hits & ~truth).ravel())
    if len(flagged):
        again = brute_force_map_hits(m, grown.ravel()[flagged])
        assert again.all()
    assert 0.05 < truth.mean() < 0.95  # the sample really mixes free and blocked bodies


@pytest.mark.parametrize("name", ["nav2-warehouse", "demo-warehouse"])
def test_prechecks_never_change_the_verdict(name):
    m = load_map(name)
    train = benchmark_train()
    poses = sample_poses(m, train, 2000, np.random.default_rng(3))
    fast = CollisionWorld(m, CACHE.get(m), train)
    slow = CollisionWorld(m, CACHE.get(m), train, use_prechecks=False)
    np.testing.assert_array_equal(fast.map_hits(poses), slow.map_hits(poses))
    assert fast.stats.fcl < slow.stats.fcl / 3


@pytest.mark.parametrize("hitch", ["off_axle", "on_axle", "three_point"])
@pytest.mark.parametrize("name", ["nav2-depot", "demo-warehouse"])
def test_one_pass_screen_gives_the_separate_checks_verdicts(name, hitch):
    """``valid`` (one compiled pass, then FCL) against hitch limits, self-overlap and map hits apart."""
    m = load_map(name)
    train = make_train(hitch, n=4, link=0.7, max_hitch_angle=2.8)
    rng = np.random.default_rng(5)
    poses = np.concatenate([sample_poses(m, train, 1000, rng, near=True), sample_poses(m, train, 1000, rng)])
    # Bend some chains hard: past the hitch limit, and folded onto themselves.
    bend = rng.uniform(-np.pi, np.pi, (len(poses), train.n_vehicles - 1))
    bent = chain_positions(poses[:, 0], poses[:, 0, 2:3] + bend, train)
    poses = np.concatenate([poses, bent])
    world = CollisionWorld(m, CACHE.get(m), train)
    expected = ~(
        world.hitch_violations(poses).any(axis=1)
        | world.self_hits(poses).any(axis=1)
        | world.map_hits(poses).any(axis=1)
    )
    np.testing.assert_array_equal(world.valid(poses), expected)
    slow = CollisionWorld(m, CACHE.get(m), train, use_prechecks=False)
    np.testing.assert_array_equal(slow.valid(poses), expected)
    # All three kinds of failure occur in the sample.
    assert world.hitch_violations(poses).any(axis=1).sum() > 50
    assert (world.self_hits(poses).any(axis=1) & ~world.hitch_violations(poses).any(axis=1)).sum() > 5
    assert 100 < expected.sum() < len(poses) - 100


def test_clearance_margin_and_distance():
    m = load_map("demo-warehouse")
    train = make_train("on_axle", n=1)
    # Straight train heading +x in the main aisle, rack A's face at y = 10.5.
    pose = chain_positions(np.array([[12.0, 9.7, 0.0]]), np.array([[0.0]]), train)
    plain = CollisionWorld(m, CACHE.get(m), train)
    assert plain.valid(pose).all()
    # Body half width 0.3 -> 0.5 m from the rack face.
    assert plain.clearance_of(pose)[0] == pytest.approx(0.5, abs=1e-3)
    margin = CollisionWorld(m, CACHE.get(m), train, clearance=0.6)
    assert not margin.valid(pose).any()
    assert "vehicle 0 (tractor) overlaps" in margin.explain(pose[0])[0]


@pytest.mark.parametrize("name", ["nav2-depot", "demo-warehouse"])
def test_min_clearance_is_the_smallest_distance_to_the_map(name):
    """The plan's ``min_clearance_m`` against shapely's distance of every body to the blocked cells."""
    from tests.checks import MapTruth

    m = load_map(name)
    train = benchmark_train()
    world = CollisionWorld(m, CACHE.get(m), train)
    truth = MapTruth(m)
    rng = np.random.default_rng(11)
    poses = sample_poses(m, train, 4000, rng, near=True)
    poses = poses[world.valid(poses)][:60]
    assert len(poses) > 20
    polys = shapely.polygons(body_corners(poses, train).reshape(-1, 4, 2))
    geoms = truth.geoms[truth.tree.query_nearest(polys, all_matches=False)[1]]
    expected = float(shapely.distance(polys, geoms).min())
    assert world.min_clearance(poses) == pytest.approx(expected, abs=2e-3)
    assert world.min_clearance(poses) == pytest.approx(float(world.clearance_of(poses).min()), abs=1e-9)


def test_self_collision_and_hitch_limits():
    m = load_map("demo-warehouse")
    train = make_train("on_axle", n=4, link=0.7, max_hitch_angle=3.0)
    world = CollisionWorld(m, CACHE.get(m), train)
    # Folded back on itself: trailer 3 lies over the tractor.
    folded = chain_positions(np.array([[20.0, 8.0, 0.0]]), np.array([[0.0, np.pi, np.pi, 0.0]]), train)
    assert world.self_hits(folded).any()
    assert not world.valid(folded).any()
    assert any("overlap each other" in r for r in world.explain(folded[0]))
    strict = CollisionWorld(m, CACHE.get(m), make_train("on_axle", n=4, link=0.7, max_hitch_angle=0.5))
    bent = chain_positions(np.array([[20.0, 8.0, 0.0]]), np.array([[0.0, 0.8, 0.8, 0.8]]), train)
    assert strict.hitch_violations(bent)[0].tolist() == [False, True, False, False]
    assert strict.first_bad_vehicle(bent[0]) == 2
    straight = chain_positions(np.array([[20.0, 8.0, 0.0]]), np.zeros((1, 4)), train)
    assert strict.valid(straight).all() and world.explain(straight[0]) == []


def test_verify_covers_the_motion_between_samples():
    """A final path's check (MotionModel.verify) refuses every motion that clips the map between samples.

    Coarse samples (0.8 m of body travel) make clipped corners common; each
    accepted motion is re-rolled 40 times finer and checked with shapely.
    """
    from tests.checks import MapTruth, check_bodies
    from trailerplan.kinematics.rollout import rollout, subdivide
    from trailerplan.planner.motion import MotionModel

    m = load_map("nav2-depot")
    train = benchmark_train()
    world = CollisionWorld(m, CACHE.get(m), train)
    model = MotionModel(world, 0.8)
    truth = MapTruth(m)
    rng = np.random.default_rng(5)
    near = sample_poses(m, train, 20000, rng, near=True)[:, 0]
    starts = chain_positions(near, np.repeat(near[:, 2:], train.n_vehicles - 1, axis=1), train)
    starts = starts[world.valid(starts)]
    clipped = accepted = 0
    for pose in starts[:800]:
        state = model.state_of(pose)
        heading = pose[0, 2] + rng.uniform(-1.0, 1.0)
        reach = rng.uniform(0.5, 2.0)
        offset = np.array([reach * np.cos(heading), reach * np.sin(heading), rng.uniform(-1.0, 1.0)])
        target = state[:3] + offset
        ok, poses = model.motion(state, target)
        if not ok:
            continue
        fine = rollout(subdivide(poses[:, 0], 40), train, poses[0, 1:, 2], max_step=0.002)
        problems, _ = check_bodies(truth, fine, train)
        clipped += bool(problems)
        if model.verify(poses):
            accepted += 1
            assert not problems, problems
    assert clipped > 0, "no motion clipped the map between samples: the test proves nothing"
    assert accepted > 50
