"""The store on SQLAlchemy: every table round-trips, migrations version the schema, old files are adopted.

The round-trip tests run on every database the store speaks (a real SQLite file,
and a real PostgreSQL server when there is one, see tests/service/postgres.py).
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from pathlib import Path

import httpx
import pytest
import sqlalchemy as sa

from tests.scenes import WALLED_ROOM
from tests.service import missions
from tests.service.server import Server
from trailerplan.service.settings import Settings
from trailerplan.service.storage import NotFound, Store, database_url

# The schema exactly as d1cf816's service/storage.py made it on start-up, before migrations.
LEGACY_SCHEMA = """
CREATE TABLE IF NOT EXISTS maps (
    id TEXT PRIMARY KEY, name TEXT NOT NULL, kind TEXT NOT NULL, created REAL NOT NULL,
    summary TEXT NOT NULL, files TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS trains (
    id TEXT PRIMARY KEY, name TEXT NOT NULL, created REAL NOT NULL, spec TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS plans (
    id TEXT PRIMARY KEY, created REAL NOT NULL, status TEXT NOT NULL, doc TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS plans_created ON plans (created);
CREATE TABLE IF NOT EXISTS idempotency (
    key TEXT NOT NULL, route TEXT NOT NULL, body_hash TEXT NOT NULL, created REAL NOT NULL,
    status INTEGER, answer TEXT, PRIMARY KEY (key, route)
);
CREATE TABLE IF NOT EXISTS vehicle_headers (
    vehicle TEXT PRIMARY KEY, header_id INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS orders (
    id TEXT PRIMARY KEY, vehicle TEXT NOT NULL, plan_id TEXT NOT NULL, created REAL NOT NULL,
    status TEXT NOT NULL, doc TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS orders_by_vehicle ON orders (vehicle, created);
CREATE TABLE IF NOT EXISTS vehicles (
    id TEXT PRIMARY KEY, updated REAL NOT NULL, doc TEXT NOT NULL
);
"""
LEGACY_TABLES = ("maps", "trains", "plans", "idempotency", "vehicle_headers", "orders", "vehicles")

# The service tests' quick mission (solved in well under a second) and its train, named.
TRAIN = {**missions.TRAIN, "name": "tugger2"}
DEMO = {**missions.QUICK, "train": TRAIN, "options": {"time_limit": 10}}
ROOM = WALLED_ROOM


def _pause() -> None:
    # Rows ordered by their creation time: a tick between them (time.time() is finer on Linux anyway).
    time.sleep(0.002)


@pytest.fixture(params=["sqlite", "postgresql"])
def store(request, tmp_path):
    if request.param == "sqlite":
        s = Store(tmp_path / "t.db")
    else:
        s = Store(request.getfixturevalue("postgres").database())
    yield s
    s.close()


# -- every table round-trips ------------------------------------------------------------------
def test_maps_and_trains_round_trip(store):
    files = {"geojson": json.dumps(ROOM)}
    first = store.add_map("room", "geojson", {"name": "room", "kind": "geojson", "obstacle_count": 0}, files)
    _pause()
    second = store.add_map(
        "hall", "ros", {"name": "hall", "kind": "ros", "resolution_m": 0.05}, {"yaml": "y"}
    )
    assert store.map_files(first) == ("room", "geojson", files)
    assert store.map_summary(second) == {"id": second, "name": "hall", "kind": "ros", "resolution_m": 0.05}
    assert [m["id"] for m in store.list_maps()] == [first, second]  # oldest first
    store.delete_map(first)
    with pytest.raises(NotFound, match="no map with id"):
        store.delete_map(first)
    with pytest.raises(NotFound):
        store.map_files(first)
    assert [m["name"] for m in store.list_maps()] == ["hall"]

    t1 = store.add_train("a", {"name": "a", "trailers": []})
    _pause()
    t2 = store.add_train("b", {"name": "b", "trailers": [{"kind": "on_axle"}]})
    assert store.train(t2) == {"name": "b", "trailers": [{"kind": "on_axle"}]}
    assert store.list_trains() == [
        {"id": t1, "name": "a", "spec": {"name": "a", "trailers": []}},
        {"id": t2, "name": "b", "spec": {"name": "b", "trailers": [{"kind": "on_axle"}]}},
    ]
    store.delete_train(t1)
    with pytest.raises(NotFound, match="no train"):
        store.train(t1)
    assert store.counts() == {"maps": 1, "trains": 1, "plans": 0}


def test_plans_round_trip_list_and_prune(store):
    def doc(n: int, length: float | None) -> dict:
        return {
            "status": "solved" if length is not None else "no_path",
            "inputs": {"map": {"name": f"map{n}"}, "train": {"name": f"train{n}"}},
            "metrics": {"length_m": length},
            "poses": [[0.1 * n, 0.2, 0.3]] * 3,
        }

    ids = []
    for n, length in enumerate([12.25, None, 7.5]):
        ids.append(store.add_plan(doc(n, length)))
        _pause()
    assert store.plan(ids[0]) == {**doc(0, 12.25), "id": ids[0]}
    # The stored text is JSON of the document with its id, as the routes send it on.
    assert json.loads(store.plan_json(ids[2])) == {**doc(2, 7.5), "id": ids[2]}
    total, page = store.list_plans(2, 0)
    assert total == 3
    assert [(p["id"], p["status"], p["map"], p["train"], p["length_m"]) for p in page] == [
        (ids[2], "solved", "map2", "train2", 7.5),
        (ids[1], "no_path", "map1", "train1", None),
    ]
    assert isinstance(page[0]["created"], float) and page[0]["created"] > page[1]["created"]
    assert [p["id"] for p in store.list_plans(2, 2)[1]] == [ids[0]]
    assert store.prune_plans(2) == 1  # the oldest goes
    with pytest.raises(NotFound):
        store.plan(ids[0])
    store.delete_plan(ids[1])
    assert store.counts()["plans"] == 1
    with pytest.raises(NotFound, match="no plan"):
        store.delete_plan(ids[1])


def test_idempotency_keys_claim_finish_release_and_expire(store):
    assert store.claim_key("k1", "/plan", "h1", 3600, owner="A") == ("new", None)
    assert store.claim_key("k1", "/plan", "h1", 3600, owner="B") == ("pending", None)
    assert store.claim_key("k1", "/plan", "other", 3600) == ("mismatch", None)
    assert store.claim_key("k1", "/jobs", "h1", 3600) == ("new", None)  # keys are per route
    store.finish_key("k1", "/plan", 201, {"plan_id": "p1"})
    assert store.claim_key("k1", "/plan", "h1", 3600) == ("done", (201, {"plan_id": "p1"}))
    store.release_key("k1", "/plan")  # a finished key stays: only a pending one is released
    assert store.claim_key("k1", "/plan", "h1", 3600)[0] == "done"
    store.release_key("k1", "/jobs")
    assert store.claim_key("k1", "/jobs", "h1", 3600, owner="A") == ("new", None)

    # A replica's restart releases what it had pending, and nobody else's.
    assert store.claim_key("k2", "/plan", "h2", 3600, owner="B") == ("new", None)
    assert store.release_pending_keys(owner="A", stale_before=None) == 1  # k1 on /jobs
    assert store.claim_key("k1", "/jobs", "h1", 3600, owner="C") == ("new", None)
    assert store.claim_key("k2", "/plan", "h2", 3600) == ("pending", None)
    # A heartbeat keeps B's pending key from counting as stale; C, silent, loses its own.
    before = time.time()
    _pause()
    store.heartbeat("B")
    assert store.release_pending_keys(owner=None, stale_before=before) == 1
    assert store.claim_key("k1", "/jobs", "h1", 3600) == ("new", None)
    assert store.claim_key("k2", "/plan", "h2", 3600) == ("pending", None)
    assert store.release_pending_keys(owner=None, stale_before=time.time() + 1) == 2  # k2 and k1 again
    assert store.claim_key("k2", "/plan", "h2", 3600) == ("new", None)
    assert store.claim_key("k1", "/plan", "h1", 3600)[0] == "done"  # never a finished one
    with pytest.raises(ValueError, match="owner"):
        store.release_pending_keys(owner=None, stale_before=None)
    # Past their TTL, keys are forgotten when the next key is claimed.
    _pause()
    assert store.claim_key("k3", "/plan", "h3", 0.001) == ("new", None)
    assert store.claim_key("k1", "/plan", "h1", 3600) == ("new", None)


def test_header_ids_orders_and_vehicles_round_trip(store):
    assert [store.next_header_id("acme/t1") for _ in range(3)] == [0, 1, 2]
    assert store.next_header_id("acme/t2") == 0
    assert store.next_header_id("acme/t1#instantActions") == 0

    def order(ident: str, serial: str, sent: float, status: str) -> dict:
        return {
            "order_id": ident,
            "manufacturer": "acme",
            "serial": serial,
            "plan_id": "p1",
            "sent_at": sent,
            "status": status,
            "nodes": [{"nodeId": "n0"}],
        }

    now = time.time()
    store.save_order(order("o1", "t1", now - 10, "sent"))
    store.save_order(order("o2", "t1", now - 5, "sent"))
    store.save_order(order("o3", "t2", now - 1, "sent"))
    store.save_order(order("o1", "t1", now - 10, "finished"))  # the same order, moved on
    assert store.order("o1")["status"] == "finished"
    assert store.list_orders("acme/t1", 10, 0) == (2, [order("o2", "t1", now - 5, "sent"), store.order("o1")])
    assert store.list_orders(None, 1, 0)[0] == 3
    assert [d["order_id"] for d in store.list_orders(None, 1, 0)[1]] == ["o3"]
    assert [d["order_id"] for d in store.open_orders(frozenset({"finished"}))] == ["o2", "o3"]
    assert store.recent_order("acme/t1", "p1", now - 6)["order_id"] == "o2"
    assert store.recent_order("acme/t1", "p1", now - 4) is None
    store.delete_order("o2")
    with pytest.raises(NotFound, match="no order"):
        store.order("o2")

    store.save_vehicle("acme/t2", {"state": {"battery": 50}})
    store.save_vehicle("acme/t1", {"state": {"battery": 90}})
    store.save_vehicle("acme/t2", {"state": {"battery": 40}})
    assert store.vehicles() == [
        ("acme/t1", {"state": {"battery": 90}}),
        ("acme/t2", {"state": {"battery": 40}}),
    ]


def test_work_rows_round_trip(store):
    made = store.add_work("job", "j1", "A", {"start": {"x": 1.0}})
    assert (made.status, made.owner, made.finished, made.progress, made.result) == (
        "queued",
        "A",
        None,
        {},
        {},
    )
    assert store.work("j1") == made
    assert store.work("j1", kind="job") == made
    with pytest.raises(NotFound, match="no batch with id 'j1'"):
        store.work("j1", kind="batch")
    with pytest.raises(ValueError, match="already stored"):
        store.add_work("job", "j1", "A", {})
    with pytest.raises(ValueError, match="kind"):
        store.add_work("dance", "x", "A", {})
    _pause()
    store.add_work("batch", "b1", "B", {"missions": 3})
    _pause()
    store.add_work("job", "j2", "B", {"n": 2}, status="running")

    store.update_work("j1", status="running", progress={"stage": "search", "motions_tried": 10})
    row = store.work("j1")
    assert (row.status, row.progress, row.result, row.request) == (
        "running",
        {"stage": "search", "motions_tried": 10},
        {},
        {"start": {"x": 1.0}},
    )
    assert row.updated > made.updated
    with pytest.raises(NotFound, match="no work"):
        store.update_work("nope", status="running")
    with pytest.raises(ValueError, match="status"):
        store.update_work("j1", status="sleeping")

    total, page = store.list_work("job", 10, 0)
    assert (total, [w.id for w in page]) == (2, ["j2", "j1"])  # newest first
    assert store.list_work("job", 1, 1)[1][0].id == "j1"

    assert store.request_cancel("j1") is True
    assert store.cancel_requested("j1") and not store.cancel_requested("j2")
    finished = time.time()
    store.update_work("j1", status="cancelled", finished=finished, result={"error": None})
    assert store.request_cancel("j1") is False  # final: nothing to cancel
    with pytest.raises(NotFound):
        store.request_cancel("nope")
    assert store.work("j1").finished == pytest.approx(finished, abs=1e-6)

    # B stops heartbeating: its running work is found by time; A's by owner.
    assert store.heartbeat("B") == 2
    assert store.heartbeat("A") == 0  # j1 is final
    gone = store.interrupt(owner=None, stale_before=time.time() + 1, reason="replica B went silent")
    assert sorted(w.id for w in gone) == ["b1", "j2"]
    assert {(w.status, w.reason) for w in gone} == {("interrupted", "replica B went silent")}
    assert all(w.finished is not None for w in gone)
    assert store.work("b1").status == "interrupted"
    assert store.interrupt(owner="B", stale_before=None, reason="again") == []  # nothing active left
    assert store.work("j1").status == "cancelled"  # final work is never interrupted
    with pytest.raises(ValueError):
        store.interrupt(owner=None, stale_before=None, reason="x")

    taken = store.take_interrupted("job", "C")
    assert [(w.id, w.status, w.owner, w.finished, w.reason) for w in taken] == [
        ("j2", "queued", "C", None, "replica B went silent")
    ]
    assert store.take_interrupted("job", "D") == []
    assert store.work("b1").status == "interrupted"  # another kind


def test_interrupted_work_is_taken_by_one_replica_only(store, tmp_path):
    # Two stores on one database are two replicas (SQLite: two connections to the file).
    other = Store(store.path) if store.sqlite else Store(store.url.render_as_string(hide_password=False))
    try:
        ids = [f"w{i}" for i in range(40)]
        for ident in ids:
            store.add_work("batch", ident, "dead", {})
        store.interrupt(owner="dead", stale_before=None, reason="restart")
        got: dict[str, list[str]] = {}
        go = threading.Barrier(4)

        def take(s: Store, name: str) -> None:
            go.wait()
            mine = []
            for _ in range(10):
                mine += [w.id for w in s.take_interrupted("batch", name)]
            got[name] = mine

        threads = [
            threading.Thread(target=take, args=(s, f"{s is store}-{i}"))
            for i, s in enumerate([store, other, store, other])
        ]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        every = [i for v in got.values() for i in v]
        assert sorted(every) == sorted(ids)  # each row once, none twice
        owners = {w.id: w.owner for w in store.list_work("batch", 100, 0)[1]}
        assert all(owners[i] == name for name, mine in got.items() for i in mine)
    finally:
        other.close()


# -- database URLs ----------------------------------------------------------------------------
def test_database_urls():
    assert database_url("postgresql://u:p@h:5433/db").drivername == "postgresql+psycopg"
    assert database_url("postgres://h/db").drivername == "postgresql+psycopg"
    assert database_url("sqlite:////tmp/x.db").database == "/tmp/x.db"
    for bad, said in [("mysql://h/db", "mysql://"), ("sqlite://", "needs a file"), ("::", "not a URL")]:
        with pytest.raises(ValueError, match=said):
            database_url(bad)
    with pytest.raises(ValueError, match="mysql"):
        Settings(database_url="mysql://h/db")
    assert Settings(data_dir=Path("/d")).database() == "sqlite:////d/trailerplan.db"
    assert Settings(port=8123).replica_id.endswith(":8123")


# -- migrations -------------------------------------------------------------------------------
def _columns(db: sqlite3.Connection, table: str) -> list[tuple]:
    # (name, type, notnull, default, pk) of each column, in order.
    return [tuple(r[1:]) for r in db.execute(f"PRAGMA table_info({table})")]


def _indexes(db: sqlite3.Connection, table: str) -> set[tuple]:
    out = set()
    for _, name, unique, origin, _ in db.execute(f"PRAGMA index_list({table})"):
        cols = tuple(r[2] for r in db.execute(f"PRAGMA index_info({name})"))
        # An automatic index (a primary key's) has a generated name: its columns say what it is.
        out.add((name if origin == "c" else origin, unique, cols))
    return out


def test_migrations_are_two_revisions_in_a_line():
    from alembic.script import ScriptDirectory

    import trailerplan.service.migrations as mig

    script = ScriptDirectory(str(Path(mig.__file__).parent))
    assert [r.revision for r in script.walk_revisions()] == ["0002", "0001"]
    assert script.get_heads() == ["0002"]


def test_revision_one_is_the_schema_before_migrations_and_two_adds_work(tmp_path):
    legacy = sqlite3.connect(tmp_path / "legacy.db")
    legacy.executescript(LEGACY_SCHEMA)
    Store(tmp_path / "new.db").close()
    new = sqlite3.connect(tmp_path / "new.db")
    try:
        for table in LEGACY_TABLES:
            old_cols = _columns(legacy, table)
            new_cols = _columns(new, table)
            assert new_cols[: len(old_cols)] == old_cols, table
            assert _indexes(new, table) == _indexes(legacy, table), table
            extra = [c[:3] for c in new_cols[len(old_cols) :]]
            assert extra == ([("owner", "TEXT", 1), ("updated", "REAL", 0)] if table == "idempotency" else [])
        names = {r[0] for r in new.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        assert names == {*LEGACY_TABLES, "work", "alembic_version"}
        assert [c[0] for c in _columns(new, "work")] == [
            "id", "kind", "status", "owner", "created", "updated", "finished",
            "request", "progress", "result", "cancel_requested", "reason",
        ]  # fmt: skip
        assert new.execute("SELECT version_num FROM alembic_version").fetchall() == [("0002",)]
    finally:
        legacy.close()
        new.close()


def test_the_head_tables_are_what_the_migrations_make(store):
    from trailerplan.service.tables import METADATA

    inspector = sa.inspect(store._engine)
    for table in METADATA.sorted_tables:
        made = {c["name"]: c for c in inspector.get_columns(table.name)}
        assert list(made) == [c.name for c in table.columns], table.name
        for col in table.columns:
            assert made[col.name]["nullable"] == (
                col.nullable and not (col.primary_key and not store.sqlite)
            ), (
                table.name,
                col.name,
            )
        pk = inspector.get_pk_constraint(table.name)["constrained_columns"]
        assert pk == [c.name for c in table.primary_key.columns], table.name
        assert {i["name"] for i in inspector.get_indexes(table.name)} == {i.name for i in table.indexes}


def test_opening_twice_migrates_once_and_keeps_everything(tmp_path):
    s = Store(tmp_path / "t.db")
    plan = s.add_plan({"status": "solved", "poses": []})
    s.add_work("audit", "a1", "A", {"map": "m"})
    s.close()
    s = Store(tmp_path / "t.db")
    try:
        assert s.revision() == "0002"
        assert s.plan(plan)["id"] == plan and s.work("a1").request == {"map": "m"}
    finally:
        s.close()
    with sqlite3.connect(tmp_path / "t.db") as db:
        assert db.execute("SELECT COUNT(*) FROM alembic_version").fetchone() == (1,)


def test_a_file_from_before_migrations_is_upgraded_in_place_and_served(tmp_path):
    """The issue's done-when: a SQLite file from today's main is migrated on first start, all served."""
    # Real rows, as the service writes them: a map, a train and two plans made over HTTP.
    made = Server(tmp_path / "made", workers=1).start()
    try:
        map_id = httpx.post(made.url + "/maps", json={**ROOM, "name": "room"}).json()["id"]
        train_id = httpx.post(made.url + "/trains", json=TRAIN).json()["id"]
        plan_ids = []
        for req in (DEMO, {**DEMO, "train": {"id": train_id}}):
            r = httpx.post(made.url + "/plan", json=req, timeout=60)
            assert r.status_code == 200 and r.json()["status"] == "solved", r.text
            plan_ids.append(r.json()["id"])
        served = {
            p: httpx.get(f"{made.url}{p}").content
            for p in [f"/plans/{i}" for i in plan_ids] + [f"/maps/{map_id}", f"/trains/{train_id}", "/plans"]
        }
    finally:
        made.stop()
    with sqlite3.connect(tmp_path / "made" / "trailerplan.db") as db:
        rows = {t: db.execute(f"SELECT {_legacy_columns(t)} FROM {t}").fetchall() for t in LEGACY_TABLES}

    # The same rows in a file with d1cf816's schema exactly, written with plain sqlite3.
    old = tmp_path / "old"
    old.mkdir()
    with sqlite3.connect(old / "trailerplan.db") as db:
        db.execute("PRAGMA journal_mode=WAL")
        db.executescript(LEGACY_SCHEMA)
        for table, values in rows.items():
            for row in values:
                db.execute(f"INSERT INTO {table} VALUES ({', '.join('?' * len(row))})", row)
        # And what only the old server leaves: a key pending forever, an order, a vehicle, a header id.
        created = time.time() - 60
        db.execute("INSERT INTO idempotency VALUES ('stuck', '/plan', 'h', ?, NULL, NULL)", (created,))
        db.execute("INSERT INTO vehicle_headers VALUES ('acme/t1', 41)")
        order = {"order_id": "o1", "manufacturer": "acme", "serial": "t1", "plan_id": plan_ids[0]}
        db.execute(
            "INSERT INTO orders VALUES ('o1', 'acme/t1', ?, ?, 'sent', ?)",
            (plan_ids[0], created, json.dumps(order)),
        )
        db.execute("INSERT INTO vehicles VALUES ('acme/t1', ?, '{\"battery\": 77}')", (created,))
    before = {t: len(v) for t, v in rows.items()}

    srv = Server(old, workers=1).start()
    try:
        for path, body in served.items():
            r = httpx.get(f"{srv.url}{path}")
            assert r.status_code == 200, (path, r.text)
            assert r.content == body, path  # byte for byte what the first server answered
        assert {m["id"] for m in httpx.get(srv.url + "/maps").json()["maps"]} >= {map_id, "demo-warehouse"}
        r = httpx.post(srv.url + "/plan", json=DEMO, timeout=60)
        assert r.status_code == 200 and r.json()["status"] == "solved", r.text  # and it goes on storing
    finally:
        srv.stop()
    with sqlite3.connect(old / "trailerplan.db") as db:
        assert db.execute("SELECT version_num FROM alembic_version").fetchall() == [("0002",)]
        for table, count in before.items():
            # The key left pending by the old server is released at start-up (it was cut off, and
            # its retry would otherwise get 409 for the key's whole TTL): one row fewer than added.
            extra = {"vehicle_headers": 1, "orders": 1, "vehicles": 1, "plans": 1}.get(table, 0)
            assert db.execute(f"SELECT COUNT(*) FROM {table}").fetchone() == (count + extra,), table
        assert db.execute("SELECT owner, updated FROM idempotency WHERE key = 'stuck'").fetchone() is None
    s = Store(old / "trailerplan.db")
    try:
        assert s.next_header_id("acme/t1") == 42
        assert s.order("o1") == order
        assert s.vehicles() == [("acme/t1", {"battery": 77})]
    finally:
        s.close()


def _legacy_columns(table: str) -> str:
    # The columns d1cf816 had, in its order (today's idempotency has two more).
    legacy = sqlite3.connect(":memory:")
    legacy.executescript(LEGACY_SCHEMA)
    names = [r[1] for r in legacy.execute(f"PRAGMA table_info({table})")]
    legacy.close()
    return ", ".join(names)


def test_a_key_claimed_at_once_through_two_stores_is_won_once(store):
    # Two stores on one database are two replicas; each key is claimed by 4 threads over both.
    other = Store(store.path) if store.sqlite else Store(store.url.render_as_string(hide_password=False))
    try:
        keys = [f"k{i}" for i in range(30)]
        wins: list[str] = []
        lock = threading.Lock()
        go = threading.Barrier(4)

        def claim(s: Store, name: str) -> None:
            go.wait()
            for key in keys:
                state, _ = s.claim_key(key, "/plan", "h", 3600, owner=name)
                assert state in ("new", "pending")
                if state == "new":
                    with lock:
                        wins.append(key)

        threads = [
            threading.Thread(target=claim, args=(s, f"r{i}")) for i, s in enumerate([store, other] * 2)
        ]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert sorted(wins) == sorted(keys)  # each key won exactly once
    finally:
        other.close()
