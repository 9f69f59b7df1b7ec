"""One admission for every way in, against a real server: limits, ids, echoes, the shared queue, cancelling.

``POST /plan``, ``/jobs`` and ``/batches`` admit missions under the same limits
(the server's time limits, its train limits, the one label check of every id),
hold places in one bounded queue, and answer within a bounded size.
"""

from __future__ import annotations

import json
import math
import sqlite3
import time

import httpx
import pytest

from tests.scenes import TRACTOR
from tests.service.missions import (
    QUICK,
    TRAIN,
    fleet,
    health,
    hopeless_mission,
    hopeless_plan,
    items,
    mission,
    poll,
)
from tests.service.server import Server
from trailerplan.fleet.batch import mission_file
from trailerplan.service.storage import Store


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    # Small limits, so that going over them is cheap: 4 s at most, 2 s by default, 3 trailers.
    srv = Server(
        tmp_path_factory.mktemp("admission"),
        workers=2,
        max_time_limit=4,
        default_time_limit=2,
        max_trailers=3,
    ).start()
    yield srv
    srv.stop()


# -- A: the server's limits hold for batch missions as for plans ------------------------------------
def test_a_batch_mission_over_the_time_limit_is_refused_like_a_plan(server):
    r = httpx.post(server.url + "/plan", json={**QUICK, "options": {"time_limit": 5}}, timeout=30)
    assert r.status_code == 422 and items(r)[0]["field"] == "options.time_limit"
    # Before: 202, and a 70 s mission planned for 70 s on a server whose maximum was 60 s.
    doc = fleet(
        [mission("long", options={"time_limit": 3600}), mission("ok")],
        defaults={"time_limit": 5},
    )
    r = httpx.post(server.url + "/batches", json=doc, timeout=30)
    assert r.status_code == 422, r.text[:300]
    by_field = {i["field"]: i["message"] for i in items(r)}
    # Both missions are named: one by its own option, one by the fleet's default.
    assert set(by_field) == {"mission long.options.time_limit", "mission ok.options.time_limit"}
    assert all("at most 4 s (this server's maximum)" in m for m in by_field.values())
    assert health(server)["pool"]["in_flight"] == 0  # nothing refused was queued


def test_a_batch_mission_without_a_time_limit_gets_the_servers_default(server):
    r = httpx.post(server.url + "/batches", json=fleet([mission("dock run. 7")]), timeout=30)
    assert r.status_code == 202, r.text[:300]
    batch = poll(server.url + r.headers["location"], lambda b: b["status"] in ("done", "failed"))
    assert batch["status"] == "done" and batch["summary"]["counts"]["solved"] == 1, batch
    (row,) = batch["summary"]["missions"]
    # The record is named by a digest of the id (which has a space and a dot), and holds the id.
    assert row["file"] == mission_file("dock run. 7") and row["file"].startswith("plans/")
    record = json.loads((server.data_dir / "batches" / batch["id"] / row["file"]).read_text())
    assert record["id"] == "dock run. 7"
    assert record["plan"]["inputs"]["options"]["time_limit"] == 2  # the server's, not the CLI's 5 s


def test_batch_trains_have_the_servers_trailer_limit(server):
    four = {**TRAIN, "trailers": TRAIN["trailers"][:1] * 4}
    r = httpx.post(server.url + "/plan", json={**QUICK, "train": four}, timeout=30)
    assert r.status_code == 422 and items(r)[0]["field"] == "train.trailers"
    r = httpx.post(server.url + "/batches", json={**fleet([mission("m")]), "trains": {"t": four}}, timeout=30)
    assert r.status_code == 422, r.text[:300]
    (item,) = items(r)
    assert item["field"] == "trains.t.trailers" and "over the limit of 3" in item["message"]


@pytest.mark.parametrize("route", ["/plan", "/batches", "/trains"])
def test_a_turning_radius_under_a_millimetre_is_refused(server, route):
    tiny = {**TRAIN, "tractor": {**TRACTOR, "min_turning_radius": 1e-9}}
    body = {
        "/plan": {**QUICK, "train": tiny},
        "/batches": {**fleet([mission("m")]), "trains": {"t": tiny}},
        "/trains": tiny,
    }[route]
    r = httpx.post(server.url + route, json=body, timeout=30)
    assert r.status_code == 422, r.text[:300]
    assert items(r)[0]["field"].endswith("tractor.min_turning_radius")
    assert "at least 0.001 m (1 mm)" in items(r)[0]["message"]


# -- B: ids are labels, and nothing is echoed whole -----------------------------------------------
BAD_IDS = {"NUL": "a\x00b", "lone surrogate": "\ud800", "300 characters": "m" * 300, "empty": ""}


@pytest.mark.parametrize("name", list(BAD_IDS))
def test_bad_ids_are_422_on_every_route(server, name):
    bad = BAD_IDS[name]
    # json.dumps writes a lone surrogate as the escape \ud800, which JSON allows and Python reads back.
    cases = [
        ("/plan", {**QUICK, "train": {"id": bad}}, "train.id"),
        ("/jobs", {**QUICK, "train": {"id": bad}}, "train.id"),
        ("/plan", {**QUICK, "map": {"id": bad}}, "map.id"),
        ("/plan", {**QUICK, "map": {"name": bad}}, "map.name"),
        ("/trains", {**TRAIN, "name": bad}, "name"),
    ]
    for route, body, field in cases:
        r = httpx.post(
            server.url + route, content=json.dumps(body), headers={"content-type": "application/json"}
        )
        assert r.status_code == 422, (route, field, r.status_code, r.text[:200])
        assert items(r)[0]["field"] == field, (route, r.json())
    # A batch: the bad id next to another error (before: a 500), and alone (before: a 202, then a
    # batch failed with "OSError: [Errno 36] File name too long: '<data dir>/batches/...'").
    for missions in ([mission(bad), mission("x", start="nowhere")], [mission(bad)]):
        r = httpx.post(
            server.url + "/batches",
            content=json.dumps(fleet(missions)),
            headers={"content-type": "application/json"},
        )
        assert r.status_code == 422, r.text[:300]
        fields = [i["field"] for i in items(r)]
        assert fields[0] == "missions[0].id" and "printable characters" in items(r)[0]["message"]
        assert str(server.data_dir) not in r.text


def test_bad_train_names_in_a_fleet_are_422(server):
    doc = {**fleet([mission("m")]), "trains": {"\ud800": TRAIN, "t": TRAIN, "x" * 100: TRAIN}}
    r = httpx.post(
        server.url + "/batches", content=json.dumps(doc), headers={"content-type": "application/json"}
    )
    assert r.status_code == 422
    assert [i["field"] for i in items(r)] == ["trains", "trains"]
    assert [i["message"].split(":")[0] for i in items(r)] == ["name 1", "name 3"]


def test_a_5_mb_value_is_not_echoed(server):
    # Before: a 5,000,147-byte 422, the start string sent back whole.
    huge, big = "x" * 5_000_000, "y" * 1_000_000
    doc = fleet(
        [
            {**mission("m"), "start": huge},
            {**mission("n"), "priority": big, "depart_at": big},
            {**mission("o"), "train": big},
            {**mission("p"), "options": {"planner": big}},
            {**mission("q"), big: 1},
        ],
        time_margin_s=big,
    )
    r = httpx.post(server.url + "/batches", json=doc, timeout=60)
    assert r.status_code == 422
    assert len(r.content) < 4000, len(r.content)
    fields = {i["field"] for i in items(r)}
    assert fields == {
        "time_margin_s",
        "mission m.start",
        "mission n.depart_at",
        "mission n.priority",
        "mission o.train",
        "mission p.options.planner",
        "mission q",
    }
    assert all(len(i["message"]) < 200 for i in items(r))
    # Described, not sent back: a few quoted characters of each value, never a long run of them.
    assert "'xxxxxxxxxx" in r.text and "'yyyyyyyyyy" in r.text
    assert "x" * 60 not in r.text and "y" * 60 not in r.text


def test_a_fleet_of_many_problems_gets_a_bounded_answer(server):
    doc = fleet([{**mission(f"m{i}"), "start": "x" * 1000, "goal": "y" * 1000} for i in range(300)])
    r = httpx.post(server.url + "/batches", json=doc, timeout=60)
    assert r.status_code == 422
    listed = items(r)
    assert len(listed) == 101 and listed[-1] == {
        "field": None,
        "message": "and 500 more problems",
        "request_id": listed[0]["request_id"],
    }
    assert len(r.content) < 40_000


# -- A: one bounded queue, and batches that can be cancelled -----------------------------------------
def test_batches_share_the_queue_and_a_full_queue_answers_at_once(tmp_path):
    srv = Server(tmp_path, workers=1, queue_size=2).start()
    try:
        batch = httpx.post(
            srv.url + "/batches", json=fleet([hopeless_mission(f"h{i}", 20) for i in range(3)])
        )
        assert batch.status_code == 202
        job = httpx.post(srv.url + "/jobs", json=hopeless_plan(20))
        assert job.status_code == 202
        pool = health(srv)["pool"]
        assert pool["in_flight"] == 2 and pool["queue_size"] == 2  # the batch's mission counts
        for route, body in [
            ("/plan", QUICK),
            ("/jobs", QUICK),
            ("/batches", fleet([mission("one more")])),
        ]:
            t0 = time.monotonic()
            r = httpx.post(srv.url + route, json=body, timeout=30)
            assert r.status_code == 503 and r.headers["retry-after"], (route, r.text[:200])
            assert time.monotonic() - t0 < 2.0  # at once, never a hang
            assert "queued or running (limit 2)" in items(r)[0]["message"]
        # Cancelling the batch frees its place: the running mission stops, the others stay pending.
        t0 = time.monotonic()
        gone = httpx.delete(srv.url + batch.headers["location"], timeout=30)
        assert time.monotonic() - t0 < 5.0  # not the mission's 20 s
        view = gone.json()
        assert gone.status_code == 200 and view["status"] == "cancelled", view
        rows = view["summary"]["missions"]
        assert [m["status"] for m in rows] == ["pending"] * 3
        assert health(srv)["pool"]["in_flight"] == 1
        # A cancelled (finished) batch stays as it is.
        again = httpx.delete(srv.url + batch.headers["location"], timeout=30).json()
        assert again["status"] == "cancelled" and again["summary"] == view["summary"]
        assert httpx.delete(srv.url + "/batches/nope", timeout=10).status_code == 404
        httpx.delete(srv.url + job.headers["location"], timeout=30)
        assert health(srv)["pool"]["in_flight"] == 0
    finally:
        srv.stop()


def test_a_plan_does_not_wait_behind_a_batch_and_a_done_batch_stays(tmp_path):
    srv = Server(tmp_path, workers=1, queue_size=4).start()
    try:
        mission_s = 2.0
        doc = fleet([hopeless_mission(f"h{i}", mission_s) for i in range(3)] + [mission("quick")])
        batch = httpx.post(srv.url + "/batches", json=doc)
        other = httpx.post(srv.url + "/batches", json=fleet([hopeless_mission("b0", mission_s)] * 1))
        assert batch.status_code == other.status_code == 202
        poll(srv.url + batch.headers["location"], lambda b: b["status"] == "running")
        time.sleep(0.5)  # the first batch's first mission is on the one worker, the other's waits
        t0 = time.monotonic()
        r = httpx.post(srv.url + "/plan", json=QUICK, timeout=60)
        waited = time.monotonic() - t0
        assert r.status_code == 200 and r.json()["status"] == "solved"
        # The mission on the worker, then the plan: not the other batch's mission first (before:
        # first come, first served, so a plan waited behind one mission per running batch).
        assert waited < 2 * mission_s, waited
        assert poll(srv.url + other.headers["location"], lambda b: b["status"] == "done")["status"] == "done"
        view = poll(srv.url + batch.headers["location"], lambda b: b["status"] == "done", timeout=60)
        assert view["summary"]["counts"] == {"solved": 1, "no_path": 3, "error": 0}
        kept = httpx.delete(srv.url + batch.headers["location"], timeout=30).json()
        assert kept["status"] == "done" and kept["summary"]["counts"] == view["summary"]["counts"]
    finally:
        srv.stop()


# -- E: the store is bounded by default ------------------------------------------------------------------
def test_plan_retention_has_a_default_that_bounds_the_store(tmp_path):
    # 10,000 plans already stored (rows written here; the schema is the server's own).
    Store(tmp_path / "trailerplan.db").close()
    with sqlite3.connect(tmp_path / "trailerplan.db") as db:
        doc = json.dumps({"status": "solved", "inputs": {}, "metrics": {}})
        db.executemany(
            "INSERT INTO plans VALUES (?, ?, ?, ?)",
            ((f"old{i}", 1000.0 + i, "solved", doc) for i in range(10_000)),
        )
    srv = Server(tmp_path, workers=1).start()  # no TRAILERPLAN_PLAN_RETENTION given
    try:
        r = httpx.post(srv.url + "/plan", json=QUICK, timeout=60)
        assert r.status_code == 200
        with sqlite3.connect(tmp_path / "trailerplan.db") as db:
            count, oldest = db.execute("SELECT COUNT(*), MIN(created) FROM plans").fetchone()
        assert count == 10_000 and math.isclose(oldest, 1001.0)  # the oldest went, the new one stayed
        assert httpx.get(srv.url + "/plans/old0", timeout=10).status_code == 404
        assert httpx.get(srv.url + f"/plans/{r.json()['id']}", timeout=10).status_code == 200
    finally:
        srv.stop()
