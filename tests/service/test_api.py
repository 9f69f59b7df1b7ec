"""The REST service, over real HTTP against a real uvicorn on a loopback port."""

from __future__ import annotations

import math
import statistics
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import jsonschema
import pytest

from tests.checks import check_plan
from tests.scenes import HOPELESS_GOAL, TRACTOR, WALLED_ROOM, trailer
from tests.service.server import Server
from trailerplan.maps.bundled import bundled_dir
from trailerplan.planner.document import plan_from_dict
from trailerplan.planner.problem import Goal
from trailerplan.vda5050.orders import load_schema

TRAIN = {
    "name": "tugger3",
    "tractor": TRACTOR,
    "trailers": [trailer("off_axle", 0.5, 0.5, max_hitch_angle=1.3)] * 3,
}
DEMO = {
    "map": {"name": "demo-warehouse"},
    "train": TRAIN,
    "start": {"x": 6.0, "y": 4.0, "yaw": 0.0},
    "goal": {"x": 19.75, "y": 19.5, "yaw": math.pi / 2},
}
ROOM = WALLED_ROOM
# Out of reach, but only a search can tell: it runs its whole time limit. Three trailers stand
# 1 m farther from the wall than HOPELESS_GOAL's two (nearer, plan() refuses it at once).
STUCK = {
    "map": {"geojson": ROOM},
    "train": TRAIN,
    "start": {"x": 6.0, "y": 3.0, "yaw": 0.0},
    "goal": {**HOPELESS_GOAL, "x": HOPELESS_GOAL["x"] + 1.0},
}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("data"), workers=2).start()
    yield srv
    srv.stop()


def test_plan_on_bundled_maps_passes_independent_recheck(server, truths):
    for name, req in [
        ("demo-warehouse", DEMO),
        (
            "nav2-warehouse",
            {
                **DEMO,
                "map": {"name": "nav2-warehouse"},
                "start": {"x": 6.0, "y": -23.3, "yaw": 0.0},
                "goal": {"x": -5.5, "y": -8.0, "yaw": math.pi / 2, "straight_train": True},
            },
        ),
    ]:
        r = httpx.post(server.url + "/plan", json=req, timeout=60)
        assert r.status_code == 200, r.text
        doc = r.json()
        assert doc["status"] == "solved" and doc["id"]
        plan = plan_from_dict(doc)
        goal = Goal(**req["goal"])
        assert check_plan(truths(name), plan, goal) == [], name
        again = httpx.get(f"{server.url}/plans/{doc['id']}").json()
        assert again["poses"] == doc["poses"]
        fp = httpx.get(f"{server.url}/plans/{doc['id']}/footprints.geojson")
        assert fp.headers["content-type"] == "application/geo+json"
        assert [f["properties"].get("vehicle") for f in fp.json()["features"]] == [0, 1, 2, 3, None]
        order = httpx.get(f"{server.url}/plans/{doc['id']}/vda5050", params={"version": "3.0.0"})
        assert order.status_code == 200
        jsonschema.validate(order.json(), load_schema("3.0.0"))
        png = httpx.get(f"{server.url}/plans/{doc['id']}/plan.png", timeout=60)
        assert png.status_code == 200 and png.content[:4] == b"\x89PNG"


def test_no_path_is_200_with_status(server):
    req = {**STUCK, "options": {"time_limit": 1.0}}
    r = httpx.post(server.url + "/plan", json=req, timeout=30)
    assert r.status_code == 200
    assert r.json()["status"] == "no_path" and "time limit" in r.json()["reason"]


def test_concurrent_plans_keep_health_fast(server):
    latencies: list[float] = []
    stop = threading.Event()

    def poll_health():
        with httpx.Client() as c:
            while not stop.is_set():
                t = time.perf_counter()
                assert c.get(server.url + "/health").status_code == 200
                latencies.append(time.perf_counter() - t)
                time.sleep(0.02)

    def timed_plan(body: dict) -> tuple[httpx.Response, float]:
        t = time.perf_counter()
        r = httpx.post(server.url + "/plan", json=body, timeout=120)
        return r, time.perf_counter() - t

    poller = threading.Thread(target=poll_health)
    poller.start()
    reqs = [{**DEMO, "options": {"seed": s, "time_limit": 10}} for s in range(1, 9)]
    with ThreadPoolExecutor(8) as ex:
        timed = list(ex.map(timed_plan, reqs))
    stop.set()
    poller.join()
    results = [r for r, _ in timed]
    assert [r.status_code for r in results] == [200] * 8
    assert all(r.json()["status"] == "solved" for r in results)
    assert len(latencies) > 20
    # /health does not wait behind plans: its median answer is far quicker than the quickest
    # plan (8 plans on 2 workers: each waits its turn). Plans run or encoded on the event loop
    # would hold most polls for as long as a plan. The median, not the slowest poll: one poll
    # stalled by a neighbour on a shared machine says nothing of the server. The absolute bar
    # (p95 <= 50 ms) is the service and replica benches' (bench/service.py, bench/replicas.py),
    # not a timed test's.
    quickest = min(d for _, d in timed)
    assert statistics.median(latencies) < 0.25 * quickest, (statistics.median(latencies), quickest)


@pytest.mark.parametrize(
    ("patch", "status", "needle"),
    [
        ({"start": {"x": 10.0, "y": 11.0, "yaw": 0.0}}, 422, "vehicle 0 (tractor)"),
        ({"goal": {"x": 10.0, "y": 16.0, "yaw": 0.0}}, 422, "goal"),
        ({"start": {"x": "left", "y": 0, "yaw": 0}}, 422, "start"),
        ({"options": {"planner": "astar"}}, 422, "planner"),
        ({"options": {"time_limit": -1}}, 422, "time_limit"),
        (
            {"train": {**TRAIN, "trailers": [{**TRAIN["trailers"][0], "link_length": 0}]}},
            422,
            "trailers[0].link_length",
        ),
        ({"map": {"name": "nav9"}}, 404, "nav9"),
        ({"map": {"id": "0123"}}, 404, "no map with id"),
        ({"train": {"id": "abc"}}, 404, "no train with id"),
        ({"map": {"name": "demo-warehouse", "id": "x"}}, 422, "exactly one"),
        (
            {
                "map": {
                    "geojson": {
                        "type": "FeatureCollection",
                        "features": [
                            {
                                "type": "Feature",
                                "properties": {},
                                "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [0, 1]]]},
                            }
                        ],
                    }
                }
            },
            422,
            "ring has 3 points",
        ),
    ],
)
def test_plan_errors(server, patch, status, needle):
    r = httpx.post(server.url + "/plan", json={**DEMO, **patch}, timeout=30)
    assert r.status_code == status, r.text
    assert needle in r.text


def test_body_over_limit_is_413(server):
    big = {**DEMO, "padding": "x" * 21_000_000}
    r = httpx.post(server.url + "/plan", json=big, timeout=60)
    assert r.status_code == 413
    assert "over the limit" in r.json()["detail"]["message"]


def test_maps_and_trains_crud_and_survive_a_crash(tmp_path):
    srv = Server(tmp_path, workers=1).start()
    try:
        r = httpx.post(srv.url + "/maps", json={**ROOM, "name": "room"})
        assert r.status_code == 201, r.text
        map_id = r.json()["id"]
        assert r.json()["obstacle_count"] > 0
        wh = bundled_dir() / "nav2-depot"
        files = {
            "yaml": ("depot.yaml", (wh / "depot.yaml").read_bytes()),
            "image": ("depot.pgm", (wh / "depot.pgm").read_bytes()),
        }
        r = httpx.post(srv.url + "/maps", files=files, timeout=30)
        assert r.status_code == 201, r.text
        ros_id = r.json()["id"]
        assert r.json()["resolution_m"] == 0.05
        t = httpx.post(srv.url + "/trains", json=TRAIN)
        assert t.status_code == 201
        train_id = t.json()["id"]
        bad = httpx.post(srv.url + "/trains", json={**TRAIN, "colour": "red"})
        assert bad.status_code == 422 and "unknown key 'colour'" in bad.text
        assert httpx.delete(srv.url + "/maps/nav2-warehouse").status_code == 403
    finally:
        srv.kill()  # a crash: nothing answered 201 may be lost
    srv = Server(tmp_path, workers=1).start()
    try:
        names = [m["id"] for m in httpx.get(srv.url + "/maps").json()["maps"]]
        assert {"nav2-warehouse", map_id, ros_id} <= set(names)
        assert httpx.get(f"{srv.url}/trains/{train_id}").json()["spec"]["name"] == "tugger3"
        req = {
            **STUCK,
            "map": {"id": map_id},
            "train": {"id": train_id},
            "goal": {"x": 12.0, "y": 17.5, "yaw": 0.0},
            "options": {"time_limit": 10},
        }
        r = httpx.post(srv.url + "/plan", json=req, timeout=60)
        assert r.status_code == 200 and r.json()["status"] == "solved", r.text
        assert httpx.delete(f"{srv.url}/maps/{map_id}").status_code == 204
        assert httpx.get(f"{srv.url}/maps/{map_id}").status_code == 404
        assert httpx.delete(f"{srv.url}/trains/{train_id}").status_code == 204
        assert httpx.get(f"{srv.url}/trains/{train_id}").status_code == 404
    finally:
        srv.stop()


def test_queue_full_is_503_and_disconnect_frees_worker(tmp_path):
    srv = Server(tmp_path, workers=1, queue_size=1).start()
    try:
        slow = {**STUCK, "options": {"time_limit": 30}}
        with httpx.Client(timeout=httpx.Timeout(2.0)) as c, pytest.raises(httpx.ReadTimeout):
            c.post(srv.url + "/plan", json=slow)  # gives up after 2 s: a disconnect
        # The first request still holds its slot until the server notices the disconnect.
        deadline = time.monotonic() + 10
        while httpx.get(srv.url + "/health").json()["pool"]["in_flight"] and time.monotonic() < deadline:
            time.sleep(0.1)
        assert httpx.get(srv.url + "/health").json()["pool"]["in_flight"] == 0
        # Fill the one slot, then ask again.
        results = {}

        def first():
            results["first"] = httpx.post(
                srv.url + "/plan", json={**STUCK, "options": {"time_limit": 3}}, timeout=30
            )

        th = threading.Thread(target=first)
        th.start()
        time.sleep(1.0)
        r = httpx.post(srv.url + "/plan", json=DEMO, timeout=30)
        th.join()
        assert r.status_code == 503
        assert r.headers["retry-after"]
        assert "queued or running" in r.json()["detail"]["message"]
        assert results["first"].status_code == 200
    finally:
        srv.stop()


def test_api_key(tmp_path):
    srv = Server(tmp_path, workers=1, api_key="s3cret").start()
    try:
        assert httpx.get(srv.url + "/health").status_code == 200
        r = httpx.get(srv.url + "/maps")
        assert r.status_code == 401 and "X-API-Key" in r.json()["detail"]["message"]
        assert httpx.post(srv.url + "/plan", json=DEMO).status_code == 401
        ok = httpx.get(srv.url + "/maps", headers={"X-API-Key": "s3cret"})
        assert ok.status_code == 200
    finally:
        srv.stop()


def test_openapi_served(server):
    doc = httpx.get(server.url + "/openapi.json").json()
    assert "/plan" in doc["paths"] and "/maps" in doc["paths"]
    assert httpx.get(server.url + "/docs").status_code == 200


@pytest.mark.parametrize(
    ("patch", "field", "hint"),
    [
        ({"options": {"clearance": 0.1}}, "options.clearance", "did you mean 'clearance_m'?"),
        (
            {"goal": {**DEMO["goal"], "straigth_train": True}},
            "goal.straigth_train",
            "did you mean 'straight_train'?",
        ),
        ({"strat": DEMO["start"]}, "strat", "did you mean 'start'?"),
    ],
)
def test_an_unknown_field_gets_a_did_you_mean(server, patch, field, hint):
    # As the CLI answers a misspelt option: the closest known field, then the valid ones.
    r = httpx.post(server.url + "/plan", json={**DEMO, **patch}, timeout=30)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert [d["field"] for d in detail] == [field], detail
    message = detail[0]["message"]
    assert hint in message and "valid: " in message, message


def test_a_misspelt_map_name_gets_the_bundled_names(server):
    r = httpx.post(server.url + "/plan", json={**DEMO, "map": {"name": "demo-warehous"}}, timeout=30)
    assert r.status_code == 404, r.text
    message = r.json()["detail"]["message"]
    assert "did you mean 'demo-warehouse'?" in message and "nav2-warehouse" in message, message
    r = httpx.get(server.url + "/maps/demo-warehous")
    assert r.status_code == 404
    assert "did you mean the bundled map 'demo-warehouse'?" in r.json()["detail"]["message"]
    # A stored id that is not near any name gets no suggestion.
    r = httpx.get(server.url + "/maps/0123abcd")
    assert r.status_code == 404 and "did you mean" not in r.text


def test_a_train_is_stored_from_its_yaml_file(server):
    yaml_file = (Path(__file__).resolve().parents[2] / "examples" / "tugger3.yaml").read_bytes()
    headers = {"content-type": "application/yaml"}
    r = httpx.post(server.url + "/trains", content=yaml_file, headers=headers)
    assert r.status_code == 201, r.text
    import yaml

    # The same train as the YAML file says, key by key (the stored spec fills in defaults).
    written = yaml.safe_load(yaml_file)
    stored = r.json()["spec"]
    assert stored["name"] == written["name"] and len(stored["trailers"]) == len(written["trailers"])
    assert stored["tractor"]["min_turning_radius"] == written["tractor"]["min_turning_radius"]
    assert httpx.delete(server.url + f"/trains/{r.json()['id']}").status_code == 204
    # YAML's hazards are refused as in a file; YAML sent as JSON is told so.
    # Aliases read as copies, within the budget; a billion laughs does not.
    levels = ["&l0 [" + ",".join(["lol"] * 9) + "]"]
    levels += [f"&l{k} [" + ",".join([f"*l{k - 1}"] * 9) + "]" for k in range(1, 8)]
    laughs = "[" + ",".join(levels) + "]"
    r = httpx.post(server.url + "/trains", content=f"name: t\ntractor: {laughs}\n".encode(), headers=headers)
    assert r.status_code == 422 and "expand it to over 200000 values" in r.text, r.text
    r = httpx.post(server.url + "/trains", content=yaml_file, headers={"content-type": "application/json"})
    assert r.status_code == 422 and "is not valid JSON" in r.text, r.text
