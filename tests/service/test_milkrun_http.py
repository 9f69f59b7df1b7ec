"""Milk runs over HTTP, against a real server: stations, a tour, a matrix, and their errors."""

from __future__ import annotations

from pathlib import Path

import httpx
import numpy as np
import pytest
import yaml

from tests.checks import MapTruth, check_plan
from tests.service.server import Server
from trailerplan.maps.bundled import load_map
from trailerplan.planner.document import plan_from_dict

TRAIN = yaml.safe_load((Path(__file__).resolve().parents[2] / "examples" / "tugger3.yaml").read_text())


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("milkrun"), workers=2).start()
    yield srv
    srv.stop()


def test_stations_are_listed_and_a_misspelt_map_is_a_404(server):
    r = httpx.get(server.url + "/maps/demo-warehouse/stations", timeout=30)
    assert r.status_code == 200, r.text
    names = [s["name"] for s in r.json()["stations"]]
    assert "supermarket" in names and len(names) >= 6
    assert httpx.get(server.url + "/maps/demo-warehous/stations", timeout=30).status_code == 404


def test_a_tour_over_http_is_one_valid_drive_with_its_stops(server):
    tour = {
        "start": "supermarket",
        "stops": [{"station": "line-1", "align": 1, "dwell_s": 20}, {"station": "line-2", "align": 2}],
        "return_to_start": False,
        "options": {"seed": 1, "time_limit": 10},
    }
    body = {"map": {"name": "demo-warehouse"}, "train": TRAIN, "tour": tour}
    r = httpx.post(server.url + "/tours", json=body, timeout=180)
    assert r.status_code == 200, r.text
    doc = r.json()
    assert doc["status"] == "solved"
    plan = plan_from_dict(doc)
    assert check_plan(MapTruth(load_map("demo-warehouse")), plan) == []
    stops = doc["tour"]["stops"]
    assert [s["station"] for s in stops] == ["line-1", "line-2"]
    assert stops[0]["depart_s"] == pytest.approx(stops[0]["arrive_s"] + 20, abs=1e-3)
    assert np.all(np.diff(np.asarray(doc["t"])) >= 0)


@pytest.mark.parametrize(
    ("tour", "field"),
    [
        ({"start": "supermarket", "stops": []}, "stops"),
        ({"start": "supermarket", "stops": [{"station": "line-1"}] * 201}, "stops"),
        ({"start": "supermarket", "stops": [{"station": "lin-1"}]}, "stops[0]"),
    ],
)
def test_bad_tours_are_422_naming_the_field(server, tour, field):
    body = {"map": {"name": "demo-warehouse"}, "train": TRAIN, "tour": tour}
    r = httpx.post(server.url + "/tours", json=body, timeout=60)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    detail = detail[0] if isinstance(detail, list) else detail
    assert field in (detail["field"] or ""), detail


def test_a_matrix_over_http_and_its_cached_second_call(server):
    body = {
        "map": {"name": "demo-warehouse"},
        "train": TRAIN,
        "stations": ["supermarket", "line-1", "line-4"],
        "options": {"seed": 1, "time_limit": 5},
    }
    r = httpx.post(server.url + "/matrix", json=body, timeout=300)
    assert r.status_code == 200, r.text
    m = r.json()
    lengths, bounds = m["length_m"], m["lower_bound_m"]
    assert len(lengths) == 3 and all(len(row) == 3 for row in lengths)
    for i in range(3):
        for j in range(3):
            if i != j and lengths[i][j] is not None:
                assert lengths[i][j] >= bounds[i][j] - 1e-6
    again = httpx.post(server.url + "/matrix", json=body, timeout=60)
    assert again.status_code == 200 and again.json()["length_m"] == lengths
    csv = httpx.post(server.url + "/matrix", json={**body, "format": "csv"}, timeout=60)
    assert csv.status_code == 200 and csv.text.count("\n") >= 7


def test_a_stop_that_cannot_be_aligned_is_a_422_naming_the_stop(server):
    # Trailer 3 stands 4 m behind the tractor: within 1 mm of its station it would need
    # headings within a fraction of a milliradian, more than the planner can be asked.
    tour = {"start": "supermarket", "align_tolerance": 0.001, "stops": [{"station": "line-3", "align": 3}]}
    body = {"map": {"name": "demo-warehouse"}, "train": TRAIN, "tour": tour}
    r = httpx.post(server.url + "/tours", json=body, timeout=60)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    detail = detail[0] if isinstance(detail, list) else detail
    assert detail["field"] == "stops[0]", detail
    assert "'line-3'" in detail["message"] and "trailer 3 aligned" in detail["message"], detail
