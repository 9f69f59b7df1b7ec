"""Two real ``trailerplan serve`` replicas on one real PostgreSQL: they share the store.

What one stores the other serves, an Idempotency-Key sent to both at once stores
one plan, and both plan under load without an error. (/health's p95 under load
is a figure, measured in bench/replicas.py, not a timed test.)
"""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
import sqlalchemy as sa

from tests.scenes import WALLED_ROOM
from tests.service import missions
from tests.service.server import Server

# The service tests' quick mission (solved in well under a second) and its train, named.
TRAIN = {**missions.TRAIN, "name": "tugger2"}
DEMO = {**missions.QUICK, "train": TRAIN, "options": {"time_limit": 10}}
# The load test's length (s): short here to keep the suite's cost small; the 60 s run
# with its /health p95 is bench/replicas.py.
LOAD_S = float(os.environ.get("TRAILERPLAN_REPLICA_LOAD_S", "20"))


@pytest.fixture(scope="module")
def database(postgres):
    return postgres.database()


@pytest.fixture(scope="module")
def replicas(database, tmp_path_factory):
    a = b = None
    try:
        a = Server(tmp_path_factory.mktemp("a"), workers=1, database_url=database).start()
        b = Server(tmp_path_factory.mktemp("b"), workers=1, database_url=database).start()
        yield a, b
    finally:
        for s in (a, b):
            if s is not None:
                s.stop()


def _count(database: str, table: str) -> int:
    engine = sa.create_engine(
        database.replace("postgresql://", "postgresql+psycopg://"), poolclass=sa.NullPool
    )
    try:
        with engine.connect() as conn:
            return int(conn.execute(sa.text(f"SELECT COUNT(*) FROM {table}")).scalar_one())
    finally:
        engine.dispose()


def test_replicas_share_plans_maps_and_trains(replicas):
    a, b = replicas
    r = httpx.post(a.url + "/maps", json={**WALLED_ROOM, "name": "room"})
    assert r.status_code == 201, r.text
    map_id = r.json()["id"]
    train_id = httpx.post(a.url + "/trains", json=TRAIN).json()["id"]
    r = httpx.post(a.url + "/plan", json={**DEMO, "train": {"id": train_id}}, timeout=60)
    assert r.status_code == 200 and r.json()["status"] == "solved", r.text
    plan_id = r.json()["id"]
    for path in (f"/maps/{map_id}", f"/trains/{train_id}", f"/plans/{plan_id}"):
        on_a, on_b = httpx.get(a.url + path), httpx.get(b.url + path)
        assert on_b.status_code == 200, (path, on_b.text)
        assert on_b.content == on_a.content, path
    assert plan_id in {p["id"] for p in httpx.get(b.url + "/plans").json()["plans"]}
    # B plans on A's map and train, and deleting on B is gone on A.
    r = httpx.post(
        b.url + "/plan", json={**DEMO, "train": {"id": train_id}, "options": {"seed": 2}}, timeout=60
    )
    assert r.status_code == 200, r.text
    assert httpx.delete(f"{b.url}/plans/{plan_id}").status_code == 204
    assert httpx.get(f"{a.url}/plans/{plan_id}").status_code == 404
    assert httpx.delete(f"{b.url}/maps/{map_id}").status_code == 204
    assert httpx.get(f"{a.url}/maps/{map_id}").status_code == 404


def test_one_key_sent_to_both_replicas_at_once_stores_one_plan(replicas, database):
    a, b = replicas
    before = _count(database, "plans")
    key = {"Idempotency-Key": "replicas-8-threads"}
    body = {**DEMO, "options": {"time_limit": 10, "seed": 7}}
    go = threading.Barrier(8)

    def send(i: int) -> httpx.Response:
        go.wait()
        return httpx.post((a, b)[i % 2].url + "/plan", json=body, headers=key, timeout=60)

    with ThreadPoolExecutor(8) as ex:
        answers = list(ex.map(send, range(8)))
    codes = sorted(r.status_code for r in answers)
    # One did the work; the rest got its answer, or 409 while it was still being answered.
    assert set(codes) <= {200, 409}, [r.text for r in answers]
    assert 200 in codes
    assert all(r.headers["retry-after"] == "1" for r in answers if r.status_code == 409)
    assert len({r.content for r in answers if r.status_code == 200}) == 1
    assert _count(database, "plans") == before + 1
    # Once answered, both replicas give the same answer again, and store nothing more.
    first = next(r for r in answers if r.status_code == 200)
    for srv in (a, b):
        again = httpx.post(srv.url + "/plan", json=body, headers=key, timeout=60)
        assert again.status_code == 200 and again.content == first.content
    assert _count(database, "plans") == before + 1


def test_sixteen_clients_on_two_replicas_plan_without_an_error(replicas):
    a, b = replicas
    deadline = time.monotonic() + LOAD_S
    answers: list[int | str] = []
    health: dict[str, list[int]] = {a.url: [], b.url: []}
    lock = threading.Lock()

    def client(k: int) -> None:
        with httpx.Client(timeout=120) as c:
            i = k
            while time.monotonic() < deadline:
                body = {**DEMO, "options": {"time_limit": 10, "seed": 1 + i % 5}}
                try:
                    r = c.post((a, b)[i % 2].url + "/plan", json=body)
                    code: int | str = r.status_code
                except httpx.HTTPError as exc:
                    code = type(exc).__name__
                i += 16
                with lock:
                    answers.append(code)

    def poll(url: str) -> None:
        with httpx.Client(timeout=10) as c:
            while time.monotonic() < deadline:
                health[url].append(c.get(url + "/health").status_code)
                time.sleep(0.1)

    threads = [threading.Thread(target=client, args=(k,)) for k in range(16)]
    threads += [threading.Thread(target=poll, args=(url,)) for url in health]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(answers) >= 16, answers
    assert set(answers) == {200}, {c: answers.count(c) for c in set(answers)}
    for url, codes in health.items():
        assert len(codes) > 10 and set(codes) == {200}, (url, codes)


def test_a_database_that_goes_away_is_a_503_and_its_return_is_served(tmp_path):
    # A PostgreSQL of its own, to stop under a running server.
    from tests.service.postgres import Postgres, required

    pg = Postgres(required()).start()
    srv = None
    try:
        srv = Server(tmp_path / "data", workers=1, database_url=pg.database()).start()
        train_id = httpx.post(srv.url + "/trains", json=TRAIN).json()["id"]
        pg.stop_server()
        r = httpx.get(f"{srv.url}/trains/{train_id}", timeout=30)
        assert r.status_code == 503 and r.headers["retry-after"] == "1", r.text
        assert r.json()["detail"]["message"] == "the database is unavailable or busy; retry"
        assert "Traceback" not in srv.log()
        pg.start_server()
        # The pool's dead connections are found out and replaced: the first request after works.
        r = httpx.get(f"{srv.url}/trains/{train_id}", timeout=30)
        assert r.status_code == 200 and r.json()["spec"]["name"] == "tugger2"
    finally:
        if srv is not None:
            srv.stop()
        pg.stop()
