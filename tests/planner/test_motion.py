"""The motion model's strict twin against the final check between samples."""

import numpy as np
import pytest

from tests.scenes import TRACTOR, benchmark_train, make_train, tractor_in_hall
from trailerplan.kinematics.geometry import body_centres
from trailerplan.kinematics.rollout import chain_positions
from trailerplan.maps.bundled import load_map
from trailerplan.maps.geometry import build_geometry
from trailerplan.planner.collision import CollisionWorld
from trailerplan.planner.heuristic import HeuristicCache
from trailerplan.planner.motion import VERIFY_SLACK_M, MotionModel


def _hall_with_wall() -> MotionModel:
    # A wall whose lower face is the line y = 5 exactly.
    return tractor_in_hall((0, 0, 20, 10), (2, 5, 18, 6))


@pytest.mark.parametrize("gap_mm", [0.5, 1.0, 1.5, 1.9, 2.2, 3.0, 4.5, 6.0])
def test_what_the_strict_model_refuses_the_final_check_refuses_too(gap_mm):
    model = _hall_with_wall()
    half_width = TRACTOR["width"] / 2
    y = 5.0 - half_width - gap_mm / 1000
    # Along the wall, every sample the same gap from it.
    start, target = np.array([4.0, y, 0.0]), np.array([12.0, y, 0.0])
    ok, poses = model.motion(start, target)
    strict_ok, _ = model.strict().motion(start, target)
    assert ok  # the samples themselves are clear of the wall
    if not strict_ok:
        assert not model.verify(poses)
    # The twin refuses exactly the samples within its slack of the wall.
    assert strict_ok == (gap_mm > VERIFY_SLACK_M * 1000 + 0.05)


def test_the_strict_model_counts_its_own_motions():
    model = _hall_with_wall()
    strict = model.strict()
    assert strict is model.strict() and strict.strict() is strict
    model.motion(np.array([4.0, 2.0, 0.0]), np.array([8.0, 2.0, 0.0]))
    strict.motion(np.array([4.0, 2.0, 0.0]), np.array([8.0, 2.0, 0.0]))
    assert (model.motions_checked, strict.motions_checked, model.all_motions) == (1, 1, 2)


def _planner_shaped(world, n: int, rng: np.random.Generator) -> np.ndarray:
    """(3n, 3+N) states as bench/collision.py draws its poses: a third on open floor, a third
    within half a metre of racks and walls, a third in collision."""
    m, train = world.map, world.train
    x0, y0, x1, y1 = m.bounds
    got: dict[str, list[np.ndarray]] = {"open": [], "near": [], "hit": []}
    while any(len(v) < n for v in got.values()):
        tractor = np.column_stack(
            [rng.uniform(x0, x1, 500), rng.uniform(y0, y1, 500), rng.uniform(-np.pi, np.pi, 500)]
        )
        yaws = tractor[:, 2:3] + rng.uniform(-0.5, 0.5, (500, len(train.trailers)))
        poses = chain_positions(tractor, yaws, train)
        valid, clear = world.valid(poses), world.clearance_of(poses)
        for key, mask in (("open", valid & (clear > 1.0)), ("near", valid & (clear < 0.5)), ("hit", ~valid)):
            got[key].extend(np.concatenate([tractor[mask], yaws[mask]], axis=1)[: n - len(got[key])])
    return np.array([s for v in got.values() for s in v])


@pytest.mark.parametrize("name", ["nav2-warehouse", "demo-warehouse"])
def test_the_compiled_motion_pass_gives_the_reference_verdicts_and_poses(name):
    # The reference: the step-by-step path on a world whose undecided bodies go to FCL.
    # A raster map (merged cell boxes) and a layout (triangle prisms).
    m = load_map(name)
    train = benchmark_train()
    geometry = build_geometry(m)
    fused, reference = (MotionModel(CollisionWorld(m, geometry, train), 0.05) for _ in range(2))
    reference.fused = False
    reference.world.exact = False
    assert fused.fused
    rng = np.random.default_rng(7)
    states = _planner_shaped(fused.world, 100, rng)
    d = rng.uniform(0.3, 4.0, len(states))
    heading = states[:, 2] + rng.uniform(-1.5, 1.5, len(states))
    targets = np.column_stack(
        [
            states[:, 0] + d * np.cos(heading),
            states[:, 1] + d * np.sin(heading),
            heading + rng.uniform(-1, 1, len(d)),
        ]
    )
    field = HeuristicCache(2).get(m, 0.3, (5.0, -20.0))
    fused.world.stats.__init__()  # count only the motions' checks
    reference.world.stats.__init__()
    refused = valid = 0
    for use_field in (False, True):
        for model in (fused, reference):
            model.field = field if use_field else None
        for s, q in zip(states, targets, strict=True):
            a, b = fused.motion(s, q), reference.motion(s, q)
            assert a[0] == b[0]
            if a[0]:
                # The tractrix as heading vectors rounds apart from the angle form by ulps.
                valid += 1
                assert a[1].shape == b[1].shape
                np.testing.assert_allclose(a[1], b[1], rtol=0, atol=1e-9)
            refused += len(b[1]) == 0
    assert fused.motions_checked == reference.motions_checked == 2 * len(states)
    # Every way through the pass was taken: the field's refusals, bodies the pre-check left
    # to the exact test (and to FCL in the reference), and motions valid and not.
    assert refused > 10 and reference.world.stats.fcl > 0 and fused.world.stats.exact > 0
    assert fused.world.stats.fcl == 0
    assert 20 < valid < 2 * len(states) - 20


@pytest.mark.parametrize("name", ["nav2-warehouse", "nav2-depot", "demo-warehouse"])
def test_the_exact_test_gives_fcl_verdicts_on_bodies_near_the_map(name):
    m = load_map(name)
    train = benchmark_train()
    world = CollisionWorld(m, build_geometry(m), train, clearance=0.05)
    rng = np.random.default_rng(11)
    x0, y0, x1, y1 = m.extent
    # Bodies near walls and racks (or past the map's edge) are what the pre-check leaves.
    tractor = np.column_stack(
        [
            rng.uniform(x0 - 0.5, x1 + 0.5, 3000),
            rng.uniform(y0 - 0.5, y1 + 0.5, 3000),
            rng.uniform(-4, 4, 3000),
        ]
    )
    poses = chain_positions(tractor, tractor[:, 2:3] + rng.uniform(-0.6, 0.6, (3000, 3)), train)
    near = world.clearance_of(poses) < 0.3
    exact = world.exact_hits(poses)
    centres = body_centres(poses, train)
    fcl = np.array(
        [
            [world._fcl_hit(v, centres[k, v, 0], centres[k, v, 1], poses[k, v, 2]) for v in range(4)]
            for k in range(len(poses))
        ]
    )
    assert near.sum() > 300 and 0.1 < fcl.mean() < 0.9
    np.testing.assert_array_equal(exact, fcl)


def test_a_steered_train_takes_the_reference_way():
    m = load_map("nav2-warehouse")
    model = MotionModel(CollisionWorld(m, build_geometry(m), make_train("three_point", n=2)), 0.05)
    assert not model.fused


def test_a_motion_whose_trailers_swing_fast_is_rolled_out_finer_the_same_way():
    # Short links swing faster than the tractor turns: their corners outrun the resolution.
    train = make_train("on_axle", n=2, link=0.25)
    m = load_map("demo-warehouse")
    geometry = build_geometry(m)
    fused, reference = (MotionModel(CollisionWorld(m, geometry, train), 0.05) for _ in range(2))
    reference.fused = False
    rng = np.random.default_rng(3)
    finer = 0
    for _ in range(40):
        s = np.array([6.0, 4.0, 0.0, *rng.uniform(-1.0, 1.0, 2)])
        q = np.array([6.0 + rng.uniform(1, 3), 4.0 + rng.uniform(-1, 1), rng.uniform(-1, 1)])
        a, b = fused.motion(s, q), reference.motion(s, q)
        assert a[0] == b[0]
        if a[0]:
            assert np.array_equal(a[1], b[1])  # both rolled out by kinematics.rollout
        finer += len(b[1]) > len(reference.curve(s[:3], q[:3]))
    assert finer > 5


def _plain_verify(model: MotionModel, poses: np.ndarray) -> bool:
    """MotionModel.verify as its docstring defines it, every interval looked at in order."""
    from trailerplan.kinematics.rollout import rollout, subdivide
    from trailerplan.planner.motion import VERIFY_STEP_M, _largest_corner_move

    if len(poses) < 2:
        return bool(model.world.valid(poses).all())
    step = _largest_corner_move(poses, *model._extents)
    free = model._grown(step / 2).valid(poses)
    bad = ~(free[:-1] & free[1:])
    if not bad.any():
        return True
    if step <= VERIFY_STEP_M:
        return False
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(np.int8), [0]])))
    for i, j in zip(edges[::2], edges[1::2], strict=True):
        piece = rollout(subdivide(poses[i : j + 1, 0], 4), model.train, poses[i, 1:, 2], model.rollout_step)
        if not _plain_verify(model, piece):
            return False
    return True


def test_the_final_check_gives_one_verdict_wherever_it_looks_first():
    """verify() looks first where its last refusal was found; its verdicts are the plain check's."""
    rng = np.random.default_rng(2)
    m = load_map("nav2-warehouse")
    train = benchmark_train()
    geometry = build_geometry(m)
    drawn = MotionModel(CollisionWorld(m, geometry, train, 0.0), 0.05)
    # Checked with a margin of 10 cm: of motions drawn clear of the racks at their samples, those
    # less than that clear, along a few samples or many, are refused after refining.
    model = MotionModel(CollisionWorld(m, geometry, train, 0.1), 0.05)
    starts = _planner_shaped(drawn.world, 40, rng)[40:80]  # the ones within half a metre of the racks
    motions = []
    for start in starts:
        for _ in range(6):
            reach = rng.uniform(0.5, 3.0)
            heading = start[2] + rng.uniform(-0.6, 0.6)
            turn = rng.uniform(-1, 1)
            target = start[:3] + np.array([reach * np.cos(heading), reach * np.sin(heading), turn])
            ok, poses = drawn.motion(start, target)
            if ok and len(poses) > 8:
                motions.append(poses)
    assert len(motions) > 60
    plain = [_plain_verify(model, p) for p in motions]
    assert 5 <= plain.count(False) <= len(motions) - 5  # refusals and passes both
    # In order, each refusal leading the next check to its place; then with that place moved
    # to where every other motion runs.
    assert [model.verify(p) for p in motions] == plain
    for k, p in enumerate(motions):
        model._trouble = motions[(k * 7) % len(motions)][len(p) // 2 % 8, 0, :2].copy()
        assert model.verify(p) == plain[k], k
