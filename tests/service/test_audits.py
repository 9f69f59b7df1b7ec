"""``/audits`` on a real server: the audit as a job with progress, its results, and bad input as 4xx."""

from __future__ import annotations

import csv
import io
import json
import time

import httpx
import pytest

from tests.scenes import audit_graph, audit_layout, benchmark_train
from tests.service.server import Server
from trailerplan.kinematics.train import train_to_mapping
from trailerplan.maps.routegraph import MAX_GRAPH_EDGES


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("audits"), workers=2).start()
    yield srv
    srv.stop()


def _body(**change):
    body = {
        "map": {"geojson": audit_layout()},
        "train": train_to_mapping(benchmark_train()),
        "graph": audit_graph(),
        "options": {"fallback_time_s": 1.0},
    }
    return {**body, **change}


def _settle(server, url, limit=180):
    seen = []
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        view = httpx.get(server.url + url).json()
        seen.append(view["done"])
        if view["status"] not in ("queued", "running"):
            return view, seen
        time.sleep(0.2)
    raise AssertionError(f"audit still running after {limit} s")


def test_an_audit_runs_as_a_job_and_serves_what_the_cli_writes(server):
    r = httpx.post(server.url + "/audits", json=_body(), headers={"Idempotency-Key": "audit-1"})
    assert r.status_code == 202, r.text
    url = r.headers["location"]
    assert url == f"/audits/{r.json()['id']}" and r.json()["moves"] == 18
    again = httpx.post(server.url + "/audits", json=_body(), headers={"Idempotency-Key": "audit-1"})
    assert again.headers["location"] == url  # the same audit, not a second one
    view, seen = _settle(server, url)
    assert view["status"] == "done", view
    assert seen == sorted(seen) and view["done"] == 18
    s = view["summary"]
    assert s["moves"] == 18 and s["drivable"] == 13 and len(s["failures"]) == 5
    assert set(view["results"]) == {"audit.json", "audit.csv", "audit.geojson", "report.html"}
    doc = httpx.get(server.url + view["results"]["audit.json"]).json()
    # The planner was asked about each failure: the dead end cannot even stand at its start.
    fallbacks = {m["id"]: m["fallback"]["status"] for m in doc["moves"] if m["fallback"]}
    assert len(fallbacks) == 5 and fallbacks["edge:16"] == "start_blocked"
    rows = list(csv.DictReader(io.StringIO(httpx.get(server.url + view["results"]["audit.csv"]).text)))
    assert len(rows) == 18
    geo = httpx.get(server.url + view["results"]["audit.geojson"])
    assert geo.headers["content-type"].startswith("application/geo+json")
    page = httpx.get(server.url + view["results"]["report.html"])
    assert page.headers["content-type"].startswith("text/html") and "Content-Security-Policy" in page.text
    assert httpx.get(server.url + url + "/secrets.txt").status_code == 404


def test_bad_graphs_are_refused_naming_the_feature(server):
    bad = audit_graph()
    bad["features"][8]["properties"]["endid"] = 404
    r = httpx.post(server.url + "/audits", json=_body(graph=bad))
    assert r.status_code == 422
    detail = r.json()["detail"]
    assert detail["field"] == "graph.features[8].properties.endid" and "node 404" in detail["message"]
    # 1e999 is valid JSON and reads as infinity: the node's coordinates are refused.
    text = json.dumps(_body()).replace('"coordinates": [20, 3]}', '"coordinates": [1e999, 3]}', 1)
    assert "1e999" in text
    r = httpx.post(server.url + "/audits", content=text, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert r.json()["detail"]["field"] == "graph.features[1].geometry.coordinates"


def test_too_many_edges_is_refused_before_any_work(server):
    node = {"type": "Feature", "properties": {"id": 0}, "geometry": {"type": "Point", "coordinates": [0, 0]}}
    edge = {"type": "Feature", "properties": {}, "geometry": {"type": "LineString", "coordinates": []}}
    graph = {"type": "FeatureCollection", "features": [node] + [edge] * (MAX_GRAPH_EDGES + 1)}
    t0 = time.monotonic()
    r = httpx.post(server.url + "/audits", json=_body(graph=graph), timeout=60)
    assert r.status_code == 422 and r.json()["detail"]["field"] == "graph.features"
    assert "over the limit of 20000" in r.json()["detail"]["message"]
    assert time.monotonic() - t0 < 20


def test_a_map_without_a_graph_of_its_own_needs_one(server):
    r = httpx.post(server.url + "/audits", json=_body(map={"name": "aws-small-warehouse"}, graph=None))
    assert r.status_code == 422 and r.json()["detail"]["field"] == "graph"


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"options": {"fallback_time_s": 3600}}, "options.fallback_time_s"),
        ({"options": {"clearance_m": -1}}, "options.clearance_m"),
        ({"map": {"name": "nope"}}, None),
    ],
)
def test_bad_options_and_maps_are_4xx(server, change, field):
    r = httpx.post(server.url + "/audits", json=_body(**change))
    assert r.status_code in (404, 422), r.text
    if field:
        details = r.json()["detail"]
        fields = [d["field"] for d in details] if isinstance(details, list) else [details["field"]]
        assert field in fields


def test_an_unknown_audit_is_a_404(server):
    r = httpx.get(server.url + "/audits/nope")
    assert r.status_code == 404 and r.json()["detail"]["message"] == "no audit with id 'nope'"


def test_the_audit_routes_answer_within_their_schema(server):
    from tests.service.test_responses import check

    spec = httpx.get(server.url + "/openapi.json").json()
    r = httpx.post(server.url + "/audits", json=_body(options={"fallback_time_s": 0}))
    check(spec, "post", "/audits", r)
    _settle(server, r.headers["location"])
    done = httpx.get(server.url + r.headers["location"])
    check(spec, "get", "/audits/{audit_id}", done)
    assert done.json()["status"] == "done"
    check(spec, "get", "/audits/{audit_id}", httpx.get(server.url + "/audits/nope"))
    check(spec, "post", "/audits", httpx.post(server.url + "/audits", json=_body(graph={"type": "x"})))
