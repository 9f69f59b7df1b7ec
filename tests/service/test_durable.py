"""Durable work against real servers killed with SIGKILL: jobs and batches survive restarts, and replicas.

Each restart is a new ``trailerplan serve`` on the same data dir with the same
replica id (as systemd restarts a service), so it finds the rows it owned. The
replica test runs two servers on one real PostgreSQL (tests/service/postgres.py).
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from pathlib import Path

import httpx

from tests.service.missions import QUICK, fleet, hopeless_plan, mission, poll
from tests.service.server import Server

INTERRUPTED = "the server stopped while this ran"
# Solved, but only after a few seconds of restarts: a job that is surely running when the
# server is killed, and that ends solved. Across the hall to the east aisle (2.4 s in one quiet
# process with today's planner; the short QUICK route took 1.0 s, and once was done before
# the kill).
SLOW = {
    **QUICK,
    "goal": {"x": 36.0, "y": 19.5, "yaw": 1.5708},
    "options": {"time_limit": 20, "restarts": 100},
}


def _crash(srv: Server) -> None:
    """SIGKILL the server alone, as the OOM killer would; then nothing of it may be left."""
    assert srv.proc is not None
    os.kill(srv.proc.pid, signal.SIGKILL)
    srv.proc.wait(timeout=10)
    left = srv.leftovers(wait_s=10)
    if left:
        os.killpg(srv.proc.pid, signal.SIGKILL)  # do not leak them into later tests
    assert left == [], left


def _server(data: Path, **env: str) -> Server:
    return Server(data, workers=2, replica_id="tp-a", work_lease_s=5, **env).start()


def _running(srv: Server, job_id: str, timeout: float = 30) -> dict:
    doc = poll(srv.url + f"/jobs/{job_id}", lambda d: d["progress"]["stage"] is not None, timeout)
    assert doc["status"] == "running", doc
    return doc


def test_a_job_killed_while_running_is_interrupted_then_planned_again_and_no_write_is_lost(tmp_path):
    srv = _server(tmp_path)
    try:
        # Acknowledged writes: three plans answered 200.
        acked = [
            httpx.post(srv.url + "/plan", json={**QUICK, "options": {"seed": s}}, timeout=60).json()["id"]
            for s in (1, 2, 3)
        ]
        job = httpx.post(srv.url + "/jobs", json=SLOW, headers={"Idempotency-Key": "job-1"}, timeout=30)
        assert job.status_code == 202
        job_id = job.json()["id"]
        _running(srv, job_id)
        # A plan held open with its key, cut off by the kill: its key was pending.
        held = hopeless_plan(4)
        threading.Thread(
            target=lambda: _quietly(srv.url, held, "plan-1"),
            daemon=True,
        ).start()
        # Killed as soon as the held plan has its place (its key claimed before that), not
        # after a fixed sleep that a fast job could outlive.
        poll(srv.url + "/health", lambda h: h["pool"]["in_flight"] >= 2, 10)
        time.sleep(0.2)
    finally:
        _crash(srv)

    srv = _server(tmp_path)
    try:
        doc = httpx.get(srv.url + f"/jobs/{job_id}", timeout=10).json()
        assert doc["status"] == "interrupted" and doc["reason"] == INTERRUPTED
        assert doc["plan_id"] is None
        # The retry of the job with its key answers the stored job, not a 404 or a second job.
        again = httpx.post(srv.url + "/jobs", json=SLOW, headers={"Idempotency-Key": "job-1"}, timeout=30)
        assert again.status_code == 202 and again.json()["id"] == job_id
        assert again.json()["status"] == "interrupted"
        # The plan's key was released at start-up: the retry plans (no 409 for the key's 24 h).
        r = httpx.post(srv.url + "/plan", json=held, headers={"Idempotency-Key": "plan-1"}, timeout=60)
        assert r.status_code == 200, r.text
        assert r.json()["status"] == "no_path"
        # Every plan acknowledged before the kill is still served, and only those and the retry.
        for ident in acked:
            assert httpx.get(srv.url + f"/plans/{ident}", timeout=10).status_code == 200
        assert httpx.get(srv.url + "/plans", timeout=10).json()["total"] == len(acked) + 1
    finally:
        srv.stop()

    # With requeue on, the interrupted job is planned again from its request, to solved.
    srv = _server(tmp_path, requeue_interrupted="true")
    try:
        doc = poll(srv.url + f"/jobs/{job_id}", lambda d: d["status"] not in ("queued", "running"), 60)
        assert doc["status"] == "solved", doc
        assert doc["reason"] == INTERRUPTED  # why it ran again
        plan = httpx.get(srv.url + doc["plan_url"], timeout=10).json()
        assert plan["status"] == "solved" and plan["metrics"]["restarts"] == 100
    finally:
        srv.stop()


def _quietly(url: str, body: dict, key: str) -> None:
    with contextlib.suppress(httpx.HTTPError):  # the server was killed under it: the point of the test
        httpx.post(url + "/plan", json=body, headers={"Idempotency-Key": key}, timeout=60)


def test_a_batch_killed_midway_resumes_with_its_finished_missions_kept(tmp_path):
    slow = {"time_limit": 20, "restarts": 100}
    missions = [mission("q1"), mission("q2"), mission("s3", options=slow), mission("s4", options=slow)]
    srv = _server(tmp_path)
    try:
        r = httpx.post(
            srv.url + "/batches", json=fleet(missions), headers={"Idempotency-Key": "b-1"}, timeout=30
        )
        assert r.status_code == 202
        batch_id = r.json()["id"]
        doc = poll(srv.url + f"/batches/{batch_id}", lambda d: len(_finished(d)) >= 2, 60)
        summary = doc["summary"]
        finished = {m["id"]: m["file"] for m in summary["missions"] if m["status"] != "pending"}
        assert doc["status"] == "running" and len(finished) < 4, doc
        folder = tmp_path / "batches" / batch_id
        stamps = {ident: (folder / f).stat().st_mtime_ns for ident, f in finished.items()}
    finally:
        _crash(srv)

    srv = _server(tmp_path, requeue_interrupted="true")
    try:
        doc = poll(srv.url + f"/batches/{batch_id}", lambda d: d["status"] not in ("queued", "running"), 90)
        assert doc["status"] == "done", doc
        assert doc["reason"] == INTERRUPTED
        summary = doc["summary"]
        assert summary["counts"]["solved"] == 4
        # The missions finished before the kill were kept, not planned again: their files are
        # the same files, and the summary counts them as kept.
        assert summary["kept_from_earlier_run"] == len(finished)
        assert {i: (folder / f).stat().st_mtime_ns for i, f in finished.items()} == stamps
        # The retry with the batch's key answers the stored batch.
        again = httpx.post(
            srv.url + "/batches", json=fleet(missions), headers={"Idempotency-Key": "b-1"}, timeout=30
        )
        assert again.status_code == 202 and again.json()["id"] == batch_id
        assert again.json()["status"] == "done"
    finally:
        srv.stop()


def _finished(batch: dict) -> list[str]:
    """The missions the batch's summary has a record of (its files are written before it)."""
    summary = batch["summary"] or {"missions": []}
    return [m["id"] for m in summary["missions"] if m["status"] != "pending"]


def test_a_job_made_on_one_replica_is_polled_streamed_and_cancelled_through_another(tmp_path, postgres):
    # Two servers on one real PostgreSQL, each its own data dir.
    url = postgres.database()
    a = Server(tmp_path / "a", workers=1, replica_id="tp-a", database_url=url).start()
    b = Server(tmp_path / "b", workers=1, replica_id="tp-b", database_url=url).start()
    try:
        made = httpx.post(a.url + "/jobs", json=SLOW, timeout=30).json()
        # Polled through B, to solved: B has no such job in memory, only the row.
        seen = poll(b.url + f"/jobs/{made['id']}", lambda d: d["status"] not in ("queued", "running"), 60)
        assert seen["status"] == "solved", seen
        assert httpx.get(b.url + seen["plan_url"], timeout=10).json()["status"] == "solved"
        # Streamed through B: progress events, then the end.
        streamed = httpx.post(a.url + "/jobs", json=hopeless_plan(30), timeout=30).json()
        _running(b, streamed["id"])
        events: list[str] = []
        gone: dict = {}
        took = float("inf")
        with httpx.stream("GET", b.url + f"/jobs/{streamed['id']}/events", timeout=60) as s:
            for line in s.iter_lines():
                if line.startswith("event: "):
                    events.append(line[7:])
                    if events.count("progress") == 2:
                        # Cancelled through B: A's job stops, and B answers it cancelled.
                        t0 = time.monotonic()
                        gone = httpx.delete(b.url + f"/jobs/{streamed['id']}", timeout=30).json()
                        took = time.monotonic() - t0
                if events and events[-1] == "end":
                    break
        assert events[0] == "progress" and events[-1] == "end"
        assert gone["status"] == "cancelled" and took < 3, (gone, took)
        # A's worker let go: A plans the next at once.
        assert httpx.get(a.url + f"/jobs/{streamed['id']}", timeout=10).json()["status"] == "cancelled"
        health = httpx.get(a.url + "/health", timeout=10).json()
        assert health["pool"]["in_flight"] == 0
    finally:
        a.stop()
        b.stop()


def test_a_dead_replicas_job_is_found_by_the_live_one_within_the_lease_and_planned_there(tmp_path, postgres):
    url = postgres.database()
    lease = 3.0
    a = Server(tmp_path / "a", workers=1, replica_id="tp-a", database_url=url, work_lease_s=lease).start()
    b = Server(
        tmp_path / "b",
        workers=1,
        replica_id="tp-b",
        database_url=url,
        work_lease_s=lease,
        requeue_interrupted="true",
    ).start()
    try:
        try:
            made = httpx.post(a.url + "/jobs", json=SLOW, timeout=30).json()
            _running(b, made["id"])
        finally:
            _crash(a)
        killed = time.monotonic()
        # B stays up: its supervisor finds A's row stale after the lease, and takes it up.
        doc = poll(b.url + f"/jobs/{made['id']}", lambda d: d["reason"] is not None, 30)
        found = time.monotonic() - killed
        assert "stopped" in doc["reason"] and "heartbeat" in doc["reason"], doc
        # Within the lease plus a heartbeat period (a third of it), and some slack for a busy machine.
        assert found < lease + lease / 3 + 3, found
        doc = poll(b.url + f"/jobs/{made['id']}", lambda d: d["status"] not in ("queued", "running"), 60)
        assert doc["status"] == "solved", doc
    finally:
        a.stop()
        b.stop()
