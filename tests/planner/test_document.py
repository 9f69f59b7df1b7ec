"""The plan document's footprints: on a 0.1 mm grid, valid, and still holding every point they served."""

import gc
import json
import math

import numpy as np
import pytest
import shapely
import shapely.geometry

from tests.scenes import benchmark_train
from trailerplan.kinematics.path import Arc, Line, sample_segments
from trailerplan.kinematics.rollout import rollout
from trailerplan.planner.document import geojson_polygon, on_grid, plan_to_dict
from trailerplan.planner.footprint import swept_footprints
from trailerplan.planner.plan import Plan


def _driven():
    train = benchmark_train()
    segments = [Line(1.0), Arc(1.5, 2.0), Arc(2.0, -1.2), Line(0.7)]
    tractor, s = sample_segments(segments, (3.1, -2.7, 0.4), 0.03)
    poses = rollout(tractor, train, np.full(3, 0.4))
    return train, poses, s


def _decimals(geometry: dict) -> int:
    coords = np.asarray(shapely.get_coordinates(shapely.geometry.shape(geometry)))
    return max(len(repr(float(c)).partition(".")[2]) for c in coords.ravel())


def test_a_swept_footprint_is_served_on_the_grid_and_still_holds_it():
    train, poses, _ = _driven()
    footprints, union = swept_footprints(poses, train)
    for geom in [*footprints, union]:
        served = geojson_polygon(geom)
        shape = shapely.geometry.shape(served)
        assert shape.is_valid and shapely.covers(shape, geom)
        xy = shapely.get_coordinates(shape)
        np.testing.assert_allclose(xy * 1e4, np.round(xy * 1e4), atol=1e-6)  # on the 0.1 mm grid
        assert _decimals(served) <= 4  # and written so: 12.3457, not 12.345700000000001
        # Grown by the rounding's margin and no more: 0.2 mm along an outline of some 20 m.
        assert 0 < shape.area - geom.area < 2.5e-4 * geom.length


# A crack thinner than the grid, two vertices a rounding apart, two boxes 0.41 mm apart, a
# hole that the growth leaves two hundredths of a millimetre wide.
AWKWARD = [
    shapely.box(0, 0, 2, 1).difference(shapely.box(0.7, 0.3, 0.7 + 3e-5, 0.6)),
    shapely.Polygon([(0, 0), (1, 0), (1, 1), (1.00003, 1.00002), (0, 1)]),
    shapely.MultiPolygon([shapely.box(0, 0, 1, 1), shapely.box(1.00041, 0, 2, 1)]),
    shapely.box(0, 0, 1, 1).difference(shapely.box(0.50003, 0.50003, 0.50045, 0.50045)),
]


@pytest.mark.parametrize("geom", AWKWARD)
def test_awkward_outlines_still_give_a_valid_polygon_holding_them(geom):
    served = on_grid(geom)
    assert served.is_valid and shapely.covers(served, geom)
    xy = shapely.get_coordinates(served)
    np.testing.assert_allclose(xy * 1e4, np.round(xy * 1e4), atol=1e-6)


@pytest.mark.parametrize("enabled", [True, False])
def test_the_document_leaves_the_cycle_collector_as_it_found_it(enabled):
    train, poses, s = _driven()
    footprints, union = swept_footprints(poses, train)
    plan = Plan("solved", poses, s, train, footprints, union, np.zeros(len(s)), np.zeros(len(s)))
    was = gc.isenabled()
    try:
        (gc.enable if enabled else gc.disable)()
        doc = json.loads(json.dumps(plan_to_dict(plan)))
        assert gc.isenabled() is enabled
    finally:
        (gc.enable if was else gc.disable)()
    assert np.asarray(doc["poses"]).shape == poses.shape
    assert math.isclose(doc["footprints"]["features"][-1]["properties"]["area_m2"], round(union.area, 4))
