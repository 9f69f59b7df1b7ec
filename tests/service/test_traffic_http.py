"""Traffic rules uploaded with a map_server map, against a real server: overlay and Nav2 masks."""

from __future__ import annotations

import json
from pathlib import Path

import httpx
import numpy as np
import pytest

from tests.planner.test_traffic import LOWER_WESTBOUND, _box, _cells, _ros, _wrong_way_samples
from tests.scenes import TRACTOR
from tests.service.server import Server


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("traffic"), workers=2).start()
    yield srv
    srv.stop()


def _hall(tmp_path) -> str:
    px = np.full((200, 440), 254)
    px[:2], px[-2:], px[:, :2], px[:, -2:] = 0, 0, 0, 0
    px[_cells(8, 8, 36, 12)] = 0
    return _ros(tmp_path, "hall", px)


def test_a_scan_uploaded_with_an_overlay_and_a_speed_mask_plans_under_both(server, tmp_path):
    hall = _hall(tmp_path)
    mask_px = np.zeros((200, 440))
    mask_px[_cells(18, 12, 26, 18)] = 77  # rint(100 * 77 / 255) = 30 -> 0.30 m/s
    mask = _ros(tmp_path, "speed", mask_px, negate=1, occupied_thresh=1.0, free_thresh=0.0, mode="scale")
    overlay = {"type": "FeatureCollection", "features": [LOWER_WESTBOUND]}
    files = {
        "yaml": ("hall.yaml", Path(hall).read_bytes()),
        "image": ("hall.pgm", (tmp_path / "hall.pgm").read_bytes()),
        "zones": ("zones.geojson", json.dumps(overlay).encode()),
        "speed_mask": ("speed.yaml", Path(mask).read_bytes()),
        "speed_mask_image": ("speed.pgm", (tmp_path / "speed.pgm").read_bytes()),
    }
    r = httpx.post(server.url + "/maps", files=files, data={"speed_filter": "2,0,0.01"}, timeout=60)
    assert r.status_code == 201, r.text
    ident = r.json()["id"]
    zones = httpx.get(f"{server.url}/maps/{ident}/zones", timeout=30).json()["features"]
    assert sorted(f["properties"]["role"] for f in zones) == ["one_way", "speed_limit"]
    assert (
        next(f for f in zones if f["properties"]["role"] == "speed_limit")["properties"]["max_speed_mps"]
        == 0.3
    )
    train = {"tractor": TRACTOR, "trailers": []}
    body = {
        "map": {"id": ident},
        "train": train,
        "start": {"x": 4, "y": 5, "yaw": 0},
        "goal": {"x": 40, "y": 5, "yaw": 0},
        "options": {"seed": 2, "time_limit": 10},
    }
    plan = httpx.post(server.url + "/plan", json=body, timeout=120).json()
    assert plan["status"] == "solved", plan
    poses, v = np.asarray(plan["poses"]), np.asarray(plan["v"])
    assert _wrong_way_samples(poses, LOWER_WESTBOUND) == 0  # round by the upper aisle
    x, y = poses[:, 0, 0], poses[:, 0, 1]
    in_zone = (x > 18.5) & (x < 25.5) & (y > 12.5) & (y < 17.5)  # the tractor well inside
    assert in_zone.sum() > 20 and v[in_zone].max() <= 0.3 + 1e-9


@pytest.mark.parametrize(
    ("extra", "data", "field"),
    [
        (
            {
                "zones": (
                    "z.geojson",
                    json.dumps(
                        {"type": "FeatureCollection", "features": [_box(1, 1, 2, 2, role="one_way", yaw=90)]}
                    ).encode(),
                )
            },
            {},
            "features[0].properties.yaw",
        ),
        ({"speed_mask": ("s.yaml", b"image: s.pgm\n")}, {}, "speed_mask"),
        ({}, {"speed_filter": "3,0,1"}, None),
    ],
)
def test_bad_rules_in_an_upload_are_422_naming_the_field(server, tmp_path, extra, data, field):
    hall = _hall(tmp_path)
    files = {
        "yaml": ("hall.yaml", Path(hall).read_bytes()),
        "image": ("hall.pgm", (tmp_path / "hall.pgm").read_bytes()),
    }
    r = httpx.post(server.url + "/maps", files={**files, **extra}, data=data, timeout=60)
    if field is None:  # a bad filter with no mask to apply it to is refused all the same
        assert r.status_code == 422 and r.json()["detail"]["field"] == "speed_filter"
        return
    assert r.status_code == 422, r.text
    assert field in (r.json()["detail"]["field"] or "")
    assert (
        len(httpx.get(server.url + "/maps", timeout=30).json()["maps"]) >= 4
    )  # nothing half-stored broke listing
