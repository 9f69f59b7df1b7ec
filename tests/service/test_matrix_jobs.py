"""A large matrix as a job, against a real server: 202, progress pair by pair, the result, a cancel.

The server makes a job of any matrix over 6 pairs (``TRAILERPLAN_MATRIX_JOB_PAIRS``),
so four of nav2-warehouse's route-graph nodes (12 pairs) are one. The job's matrix
is compared with the synchronous answer of ``trailerplan matrix`` (the same seed
gives the same plans), computed apart from the server and its cache.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
import yaml

from tests.service.server import Server

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
TRAIN = yaml.safe_load((EXAMPLES / "tugger3.yaml").read_text())
NODES = [4, 5, 9, 10]  # every pair drivable in well under a second of search
BODY = {
    "map": {"name": "nav2-warehouse"},
    "train": TRAIN,
    "route_graph_nodes": NODES,
    "options": {"seed": 1, "time_limit": 3},
}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("matrix-jobs"), workers=2, matrix_job_pairs="6").start()
    yield srv
    srv.stop()


def follow(server: Server, where: str, timeout: float = 240) -> tuple[dict, list[float]]:
    seen: list[float] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        view = httpx.get(server.url + where, timeout=30).json()
        seen.append(view["progress"])
        if view["status"] not in ("queued", "running"):
            return view, seen
        time.sleep(0.05)
    raise AssertionError(f"the job did not end: {view}")


def test_a_large_matrix_is_a_job_whose_progress_grows_to_the_synchronous_answer(server, tmp_path):
    r = httpx.post(server.url + "/matrix", json=BODY, timeout=60)
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["location"] == f"/matrix/jobs/{job['id']}"
    assert job["pairs"] == 12 and job["matrix"] is None
    view, seen = follow(server, r.headers["location"])
    assert view["status"] == "done" and view["done"] == 12 and view["progress"] == 1.0, view
    # Pair by pair: never back, and seen between nothing and all.
    assert seen == sorted(seen) and any(0 < p < 1 for p in seen), seen
    matrix = view["matrix"]
    assert matrix["stations"] == [f"node-{n}" for n in NODES]

    out = tmp_path / "sync.json"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "trailerplan.cli",
            "matrix",
            "nav2-warehouse",
            "--train",
            str(EXAMPLES / "tugger3.yaml"),
            "--route-graph-nodes",
            ",".join(map(str, NODES)),
            "--seed",
            "1",
            "--time-limit",
            "3",
            "--workers",
            "2",
            "--no-cache",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    sync = json.loads(out.read_text())
    for key in ("stations", "length_m", "duration_s", "lower_bound_m", "reasons"):
        assert matrix[key] == sync[key], key
    assert all(v is not None for row in matrix["length_m"] for v in row)
    # The same request again is the cache's: answered at once, no job.
    again = httpx.post(server.url + "/matrix", json=BODY, timeout=30)
    assert (
        again.status_code == 200 and again.json()["cached"] and again.json()["length_m"] == matrix["length_m"]
    )
    csv = httpx.get(server.url + r.headers["location"] + "/matrix.csv", timeout=30)
    assert csv.status_code == 200 and len(csv.text.splitlines()) == 1 + 12


def test_a_cancelled_matrix_job_stops_and_is_not_cached(server):
    body = {**BODY, "options": {"seed": 2, "time_limit": 3}}
    r = httpx.post(server.url + "/matrix", json=body, timeout=60)
    assert r.status_code == 202, r.text
    gone = httpx.delete(server.url + r.headers["location"], timeout=30)
    assert gone.status_code == 200 and gone.json()["status"] == "cancelled", gone.text
    assert gone.json()["done"] < 12 and gone.json()["matrix"] is None
    # What it planned was not kept as a matrix: the same request is a new job.
    assert httpx.post(server.url + "/matrix", json=body, timeout=60).status_code == 202
    assert httpx.get(server.url + "/matrix/jobs/nope", timeout=30).status_code == 404
    # A small matrix asked as a job is one too.
    small = {**BODY, "route_graph_nodes": NODES[:2], "async": True}
    r = httpx.post(server.url + "/matrix", json=small, timeout=60)
    assert r.status_code == 202 and r.json()["pairs"] == 2
    view, _ = follow(server, r.headers["location"])
    assert view["status"] == "done" and len(view["matrix"]["length_m"]) == 2
