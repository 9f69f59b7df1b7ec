"""Missions and helpers the service tests share: a quick plan, a hopeless one, fleets, polling.

No test here: the test modules import these, and so does ``bench/worker_death.py``.
"""

from __future__ import annotations

import os
import time

import httpx

from tests.scenes import TRACTOR, TRAILER_BODY
from tests.service.server import Server

TRAIN = {
    "tractor": TRACTOR,
    "trailers": [{"hitch": "off_axle", "hitch_offset": 0.5, "link_length": 0.5, **TRAILER_BODY}] * 2,
}
# Reachable, solved in well under a second.
QUICK = {
    "map": {"name": "demo-warehouse"},
    "train": TRAIN,
    "start": {"x": 6, "y": 4, "yaw": 0},
    "goal": {"x": 19.75, "y": 19.5, "yaw": 1.5708},
}
# Straight near the west wall, heading east, its last trailer 1.05 m off it: the train fits, but
# nothing can have driven in that way and settled, so the search runs its whole time limit
# (checked: no_path, stop_cause time_limit); 1 m nearer, plan() refuses it before any search.
HOPELESS = [3.5, 8.2, 0.0]


def hopeless_plan(time_limit: float) -> dict:
    return {
        **QUICK,
        "goal": {"x": HOPELESS[0], "y": HOPELESS[1], "yaw": HOPELESS[2], "straight_train": True},
        "options": {"time_limit": time_limit},
    }


def fleet(missions: list[dict], **extra) -> dict:
    return {"map": "demo-warehouse", "trains": {"t": TRAIN}, "missions": missions, **extra}


def mission(ident: str, goal=(19.75, 19.5, 1.5708), **extra) -> dict:
    return {"id": ident, "train": "t", "start": [6.0, 4.0, 0.0], "goal": list(goal), **extra}


def hopeless_mission(ident: str, time_limit: float) -> dict:
    return mission(ident, HOPELESS, options={"time_limit": time_limit, "straight_train": True})


def poll(url: str, until, timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        doc = httpx.get(url, timeout=10).json()
        if until(doc) or time.monotonic() > deadline:
            return doc
        time.sleep(0.1)


def health(srv: Server) -> dict:
    return httpx.get(srv.url + "/health", timeout=10).json()


def items(r: httpx.Response) -> list[dict]:
    detail = r.json()["detail"]
    return detail if isinstance(detail, list) else [detail]


def _cpu_ticks(pid: int) -> int:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])  # utime + stime


def busy_workers(pids: list[int], window_s: float = 0.6) -> list[int]:
    """The workers that used the CPU over ``window_s`` (a search runs flat out; an idle worker sleeps)."""
    before = {p: _cpu_ticks(p) for p in pids}
    time.sleep(window_s)
    per_s = os.sysconf("SC_CLK_TCK")
    return [p for p in pids if (_cpu_ticks(p) - before[p]) / per_s > 0.2 * window_s]


def wait_ready(srv: Server, timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        h = health(srv)
        if h["pool"]["state"] == "ok" or time.monotonic() > deadline:
            return h
        time.sleep(0.1)
