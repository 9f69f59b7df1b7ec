import copy
import json

import pytest

from tests.scenes import TRACTOR, trailer
from trailerplan.errors import InvalidTrainError
from trailerplan.kinematics.train import DriveLimits, load_train, train_from_mapping, train_to_mapping

BASE = {
    "name": "t",
    "tractor": TRACTOR,
    "trailers": [trailer("off_axle"), trailer("on_axle"), trailer("three_point", steering_gain=0.4)],
}


def spec_with(path, value):
    spec = copy.deepcopy(BASE)
    target = spec
    for key in path[:-1]:
        target = target[key]
    if value is DELETE:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return spec


DELETE = object()


@pytest.mark.parametrize(
    ("path", "value", "field", "message"),
    [
        (("trailers", 0, "link_length"), 0.0, "trailers[0].link_length", "must be at least 0.001 m"),
        (("trailers", 0, "link_length"), -1.0, "trailers[0].link_length", "must be at least 0.001 m"),
        (("trailers", 0, "width"), 0, "trailers[0].width", "must be at least 0.001 m"),
        (("tractor", "front"), -0.1, "tractor.front", "must be at least 0.001 m"),
        (("trailers", 0, "hitch_offset"), -0.2, "trailers[0].hitch_offset", "must not be negative"),
        (("trailers", 1, "hitch_offset"), 0.3, "trailers[1].hitch_offset", "must be 0 for an on_axle"),
        (("trailers", 2, "steering_gain"), 1.0, "trailers[2].steering_gain", "[0, 1)"),
        (("trailers", 2, "steering_gain"), -0.1, "trailers[2].steering_gain", "[0, 1)"),
        (("trailers", 0, "steering_gain"), 0.5, "trailers[0].steering_gain", "only to three_point"),
        (("trailers", 0, "max_hitch_angle"), 3.2, "trailers[0].max_hitch_angle", "(0, pi)"),
        (("trailers", 0, "max_hitch_angle"), 0.0, "trailers[0].max_hitch_angle", "(0, pi)"),
        # 60 was meant in degrees: told so, with the value in radians (60° = 1.0472 rad).
        (("trailers", 0, "max_hitch_angle"), 60, "trailers[0].max_hitch_angle", "degrees: 1.0472 rad)"),
        (("trailers", 0, "max_hitch_angle"), 3.2, "trailers[0].max_hitch_angle", "is in radians"),
        (
            ("tractor", "min_turning_radius"),
            0.0,
            "tractor.min_turning_radius",
            "at least 0.001 m (1 mm) for a car",
        ),
        # The README's lower end of every length, 1 mm, holds for the turning radius too.
        (
            ("tractor", "min_turning_radius"),
            1e-9,
            "tractor.min_turning_radius",
            "at least 0.001 m (1 mm) for a car",
        ),
        (("tractor", "name"), 1, "tractor", "unknown key 'name'"),
        (("name",), "a\x00b", "name", "must be 1 to 64 printable characters"),
        (("name",), "\ud800", "name", "must be 1 to 64 printable characters"),
        (("name",), "n" * 65, "name", "must be 1 to 64 printable characters"),
        (("tractor", "wheels"), 4, "tractor", "unknown key 'wheels'"),
        (("trailers", 1, "colour"), "red", "trailers[1]", "unknown key 'colour'"),
        (("trailers", 0, "link_length"), float("nan"), "trailers[0].link_length", "must be finite"),
        (("trailers", 0, "front"), float("inf"), "trailers[0].front", "must be finite"),
        (("trailers", 0, "hitch"), "ball", "trailers[0].hitch", "must be one of"),
        (("trailers", 0, "link_length"), "long", "trailers[0].link_length", "must be a number"),
        (("trailers", 0, "link_length"), DELETE, "trailers[0].link_length", "is required"),
        (("tractor", "kind"), "tank", "tractor.kind", "must be one of"),
        (("tractor", "max_speed"), 0.0, "tractor.max_speed", "must lie in [0.01, 10]"),
        (("tractor", "max_speed"), 11, "tractor.max_speed", "must lie in [0.01, 10]"),
        (("tractor", "max_accel"), -1, "tractor.max_accel", "must lie in [0.01, 10]"),
        (("tractor", "max_decel"), float("inf"), "tractor.max_decel", "must be finite"),
        (("tractor", "max_lateral_accel"), "fast", "tractor.max_lateral_accel", "must be a number"),
        (("tractor", "max_curvature_rate"), 1000, "tractor.max_curvature_rate", "at most 100"),
        (("trailers", 1, "max_speed"), 0.0, "trailers[1].max_speed", "must lie in [0.01, 10]"),
    ],
)
def test_invalid_fields_are_named(path, value, field, message):
    with pytest.raises(InvalidTrainError) as info:
        train_from_mapping(spec_with(path, value), source="fleet.yaml")
    assert info.value.field == field
    assert message in str(info.value)
    assert str(info.value).startswith(f"fleet.yaml: {field}: ")


def test_drive_limits_defaults_and_round_trip():
    train = train_from_mapping(BASE)
    assert train.tractor.drive == DriveLimits()
    assert train.tractor.drive.max_curvature_rate == 1.0
    diff = train_from_mapping({"tractor": {"kind": "differential", "front": 0.4, "rear": 0.4, "width": 0.5}})
    assert diff.tractor.drive.max_curvature_rate is None  # steers by wheel speeds
    assert train_from_mapping(train_to_mapping(diff)) == diff
    given = spec_with(("tractor", "max_speed"), 2.5)
    given["trailers"][1]["max_speed"] = 0.7
    slow = train_from_mapping(given)
    assert slow.tractor.drive.max_speed == 2.5 and slow.trailers[1].max_speed == 0.7
    assert slow.trailers[0].max_speed is None
    assert train_from_mapping(train_to_mapping(slow)) == slow


def test_round_trip_and_defaults():
    train = train_from_mapping(BASE)
    assert train_from_mapping(train_to_mapping(train)) == train
    assert train.trailers[1].hitch_offset == 0
    assert train.trailers[2].steering_gain == 0.4
    assert train.steered


def test_load_files(tmp_path):
    p = tmp_path / "t.json"
    p.write_text(json.dumps(BASE))
    assert load_train(p).name == "t"
    bad = tmp_path / "bad.yaml"
    bad.write_text("tractor: [unclosed")
    with pytest.raises(InvalidTrainError, match="bad.yaml: is not valid YAML/JSON"):
        load_train(bad)
    with pytest.raises(InvalidTrainError, match="missing.yaml: cannot read file"):
        load_train(tmp_path / "missing.yaml")


def test_planning_radius_respects_zigzag_bound():
    spec = spec_with(("tractor",), {"kind": "differential", "front": 0.5, "rear": 0.2, "width": 0.5})
    spec["trailers"] = [trailer("off_axle", 1.6)]
    assert train_from_mapping(spec).planning_radius == pytest.approx(0.8)
