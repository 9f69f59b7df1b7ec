"""The obstacle heuristic's lower bound is a true lower bound: against an exact 2-D shortest path.

On small layouts of rectangles the shortest path for a disc of the tractor's
inscribed radius is found exactly (a visibility graph over the inflated
obstacles, in shapely); the bound must never exceed it, and must not be
uselessly loose. Every plan's length is above its bound too.
"""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
import shapely
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from tests.scenes import make_train
from trailerplan.maps.layout import layout_from_geojson
from trailerplan.planner.heuristic import GUIDE_CLEARANCE_M, distance_field, guide_field
from trailerplan.planner.plan import plan
from trailerplan.planner.problem import Goal, PlanOptions, Start


def _layout(rects: list[tuple[float, float, float, float]]) -> dict:
    feats = [
        {
            "type": "Feature",
            "properties": {"role": "boundary"},
            "geometry": shapely.geometry.mapping(shapely.box(0, 0, 20, 12)),
        }
    ]
    for r in rects:
        feats.append(
            {
                "type": "Feature",
                "properties": {"role": "obstacle"},
                "geometry": shapely.geometry.mapping(shapely.box(*r)),
            }
        )
    return json.loads(json.dumps({"type": "FeatureCollection", "features": feats}))  # tuples to lists


def _exact(rects, radius: float, a: tuple[float, float], b: tuple[float, float]) -> float:
    """Shortest path for a point kept ``radius`` from every rectangle and the walls (visibility graph)."""
    walls = shapely.difference(shapely.box(-5, -5, 25, 17), shapely.box(0, 0, 20, 12))
    # Inflated with many segments per corner: the polygon lies inside the true inflated shape,
    # so paths round it are never longer than the true shortest path.
    blocked = shapely.union_all(
        [shapely.buffer(shapely.box(*r), radius, quad_segs=32) for r in rects]
        + [shapely.buffer(walls, radius, quad_segs=32)]
    )
    inner = shapely.buffer(blocked, -1e-6)
    nodes = [a, b]
    for g in getattr(blocked, "geoms", [blocked]):
        for ring in [g.exterior, *g.interiors]:
            nodes += [tuple(p) for p in np.asarray(ring.coords)[:-1]]
    n = len(nodes)
    w = np.zeros((n, n))
    for i, j in itertools.combinations(range(n), 2):
        seg = shapely.LineString([nodes[i], nodes[j]])
        if not seg.intersects(inner):
            w[i, j] = w[j, i] = seg.length
    return float(dijkstra(csr_matrix(w), indices=0)[1])


SCENES = [
    ([(4, 0, 6, 8), (10, 4, 12, 12), (14, 0, 16, 7)], (2.0, 2.0), (18.0, 2.0)),  # a slalom
    ([(6, 2, 14, 10)], (3.0, 6.0), (17.0, 6.0)),  # round one block
    ([(8, 0, 9, 5.5), (8, 6.5, 9, 12)], (4.0, 6.0), (16.0, 6.0)),  # through a 1 m gap
    ([], (2.0, 2.0), (18.0, 10.0)),  # open floor: the straight line
]


@pytest.mark.parametrize(("rects", "a", "b"), SCENES)
@pytest.mark.parametrize("radius", [0.2, 0.3])
def test_lower_bound_never_exceeds_the_exact_shortest_path(rects, a, b, radius):
    m = layout_from_geojson(_layout(rects))
    field = distance_field(m, radius, b)
    bound = field.lower_bound(a[0], a[1], b, 0.0)
    exact = _exact(rects, radius, a, b)
    assert bound <= exact + 1e-9, (bound, exact)
    # ... and close to it: within the grid's own slack of the octile excess and two cells.
    assert bound >= exact / 1.0824 - 1.0, (bound, exact)


def test_a_closed_gap_makes_the_bound_go_round():
    # The 1 m gap is too narrow for a 0.6 m disc: the bound goes round the wall's end.
    rects = [(8, 0, 9, 5.5), (8, 6.5, 9, 11.0)]
    m = layout_from_geojson(_layout(rects))
    open_bound = distance_field(m, 0.2, (16.0, 6.0)).lower_bound(4.0, 6.0, (16.0, 6.0), 0.0)
    shut_bound = distance_field(m, 0.6, (16.0, 6.0)).lower_bound(4.0, 6.0, (16.0, 6.0), 0.0)
    assert open_bound < 12.5 < shut_bound <= _exact(rects, 0.6, (4.0, 6.0), (16.0, 6.0)) + 1e-9


def _obstacles(rects) -> shapely.Geometry:
    walls = shapely.difference(shapely.box(-5, -5, 25, 17), shapely.box(0, 0, 20, 12))
    return shapely.union_all([shapely.box(*r) for r in rects] + [walls])


def test_the_guide_never_leads_through_a_crack_no_body_fits_through():
    # A wall with a 0.3 m crack: the bound's field may pass it (its safe-side allowance),
    # a 0.6 m wide tractor cannot; the way round is over the wall's end, 2 m wide.
    rects = [(9, 0, 10, 6), (9, 6.3, 10, 10)]
    m = layout_from_geojson(_layout(rects))
    walls = _obstacles(rects)
    bound = distance_field(m, 0.2, (16.0, 6.0)).corridor(4.0, 6.0)
    guide = guide_field(m, 0.3, (16.0, 6.0)).corridor(4.0, 6.0)
    assert shapely.distance(walls, shapely.points(bound[:, :2])).min() < 0.3  # through the crack
    assert shapely.distance(walls, shapely.points(guide[:, :2])).min() >= 0.3
    assert guide[:, 1].max() > 10.0  # over the wall's end
    assert np.hypot(*(guide[-1, :2] - (16.0, 6.0))) < 0.5


def test_the_guide_keeps_to_the_middle_of_an_aisle():
    # Round one block through 2 m aisles: the shortest way hugs the block, the guide keeps
    # as far off as the aisle allows (its middle is 1 m off, GUIDE_CLEARANCE_M).
    rects = [(6, 2, 14, 10)]
    m = layout_from_geojson(_layout(rects))
    block = shapely.box(*rects[0])
    for field, near, far in (
        (distance_field(m, 0.2, (17.0, 6.0)), 0.0, 0.4),
        (guide_field(m, 0.3, (17.0, 6.0)), GUIDE_CLEARANCE_M - 0.25, GUIDE_CLEARANCE_M + 0.25),
    ):
        way = field.corridor(3.0, 6.0)
        alongside = way[(way[:, 0] > 7) & (way[:, 0] < 13), :2]
        off = shapely.distance(block, shapely.points(alongside))
        assert len(alongside) > 8
        assert near <= off.min() and off.max() <= far, (off.min(), off.max())


def test_every_plan_is_at_least_its_lower_bound():
    m = layout_from_geojson(_layout([(6, 2, 14, 10)]))
    train = make_train("off_axle", 2)
    p = plan(m, train, Start(3.5, 6.0, 0.0), Goal(17.0, 6.0, 0.0), PlanOptions(seed=1, time_limit=10))
    assert p.status == "solved"
    assert 0 < p.metrics["lower_bound_m"] <= p.metrics["length_m"]
    assert p.metrics["length_over_lower_bound"] == pytest.approx(
        p.metrics["length_m"] / p.metrics["lower_bound_m"], rel=1e-3
    )
    assert math.isfinite(p.metrics["lower_bound_m"])


@pytest.mark.parametrize("name", ["nav2-depot", "nav2-warehouse"])
def test_the_field_never_closes_a_place_a_valid_tractor_can_be(name):
    """Motions are refused on the field's infinite cells: every valid pose must lie on a finite one.

    Valid straight trains (the collision world's verdict) are sampled near the
    map's walls, where erosion errors would show; each one's tractor cell must
    be open in the eroded graph the fields are computed on.
    """
    from tests.scenes import benchmark_train
    from trailerplan.kinematics.rollout import chain_positions
    from trailerplan.maps.bundled import load_map
    from trailerplan.maps.geometry import GeometryCache
    from trailerplan.planner.collision import CollisionWorld
    from trailerplan.planner.heuristic import _graph

    m = load_map(name)
    train = benchmark_train()
    world = CollisionWorld(m, GeometryCache().get(m), train)
    body = train.tractor.body
    radius = min(body.front, body.rear, body.width / 2)
    graph = _graph(m, radius)
    rng = np.random.default_rng(3)
    rows, cols = np.nonzero(m.blocked & ~np.roll(m.blocked, 1, axis=0))
    pick = rng.integers(0, len(rows), 20000)
    xy = np.stack([m.origin[0] + cols[pick] * m.resolution, m.origin[1] + rows[pick] * m.resolution], 1)
    xy += rng.normal(0, 0.4, xy.shape)
    yaw = rng.uniform(-np.pi, np.pi, len(xy))
    poses = chain_positions(np.column_stack([xy, yaw]), np.repeat(yaw[:, None], 3, axis=1), train)
    valid = poses[world.valid(poses)][:, 0, :2]
    assert len(valid) > 500
    r = np.floor((valid[:, 1] - graph.origin[1]) / graph.cell).astype(int)
    c = np.floor((valid[:, 0] - graph.origin[0]) / graph.cell).astype(int)
    assert (graph.index[r, c] >= 0).all(), "a valid tractor position lies on a cell the erosion closed"
    # Non-vacuous: the field does close cells, and a line through a wall is refused.
    assert (graph.index < 0).mean() > 0.01
    field = distance_field(m, radius, tuple(valid[0]))
    assert field.all_open(valid[:1])
    through = np.linspace(valid[0], valid[0] + [60.0, 0.0], 400)
    assert not field.all_open(through)
