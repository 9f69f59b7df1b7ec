"""SIGTERM and SIGKILL against a real server: accepted plans finish, nothing gets a 5xx, nothing outlives it.

The server is signalled as systemd stops a service (``KillMode=control-group``):
SIGTERM to its whole process group, so the planning workers get it too and must
wait for the server to stop them.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import httpx

from tests.service.missions import QUICK, busy_workers, hopeless_plan, wait_ready
from tests.service.server import Server, session_processes

# The hopeless plans of the load run exactly their time limit (stop cause: time limit), so
# several are always on the workers when the signal comes.
LOAD_PLAN_S = 1.5


@dataclass(frozen=True, slots=True)
class Answer:
    started: float
    ended: float
    status: int | None  # None: no HTTP answer
    error: str | None = None  # the transport error's type, for those


def _alive(entries: list[str]) -> list[str]:
    """Which of the ``pid command`` lines still name a live process with that command."""
    left = []
    for line in entries:
        pid, _, cmd = line.partition(" ")
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
            now = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X") and now[:100] == cmd:
            left.append(line)
    return left


def _client(srv: Server, k: int, stop: threading.Event, out: list[Answer]) -> None:
    """Post plans until the server refuses the connection: half on keep-alive, half fresh each time."""
    body = hopeless_plan(LOAD_PLAN_S) if k % 2 else {**QUICK, "options": {"time_limit": 3, "seed": k + 1}}
    with httpx.Client(timeout=60) as keep:
        while not stop.is_set():
            t0 = time.monotonic()
            try:
                if k < 2:
                    r = keep.post(srv.url + "/plan", json=body)
                else:
                    r = httpx.post(srv.url + "/plan", json=body, timeout=60)
                out.append(Answer(t0, time.monotonic(), r.status_code))
            except httpx.ConnectError:
                out.append(Answer(t0, time.monotonic(), None, "refused"))
                return  # the socket is closed: a load balancer goes elsewhere now
            except httpx.TransportError as exc:
                out.append(Answer(t0, time.monotonic(), None, type(exc).__name__))


def test_sigterm_under_load_finishes_accepted_plans_with_no_5xx_and_exits_0(tmp_path):
    grace = 20.0
    srv = Server(tmp_path, workers=2, shutdown_grace_s=grace, queue_size=64).start()
    assert srv.proc is not None
    wait_ready(srv)
    started = session_processes(srv.proc.pid)
    assert len(started) >= 4, started  # the server, 2 workers, the resource tracker
    answers: list[Answer] = []
    stop = threading.Event()
    clients = [threading.Thread(target=_client, args=(srv, k, stop, answers)) for k in range(4)]
    try:
        for c in clients:
            c.start()
        time.sleep(4.0)
        signalled = time.monotonic()
        os.killpg(srv.proc.pid, signal.SIGTERM)
        code = srv.proc.wait(timeout=grace + 15)
        exited = time.monotonic() - signalled
        for c in clients:
            c.join(timeout=30)
    finally:
        stop.set()
        srv.kill()
    log = srv.log()
    assert code == 0, log[-3000:]
    answered = [a for a in answers if a.status is not None]
    # Every answer before, during and after the signal: none a 5xx.
    assert [a.status for a in answered if a.status >= 500] == [], log[-3000:]
    assert [a for a in answered if a.status != 200] == []
    # The plans on the workers when the signal came were answered normally...
    in_flight = [a for a in answered if a.started < signalled - 0.2 and a.ended > signalled]
    assert len(in_flight) >= 2, answers
    # ... within the grace period (they take 1.5 s each, and the queue was short).
    assert exited < grace, exited
    # Once the socket is closed every client is refused at the TCP level (a load balancer's cue).
    refused = [a for a in answers if a.error == "refused"]
    assert len(refused) == len(clients)
    assert all(a.started > signalled for a in refused)
    # A request that only raced the closing of an idle keep-alive connection may get no answer at
    # all (never a 5xx); counted, and rare: at most one per keep-alive client.
    dropped = [a for a in answers if a.status is None and a.error != "refused"]
    assert len(dropped) <= 2, dropped
    assert "Cancel" not in log  # uvicorn did not have to cancel a request at its own timeout
    # Nothing it started outlives it: the workers and the resource tracker, by pid and command.
    deadline = time.monotonic() + 10
    while _alive(started) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _alive(started) == []
    assert session_processes(srv.proc.pid) == []


def test_a_plan_past_the_grace_period_is_cut_with_a_503_to_retry_and_the_server_exits_0(tmp_path):
    grace = 2.0
    srv = Server(tmp_path, workers=1, shutdown_grace_s=grace).start()
    assert srv.proc is not None
    pids = wait_ready(srv)["pool"]["worker_pids"]
    answer: dict[str, httpx.Response] = {}

    def post() -> None:
        answer["r"] = httpx.post(srv.url + "/plan", json=hopeless_plan(30), timeout=60)

    t = threading.Thread(target=post)
    t.start()
    # And a job queued behind it: still not done when the grace ends.
    job = httpx.post(srv.url + "/jobs", json=hopeless_plan(30), timeout=30).json()
    try:
        deadline = time.monotonic() + 30
        while not busy_workers(pids) and time.monotonic() < deadline:
            pass
        signalled = time.monotonic()
        os.killpg(srv.proc.pid, signal.SIGTERM)
        code = srv.proc.wait(timeout=30)
        exited = time.monotonic() - signalled
        t.join(timeout=30)
    finally:
        srv.kill()
    assert code == 0, srv.log()[-3000:]
    r = answer["r"]
    # Not a hang-up and not a 500: a 503 a client or a load balancer retries elsewhere.
    assert r.status_code == 503 and r.headers["retry-after"] == "1"
    assert "shutting down" in r.json()["detail"]["message"]
    # Cut at the end of the grace period, not at the plan's own 30 s.
    assert grace <= exited < grace + 5, exited
    assert srv.leftovers(wait_s=10) == []
    # The job was marked interrupted as the server stopped: the next server answers it so.
    again = Server(tmp_path, workers=1).start()
    try:
        doc = httpx.get(again.url + f"/jobs/{job['id']}", timeout=10).json()
    finally:
        again.stop()
    assert doc["status"] == "interrupted" and doc["reason"] == "the server stopped while this ran"


def test_a_sigkilled_server_busy_planning_leaves_no_process_behind(tmp_path):
    # The SIGKILL of the server alone (not its group), while both workers are deep in a search.
    srv = Server(tmp_path, workers=2).start()
    assert srv.proc is not None
    pids = wait_ready(srv)["pool"]["worker_pids"]
    started = session_processes(srv.proc.pid)
    posts = [
        threading.Thread(
            target=lambda: _quietly(lambda: httpx.post(srv.url + "/plan", json=hopeless_plan(30), timeout=60))
        )
        for _ in range(2)
    ]
    for p in posts:
        p.start()
    deadline = time.monotonic() + 30
    while len(busy_workers(pids)) < 2 and time.monotonic() < deadline:
        pass
    os.kill(srv.proc.pid, signal.SIGKILL)
    srv.proc.wait(timeout=10)
    killed = time.monotonic()
    left = srv.leftovers(wait_s=5)
    gone_after = time.monotonic() - killed
    for p in posts:
        p.join(timeout=30)
    if left:
        os.killpg(srv.proc.pid, signal.SIGKILL)  # do not leak them into later tests
    assert len(started) >= 4
    assert left == [], left
    assert _alive(started) == []
    assert gone_after < 5


def _quietly(call) -> None:
    with contextlib.suppress(httpx.HTTPError):  # the server was killed under it: the point of the test
        call()
