"""Worker-death benchmark: how soon a real server plans again after a planning worker is SIGKILLed.

A real ``trailerplan serve`` is started on a loopback port. Each round posts a
plan that searches its whole time limit, finds the worker running it (by its
CPU time), kills it with SIGKILL and at once posts a quick plan (demo-warehouse,
solved in well under a second). Measured from the kill: when the killed plan
got its 503, when the quick plan was answered (200, solved), and when the
replacement worker was ready (``/health`` back to ``ok``). With one worker the
quick plan waits for the replacement; with two, the idle worker takes it.
Prints JSON.

    python bench/worker_death.py [--workers 2] [--rounds 5]
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
from common import emit, percentile

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.service.missions import QUICK, busy_workers, hopeless_plan
from tests.service.server import Server


def _round(srv: Server) -> dict[str, float]:
    pids = httpx.get(srv.url + "/health", timeout=10).json()["pool"]["worker_pids"]
    slow: dict[str, float] = {}

    def post_slow() -> None:
        r = httpx.post(srv.url + "/plan", json=hopeless_plan(20), timeout=60)
        slow["t"] = time.monotonic()
        slow["code"] = r.status_code

    t = threading.Thread(target=post_slow)
    t.start()
    busy: list[int] = []
    while len(busy) != 1:
        busy = busy_workers(pids, 0.3)
    os.kill(busy[0], signal.SIGKILL)
    killed = time.monotonic()
    r = httpx.post(srv.url + "/plan", json=QUICK, timeout=60)
    answered = time.monotonic()
    assert r.status_code == 200 and r.json()["status"] == "solved", r.text[:200]
    t.join()
    assert slow["code"] == 503
    while httpx.get(srv.url + "/health", timeout=10).json()["pool"]["state"] != "ok":
        time.sleep(0.05)
    return {
        "killed_plan_503_s": slow["t"] - killed,
        "next_plan_solved_s": answered - killed,
        "next_plan_planning_s": r.json()["metrics"]["total_time_s"],
        "replacement_ready_s": time.monotonic() - killed,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        srv = Server(Path(tmp), workers=args.workers).start()
        try:
            while httpx.get(srv.url + "/health", timeout=10).json()["pool"]["state"] != "ok":
                time.sleep(0.1)
            rounds = [_round(srv) for _ in range(args.rounds)]
        finally:
            srv.stop()
    keys = rounds[0].keys()
    emit(
        {
            "benchmark": "worker_death",
            "workers": args.workers,
            "rounds": args.rounds,
            **{
                k: {"p50": percentile([r[k] for r in rounds], 50), "max": max(r[k] for r in rounds)}
                for k in keys
            },
        }
    )


if __name__ == "__main__":
    main()
