"""A full disk, against a real server whose data dir is a real 24 MB tmpfs filled to the last byte.

Before: uploads and ``POST /plan`` answered 500 after planning; 8 of 10
``DELETE /maps`` answered 500, so no space could be freed; a job stayed
``running`` for ever and its event stream never sent ``end``; ``/health`` said ok.
Now writes answer 507 in the one error shape, deletes work and give the space
back, jobs and batches end with a reason, and ``/health`` is degraded with the
free bytes. No mocks: the file system really is full (``ENOSPC``).
"""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import threading
import time
from pathlib import Path

import httpx
import pytest

from tests.service.missions import QUICK, TRAIN, fleet, hopeless_mission, hopeless_plan, poll
from tests.service.server import Server


@pytest.fixture
def tmpfs(tmp_path):
    mount = tmp_path / "data"
    mount.mkdir()
    # Root mounts it; anyone else through sudo without a password (as CI does).
    sudo = [] if os.geteuid() == 0 else ["sudo", "-n"]
    done = subprocess.run(
        [*sudo, "mount", "-t", "tmpfs", "-o", "size=24m,mode=1777", "tmpfs", str(mount)],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        why = f"cannot mount a tmpfs here (root or sudo is needed): {done.stderr.strip()}"
        if os.environ.get("TRAILERPLAN_REQUIRE_SYSTEM"):
            pytest.fail(f"TRAILERPLAN_REQUIRE_SYSTEM is set but {why}")
        pytest.skip(why)
    yield mount
    subprocess.run([*sudo, "umount", "-l", str(mount)], check=False)


def fill(folder: Path) -> Path:
    """Write a file until the file system has not one block left."""
    path = folder / "filler"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
    try:
        for size in (1 << 20, 1 << 16, 1 << 12, 512):
            try:
                while True:
                    os.write(fd, b"\0" * size)
            except OSError as exc:
                assert exc.errno == 28  # ENOSPC, and nothing else
    finally:
        os.close(fd)
    return path


def free(folder: Path) -> int:
    st = os.statvfs(folder)
    return st.f_bavail * st.f_frsize


def ros_map(side: int) -> dict:
    yaml_text = "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n"
    yaml_text += "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    pgm = f"P5\n{side} {side}\n255\n".encode() + bytes([254]) * (side * side)
    return {"yaml": ("m.yaml", yaml_text.encode()), "image": ("m.pgm", pgm)}


def detail(r: httpx.Response) -> dict:
    body = r.json()["detail"]
    assert set(body) >= {"field", "message", "request_id"}, body
    return body


def test_a_full_disk_answers_507_frees_space_on_delete_and_ends_every_job(tmpfs, tmp_path):
    srv = Server(tmpfs, workers=2, log_dir=tmp_path, min_free_mb=1).start()
    try:
        # About 4 MB of maps, to delete once the disk is full.
        maps = []
        for _ in range(3):
            r = httpx.post(srv.url + "/maps", files=ros_map(1000), timeout=60)
            assert r.status_code == 201, r.text[:300]
            maps.append(r.json()["id"])
        # Work in flight when the disk fills: a job, a plan and a batch, each to be stored later.
        job = httpx.post(srv.url + "/jobs", json=hopeless_plan(3)).headers["location"]
        answer: dict[str, httpx.Response] = {}
        planner = threading.Thread(
            target=lambda: answer.update(r=httpx.post(srv.url + "/plan", json=hopeless_plan(3), timeout=60))
        )
        planner.start()
        batch = httpx.post(srv.url + "/batches", json=fleet([hopeless_mission("b", 1)]))
        assert batch.status_code == 202
        poll(srv.url + job, lambda j: j["progress"]["stage"] == "search")
        # SQLite's WAL keeps the room of its earlier writes (up to 4 MB after the uploads), which
        # its next write would take back: truncated first, the disk is full for SQLite too.
        with sqlite3.connect(tmpfs / "trailerplan.db") as db:
            db.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()
        filler = fill(tmpfs)
        assert free(tmpfs) == 0

        # The job ends, with its reason, and its stream says so; the plan is a 507, not a 500.
        ended = poll(srv.url + job, lambda j: j["status"] != "running", timeout=30)
        assert ended["status"] == "error" and "disk is full" in ended["error"]["message"], ended
        with httpx.stream("GET", srv.url + job + "/events", timeout=10) as events:
            text = "".join(events.iter_text())
        assert text.startswith("event: end\n") and '"status": "error"' in text
        planner.join(timeout=30)
        assert answer["r"].status_code == 507 and "disk is full" in detail(answer["r"])["message"]
        failed = poll(srv.url + batch.headers["location"], lambda b: b["status"] != "running", timeout=30)
        assert failed["status"] == "failed" and "disk is full" in failed["error"], failed
        assert str(tmpfs) not in json.dumps(failed)  # no server path in what the client sees

        # Health says so, with the free bytes.
        h = httpx.get(srv.url + "/health", timeout=10)
        assert h.status_code == 503 and h.json()["status"] == "degraded"
        assert h.json()["disk"] == {"state": "low", "free_bytes": 0, "min_free_bytes": 1 << 20}

        # New writes are refused at once, before any planning or decoding.
        for method, route, kw in [
            ("POST", "/plan", {"json": QUICK}),
            ("POST", "/jobs", {"json": QUICK}),
            ("POST", "/batches", {"json": fleet([hopeless_mission("c", 1)])}),
            ("POST", "/trains", {"json": TRAIN}),
            ("POST", "/maps", {"files": ros_map(10)}),
        ]:
            t0 = time.monotonic()
            r = httpx.request(method, srv.url + route, timeout=30, **kw)
            assert r.status_code == 507, (route, r.status_code, r.text[:200])
            assert "disk is full" in detail(r)["message"] and time.monotonic() - t0 < 1.0
        assert httpx.get(srv.url + "/maps", timeout=10).status_code == 200  # reads go on

        # Deletes work on the full disk, and give the space back to the file system.
        for ident in maps:
            r = httpx.delete(srv.url + f"/maps/{ident}", timeout=30)
            assert r.status_code == 204, r.text[:300]
        assert free(tmpfs) > 3 * 1000 * 1000  # most of the maps' 4 MB, not a page or two
        h = httpx.get(srv.url + "/health", timeout=10).json()
        assert h["status"] == "ok" and h["disk"]["free_bytes"] > 3 * 1000 * 1000
        # So the server stores again: a plan, in the space the maps left.
        r = httpx.post(srv.url + "/plan", json=QUICK, timeout=60)
        assert r.status_code == 200 and r.json()["status"] == "solved"
        filler.unlink()
        assert "Traceback" not in srv.log()
    finally:
        srv.stop()
