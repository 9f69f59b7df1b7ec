"""Replica benchmark: clients planning against two real servers that share one real PostgreSQL.

A PostgreSQL server is made in a temporary directory (Debian's ``initdb`` and
``pg_ctl``, as the tests do: tests/service/postgres.py) and two ``trailerplan
serve`` replicas are started on it. ``--clients`` threads post the service
benchmark's nav2-warehouse missions back to back for ``--seconds``, client k
to replica k mod 2, while one thread per replica polls its ``/health`` every
100 ms. Prints JSON: answers by status, plans per second, and each replica's
``/health`` p50/p95 under load with ``health_p95_ok`` (the issue's bar: 50 ms).
The test suite runs the same load for 20 s and asserts only 0 errors; the
latency bar is this script's, on a machine not shared with other work.

    python bench/replicas.py [--clients 16] [--seconds 60] [--workers 1]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

import httpx
from common import emit, percentile

# The service benchmark's missions and its measure of an answer, not a copy of them: bench/service.py,
# found beside this file before the repository root (with its own service/) goes on the path.
import service as service_bench

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.service.postgres import Postgres, postgres_bin
from tests.service.server import Server

HEALTH_P95_BAR_S = 0.050


def run(clients: int, seconds: float, workers: int) -> dict:
    where = postgres_bin()
    if where is None:
        raise SystemExit("PostgreSQL is missing: apt-get install -y postgresql")
    pg = Postgres(where).start()
    servers: list[Server] = []
    try:
        url = pg.database()
        with tempfile.TemporaryDirectory() as tmp:
            for name in ("a", "b"):
                servers.append(
                    Server(
                        Path(tmp) / name, workers=workers, queue_size=max(16, clients), database_url=url
                    ).start()
                )
            requests = service_bench._requests()
            deadline = time.monotonic() + seconds
            statuses: Counter[str] = Counter()
            health: dict[str, list[float]] = {s.url: [] for s in servers}
            lock = threading.Lock()

            def client(k: int) -> None:
                target = servers[k % len(servers)].url
                with httpx.Client(timeout=120) as c:
                    i = k
                    while time.monotonic() < deadline:
                        body = requests[i % len(requests)]
                        i += clients
                        try:
                            r = c.post(target + "/plan", json=body)
                            status = r.json()["status"] if r.status_code == 200 else str(r.status_code)
                        except httpx.HTTPError as exc:  # counted, not fatal: the figures must show it
                            status = type(exc).__name__
                        with lock:
                            statuses[status] += 1

            def poll(url: str) -> None:
                with httpx.Client(timeout=30) as c:
                    while time.monotonic() < deadline:
                        t0 = time.perf_counter()
                        try:
                            ok = c.get(url + "/health").status_code == 200
                        except httpx.HTTPError:
                            ok = False
                        # A /health that did not answer 200 counts as the slowest.
                        health[url].append(time.perf_counter() - t0 if ok else float("inf"))
                        time.sleep(0.1)

            threads = [threading.Thread(target=client, args=(k,)) for k in range(clients)]
            threads += [threading.Thread(target=poll, args=(u,)) for u in health]
            t0 = time.monotonic()
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            wall = time.monotonic() - t0
            for s in servers:
                s.stop()
            servers.clear()
    finally:
        for s in servers:
            s.stop()
        pg.stop()
    errors = sum(n for s, n in statuses.items() if s not in ("solved", "no_path"))
    replicas = []
    for name, times in zip("ab", health.values(), strict=True):
        p95 = percentile(times, 95)
        replicas.append(
            {
                "replica": name,
                "health_ms": {"p50": _ms(percentile(times, 50)), "p95": _ms(p95), "polls": len(times)},
                "health_p95_ok": p95 is not None and p95 <= HEALTH_P95_BAR_S,
            }
        )
    return {
        "benchmark": "replicas",
        "database": "postgresql",
        "clients": clients,
        "workers_per_replica": workers,
        "seconds": round(wall, 1),
        "answers": dict(statuses),
        "errors": errors,
        "plans_per_s": round(service_bench.answers_ok(statuses) / wall, 3),
        "replicas": replicas,
    }


def _ms(v: float | None) -> float | None:
    return None if v is None or v == float("inf") else round(v * 1e3, 1)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clients", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--workers", type=int, default=1, help="planning workers per replica")
    args = ap.parse_args()
    emit(run(args.clients, args.seconds, args.workers))


if __name__ == "__main__":
    main()
