"""Dispatch integration with real parts: async jobs and their events, idempotent retries,
batches over HTTP, a Dask cluster behind the service, orders over a real Mosquitto broker,
and a client generated from the OpenAPI document.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import httpx
import jsonschema
import pytest
import yaml

from tests.checks import check_plan
from tests.service.server import Server, free_port
from tests.service.test_viewer import DEMO
from trailerplan.planner.document import plan_from_dict
from trailerplan.planner.problem import Goal
from trailerplan.vda5050.orders import load_schema

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
# Unreachable within the limit: the goal inside the walled-off back of the demo layout is
# reachable, but 30 s of search for a far goal keeps a worker busy long enough to cancel.
# Out of reach: the train fits straight there, but has no room behind to have driven in straight.
LONG = {
    **DEMO,
    # 1 m nearer the west wall, plan() would refuse it at once (stop_cause kinematic).
    "goal": {"x": 4.5, "y": 13.0, "yaw": 0.0, "straight_train": True},
    "options": {"time_limit": 30, "seed": 3},
}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("integration"), workers=2, max_time_limit="30").start()
    yield srv
    srv.stop()


def _poll(url: str, until: set[str], timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        doc = httpx.get(url).json()
        if doc["status"] in until:
            return doc
        time.sleep(0.2)
    raise AssertionError(f"{url} did not reach {until}: {doc}")


def _db_plans(srv: Server) -> int:
    """Plans in the server's SQLite file, counted with sqlite3 itself."""
    with sqlite3.connect(srv.data_dir / "trailerplan.db") as db:
        return int(db.execute("SELECT COUNT(*) FROM plans").fetchone()[0])


def test_a_job_is_polled_to_solved_and_its_plan_rechecks(server, truths):
    r = httpx.post(server.url + "/jobs", json=DEMO)
    assert r.status_code == 202 and r.headers["location"].startswith("/jobs/")
    assert r.json()["status"] in ("queued", "running")
    job = _poll(server.url + r.headers["location"], {"solved", "no_path", "error"})
    assert job["status"] == "solved" and job["plan_url"] == f"/plans/{job['plan_id']}"
    assert job["progress"]["motions_tried"] > 0 and job["progress"]["best_length_m"] > 0
    doc = httpx.get(server.url + job["plan_url"]).json()
    goal = Goal(DEMO["goal"]["x"], DEMO["goal"]["y"], DEMO["goal"]["yaw"])
    assert check_plan(truths("demo-warehouse"), plan_from_dict(doc), goal) == []


def test_the_event_stream_gives_progress_then_the_end(server):
    # A search that runs its whole 2 s limit, so the stream sees it searching.
    loc = httpx.post(server.url + "/jobs", json={**LONG, "options": {"time_limit": 2, "seed": 3}}).headers[
        "location"
    ]
    events = []
    with httpx.stream("GET", server.url + loc + "/events", timeout=60) as stream:
        assert stream.headers["content-type"].startswith("text/event-stream")
        kind = None
        for line in stream.iter_lines():
            if line.startswith("event: "):
                kind = line[len("event: ") :]
            elif line.startswith("data: "):
                events.append((kind, json.loads(line[len("data: ") :])))
    kinds = [k for k, _ in events]
    assert kinds[-1] == "end" and kinds.count("end") == 1 and "progress" in kinds
    stages = [d["progress"]["stage"] for k, d in events if k == "progress"]
    assert "search" in stages
    end = events[-1][1]
    assert end["status"] == "no_path"
    assert httpx.get(server.url + end["plan_url"]).json()["metrics"]["stop_cause"] == "time_limit"


def test_a_cancelled_job_frees_its_worker(server):
    loc = httpx.post(server.url + "/jobs", json=LONG).headers["location"]
    _poll(server.url + loc, {"running"})
    time.sleep(0.5)
    assert httpx.get(server.url + "/health").json()["pool"]["in_flight"] == 1
    t0 = time.monotonic()
    gone = httpx.delete(server.url + loc, timeout=30).json()
    assert gone["status"] == "cancelled" and gone["plan_id"] is None
    assert time.monotonic() - t0 < 5  # not the 30 s time limit
    assert httpx.get(server.url + "/health").json()["pool"]["in_flight"] == 0
    # The worker is free: a plan now is answered at its usual speed.
    t0 = time.monotonic()
    assert httpx.post(server.url + "/plan", json=DEMO, timeout=60).status_code == 200
    assert time.monotonic() - t0 < 15


def test_an_idempotent_retry_stores_one_plan(server):
    before = _db_plans(server)
    key = {"Idempotency-Key": "dispatch-7f3a-retry"}
    first = httpx.post(server.url + "/plan", json=DEMO, headers=key, timeout=60)
    # The same body, its keys reordered: the same request.
    again = httpx.post(server.url + "/plan", json=dict(reversed(list(DEMO.items()))), headers=key, timeout=60)
    assert first.status_code == again.status_code == 200
    assert first.json()["id"] == again.json()["id"] and first.json()["poses"] == again.json()["poses"]
    assert _db_plans(server) == before + 1
    other = httpx.post(server.url + "/plan", json={**DEMO, "options": {"seed": 9}}, headers=key, timeout=60)
    assert other.status_code == 422 and other.json()["detail"]["field"] == "Idempotency-Key"
    assert _db_plans(server) == before + 1
    # Jobs too: a retried POST /jobs is the same job.
    jkey = {"Idempotency-Key": "job-retry-1"}
    a = httpx.post(server.url + "/jobs", json=DEMO, headers=jkey).json()["id"]
    b = httpx.post(server.url + "/jobs", json=DEMO, headers=jkey).json()["id"]
    assert a == b
    _poll(f"{server.url}/jobs/{a}", {"solved"})
    assert _db_plans(server) == before + 2


def _http_fleet() -> dict:
    doc = yaml.safe_load((EXAMPLES / "fleet.yaml").read_text())
    doc["trains"] = {"tugger3": yaml.safe_load((EXAMPLES / "tugger3.yaml").read_text())}
    return doc


def test_a_batch_over_http_gives_the_cli_plans(server, tmp_path):
    r = httpx.post(server.url + "/batches", json=_http_fleet(), headers={"Idempotency-Key": "fleet-1"})
    assert r.status_code == 202
    batch = _poll(server.url + r.headers["location"], {"done", "failed"}, timeout=120)
    assert batch["status"] == "done" and batch["done"] == 3, batch
    summary = batch["summary"]
    cli = subprocess.run(
        [
            sys.executable,
            "-m",
            "trailerplan.cli",
            "batch",
            str(EXAMPLES / "fleet.yaml"),
            "--out",
            str(tmp_path / "cli"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert cli.returncode == 0, cli.stderr
    local = json.loads((tmp_path / "cli" / "summary.json").read_text())
    assert summary["conflicts"] == local["conflicts"]
    assert [m["status"] for m in summary["missions"]] == [m["status"] for m in local["missions"]]
    for m in local["missions"]:
        ours = json.loads((tmp_path / "cli" / m["file"]).read_text())["plan"]
        theirs = server.data_dir / "batches" / batch["id"] / m["file"]
        assert json.loads(theirs.read_text())["plan"]["poses"] == ours["poses"], m["id"]
    fp = httpx.get(f"{server.url}/batches/{batch['id']}/footprints.geojson")
    assert fp.status_code == 200 and len(fp.json()["features"]) == 3
    report = httpx.get(f"{server.url}/batches/{batch['id']}/report.html")
    assert report.status_code == 200 and "dock-east-run" in report.text
    bad = httpx.post(server.url + "/batches", json={**_http_fleet(), "trains": {"tugger3": "tugger3.yaml"}})
    assert bad.status_code == 422 and bad.json()["detail"][0]["field"] == "trains.tugger3"


def _mosquitto() -> str:
    exe = shutil.which("mosquitto") or (
        "/usr/sbin/mosquitto" if Path("/usr/sbin/mosquitto").exists() else None
    )
    if exe is None:
        if os.environ.get("TRAILERPLAN_REQUIRE_SYSTEM"):
            pytest.fail("TRAILERPLAN_REQUIRE_SYSTEM is set but mosquitto is not installed")
        pytest.skip("no mosquitto found (apt-get install -y mosquitto)")
    return exe


@pytest.fixture(scope="module")
def broker(tmp_path_factory):
    exe = _mosquitto()
    port = free_port()
    folder = tmp_path_factory.mktemp("mqtt")
    conf = folder / "mosquitto.conf"
    conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\npersistence false\n")
    proc = subprocess.Popen([exe, "-c", str(conf)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 10
    import socket

    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            break
        except OSError:
            time.sleep(0.1)
    yield port
    proc.terminate()
    proc.wait(timeout=10)


def test_dispatch_publishes_a_valid_order_on_the_vehicles_topic(tmp_path, broker):
    import paho.mqtt.client as mqtt

    got: list[tuple[str, dict]] = []
    sub = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
    sub.on_message = lambda c, u, msg: got.append((msg.topic, json.loads(msg.payload)))
    sub.connect("127.0.0.1", broker)
    sub.subscribe("uagv/+/+/+/order", qos=0)
    sub.loop_start()
    srv = Server(tmp_path / "data", workers=1, mqtt_url=f"mqtt://127.0.0.1:{broker}").start()
    try:
        time.sleep(0.3)  # the subscription is in place
        plan_id = httpx.post(srv.url + "/plan", json=DEMO, timeout=60).json()["id"]
        target = {"manufacturer": "acme", "serialNumber": "tug-7", "version": "2.1.0"}
        first = httpx.post(f"{srv.url}/plans/{plan_id}/dispatch", json=target, timeout=30)
        # The same plan to the same vehicle again is the same order; forced, a new one.
        again = httpx.post(f"{srv.url}/plans/{plan_id}/dispatch", json=target, timeout=30)
        second = httpx.post(f"{srv.url}/plans/{plan_id}/dispatch", json={**target, "force": True}, timeout=30)
        assert first.status_code == 202, first.text
        out = first.json()
        assert first.headers["location"] == f"/orders/{out['id']}" and out["status"] == "sent"
        assert out["topic"] == "uagv/v2/acme/tug-7/order"
        assert again.status_code == 200 and again.json()["id"] == out["id"]
        assert second.status_code == 202 and second.json()["headerId"] == out["headerId"] + 1
        # Other versions go out on their own topics, in their own field names.
        url = f"{srv.url}/plans/{plan_id}/dispatch"
        v3 = httpx.post(url, json={**target, "serialNumber": "tug-8", "version": "3.0.0"}, timeout=30)
        v20 = httpx.post(url, json={**target, "serialNumber": "tug-9", "version": "2.0.0"}, timeout=30)
        assert v3.json()["topic"] == "uagv/v3/acme/tug-8/order" and v20.json()["version"] == "2.0.0"
        deadline = time.monotonic() + 10
        while len(got) < 4 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert [t for t, _ in got] == [out["topic"]] * 2 + [v3.json()["topic"], "uagv/v2/acme/tug-9/order"]
        order = got[0][1]
        jsonschema.validate(order, load_schema("2.1.0"))
        jsonschema.validate(got[2][1], load_schema("3.0.0"))
        jsonschema.validate(got[3][1], load_schema("2.0.0"))
        assert order["orderId"] == out["orderId"] and order["headerId"] == out["headerId"]
        assert order["manufacturer"] == "acme" and order["serialNumber"] == "tug-7"
        assert order["timestamp"] == out["timestamp"] and order["timestamp"].endswith("Z")
        assert all(e["maxSpeed"] > 0 for e in order["edges"])
        # Nobody answers: sent, and unacknowledged after the (default 10 s) timeout.
        assert httpx.get(srv.url + first.headers["location"]).json()["status"] in ("sent", "unacknowledged")
        bad = httpx.post(f"{srv.url}/plans/{plan_id}/dispatch", json={**target, "serialNumber": "a/b"})
        assert bad.status_code == 422 and "serialNumber" in bad.text
    finally:
        srv.stop()
        sub.loop_stop()


def test_dispatch_without_a_broker_is_a_clear_409(server):
    plan_id = httpx.post(server.url + "/plan", json=DEMO, timeout=60).json()["id"]
    r = httpx.post(f"{server.url}/plans/{plan_id}/dispatch", json={"manufacturer": "a", "serialNumber": "b"})
    assert r.status_code == 409 and "TRAILERPLAN_MQTT_URL" in r.json()["detail"]["message"]


def test_a_dask_cluster_behind_the_service_gives_the_local_plans(server, tmp_path):
    port = free_port()
    bin_dir = Path(sys.executable).parent
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    sched = subprocess.Popen(
        [str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    worker = subprocess.Popen(
        [
            str(bin_dir / "dask"),
            "worker",
            f"tcp://127.0.0.1:{port}",
            "--nworkers",
            "1",
            "--nthreads",
            "1",
            "--no-dashboard",
            "--host",
            "127.0.0.1",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    srv = None
    try:
        srv = Server(tmp_path / "data", workers=1, cluster=f"tcp://127.0.0.1:{port}").start()
        remote = httpx.post(srv.url + "/plan", json=DEMO, timeout=120)
        assert remote.status_code == 200, remote.text
        local = httpx.post(server.url + "/plan", json=DEMO, timeout=60).json()
        assert remote.json()["poses"] == local["poses"] and remote.json()["t"] == local["t"]
        job = httpx.post(srv.url + "/jobs", json={**DEMO, "options": {"seed": 2}}).headers["location"]
        done = _poll(srv.url + job, {"solved", "no_path", "error"}, timeout=120)
        assert done["status"] == "solved"
    finally:
        if srv is not None:
            srv.stop()
        for p in (worker, sched):
            p.terminate()
            p.wait(timeout=30)


def test_a_client_generated_from_the_openapi_document_plans_polls_and_reads(server, tmp_path):
    spec = tmp_path / "openapi.json"
    spec.write_text(httpx.get(server.url + "/openapi.json").text)
    gen = subprocess.run(
        [
            str(Path(sys.executable).parent / "openapi-python-client"),
            "generate",
            "--path",
            str(spec),
            "--output-path",
            str(tmp_path / "client"),
            "--meta",
            "none",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert gen.returncode == 0, gen.stdout + gen.stderr
    code = f"""
import json, sys, time
sys.path.insert(0, {str(tmp_path)!r})
from client import Client
from client.api.plans import post_plan_plan_post
from client.api.jobs import post_job_jobs_post, get_job_jobs_job_id_get
from client.api.batches import post_batch_batches_post, get_batch_batches_batch_id_get
from client.models import PlanRequest, PostBatchBatchesPostFleetDoc
c = Client(base_url={server.url!r}, timeout=120)

def settled(get, thing, polls):
    for _ in range(polls):
        thing = get.sync(thing.id, client=c)
        if thing.status not in ("queued", "running"):
            break
        time.sleep(0.2)
    return thing

req = PlanRequest.from_dict(json.loads({json.dumps(json.dumps(DEMO))}))
plan = post_plan_plan_post.sync(client=c, body=req)
assert plan.status == "solved", plan
job = settled(get_job_jobs_job_id_get, post_job_jobs_post.sync(client=c, body=req), 300)
assert job.status == "solved" and job.plan_id, job
fleet = PostBatchBatchesPostFleetDoc.from_dict(json.loads({json.dumps(json.dumps(_http_fleet()))}))
batch = settled(get_batch_batches_batch_id_get, post_batch_batches_post.sync(client=c, body=fleet), 600)
assert batch.status == "done" and batch.done == 3, batch
print("ok", plan.metrics.length_m, job.plan_id, batch.id)
"""
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.startswith("ok ")


def test_jobs_and_batches_hold_to_the_error_shape(server):
    assert httpx.get(server.url + "/jobs/nope").status_code == 404
    assert httpx.get(server.url + "/batches/nope").json()["detail"]["message"] == "no batch with id 'nope'"
    bad_key = httpx.post(server.url + "/jobs", json=DEMO, headers={"Idempotency-Key": "x" * 201})
    assert bad_key.status_code == 422 and bad_key.json()["detail"]["field"] == "Idempotency-Key"
    huge = {**_http_fleet(), "missions": [dict(_http_fleet()["missions"][0], id=f"m{i}") for i in range(501)]}
    r = httpx.post(server.url + "/batches", json=huge)
    assert r.status_code == 422 and "over the limit of 500" in r.text
    # Nothing refused was queued: the pool is idle.
    assert httpx.get(server.url + "/health").json()["pool"]["in_flight"] == 0


def test_too_many_batches_at_once_is_a_503_not_a_pile(tmp_path):
    srv = Server(tmp_path / "data", workers=1, max_running_batches="1").start()
    try:
        first = httpx.post(srv.url + "/batches", json=_http_fleet())
        second = httpx.post(srv.url + "/batches", json=_http_fleet())
        assert first.status_code == 202
        assert second.status_code == 503 and second.headers["retry-after"]
        assert "batches are planning" in second.json()["detail"]["message"]
        _poll(srv.url + first.headers["location"], {"done", "failed"}, timeout=120)
        assert httpx.post(srv.url + "/batches", json=_http_fleet()).status_code == 202
    finally:
        srv.stop()
