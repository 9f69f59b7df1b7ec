"""Vehicles in the loop, all real: a trailerplan server, a Mosquitto broker and a third-party vehicle,
vda-5050-lib's stock virtual AGV (``AgvController`` + ``VirtualAgvAdapter``, VDA 5050 2.0.0, run
with Node). The server is told only that the vehicle speaks 2.0.0; everything else it learns from
the vehicle's own ``state`` and ``connection`` messages.

The tests run in order on one vehicle, each from where the last one left it: a plan driven to the
end, a rejected and an idempotent dispatch, a re-plan from the vehicle, a cancel, silence, a flood
of garbage, a broker restart and a server restart.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import sqlite3
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import jsonschema
import pytest

from tests.service.server import Server, free_port
from tests.service.test_viewer import DEMO
from tests.vehicles import Mosquitto, VirtualAgv
from trailerplan.vda5050.orders import load_schema

VEHICLE = {"manufacturer": "acme", "serialNumber": "tug-7"}
# The demo's goal, then back towards the start: both solved within a second here.
SECOND_GOAL = {"x": 12.0, "y": 4.0, "yaw": 0.0}


@pytest.fixture(scope="module")
def parts(tmp_path_factory):
    folder = tmp_path_factory.mktemp("vehicles")
    # Every part stopped however the set-up ends: without the npm vehicle the set-up skips
    # after the broker has started, and a broker left running outlives the module.
    with contextlib.ExitStack() as stack:
        broker = Mosquitto(folder, free_port()).start()
        stack.callback(broker.stop)
        start = DEMO["start"]
        agv = VirtualAgv(
            broker.url,
            "acme",
            "tug-7",
            start["x"],
            start["y"],
            start["yaw"],
            "demo-warehouse",
            5.0,
            folder / "agv.log",
        ).start()
        stack.callback(agv.stop)
        wire = Wire(broker.port)
        stack.callback(wire.stop)
        srv = Server(
            folder / "data",
            workers=1,
            mqtt_url=broker.url,
            vehicles="acme/tug-7@2.0.0",
            order_ack_timeout_s="2",
            mqtt_reconnect_max_s="2",
        ).start()
        stack.callback(srv.stop)
        yield {"srv": srv, "broker": broker, "agv": agv, "wire": wire, "plans": {}}


class Wire:
    """A paho client on the broker that keeps what the server sends to the vehicle."""

    def __init__(self, port: int):
        import paho.mqtt.client as mqtt

        self.got: list[tuple[str, dict]] = []
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
        self.client.on_message = lambda c, u, m: self.got.append((m.topic, json.loads(m.payload)))
        self.client.reconnect_delay_set(1, 2)
        self.client.on_connect = lambda c, u, f, r, p: c.subscribe(
            [("uagv/v2/acme/tug-7/order", 0), ("uagv/v2/acme/tug-7/instantActions", 0)]
        )
        self.client.connect("127.0.0.1", port)
        self.client.loop_start()
        time.sleep(0.3)

    def sent(self, topic_end: str, key: str, value: str) -> dict:
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            for topic, msg in self.got:
                if topic.endswith(topic_end) and msg.get(key) == value:
                    return msg
            time.sleep(0.05)
        raise AssertionError(f"no {topic_end} with {key}={value} on the wire")

    def stop(self) -> None:
        self.client.loop_stop()


def _until(url: str, statuses: set[str], timeout: float = 60.0, **expect) -> dict:
    deadline = time.monotonic() + timeout
    doc: dict = {}
    while time.monotonic() < deadline:
        doc = httpx.get(url, timeout=10).json()
        if doc.get("status") in statuses and all(doc.get(k) == v for k, v in expect.items()):
            return doc
        time.sleep(0.1)
    raise AssertionError(f"{url} did not reach {statuses} {expect}: {doc}")


def _vehicle(srv: Server) -> dict:
    return httpx.get(srv.url + "/vehicles/acme/tug-7", timeout=10).json()


def _dispatch(srv: Server, plan_id: str, **extra) -> httpx.Response:
    return httpx.post(f"{srv.url}/plans/{plan_id}/dispatch", json={**VEHICLE, **extra}, timeout=30)


def _events(url: str, into: list) -> threading.Thread:
    def read() -> None:
        kind = None
        with httpx.stream("GET", url, timeout=120) as stream:
            for line in stream.iter_lines():
                if line.startswith("event: "):
                    kind = line[len("event: ") :]
                elif line.startswith("data: "):
                    into.append((kind, json.loads(line[len("data: ") :])))

    t = threading.Thread(target=read, daemon=True)
    t.start()
    return t


def test_the_readmes_request_is_the_demo():
    assert json.loads((Path(__file__).parents[2] / "examples" / "demo-request.json").read_text()) == DEMO


def test_the_vehicle_is_followed_from_start_up(parts):
    srv = parts["srv"]
    deadline = time.monotonic() + 10
    while (v := _vehicle(srv)).get("state") is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert v["connection"]["state"] == "ONLINE"
    assert v["version"] == {"version": "2.0.0", "source": "settings"}
    assert v["position"] == {
        "x": 6.0,
        "y": 4.0,
        "theta": 0.0,
        "mapId": "demo-warehouse",
        "positionInitialized": True,
    }
    assert v["state"]["version"] == "2.0.0" and v["errors"] == [] and v["driving"] is False
    listed = httpx.get(srv.url + "/vehicles").json()
    assert [x["serialNumber"] for x in listed["vehicles"]] == ["tug-7"]
    assert listed["link"]["connected"] is True and listed["link"]["dropped"] == 0


def test_a_dispatched_plan_is_driven_to_the_end(parts):
    srv, wire = parts["srv"], parts["wire"]
    plan = httpx.post(srv.url + "/plan", json=DEMO, timeout=60).json()
    assert plan["status"] == "solved"
    parts["plans"]["first"] = plan
    r = _dispatch(srv, plan["id"])
    assert r.status_code == 202, r.text
    loc = r.headers["location"]
    first = r.json()
    assert loc == f"/orders/{first['id']}" and first["status"] in ("sent", "accepted")
    assert first["version"] == "2.0.0" and first["topic"] == "uagv/v2/acme/tug-7/order"
    events: list = []
    reader = _events(srv.url + loc + "/events", events)
    order = _until(srv.url + loc, {"finished", "rejected", "failed", "cancelled", "unacknowledged"})
    assert order["status"] == "finished", order
    assert [h["status"] for h in order["history"]] == ["sent", "accepted", "running", "finished"]
    assert order["nodes_done"] == order["nodes_total"] > 2 and order["error"] is None
    # What went out was a 2.0.0 order with 2.0.0's field names, valid by the official schema.
    msg = wire.sent("/order", "orderId", order["id"])
    jsonschema.validate(msg, load_schema("2.0.0"))
    assert msg["version"] == "2.0.0" and len(msg["nodes"]) == order["nodes_total"]
    assert all("allowedDeviationXy" in n["nodePosition"] for n in msg["nodes"])
    # The vehicle stands at the plan's end, reports no error and no order left to drive.
    v = _vehicle(srv)
    x, y, yaw = plan["poses"][-1][0]
    assert (v["position"]["x"], v["position"]["y"]) == pytest.approx((x, y), abs=1e-6)
    assert v["position"]["theta"] == pytest.approx(yaw, abs=1e-6)
    assert v["errors"] == [] and v["driving"] is False and v["state"]["nodeStates"] == []
    assert v["current_order"]["id"] == order["id"] and v["last_node_id"] == msg["nodes"][-1]["nodeId"]
    reader.join(timeout=10)
    kinds = [k for k, _ in events]
    assert kinds[-1] == "end" and events[-1][1]["status"] == "finished" and "status" in kinds
    seen = [d["status"] for _, d in events]
    assert "running" in seen and seen.index("running") < len(seen) - 1


def test_the_same_plan_again_is_the_same_order_and_a_forced_one_is_rejected(parts):
    srv = parts["srv"]
    plan = parts["plans"]["first"]
    first = httpx.get(srv.url + "/orders", params={"limit": 1}).json()["orders"][0]
    again = _dispatch(srv, plan["id"])
    assert again.status_code == 200 and again.json()["id"] == first["id"]
    assert again.headers["location"] == f"/orders/{first['id']}"
    # Forced: a new order whose first node is the first plan's start, 20 m behind the vehicle.
    forced = _dispatch(srv, plan["id"], force=True)
    assert forced.status_code == 202 and forced.json()["id"] != first["id"]
    assert forced.json()["headerId"] == first["headerId"] + 1
    x0, y0, _ = plan["poses"][0][0]
    x1, y1, _ = plan["poses"][-1][0]
    assert math.hypot(x1 - x0, y1 - y0) > 20
    order = _until(srv.url + forced.headers["location"], {"rejected", "accepted", "running", "failed"})
    assert order["status"] == "rejected"
    # The vehicle's own words, verbatim.
    assert order["error"]["errorType"] == "noRouteError"
    assert order["error"]["errorLevel"] == "WARNING"
    assert order["error"]["errorDescription"] == "first node of new order not within deviation range"
    refs = {r["referenceKey"]: r["referenceValue"] for r in order["error"]["errorReferences"]}
    assert refs["orderId"] == order["id"] and refs["topic"] == "order"
    # The vehicle did not move.
    v = _vehicle(srv)
    assert (v["position"]["x"], v["position"]["y"]) == pytest.approx((x1, y1), abs=1e-6)


def test_a_replan_from_the_vehicle_is_accepted_and_driven(parts):
    srv = parts["srv"]
    first = parts["plans"]["first"]
    r = httpx.post(srv.url + "/vehicles/acme/tug-7/plan", json={"goal": SECOND_GOAL}, timeout=60)
    assert r.status_code == 200, r.text
    out = r.json()
    start, plan = out["start"], out["plan"]
    # The start is the vehicle, the trailers as the first plan left them at its end.
    end = first["poses"][-1]
    assert start["trailer_yaws_from"] == "plan" and start["reason"] is None
    assert (start["x"], start["y"], start["yaw"]) == pytest.approx(tuple(end[0]), abs=1e-6)
    assert start["trailer_yaws"] == pytest.approx([p[2] for p in end[1:]], abs=1e-9)
    assert start["progress_s"] == pytest.approx(first["s"][-1], abs=1e-6)
    assert start["plan_id"] == first["id"] and start["mapId"] == "demo-warehouse"
    assert plan["status"] == "solved"
    # The new plan starts with the train just so (map and train from the first plan).
    assert [c for pose in plan["poses"][0] for c in pose] == pytest.approx(
        [c for p in end for c in p], abs=1e-4
    )
    assert plan["inputs"]["train"] == first["inputs"]["train"]
    r = httpx.post(srv.url + out["dispatch_url"], json=VEHICLE, timeout=30)
    assert r.status_code == 202
    order = _until(srv.url + r.headers["location"], {"finished", "rejected", "failed", "cancelled"})
    assert order["status"] == "finished" and order["nodes_done"] == order["nodes_total"]
    v = _vehicle(srv)
    x, y, _ = plan["poses"][-1][0]
    assert (v["position"]["x"], v["position"]["y"]) == pytest.approx((x, y), abs=1e-6)
    assert v["errors"] == []
    parts["plans"]["second"] = plan


def test_order_release_extends_the_base_as_the_vehicle_passes_nodes(parts):
    srv, wire = parts["srv"], parts["wire"]
    out = httpx.post(srv.url + "/vehicles/acme/tug-7/plan", json={"goal": DEMO["goal"]}, timeout=60).json()
    assert out["start"]["trailer_yaws_from"] == "plan" and out["plan"]["status"] == "solved"
    r = httpx.post(srv.url + out["dispatch_url"], json={**VEHICLE, "release_ahead": 2}, timeout=30)
    assert r.status_code == 202 and r.json()["released_nodes"] == 3
    order = _until(srv.url + r.headers["location"], {"finished", "rejected", "failed", "cancelled"})
    assert order["status"] == "finished", order
    assert order["nodes_done"] == order["released_nodes"] == order["nodes_total"] > 4
    assert [h["status"] for h in order["history"]] == ["sent", "accepted", "running", "finished"]
    sent = [m for t, m in wire.got if t.endswith("/order") and m["orderId"] == order["id"]]
    # The order, then one update per node passed: orderUpdateId 0, 1, 2, ...
    assert [m["orderUpdateId"] for m in sent] == list(range(len(sent))) and len(sent) >= 3
    assert order["order_update_id"] == len(sent) - 1
    assert [n["released"] for n in sent[0]["nodes"]] == [True] * 3 + [False] * (order["nodes_total"] - 3)
    for before, update in itertools.pairwise(sent):
        jsonschema.validate(update, load_schema("2.0.0"))
        base_end = [n for n in before["nodes"] if n["released"]][-1]
        # Each update starts at the base's last node, same id and sequenceId, and releases more.
        assert (update["nodes"][0]["nodeId"], update["nodes"][0]["sequenceId"]) == (
            base_end["nodeId"],
            base_end["sequenceId"],
        )
        assert sum(n["released"] for n in update["nodes"]) >= 2
        assert update["headerId"] > before["headerId"]
    assert sent[-1]["nodes"][-1]["released"] is True
    v = _vehicle(srv)
    x, y, _ = out["plan"]["poses"][-1][0]
    assert (v["position"]["x"], v["position"]["y"]) == pytest.approx((x, y), abs=1e-6)
    assert v["errors"] == []


def test_a_cancel_while_driving_stops_the_vehicle(parts):
    srv, wire = parts["srv"], parts["wire"]
    goal = SECOND_GOAL
    out = httpx.post(srv.url + "/vehicles/acme/tug-7/plan", json={"goal": goal}, timeout=60).json()
    assert out["start"]["trailer_yaws_from"] == "plan"
    r = httpx.post(srv.url + out["dispatch_url"], json=VEHICLE, timeout=30)
    loc = r.headers["location"]
    running = _until(srv.url + loc, {"running"}, timeout=30)
    assert running["nodes_done"] < running["nodes_total"]
    gone = httpx.delete(srv.url + loc, timeout=30)
    assert gone.status_code == 202 and gone.json()["cancel_requested"] is True
    order = _until(srv.url + loc, {"cancelled", "finished", "failed"}, timeout=30)
    assert order["status"] == "cancelled", order
    assert order["nodes_done"] < order["nodes_total"]
    msg = wire.sent("/instantActions", "version", "2.0.0")
    jsonschema.validate(msg, load_schema("2.0.0", "instantActions"))
    assert msg["instantActions"][0]["actionType"] == "cancelOrder"
    # Stopped, short of the goal, and staying there.
    v = _vehicle(srv)
    assert v["driving"] is False and v["state"]["nodeStates"] == [] and v["state"]["edgeStates"] == []
    here = (v["position"]["x"], v["position"]["y"])
    assert math.hypot(here[0] - goal["x"], here[1] - goal["y"]) > 1.0
    time.sleep(1.5)
    later = _vehicle(srv)
    assert (later["position"]["x"], later["position"]["y"]) == here
    assert later["state_received_at"] > v["state_received_at"]  # it did speak again
    again = httpx.delete(srv.url + loc, timeout=30)
    assert again.status_code == 409 and "cancelled already" in again.json()["detail"]["message"]


def test_an_order_to_a_silent_vehicle_is_unacknowledged(parts):
    srv = parts["srv"]
    plan = parts["plans"]["first"]
    r = httpx.post(
        f"{srv.url}/plans/{plan['id']}/dispatch", json={"manufacturer": "acme", "serialNumber": "ghost"}
    )
    assert r.status_code == 202 and r.json()["version"] == "2.1.0"  # nothing said otherwise
    order = _until(srv.url + r.headers["location"], {"unacknowledged"}, timeout=10)
    (sent, at_sent), (silent, at_silent) = ((h["status"], h["at"]) for h in order["history"])
    assert (sent, silent) == ("sent", "unacknowledged")
    # Not before the 2 s the server was told to wait, and not long after (it looks every 0.25 s).
    assert 2.0 <= at_silent - at_sent <= 3.0
    assert httpx.get(srv.url + "/vehicles/acme/ghost").json()["state"] is None


def test_a_flood_of_garbage_is_counted_and_dropped_and_health_stays_fast(parts):
    import paho.mqtt.client as mqtt

    srv, broker = parts["srv"], parts["broker"]
    before = httpx.get(srv.url + "/vehicles").json()["link"]
    messages_before = _vehicle(srv)["messages"]
    flood = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
    flood.connect("127.0.0.1", broker.port)
    flood.loop_start()
    topic = "uagv/v2/acme/tug-7/state"
    bad = [b"{not json", b"[]", b'{"orderId": 7}', b"\xff" * 64, b"[" * 5000]
    n_bad = 3000
    done = threading.Event()

    def send() -> None:
        for i in range(n_bad):
            flood.publish(topic, bad[i % len(bad)], qos=1)
            if i % 200 == 0:
                flood.publish(topic, b" " * (300 * 1024), qos=1)  # over the 256 KiB cap
        done.set()

    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    times = []
    with httpx.Client(base_url=srv.url, timeout=10) as client:
        while not done.is_set() or len(times) < 100:
            t0 = time.perf_counter()
            assert client.get("/health").status_code == 200
            times.append(time.perf_counter() - t0)
            time.sleep(0.005)
    sender.join()
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        link = httpx.get(srv.url + "/vehicles").json()["link"]
        if link["dropped_malformed"] - before["dropped_malformed"] >= n_bad:
            break
        time.sleep(0.2)
    flood.loop_stop()
    assert link["dropped_malformed"] - before["dropped_malformed"] == n_bad
    assert link["dropped_oversized"] - before["dropped_oversized"] == n_bad // 200 == 15
    assert link["listener_errors"] == 0 and link["connected"] is True
    p95 = statistics.quantiles(times, n=20)[-1]
    assert p95 <= 0.050, f"/health p95 {p95 * 1000:.1f} ms over {len(times)} requests"
    health = httpx.get(srv.url + "/health").json()
    assert health["vehicle_link"]["dropped"] == link["dropped"]
    # The vehicle's own states still come through, and its view is intact.
    deadline = time.monotonic() + 10
    while (v := _vehicle(srv))["messages"] <= messages_before and time.monotonic() < deadline:
        time.sleep(0.2)
    assert v["messages"] > messages_before and v["state"]["version"] == "2.0.0" and v["errors"] == []


def test_the_link_survives_a_broker_restart(parts):
    srv, broker = parts["srv"], parts["broker"]
    plan = parts["plans"]["first"]
    broker.kill()
    deadline = time.monotonic() + 10
    while httpx.get(srv.url + "/health").json()["vehicle_link"]["connected"] and time.monotonic() < deadline:
        time.sleep(0.1)
    health = httpx.get(srv.url + "/health")
    assert health.status_code == 200 and health.json()["vehicle_link"]["connected"] is False
    assert httpx.get(srv.url + "/vehicles").status_code == 200
    down = _dispatch(srv, plan["id"], force=True)
    assert down.status_code == 503 and down.headers["retry-after"]
    assert "not connected to the MQTT broker" in down.json()["detail"]["message"]
    time.sleep(1.0)
    restarted = time.time()
    broker.start()
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        v = _vehicle(srv)
        if (v["state_received_at"] or 0) > restarted + 0.2:
            break
        time.sleep(0.2)
    assert v["state_received_at"] > restarted, "no state since the broker came back"
    link = httpx.get(srv.url + "/vehicles").json()["link"]
    assert link["connected"] is True and link["connects"] >= 2 and link["disconnects"] >= 1
    assert v["connection"]["state"] == "ONLINE"
    # Never a server error, never a traceback.
    log = srv.log()
    assert '"status": 500' not in log and "Traceback" not in log


def test_orders_and_vehicle_states_survive_a_server_restart(parts):
    srv = parts["srv"]
    orders = httpx.get(srv.url + "/orders", params={"limit": 50}).json()
    # The first, the forced (rejected), the re-planned, the released, the cancelled and the ghost's.
    assert orders["total"] == 6, [(o["id"], o["serialNumber"], o["status"]) for o in orders["orders"]]
    srv.stop()
    with sqlite3.connect(srv.data_dir / "trailerplan.db") as db:
        stored = dict(db.execute("SELECT id, status FROM orders").fetchall())
        vehicles = [r[0] for r in db.execute("SELECT id FROM vehicles").fetchall()]
    assert stored == {o["id"]: o["status"] for o in orders["orders"]}
    assert "acme/tug-7" in vehicles
    srv.start()
    again = httpx.get(srv.url + "/orders", params={"limit": 50}).json()
    assert [(o["id"], o["status"], o["history"]) for o in again["orders"]] == [
        (o["id"], o["status"], o["history"]) for o in orders["orders"]
    ]
    v = _vehicle(srv)
    assert v["position"] is not None and v["connection"] is not None


def test_hostile_or_unknown_vehicle_requests_are_clear_4xx(parts):
    srv = parts["srv"]
    assert httpx.get(srv.url + "/vehicles/acme/nobody").status_code == 404
    assert httpx.get(srv.url + "/orders/nope").status_code == 404
    assert httpx.delete(srv.url + "/orders/nope").status_code == 404
    assert httpx.get(srv.url + "/orders/nope/events").status_code == 404
    bad = httpx.get(srv.url + "/vehicles/acme/tug%207")
    assert bad.status_code == 422 and "serialNumber" in bad.text
    far = httpx.get(srv.url + "/orders", params={"limit": 10_000})
    assert far.status_code == 422 and "limit" in far.text
    # A vehicle on no order of ours: the map and train must be given, and it must have a position.
    r = httpx.post(srv.url + "/vehicles/acme/ghost/plan", json={"goal": SECOND_GOAL})
    assert r.status_code == 422 and r.json()["detail"]["field"] == "map"
    r = httpx.post(
        srv.url + "/vehicles/acme/ghost/plan",
        json={"goal": SECOND_GOAL, "map": DEMO["map"], "train": DEMO["train"]},
    )
    assert r.status_code == 409 and "no position" in r.json()["detail"]["message"]
    r = httpx.post(srv.url + "/vehicles/acme/ghost/plan", json={"goal": SECOND_GOAL, "map": DEMO["map"]})
    assert r.status_code == 422 and r.json()["detail"]["field"] == "train"
    r = httpx.post(srv.url + "/vehicles/acme/nobody/plan", json={"goal": SECOND_GOAL})
    assert r.status_code == 404 and "nobody" in r.json()["detail"]["message"]
    r = httpx.post(f"{srv.url}/plans/nope/dispatch", json=VEHICLE)
    assert r.status_code == 404
    r = httpx.post(f"{srv.url}/plans/nope/dispatch", json={**VEHICLE, "version": "1.1.0"})
    assert r.status_code == 422 and "version" in r.text


def test_a_wrong_vehicles_setting_stops_the_server_with_one_line(tmp_path):
    env = {**os.environ, "TRAILERPLAN_VEHICLES": "acme/tug-7@9.9.9"}
    proc = subprocess.run(
        [sys.executable, "-m", "trailerplan.cli", "serve", "--data-dir", str(tmp_path)],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "TRAILERPLAN_VEHICLES" in proc.stderr and "acme/tug-7@9.9.9" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_the_vehicle_routes_answer_within_their_published_schemas(parts):
    from tests.service.test_responses import check

    srv = parts["srv"]
    spec = httpx.get(srv.url + "/openapi.json").json()
    orders = httpx.get(srv.url + "/orders", params={"limit": 50}).json()["orders"]
    done = next(o for o in orders if o["status"] == "finished")
    dispatch = "/plans/{plan_id}/dispatch"
    answers = [
        ("get", "/health", httpx.get(srv.url + "/health")),
        ("get", "/vehicles", httpx.get(srv.url + "/vehicles")),
        ("get", "/vehicles/{manufacturer}/{serialNumber}", httpx.get(srv.url + "/vehicles/acme/tug-7")),
        ("get", "/vehicles/{manufacturer}/{serialNumber}", httpx.get(srv.url + "/vehicles/acme/nobody")),
        ("get", "/orders", httpx.get(srv.url + "/orders")),
        ("get", "/orders/{order_id}", httpx.get(srv.url + done["url"])),
        ("delete", "/orders/{order_id}", httpx.delete(srv.url + done["url"])),
        # A vehicle nobody drives: sent, then the same again within the window.
        ("post", dispatch, _dispatch(srv, done["plan_id"], serialNumber="tug-x")),
        ("post", dispatch, _dispatch(srv, done["plan_id"], serialNumber="tug-x")),
    ]
    for method, template, r in answers:
        check(spec, method, template, r)
    assert [r.status_code for *_, r in answers] == [200, 200, 200, 404, 200, 200, 409, 202, 200]
    assert answers[0][2].json()["vehicle_link"]["connected"] is True
