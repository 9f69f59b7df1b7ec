"""Swept footprints from the traces of each body's cross-sections, held to the union of its bodies.

The reference is computed here independently of the planner: the union of the
convex hulls of each body at consecutive samples (the area a body covers from
one sample to the next, up to the chord of its corners' arcs).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from tests.scenes import TRACTOR, benchmark_train, make_train
from trailerplan.kinematics.geometry import body_corners
from trailerplan.kinematics.path import Arc, Line, sample_segments
from trailerplan.kinematics.rollout import chain_positions, rollout
from trailerplan.maps.bundled import load_map
from trailerplan.planner.footprint import swept_footprints
from trailerplan.planner.plan import plan
from trailerplan.planner.problem import Goal, PlanOptions, Start


def _reference(poses: np.ndarray, train) -> list[shapely.Geometry]:
    corners = body_corners(poses, train)
    out = []
    for v in range(train.n_vehicles):
        pairs = np.concatenate([corners[:-1, v], corners[1:, v]], axis=1) if len(poses) > 1 else corners[:, v]
        out.append(shapely.union_all(shapely.convex_hull(shapely.multipoints(pairs))))
    return out


def _uncovered(poses: np.ndarray, train, footprints, within: float) -> int:
    corners = body_corners(poses, train)
    bad = 0
    for v, area in enumerate(footprints):
        grown = shapely.buffer(area, within)
        bad += int((~shapely.covers(grown, shapely.polygons(corners[:, v]))).sum())
    return bad


def _check(poses: np.ndarray, train) -> None:
    footprints, swept = swept_footprints(poses, train)
    assert _uncovered(poses, train, footprints, 1e-6) == 0
    assert _uncovered(poses, train, [swept] * train.n_vehicles, 1e-6) == 0
    reference = _reference(poses, train)
    for own, ref in zip(footprints, reference, strict=True):
        assert own.area <= 1.02 * ref.area
        # Not smaller than the bodies' own union less a sliver: it is no mere outline.
        assert own.area >= 0.98 * ref.area
    assert swept.area <= 1.02 * shapely.union_all(reference).area


def test_a_planned_mission_sweeps_every_body_and_little_more():
    m = load_map("demo-warehouse")
    train = benchmark_train()
    result = plan(m, train, Start(6.0, 4.0, 0.0), Goal(19.75, 19.5, math.pi / 2), PlanOptions(seed=3))
    assert result.solved, result.reason
    _check(result.poses, train)


def _drive(train, segments, start=(0.0, 0.0, 0.0), spacing=0.025) -> np.ndarray:
    tractor, _ = sample_segments(segments, start, spacing=spacing)
    return rollout(tractor, train, np.full(len(train.trailers), start[2]))


@pytest.mark.parametrize("hitch", ["off_axle", "on_axle", "three_point"])
def test_s_bends_a_u_turn_and_reversing(hitch):
    train = make_train(hitch, n=2, link=0.5)
    # Left, straight, right (the turn changes side), a U-turn, then backing out straight.
    forward = _drive(train, [Arc(1.5, 1.2), Line(1.0), Arc(2.0, -1.5), Arc(1.3, math.pi)])
    x, y, yaw = forward[-1, 0]
    d = np.linspace(0.0, 2.0, 81)
    tractor = np.column_stack([x - d * math.cos(yaw), y - d * math.sin(yaw), np.full_like(d, yaw)])
    back = rollout(tractor, train, forward[-1, 1:, 2])
    _check(np.concatenate([forward, back[1:]]), train)


def test_one_sample_and_a_train_standing_still():
    train = benchmark_train()
    one = chain_positions(np.array([1.0, 2.0, 0.3]), np.full(len(train.trailers), 0.3), train)[None]
    _check(one, train)
    still = np.repeat(one, 5, axis=0)
    footprints, swept = swept_footprints(still, train)
    assert _uncovered(still, train, footprints, 1e-6) == 0
    assert swept.area == pytest.approx(sum(b.length * b.width for b in train.bodies), rel=0.01)


def test_footprint_geojson_is_what_shapely_maps_it_to():
    import json

    import shapely.geometry

    from trailerplan.planner.document import _geojson_geometry

    ring = shapely.box(0, 0, 3, 3).difference(shapely.box(1, 1, 2, 2))  # a hole
    for geom in (ring, shapely.MultiPolygon([ring, shapely.box(5, 5, 6, 7)]), shapely.Polygon()):
        assert json.dumps(_geojson_geometry(geom)) == json.dumps(shapely.geometry.mapping(geom))


def test_a_tight_circle_driven_round_more_than_once():
    # 2.8 m round a 0.4 m radius: more than a whole turn within one strip's 128 samples,
    # and a trailer swinging in tighter still.
    train = make_train("off_axle", n=1, link=0.5, tractor={**TRACTOR, "min_turning_radius": 0.4})
    poses = _drive(train, [Line(0.5), Arc(0.4, 2.25 * math.pi), Line(0.5)])
    _check(poses, train)
