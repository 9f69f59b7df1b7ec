"""Service benchmark: many clients planning at once against a real server on loopback.

A real ``trailerplan serve`` (uvicorn, worker pool, SQLite) is started on a
free loopback port. First ``/health`` is timed on the idle server (the
baseline, in the same run); then ``--clients`` threads each post route-graph
missions of nav2-warehouse (benchmark train, 5 s limit) back to back for
``--seconds`` while another thread polls ``/health`` every 100 ms. Prints
JSON: answers by status, plans per second, request latency percentiles (from the
request sent to the last byte of the answer received, as a dispatcher waits),
``/health`` latency idle and under load, and their ratio.

    python bench/service.py [--clients 16] [--seconds 60] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

import httpx
from common import MISSIONS_DIR, WITNESS_CLEARANCE_M, benchmark_train, emit, percentile

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.service.server import Server
from trailerplan.kinematics.train import train_to_mapping


def _requests() -> list[dict]:
    doc = json.loads((MISSIONS_DIR / "nav2-warehouse.json").read_text())
    train = train_to_mapping(benchmark_train())
    out = []
    for m in doc["missions"]:
        x, y, yaw = m["goal"]
        sx, sy, syaw = m["start"]
        out.append(
            {
                "map": {"name": doc["map"]},
                "train": train,
                "start": {"x": sx, "y": sy, "yaw": syaw},
                "goal": {"x": x, "y": y, "yaw": yaw},
                "options": {"time_limit": 5, "seed": 1, "clearance_m": WITNESS_CLEARANCE_M},
            }
        )
    return out


def _health_times(client: httpx.Client, url: str, n: int) -> list[float]:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        client.get(url + "/health")
        times.append(time.perf_counter() - t0)
    return times


def run(clients: int, seconds: float, workers: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        srv = Server(Path(tmp), workers=workers, queue_size=max(16, clients)).start()
        try:
            with httpx.Client(timeout=30) as c:
                idle = _health_times(c, srv.url, 200)
            requests = _requests()
            deadline = time.monotonic() + seconds
            statuses: Counter[str] = Counter()
            latencies: list[float] = []
            loaded: list[float] = []
            lock = threading.Lock()

            def client(k: int) -> None:
                with httpx.Client(timeout=120) as c:
                    i = k
                    while time.monotonic() < deadline:
                        body = requests[i % len(requests)]
                        i += clients
                        t0 = time.perf_counter()
                        try:
                            r = c.post(srv.url + "/plan", json=body)
                            # Request sent to the last byte received: parsing the answer is after.
                            dt = time.perf_counter() - t0
                            status = r.json()["status"] if r.status_code == 200 else str(r.status_code)
                        except httpx.HTTPError as exc:  # counted, not fatal: the figures must show it
                            dt = time.perf_counter() - t0
                            status = type(exc).__name__
                        with lock:
                            statuses[status] += 1
                            latencies.append(dt)

            def poll() -> None:
                with httpx.Client(timeout=30) as c:
                    while time.monotonic() < deadline:
                        try:
                            loaded.extend(_health_times(c, srv.url, 1))
                        except httpx.HTTPError:
                            loaded.append(float("inf"))  # a /health that did not answer counts as slowest
                        time.sleep(0.1)

            threads = [threading.Thread(target=client, args=(k,)) for k in range(clients)]
            threads.append(threading.Thread(target=poll))
            t0 = time.monotonic()
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            wall = time.monotonic() - t0
        finally:
            srv.stop()
    answered = sum(statuses.values())
    idle_p95 = percentile(idle, 95)
    loaded_p95 = percentile(loaded, 95)
    return {
        "benchmark": "service",
        "clients": clients,
        "workers": workers,
        "seconds": round(wall, 1),
        "answers": dict(statuses),
        "plans_per_s": round(answers_ok(statuses) / wall, 3),
        "answers_per_s": round(answered / wall, 3),
        "plan_latency_s": {q: percentile(latencies, n) for q, n in (("p50", 50), ("p90", 90), ("p99", 99))},
        "health_ms_idle": {"p50": _ms(percentile(idle, 50)), "p95": _ms(idle_p95)},
        "health_ms_loaded": {
            "p50": _ms(percentile(loaded, 50)),
            "p95": _ms(loaded_p95),
            "polls": len(loaded),
        },
        "health_p95_loaded_vs_idle": round(loaded_p95 / idle_p95, 2) if idle_p95 and loaded_p95 else None,
    }


def answers_ok(statuses: Counter[str]) -> int:
    """Answers that carry a plan (solved or no_path), not an error."""
    return statuses["solved"] + statuses["no_path"]


def _ms(v: float | None) -> float | None:
    return None if v is None else round(v * 1e3, 1)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clients", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    emit(run(args.clients, args.seconds, args.workers))


if __name__ == "__main__":
    main()
