"""SQLite storage of maps, trains, plans, vehicle orders and vehicle states.

WAL mode: a killed server loses nothing it confirmed.

Every write commits before the request that caused it is answered.

A full disk is an answer, not a crash: a write that finds no space raises
:class:`StorageFull` (the service answers 507), and deletes go on working so
that space can be freed. Three things make that so, each measured on a real
full 24 MB tmpfs:

- ``secure_delete`` is off. Debian's SQLite turns it on, and then a delete
  overwrites every freed page with zeros, through the WAL: deleting a 2 MB row
  wrote 2.03 MB to the WAL (20.6 kB without), so on a full disk no delete of a
  map could succeed.
- A small reserve file (:data:`RESERVE_BYTES`) sits beside the database. Even
  without ``secure_delete``, a delete writes a few pages to the WAL (29 kB for a
  2 MB row, with auto_vacuum's pointer map); on a full disk there is no room
  for them, so a delete that fails for want of space releases the reserve and
  runs again. The reserve comes back once there is room.
- New databases use ``auto_vacuum=INCREMENTAL``, and a client's delete gives
  the freed pages back to the file system at once (pages from the end of the
  file move into the hole, so its cost is about the size of what it freed).
  While the disk is low this goes a chunk at a time, each chunk checkpointed
  and the WAL truncated, so each step needs only a chunk's room and frees more
  than it used. Pruning old plans leaves its pages to SQLite for the next plans,
  unless the disk is low.

The WAL gives its room back once it has been checkpointed
(``journal_size_limit=0``: truncated when the next write starts it again),
instead of keeping its largest size for good (4 MB after three 1.3 MB map
uploads, measured; as much as the largest upload otherwise).
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
import sqlite3
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from trailerplan.errors import MAX_LABEL

__all__ = ["RESERVE_BYTES", "NotFound", "StorageFull", "Store", "is_disk_full"]

log = logging.getLogger("trailerplan.service")

_SCHEMA = """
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

# Room kept free for deletes on a full disk: a delete's WAL pages and one vacuum chunk.
RESERVE_BYTES = 1 << 20
# Pages given back to the file system per vacuum step (256 kB of 4 kB pages).
_VACUUM_CHUNK = 64


class StorageFull(OSError):
    """The data dir has no room for this write (the service answers 507)."""

    def __init__(self, what: str = "the server's disk is full"):
        super().__init__(errno.ENOSPC, what)


def is_disk_full(exc: BaseException) -> bool:
    """Whether an error is the disk being full: SQLite's ``SQLITE_FULL`` or an ``OSError`` ENOSPC/EDQUOT."""
    if isinstance(exc, sqlite3.OperationalError):
        code = getattr(exc, "sqlite_errorcode", None)
        return code == sqlite3.SQLITE_FULL or "database or disk is full" in str(exc)
    return isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT)


class NotFound(LookupError):
    """No stored object with that id."""

    def __init__(self, kind: str, ident: str):
        self.kind = kind
        self.ident = ident
        # An id from a URL is the client's text: named only when it is a sane label.
        sane = isinstance(ident, str) and 0 < len(ident) <= MAX_LABEL and ident.isprintable()
        super().__init__(f"no {kind} with id {ident!r}" if sane else f"no {kind} with that id")


class Store:
    """Maps, trains and plans in one SQLite file; safe to share between threads.

    Args:
        path: The database file.
        min_free_bytes: Below this much free space the disk counts as low:
            freed pages go back to the file system after every delete.
    """

    def __init__(self, path: Path, min_free_bytes: int = 0):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.min_free_bytes = min_free_bytes
        self._reserve = path.with_name(path.name + ".reserve")
        self._lock = threading.Lock()
        self._db = sqlite3.connect(str(path), check_same_thread=False, isolation_level=None)
        # Only an empty database takes auto_vacuum (an older one keeps its mode: its freed
        # pages are reused by SQLite, and deletes work on a full disk all the same).
        self._db.execute("PRAGMA auto_vacuum=INCREMENTAL")
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute("PRAGMA secure_delete=OFF")
        # The WAL back to nothing when it starts again after a checkpoint: it does not keep the
        # room of its largest write (an upload's size) for good.
        self._db.execute("PRAGMA journal_size_limit=0")
        self._db.executescript(_SCHEMA)
        self._vacuums = bool(self._db.execute("PRAGMA auto_vacuum").fetchone()[0])
        self._keep_reserve()

    def close(self) -> None:
        """Close the database."""
        with self._lock:
            self._db.close()

    # -- space ------------------------------------------------------------------
    def free_bytes(self) -> int:
        """Free space of the file system the database is on (bytes a writer may use)."""
        st = os.statvfs(self.path.parent)
        return int(st.f_bavail * st.f_frsize)

    def disk_low(self) -> bool:
        """Whether free space is below ``min_free_bytes`` (and the reserve made again if it can be)."""
        self._keep_reserve()
        return self.free_bytes() < self.min_free_bytes

    def _keep_reserve(self) -> None:
        # Made again only with as much room again to spare: never the write that fills the disk.
        if self._reserve.exists() or self.free_bytes() < 2 * RESERVE_BYTES:
            return
        try:
            with self._reserve.open("wb") as f:
                f.write(b"\0" * RESERVE_BYTES)
                f.flush()
                os.fsync(f.fileno())
        except OSError:
            self._reserve.unlink(missing_ok=True)

    def _give_back(self, low: bool) -> None:
        """Return freed pages to the file system (with the lock held); on a low disk a chunk at a time."""
        if not self._vacuums:
            return
        # executescript steps the pragma to its end; execute would move one page only.
        # A checkpoint then shrinks the file and empties the WAL: the room is the file system's again.
        if not low:
            self._db.executescript("PRAGMA incremental_vacuum;")
            self._db.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()
            return
        while self._db.execute("PRAGMA freelist_count").fetchone()[0]:
            self._db.executescript(f"PRAGMA incremental_vacuum({_VACUUM_CHUNK});")
            self._db.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()

    @contextlib.contextmanager
    def _full_is_507(self) -> Iterator[None]:
        try:
            yield
        except (sqlite3.OperationalError, OSError) as exc:
            if is_disk_full(exc):
                raise StorageFull from None
            raise

    # -- statements -------------------------------------------------------------
    def _write(self, sql: str, args: tuple) -> int:
        with self._lock, self._full_is_507():
            cur = self._db.execute(sql, args)
            return cur.rowcount

    def _delete(self, sql: str, args: tuple, give_back: bool = True) -> int:
        """A delete, which must work on a full disk: that is how space is freed.

        ``give_back``: return the freed pages to the file system even while the disk is not low.
        """
        with self._lock, self._full_is_507():
            try:
                count = self._db.execute(sql, args).rowcount
            except sqlite3.OperationalError as exc:
                if not is_disk_full(exc) or not self._reserve.exists():
                    raise
                log.warning("disk full: releasing the %d-byte reserve for a delete", RESERVE_BYTES)
                self._reserve.unlink()
                count = self._db.execute(sql, args).rowcount
            low = self.disk_low()
            if count and (give_back or low):
                try:
                    self._give_back(low)
                except sqlite3.OperationalError:
                    # The delete itself is done; the pages stay for SQLite to reuse.
                    log.warning("disk low: freed pages could not be given back yet", exc_info=True)
            self._keep_reserve()
            return count

    def _one(self, sql: str, args: tuple) -> tuple | None:
        with self._lock:
            row: tuple | None = self._db.execute(sql, args).fetchone()
            return row

    def _all(self, sql: str, args: tuple = ()) -> list[tuple]:
        with self._lock:
            return list(self._db.execute(sql, args).fetchall())

    # -- maps -------------------------------------------------------------------
    def add_map(self, name: str, kind: str, summary: dict, files: dict[str, str]) -> str:
        """Store a validated map (its files as text: GeoJSON, or YAML + base64 image)."""
        ident = uuid.uuid4().hex
        self._write(
            "INSERT INTO maps VALUES (?, ?, ?, ?, ?, ?)",
            (ident, name, kind, time.time(), json.dumps(summary), json.dumps(files)),
        )
        return ident

    def map_files(self, ident: str) -> tuple[str, str, dict[str, str]]:
        """``(name, kind, files)`` of a stored map."""
        row = self._one("SELECT name, kind, files FROM maps WHERE id = ?", (ident,))
        if row is None:
            raise NotFound("map", ident)
        return row[0], row[1], json.loads(row[2])

    def map_summary(self, ident: str) -> dict[str, Any]:
        """The stored summary of one map."""
        row = self._one("SELECT summary FROM maps WHERE id = ?", (ident,))
        if row is None:
            raise NotFound("map", ident)
        summary: dict[str, Any] = json.loads(row[0])
        return {"id": ident, **summary}

    def list_maps(self) -> list[dict[str, Any]]:
        """Summaries of every stored map, oldest first."""
        return [
            {"id": i, **json.loads(s)} for i, s in self._all("SELECT id, summary FROM maps ORDER BY created")
        ]

    def delete_map(self, ident: str) -> None:
        """Delete a stored map."""
        if not self._delete("DELETE FROM maps WHERE id = ?", (ident,)):
            raise NotFound("map", ident)

    # -- trains -----------------------------------------------------------------
    def add_train(self, name: str, spec: dict) -> str:
        """Store a validated train spec."""
        ident = uuid.uuid4().hex
        self._write("INSERT INTO trains VALUES (?, ?, ?, ?)", (ident, name, time.time(), json.dumps(spec)))
        return ident

    def train(self, ident: str) -> dict[str, Any]:
        """A stored train spec."""
        row = self._one("SELECT spec FROM trains WHERE id = ?", (ident,))
        if row is None:
            raise NotFound("train", ident)
        spec: dict[str, Any] = json.loads(row[0])
        return spec

    def list_trains(self) -> list[dict[str, Any]]:
        """Every stored train: id, name and spec."""
        return [
            {"id": i, "name": n, "spec": json.loads(s)}
            for i, n, s in self._all("SELECT id, name, spec FROM trains ORDER BY created")
        ]

    def delete_train(self, ident: str) -> None:
        """Delete a stored train."""
        if not self._delete("DELETE FROM trains WHERE id = ?", (ident,)):
            raise NotFound("train", ident)

    # -- plans ------------------------------------------------------------------
    def add_plan(self, doc: dict[str, Any]) -> str:
        """Store a plan document; returns its id."""
        ident = uuid.uuid4().hex
        doc = {**doc, "id": ident}
        self._write(
            "INSERT INTO plans VALUES (?, ?, ?, ?)",
            (ident, time.time(), doc["status"], json.dumps(doc)),
        )
        return ident

    def plan(self, ident: str) -> dict[str, Any]:
        """A stored plan document."""
        doc: dict[str, Any] = json.loads(self.plan_json(ident))
        return doc

    def plan_json(self, ident: str) -> str:
        """A stored plan document as the JSON text it is stored as."""
        row = self._one("SELECT doc FROM plans WHERE id = ?", (ident,))
        if row is None:
            raise NotFound("plan", ident)
        text: str = row[0]
        return text

    def list_plans(self, limit: int, offset: int) -> tuple[int, list[dict[str, Any]]]:
        """``(total, page)``: summaries of stored plans, newest first.

        A summary is ``{"id", "created", "status", "map", "train", "length_m"}``,
        read with SQLite's JSON functions so the pose lists are never parsed.
        """
        rows = self._all(
            "SELECT id, created, status, json_extract(doc, '$.inputs.map.name'), "
            "json_extract(doc, '$.inputs.train.name'), json_extract(doc, '$.metrics.length_m') "
            "FROM plans ORDER BY created DESC, id LIMIT ? OFFSET ?",
            (limit, offset),
        )
        total = int(self._all("SELECT COUNT(*) FROM plans")[0][0])
        keys = ("id", "created", "status", "map", "train", "length_m")
        return total, [dict(zip(keys, r, strict=True)) for r in rows]

    def delete_plan(self, ident: str) -> None:
        """Delete a stored plan."""
        if not self._delete("DELETE FROM plans WHERE id = ?", (ident,)):
            raise NotFound("plan", ident)

    def prune_plans(self, keep: int) -> int:
        """Keep only the newest ``keep`` plans; returns how many were deleted."""
        return self._delete(
            "DELETE FROM plans WHERE id NOT IN (SELECT id FROM plans ORDER BY created DESC LIMIT ?)",
            (keep,),
            give_back=False,  # the next plans take the pages
        )

    # -- idempotency keys -------------------------------------------------------
    def claim_key(self, key: str, route: str, body_hash: str, ttl_s: float) -> tuple[str, Any]:
        """Claim an ``Idempotency-Key`` for a route, atomically.

        Returns:
            ``("new", None)``: the caller does the work and then calls
            :meth:`finish_key` (or :meth:`release_key` if it failed);
            ``("done", (status, answer))``: the first request's answer;
            ``("pending", None)``: the first request is still being answered;
            ``("mismatch", None)``: the key came with a different body.
        """
        now = time.time()
        with self._lock, self._full_is_507():
            self._db.execute("DELETE FROM idempotency WHERE created < ?", (now - ttl_s,))
            row = self._db.execute(
                "SELECT body_hash, status, answer FROM idempotency WHERE key = ? AND route = ?", (key, route)
            ).fetchone()
            if row is None:
                self._db.execute(
                    "INSERT INTO idempotency VALUES (?, ?, ?, ?, NULL, NULL)", (key, route, body_hash, now)
                )
                return "new", None
        if row[0] != body_hash:
            return "mismatch", None
        if row[1] is None:
            return "pending", None
        return "done", (int(row[1]), json.loads(row[2]))

    def finish_key(self, key: str, route: str, status: int, answer: dict[str, Any]) -> None:
        """Remember a claimed key's answer."""
        self._write(
            "UPDATE idempotency SET status = ?, answer = ? WHERE key = ? AND route = ?",
            (status, json.dumps(answer), key, route),
        )

    def release_key(self, key: str, route: str) -> None:
        """Forget a claimed key whose request failed, so that a retry does the work."""
        self._delete(
            "DELETE FROM idempotency WHERE key = ? AND route = ? AND status IS NULL",
            (key, route),
            give_back=False,
        )

    # -- VDA 5050 header ids ------------------------------------------------------
    def next_header_id(self, vehicle: str) -> int:
        """The next ``headerId`` for a vehicle's orders: 0, 1, 2, ... (kept across restarts)."""
        with self._lock, self._full_is_507():
            self._db.execute(
                "INSERT INTO vehicle_headers VALUES (?, 0) "
                "ON CONFLICT(vehicle) DO UPDATE SET header_id = header_id + 1",
                (vehicle,),
            )
            row = self._db.execute(
                "SELECT header_id FROM vehicle_headers WHERE vehicle = ?", (vehicle,)
            ).fetchone()
            return int(row[0])

    # -- vehicle orders -----------------------------------------------------------
    def save_order(self, doc: dict[str, Any]) -> None:
        """Insert or replace an order record (``order_id``, ``manufacturer``, ``serial``, ... ``status``)."""
        vehicle = f"{doc['manufacturer']}/{doc['serial']}"
        self._write(
            "INSERT INTO orders VALUES (?, ?, ?, ?, ?, ?) ON CONFLICT(id) DO UPDATE SET "
            "status = excluded.status, doc = excluded.doc",
            (doc["order_id"], vehicle, doc["plan_id"], doc["sent_at"], doc["status"], json.dumps(doc)),
        )

    def delete_order(self, ident: str) -> None:
        """Forget an order record (one that never went out)."""
        self._write("DELETE FROM orders WHERE id = ?", (ident,))

    def order(self, ident: str) -> dict[str, Any]:
        """An order record."""
        row = self._one("SELECT doc FROM orders WHERE id = ?", (ident,))
        if row is None:
            raise NotFound("order", ident)
        doc: dict[str, Any] = json.loads(row[0])
        return doc

    def list_orders(self, vehicle: str | None, limit: int, offset: int) -> tuple[int, list[dict[str, Any]]]:
        """``(total, page)`` of order records, newest first, of one vehicle (``m/s``) or all."""
        where, args = ("WHERE vehicle = ?", (vehicle,)) if vehicle is not None else ("", ())
        rows = self._all(
            f"SELECT doc FROM orders {where} ORDER BY created DESC, id LIMIT ? OFFSET ?",
            (*args, limit, offset),
        )
        total = int(self._all(f"SELECT COUNT(*) FROM orders {where}", args)[0][0])
        return total, [json.loads(r[0]) for r in rows]

    def open_orders(self, final: frozenset[str]) -> list[dict[str, Any]]:
        """Every order record whose status is not in ``final``, oldest first."""
        marks = ", ".join("?" * len(final))
        rows = self._all(
            f"SELECT doc FROM orders WHERE status NOT IN ({marks}) ORDER BY created", tuple(final)
        )
        return [json.loads(r[0]) for r in rows]

    def recent_order(self, vehicle: str, plan_id: str, since: float) -> dict[str, Any] | None:
        """The newest order of a plan to a vehicle sent at or after ``since``, if any."""
        row = self._one(
            "SELECT doc FROM orders WHERE vehicle = ? AND plan_id = ? AND created >= ? "
            "ORDER BY created DESC LIMIT 1",
            (vehicle, plan_id, since),
        )
        return json.loads(row[0]) if row is not None else None

    # -- vehicles ---------------------------------------------------------------
    def save_vehicle(self, vehicle: str, doc: dict[str, Any]) -> None:
        """Insert or replace what is known of a vehicle (``m/s``): its last state, connection, ..."""
        self._write(
            "INSERT INTO vehicles VALUES (?, ?, ?) ON CONFLICT(id) DO UPDATE SET "
            "updated = excluded.updated, doc = excluded.doc",
            (vehicle, time.time(), json.dumps(doc)),
        )

    def vehicles(self) -> list[tuple[str, dict[str, Any]]]:
        """Every stored vehicle: ``(m/s, doc)``."""
        return [(i, json.loads(d)) for i, d in self._all("SELECT id, doc FROM vehicles ORDER BY id")]

    def counts(self) -> dict[str, int]:
        """How many maps, trains and plans are stored."""
        return {t: int(self._all(f"SELECT COUNT(*) FROM {t}")[0][0]) for t in ("maps", "trains", "plans")}
