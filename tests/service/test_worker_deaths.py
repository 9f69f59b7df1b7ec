"""A worker killed with SIGKILL, against a real server: only its own request fails.

Before, the pool was one ``ProcessPoolExecutor``, which one dead worker broke as
a whole: both plans in flight got 503 (the one on the other worker too), 6 of
8 batch missions were recorded as errors (4 not yet started), and the next
plan succeeded 4.0-6.7 s after the kill.
"""

from __future__ import annotations

import os
import signal
import threading
import time

import httpx
import pytest

from tests.service.missions import (
    QUICK,
    busy_workers,
    fleet,
    health,
    hopeless_mission,
    hopeless_plan,
    poll,
    wait_ready,
)
from tests.service.server import Server


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("deaths"), workers=2).start()
    yield srv
    srv.stop()


@pytest.fixture
def restarts(server):
    """The pool's restarts so far, once every worker is ready (the tests share one server)."""
    return wait_ready(server)["pool"]["restarts"]


def test_a_dead_worker_fails_its_own_plan_only(server, restarts):
    pids = health(server)["pool"]["worker_pids"]
    assert len(pids) == 2
    answers: dict[int, httpx.Response] = {}

    def post(i: int) -> None:
        answers[i] = httpx.post(server.url + "/plan", json=hopeless_plan(6), timeout=60)

    threads = [threading.Thread(target=post, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    deadline = time.monotonic() + 20
    while len(busy_workers(pids)) < 2 and time.monotonic() < deadline:
        pass  # both plans are searching, one on each worker
    victim = pids[0]
    os.kill(victim, signal.SIGKILL)
    killed = time.monotonic()
    for t in threads:
        t.join(timeout=60)
    codes = sorted(r.status_code for r in answers.values())
    assert codes == [200, 503], [r.text[:200] for r in answers.values()]
    died = next(r for r in answers.values() if r.status_code == 503)
    assert (
        died.json()["detail"]["message"].startswith("the planning worker died")
        and died.headers["retry-after"]
    )
    lived = next(r for r in answers.values() if r.status_code == 200)
    assert lived.json()["status"] == "no_path" and lived.json()["metrics"]["stop_cause"] == "time_limit"
    h = wait_ready(server)
    assert h["pool"]["restarts"] == restarts + 1 and victim not in h["pool"]["worker_pids"]
    assert len(h["pool"]["worker_pids"]) == 2 and set(pids) - {victim} <= set(h["pool"]["worker_pids"])
    assert time.monotonic() - killed < 30


def test_the_next_plan_after_a_kill_goes_to_a_live_worker_at_once(server, restarts):
    pids = health(server)["pool"]["worker_pids"]
    slow: dict[str, httpx.Response] = {}
    t = threading.Thread(
        target=lambda: slow.update(r=httpx.post(server.url + "/plan", json=hopeless_plan(4), timeout=60))
    )
    t.start()
    deadline = time.monotonic() + 20
    busy: list[int] = []
    while len(busy) != 1 and time.monotonic() < deadline:
        busy = busy_workers(pids)
    os.kill(busy[0], signal.SIGKILL)
    t0 = time.monotonic()
    r = httpx.post(server.url + "/plan", json=QUICK, timeout=60)
    after_kill = time.monotonic() - t0
    t.join(timeout=60)
    assert slow["r"].status_code == 503
    assert r.status_code == 200 and r.json()["status"] == "solved"
    # Answered by the idle worker while the dead one is replaced: the plan's own time, not a rebuild.
    # (Before: 4.0-6.7 s, the whole pool rebuilt first.)
    planning = r.json()["metrics"]["total_time_s"]
    assert after_kill < planning + 2.0, (after_kill, planning)


def test_a_dead_worker_loses_one_batch_mission_only(server, restarts):
    missions = [hopeless_mission(f"h{i}", 1.5) for i in range(6)]
    batch = httpx.post(server.url + "/batches", json=fleet(missions))
    assert batch.status_code == 202
    pids = health(server)["pool"]["worker_pids"]
    deadline = time.monotonic() + 20
    while len(busy_workers(pids)) < 2 and time.monotonic() < deadline:
        pass  # two missions are searching, one on each worker
    os.kill(pids[1], signal.SIGKILL)
    view = poll(server.url + batch.headers["location"], lambda b: b["status"] != "running", timeout=90)
    assert view["status"] == "done", view
    rows = {m["id"]: m for m in view["summary"]["missions"]}
    errors = [m for m in rows.values() if m["status"] == "error"]
    assert len(errors) == 1 and "worker died" in errors[0]["error"], rows
    assert sum(m["status"] == "no_path" for m in rows.values()) == 5  # the rest, started or not, ran
    assert wait_ready(server)["pool"]["restarts"] == restarts + 1


def test_a_request_handed_to_a_dying_worker_runs_on_another_and_can_still_be_cancelled(tmp_path):
    srv = Server(tmp_path, workers=1).start()
    try:
        (pid,) = health(srv)["pool"]["worker_pids"]
        # Stopped, the worker takes the request into its pipe but never says it started it;
        # killed then, it dies before running it: the request goes to the replacement, once.
        os.kill(pid, signal.SIGSTOP)
        job = httpx.post(srv.url + "/jobs", json=hopeless_plan(30))
        assert job.status_code == 202
        time.sleep(0.5)
        os.kill(pid, signal.SIGKILL)
        running = poll(srv.url + job.headers["location"], lambda j: j["progress"]["stage"] == "search", 60)
        assert running["status"] == "running", running  # on the new worker, not failed with the old
        assert pid not in health(srv)["pool"]["worker_pids"]
        t0 = time.monotonic()
        gone = httpx.delete(srv.url + job.headers["location"], timeout=30).json()
        assert gone["status"] == "cancelled" and time.monotonic() - t0 < 3  # not its 30 s
        assert health(srv)["pool"]["in_flight"] == 0
    finally:
        srv.stop()
