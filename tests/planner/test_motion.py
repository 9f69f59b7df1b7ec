"""The motion model's strict twin against the final check between samples."""

import json

import numpy as np
import pytest
import shapely

from tests.scenes import TRACTOR
from trailerplan.kinematics.train import train_from_mapping
from trailerplan.maps.geometry import build_geometry
from trailerplan.maps.layout import layout_from_geojson
from trailerplan.planner.collision import CollisionWorld
from trailerplan.planner.motion import VERIFY_SLACK_M, MotionModel


def _hall_with_wall() -> MotionModel:
    # A wall whose lower face is the line y = 5 exactly (a layout keeps its exact polygons).
    feats = [("boundary", shapely.box(0, 0, 20, 10)), ("obstacle", shapely.box(2, 5, 18, 6))]
    features = [
        {"type": "Feature", "properties": {"role": r}, "geometry": shapely.geometry.mapping(g)}
        for r, g in feats
    ]
    m = layout_from_geojson(json.loads(json.dumps({"type": "FeatureCollection", "features": features})))
    train = train_from_mapping({"tractor": TRACTOR, "trailers": []})
    return MotionModel(CollisionWorld(m, build_geometry(m), train, 0.0), 0.05)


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
