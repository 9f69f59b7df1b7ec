"""The store of maps, trains, plans, idempotency keys, vehicle orders and states, and background work.

SQLAlchemy Core over one engine: SQLite (the embedded default, one file in the
data dir) or PostgreSQL (``DATABASE_URL=postgresql://...``, for replicas that
share one store). Alembic migrations (``migrations/``) version the schema and
run on open: a data file from before migrations is adopted in place.

Every write commits before the request that caused it is answered. On SQLite,
WAL mode: a killed server loses nothing it confirmed.

A full disk is an answer, not a crash: a write that finds no space raises
:class:`StorageFull` (the service answers 507), and deletes go on working so
that space can be freed. On SQLite three things make that so, each measured on
a real full 24 MB tmpfs:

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

On PostgreSQL the disk is the database server's: the reserve, the free-space
floor (``disk_low`` is never true) and the page give-back are SQLite's alone,
and a server that reports its disk full (SQLSTATE 53100) is a 507 all the same.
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
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy.dialects import postgresql
from sqlalchemy.dialects import sqlite as sqlite_dialect
from sqlalchemy.pool import StaticPool

from trailerplan.errors import MAX_LABEL, InvalidRequestError
from trailerplan.service.tables import (
    idempotency,
    maps,
    orders,
    plans,
    trains,
    vehicle_headers,
    vehicles,
    work,
)

__all__ = [
    "ACTIVE",
    "FINAL",
    "RESERVE_BYTES",
    "WORK_KINDS",
    "NotFound",
    "StorageFull",
    "Store",
    "WorkRow",
    "database_url",
    "is_disk_full",
    "open_store",
]

log = logging.getLogger("trailerplan.service")

# Room kept free for deletes on a full disk: a delete's WAL pages and one vacuum chunk.
RESERVE_BYTES = 1 << 20
# Pages given back to the file system per vacuum step (256 kB of 4 kB pages).
_VACUUM_CHUNK = 64
# How long a SQLite writer waits for another process's lock before "database is locked" (s):
# the sqlite3 module's default, as the store always had it.
_BUSY_TIMEOUT_S = 5.0
# pg_advisory_lock key the replicas take around their migrations: two starting at once
# must not both create the tables. Any constant; this is "trailerp" in ASCII.
_MIGRATION_LOCK = 0x747261696C657270

# Background work: what kinds there are, and its statuses. A job ends solved, no_path, error or
# cancelled; a batch, audit or matrix done, error or cancelled; any of them "interrupted" when the
# server running it died or stopped first. One definition: service/tasks.py reads it from here.
WORK_KINDS = frozenset({"job", "batch", "audit", "matrix"})
ACTIVE = frozenset({"queued", "running"})
FINAL = frozenset({"solved", "no_path", "error", "cancelled", "done", "interrupted"})


class StorageFull(OSError):
    """The data dir has no room for this write (the service answers 507)."""

    def __init__(self, what: str = "the server's disk is full"):
        super().__init__(errno.ENOSPC, what)


def is_disk_full(exc: BaseException) -> bool:
    """Whether an error is the disk being full.

    SQLite's ``SQLITE_FULL``, PostgreSQL's ``disk_full`` (SQLSTATE 53100), or an
    ``OSError`` ENOSPC/EDQUOT; a driver's error is looked at through SQLAlchemy's wrapper.
    """
    if isinstance(exc, sa.exc.DBAPIError) and exc.orig is not None:
        exc = exc.orig
    if isinstance(exc, sqlite3.OperationalError):
        code = getattr(exc, "sqlite_errorcode", None)
        return code == sqlite3.SQLITE_FULL or "database or disk is full" in str(exc)
    if getattr(exc, "sqlstate", None) == "53100":
        return True
    return isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT)


def database_url(url: str | Path) -> sa.URL:
    """The SQLAlchemy URL of a store: a SQLite file (a path or ``sqlite:///PATH``) or PostgreSQL.

    ``postgresql://`` and ``postgres://`` mean the psycopg 3 driver (``postgresql+psycopg://``).

    >>> database_url("postgresql://tp:secret@db/trailerplan").render_as_string(hide_password=True)
    'postgresql+psycopg://tp:***@db/trailerplan'
    >>> database_url(Path("data/trailerplan.db")).database
    'data/trailerplan.db'

    Raises:
        ValueError: any other scheme or driver, or no SQLite path.
    """
    if isinstance(url, Path):
        return sa.URL.create("sqlite", database=str(url))
    try:
        parsed = sa.make_url(url)
    except sa.exc.ArgumentError:
        raise ValueError("the database URL is not a URL (sqlite:///PATH or postgresql://...)") from None
    if parsed.drivername in ("postgresql", "postgres", "postgresql+psycopg"):
        return parsed.set(drivername="postgresql+psycopg")
    if parsed.drivername == "sqlite":
        if not parsed.database or parsed.database == ":memory:":
            raise ValueError("a sqlite database URL needs a file: sqlite:///PATH")
        return parsed
    raise ValueError(f"database URLs are sqlite:///PATH or postgresql://..., not {parsed.drivername}://")


class NotFound(LookupError):
    """No stored object with that id."""

    def __init__(self, kind: str, ident: str):
        self.kind = kind
        self.ident = ident
        # An id from a URL is the client's text: named only when it is a sane label.
        sane = isinstance(ident, str) and 0 < len(ident) <= MAX_LABEL and ident.isprintable()
        super().__init__(f"no {kind} with id {ident!r}" if sane else f"no {kind} with that id")


@dataclass(frozen=True, slots=True)
class WorkRow:
    """One piece of background work as stored: a job, batch, audit or matrix.

    ``status`` is queued, running, then one of :data:`FINAL`; ``owner`` is the
    replica running it (``Settings.replica_id``) and ``updated`` its last
    heartbeat; ``request`` is the body it was made from, enough to run it again;
    ``result`` holds what it ended with (plan_id, error, summary...); ``reason``
    says why it was interrupted.
    """

    id: str
    kind: str
    status: str
    owner: str
    created: float
    updated: float
    finished: float | None
    request: dict[str, Any]
    progress: dict[str, Any]
    result: dict[str, Any]
    cancel_requested: bool
    reason: str | None


def _work_row(row: sa.Row) -> WorkRow:
    m = row._mapping
    return WorkRow(
        id=m["id"],
        kind=m["kind"],
        status=m["status"],
        owner=m["owner"],
        created=float(m["created"]),
        updated=float(m["updated"]),
        finished=None if m["finished"] is None else float(m["finished"]),
        request=json.loads(m["request"]),
        progress=json.loads(m["progress"]),
        result=json.loads(m["result"]),
        cancel_requested=bool(m["cancel_requested"]),
        reason=m["reason"],
    )


def _sqlite_engine(path: Path) -> sa.Engine:
    # One connection for the process, guarded by the store's lock (as the store always was):
    # the PRAGMAs below are per connection, and SQLite has one writer at a time anyway.
    engine = sa.create_engine(
        sa.URL.create("sqlite", database=str(path)),
        poolclass=StaticPool,
        connect_args={"check_same_thread": False, "timeout": _BUSY_TIMEOUT_S},
    )

    @sa.event.listens_for(engine, "connect")
    def _connect(dbapi: Any, _record: Any) -> None:
        # The driver's own transaction handling off: SQLAlchemy's begin() below says BEGIN itself,
        # so that a transaction covers reads too and the PRAGMAs run outside one.
        dbapi.isolation_level = None
        # Only an empty database takes auto_vacuum (an older one keeps its mode: its freed
        # pages are reused by SQLite, and deletes work on a full disk all the same).
        for pragma in (
            "auto_vacuum=INCREMENTAL",
            "journal_mode=WAL",
            "synchronous=FULL",
            "secure_delete=OFF",
            # The WAL back to nothing when it starts again after a checkpoint: it does not keep
            # the room of its largest write (an upload's size) for good.
            "journal_size_limit=0",
        ):
            dbapi.execute(f"PRAGMA {pragma}").fetchall()

    @sa.event.listens_for(engine, "begin")
    def _begin(conn: sa.Connection) -> None:
        # A writer takes the write lock up front: a deferred transaction that reads and then
        # writes can find another process's writer in the way, past what the busy timeout fixes.
        write = conn.get_execution_options().get("trailerplan_write", False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if write else "BEGIN")

    return engine


class Store:
    """Maps, trains, plans, keys, orders, vehicles and work in one database; safe to share between threads.

    Args:
        target: A SQLite file (a :class:`~pathlib.Path`), or a database URL
            (``sqlite:///PATH``, ``postgresql://...``; see :func:`database_url`).
        min_free_bytes: On SQLite, below this much free space the disk counts
            as low: freed pages go back to the file system after every delete.
            On PostgreSQL the server minds its disk, and this is 0.
        data_dir: Where free space is measured on PostgreSQL (the service's data
            dir, where batches are written); a SQLite store measures its own dir.

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     store = Store(Path(tmp) / "t.db")
    ...     ident = store.add_train("demo", {"tractor": {}})
    ...     spec = store.train(ident)
    ...     store.close()
    >>> spec
    {'tractor': {}}
    """

    def __init__(self, target: Path | str, min_free_bytes: int = 0, data_dir: Path | None = None):
        self.url = database_url(target)
        self.sqlite = self.url.drivername == "sqlite"
        self.path: Path | None = Path(self.url.database or "") if self.sqlite else None
        self._lock: contextlib.AbstractContextManager[Any]
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.min_free_bytes = min_free_bytes
            self._space_dir = self.path.parent
            self._reserve: Path | None = self.path.with_name(self.path.name + ".reserve")
            self._engine = _sqlite_engine(self.path)
            self._lock = threading.Lock()
        else:
            self.min_free_bytes = 0
            self._space_dir = data_dir or Path.cwd()
            self._reserve = None
            # Connections checked before use: a restarted database server costs one retry, not a 500.
            self._engine = sa.create_engine(self.url, pool_pre_ping=True, pool_size=10, max_overflow=20)
            # PostgreSQL runs writers side by side; atomicity is each statement's and transaction's.
            self._lock = contextlib.nullcontext()
        self._writer = self._engine.execution_options(trailerplan_write=True)
        self._insert = sqlite_dialect.insert if self.sqlite else postgresql.insert
        self._migrate()
        self._vacuums = False
        if self.sqlite:
            with self._lock, self._engine.connect() as conn:
                self._vacuums = bool(conn.exec_driver_sql("PRAGMA auto_vacuum").scalar())
        self._keep_reserve()

    def close(self) -> None:
        """Close the database (every pooled connection)."""
        with self._lock:
            self._engine.dispose()

    # -- schema -----------------------------------------------------------------
    def _migrate(self) -> None:
        """Bring the schema to the newest migration (``alembic upgrade head``), in place."""
        from alembic import command
        from alembic.config import Config

        cfg = Config()
        cfg.set_main_option("script_location", str(Path(__file__).with_name("migrations")))
        with self._lock, self._full_is_507(), self._engine.connect() as conn:
            if not self.sqlite:
                # Session-wide, so it spans Alembic's own transaction; released below or with the
                # connection if this process dies.
                conn.execute(sa.text("SELECT pg_advisory_lock(:k)"), {"k": _MIGRATION_LOCK})
                conn.commit()
            try:
                names = set(sa.inspect(conn).get_table_names())
                conn.rollback()
                if "maps" in names and "alembic_version" not in names:
                    log.info("the store at %s predates migrations: adopting it as revision 0001", self)
                cfg.attributes["connection"] = conn
                command.upgrade(cfg, "head")
                conn.commit()
            finally:
                if not self.sqlite:
                    conn.execute(sa.text("SELECT pg_advisory_unlock(:k)"), {"k": _MIGRATION_LOCK})
                    conn.commit()

    def revision(self) -> str | None:
        """The schema's Alembic revision (``None``: none yet)."""
        from alembic.runtime.migration import MigrationContext

        with self._lock, self._engine.connect() as conn:
            return MigrationContext.configure(conn).get_current_revision()

    def __repr__(self) -> str:
        return f"Store({self.url.render_as_string(hide_password=True)!r})"

    # -- space ------------------------------------------------------------------
    def free_bytes(self) -> int:
        """Free space of the file system the database (on PostgreSQL: the data dir) is on."""
        st = os.statvfs(self._space_dir)
        return int(st.f_bavail * st.f_frsize)

    def disk_low(self) -> bool:
        """Whether free space is below ``min_free_bytes`` (and the reserve made again if it can be).

        Never on PostgreSQL: there the database server minds its own disk.
        """
        if not self.sqlite:
            return False
        self._keep_reserve()
        return self.free_bytes() < self.min_free_bytes

    def _keep_reserve(self) -> None:
        # Made again only with as much room again to spare: never the write that fills the disk.
        if self._reserve is None or self._reserve.exists() or self.free_bytes() < 2 * RESERVE_BYTES:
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
        with self._engine.connect() as conn:
            # The driver's connection, outside any transaction: the pragmas cannot run in one.
            db = conn.connection.driver_connection
            assert db is not None
            # executescript steps the pragma to its end; execute would move one page only.
            # A checkpoint then shrinks the file and empties the WAL: the room is the file system's again.
            if not low:
                db.executescript("PRAGMA incremental_vacuum;")
                db.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()
                return
            while db.execute("PRAGMA freelist_count").fetchone()[0]:
                db.executescript(f"PRAGMA incremental_vacuum({_VACUUM_CHUNK});")
                db.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()

    @contextlib.contextmanager
    def _full_is_507(self) -> Iterator[None]:
        try:
            yield
        except (sa.exc.DBAPIError, sqlite3.OperationalError, OSError) as exc:
            if is_disk_full(exc):
                raise StorageFull from None
            raise

    # -- statements -------------------------------------------------------------
    @contextlib.contextmanager
    def _tx(self) -> Iterator[sa.Connection]:
        """One write transaction, committed on leaving (SQLite: ``BEGIN IMMEDIATE``)."""
        with self._lock, self._full_is_507(), self._writer.begin() as conn:
            yield conn

    def writing(self) -> contextlib.AbstractContextManager[sa.Connection]:
        """A write transaction for work that spans statements (``db import``); committed on leaving."""
        return self._tx()

    @contextlib.contextmanager
    def reading(self) -> Iterator[sa.Connection]:
        """A connection to read with (``db export``), the store's own lock held on SQLite."""
        with self._lock, self._engine.connect() as conn:
            yield conn

    def insert(self, table: sa.Table) -> Any:
        """An INSERT in the store's dialect, with its ``on_conflict_do_nothing``/``_do_update``."""
        return self._insert(table)

    def _write(self, stmt: sa.Executable) -> int:
        with self._tx() as conn:
            return int(conn.execute(stmt).rowcount)

    def _delete(self, stmt: sa.Executable, give_back: bool = True) -> int:
        """A delete, which must work on a full disk: that is how space is freed.

        ``give_back``: return the freed pages to the file system even while the disk is not low.
        """

        def run() -> int:
            with self._writer.begin() as conn:
                return int(conn.execute(stmt).rowcount)

        with self._lock, self._full_is_507():
            try:
                count = run()
            except sa.exc.OperationalError as exc:
                if self._reserve is None or not is_disk_full(exc) or not self._reserve.exists():
                    raise
                log.warning("disk full: releasing the %d-byte reserve for a delete", RESERVE_BYTES)
                self._reserve.unlink()
                count = run()
            if not self.sqlite:
                return count
            low = self.disk_low()
            if count and (give_back or low):
                try:
                    self._give_back(low)
                except (sqlite3.OperationalError, sa.exc.OperationalError):
                    # The delete itself is done; the pages stay for SQLite to reuse.
                    log.warning("disk low: freed pages could not be given back yet", exc_info=True)
            self._keep_reserve()
            return count

    def _one(self, stmt: sa.Executable) -> sa.Row | None:
        with self._lock, self._engine.connect() as conn:
            return conn.execute(stmt).first()

    def _all(self, stmt: sa.Executable) -> list[sa.Row]:
        with self._lock, self._engine.connect() as conn:
            return list(conn.execute(stmt).all())

    def _count(self, table: sa.Table, *where: sa.ColumnElement[bool]) -> int:
        row = self._one(sa.select(sa.func.count()).select_from(table).where(*where))
        return int(row[0]) if row is not None else 0

    def _json_field(self, column: sa.ColumnElement[Any], *path: str) -> sa.ColumnElement[Any]:
        """One field of a JSON text column, read by the database (the document is never sent here)."""
        if self.sqlite:
            return sa.func.json_extract(column, "$." + ".".join(path))
        args = [sa.literal(p, sa.Text) for p in path]
        return sa.func.jsonb_extract_path_text(sa.cast(column, postgresql.JSONB), *args)

    # -- maps -------------------------------------------------------------------
    def add_map(self, name: str, kind: str, summary: dict, files: dict[str, str]) -> str:
        """Store a validated map (its files as text: GeoJSON, or YAML + base64 image)."""
        ident = uuid.uuid4().hex
        self._write(
            maps.insert().values(
                id=ident,
                name=name,
                kind=kind,
                created=time.time(),
                summary=json.dumps(summary),
                files=json.dumps(files),
            )
        )
        return ident

    def map_files(self, ident: str) -> tuple[str, str, dict[str, str]]:
        """``(name, kind, files)`` of a stored map."""
        row = self._one(sa.select(maps.c.name, maps.c.kind, maps.c.files).where(maps.c.id == ident))
        if row is None:
            raise NotFound("map", ident)
        return row[0], row[1], json.loads(row[2])

    def map_summary(self, ident: str) -> dict[str, Any]:
        """The stored summary of one map."""
        row = self._one(sa.select(maps.c.summary).where(maps.c.id == ident))
        if row is None:
            raise NotFound("map", ident)
        summary: dict[str, Any] = json.loads(row[0])
        return {"id": ident, **summary}

    def list_maps(self) -> list[dict[str, Any]]:
        """Summaries of every stored map, oldest first."""
        rows = self._all(sa.select(maps.c.id, maps.c.summary).order_by(maps.c.created, maps.c.id))
        return [{"id": i, **json.loads(s)} for i, s in rows]

    def delete_map(self, ident: str) -> None:
        """Delete a stored map."""
        if not self._delete(maps.delete().where(maps.c.id == ident)):
            raise NotFound("map", ident)

    # -- trains -----------------------------------------------------------------
    def add_train(self, name: str, spec: dict) -> str:
        """Store a validated train spec."""
        ident = uuid.uuid4().hex
        self._write(trains.insert().values(id=ident, name=name, created=time.time(), spec=json.dumps(spec)))
        return ident

    def train(self, ident: str) -> dict[str, Any]:
        """A stored train spec."""
        row = self._one(sa.select(trains.c.spec).where(trains.c.id == ident))
        if row is None:
            raise NotFound("train", ident)
        spec: dict[str, Any] = json.loads(row[0])
        return spec

    def list_trains(self) -> list[dict[str, Any]]:
        """Every stored train: id, name and spec."""
        rows = self._all(
            sa.select(trains.c.id, trains.c.name, trains.c.spec).order_by(trains.c.created, trains.c.id)
        )
        return [{"id": i, "name": n, "spec": json.loads(s)} for i, n, s in rows]

    def delete_train(self, ident: str) -> None:
        """Delete a stored train."""
        if not self._delete(trains.delete().where(trains.c.id == ident)):
            raise NotFound("train", ident)

    # -- plans ------------------------------------------------------------------
    def add_plan(self, doc: dict[str, Any]) -> str:
        """Store a plan document; returns its id."""
        ident = uuid.uuid4().hex
        doc = {**doc, "id": ident}
        self._write(
            plans.insert().values(id=ident, created=time.time(), status=doc["status"], doc=json.dumps(doc))
        )
        return ident

    def plan(self, ident: str) -> dict[str, Any]:
        """A stored plan document."""
        doc: dict[str, Any] = json.loads(self.plan_json(ident))
        return doc

    def plan_json(self, ident: str) -> str:
        """A stored plan document as the JSON text it is stored as."""
        row = self._one(sa.select(plans.c.doc).where(plans.c.id == ident))
        if row is None:
            raise NotFound("plan", ident)
        text: str = row[0]
        return text

    def list_plans(self, limit: int, offset: int) -> tuple[int, list[dict[str, Any]]]:
        """``(total, page)``: summaries of stored plans, newest first.

        A summary is ``{"id", "created", "status", "map", "train", "length_m"}``,
        read with the database's JSON functions so the pose lists are never parsed here.
        """
        length = self._json_field(plans.c.doc, "metrics", "length_m")
        rows = self._all(
            sa.select(
                plans.c.id,
                plans.c.created,
                plans.c.status,
                self._json_field(plans.c.doc, "inputs", "map", "name"),
                self._json_field(plans.c.doc, "inputs", "train", "name"),
                length if self.sqlite else sa.cast(length, sa.Double),
            )
            .order_by(plans.c.created.desc(), plans.c.id)
            .limit(limit)
            .offset(offset)
        )
        keys = ("id", "created", "status", "map", "train", "length_m")
        return self._count(plans), [dict(zip(keys, r, strict=True)) for r in rows]

    def delete_plan(self, ident: str) -> None:
        """Delete a stored plan."""
        if not self._delete(plans.delete().where(plans.c.id == ident)):
            raise NotFound("plan", ident)

    def prune_plans(self, keep: int) -> int:
        """Keep only the newest ``keep`` plans; returns how many were deleted."""
        newest = sa.select(plans.c.id).order_by(plans.c.created.desc()).limit(keep)
        return self._delete(
            plans.delete().where(plans.c.id.not_in(newest.scalar_subquery())),
            give_back=False,  # the next plans take the pages
        )

    # -- idempotency keys -------------------------------------------------------
    def claim_key(
        self, key: str, route: str, body_hash: str, ttl_s: float, owner: str = ""
    ) -> tuple[str, Any]:
        """Claim an ``Idempotency-Key`` for a route, atomically, across replicas too.

        ``owner`` is the claiming replica: its restart releases the key if its request
        never finished (:meth:`release_pending_keys`).

        Returns:
            ``("new", None)``: the caller does the work and then calls
            :meth:`finish_key` (or :meth:`release_key` if it failed);
            ``("done", (status, answer))``: the first request's answer;
            ``("pending", None)``: the first request is still being answered;
            ``("mismatch", None)``: the key came with a different body.
        """
        now = time.time()
        which = (idempotency.c.key == key) & (idempotency.c.route == route)
        # One INSERT that does nothing when the key is there: of two replicas claiming at once,
        # the database lets exactly one row in, and the other reads the winner's.
        claim = (
            self._insert(idempotency)
            .values(key=key, route=route, body_hash=body_hash, created=now, owner=owner, updated=now)
            .on_conflict_do_nothing(index_elements=["key", "route"])
            # A row back is the claim won (an INSERT's rowcount is -1 through psycopg here).
            .returning(idempotency.c.key)
        )
        read = sa.select(idempotency.c.body_hash, idempotency.c.status, idempotency.c.answer).where(which)
        row = None
        with self._tx() as conn:
            # Expired keys go; rows another replica's claim is purging are skipped, not waited
            # for (two purges locking the same rows in another order could deadlock).
            # SQLite has one writer at a time and no FOR UPDATE: there this is a plain delete.
            expired = (
                sa.select(idempotency.c.key, idempotency.c.route)
                .where(idempotency.c.created < now - ttl_s)
                .with_for_update(skip_locked=True)
            )
            pair = sa.tuple_(idempotency.c.key, idempotency.c.route)
            conn.execute(idempotency.delete().where(pair.in_(expired)))
            for _ in range(3):
                if conn.execute(claim).first() is not None:
                    return "new", None
                row = conn.execute(read).first()
                if row is not None:
                    break
                # The winner's key was released between the two statements: claim again.
        if row is None:
            return "pending", None
        if row[0] != body_hash:
            return "mismatch", None
        if row[1] is None:
            return "pending", None
        return "done", (int(row[1]), json.loads(row[2]))

    def finish_key(self, key: str, route: str, status: int, answer: dict[str, Any]) -> None:
        """Remember a claimed key's answer."""
        self._write(
            idempotency.update()
            .where((idempotency.c.key == key) & (idempotency.c.route == route))
            .values(status=status, answer=json.dumps(answer), updated=time.time())
        )

    def release_key(self, key: str, route: str) -> None:
        """Forget a claimed key whose request failed, so that a retry does the work."""
        self._delete(
            idempotency.delete().where(
                (idempotency.c.key == key) & (idempotency.c.route == route) & idempotency.c.status.is_(None)
            ),
            give_back=False,
        )

    def release_pending_keys(self, *, owner: str | None, stale_before: float | None) -> int:
        """Forget pending keys whose request was cut off; returns how many.

        Those claimed by ``owner`` (a replica starting again: whatever it was
        answering died with it), or whose ``updated`` is before ``stale_before``
        (a replica that stopped heartbeating, see :meth:`heartbeat`). A retry of
        such a key then does the work instead of getting 409 for the key's TTL.
        """
        which = self._owned_or_stale(idempotency, owner, stale_before)
        return self._delete(
            idempotency.delete().where(idempotency.c.status.is_(None) & which), give_back=False
        )

    @staticmethod
    def _owned_or_stale(
        table: sa.Table, owner: str | None, stale_before: float | None
    ) -> sa.ColumnElement[bool]:
        if owner is None and stale_before is None:
            raise ValueError("give an owner, a stale_before time, or both")
        terms = []
        if owner is not None:
            terms.append(table.c.owner == owner)
        if stale_before is not None:
            terms.append(sa.func.coalesce(table.c.updated, table.c.created) < stale_before)
        return sa.or_(*terms)

    # -- VDA 5050 header ids ------------------------------------------------------
    def next_header_id(self, vehicle: str) -> int:
        """The next ``headerId`` for a vehicle's orders: 0, 1, 2, ... (kept across restarts)."""
        ins = self._insert(vehicle_headers).values(vehicle=vehicle, header_id=0)
        stmt = ins.on_conflict_do_update(
            index_elements=["vehicle"], set_={"header_id": vehicle_headers.c.header_id + 1}
        ).returning(vehicle_headers.c.header_id)
        with self._tx() as conn:
            return int(conn.execute(stmt).scalar_one())

    # -- vehicle orders -----------------------------------------------------------
    def save_order(self, doc: dict[str, Any]) -> None:
        """Insert or replace an order record (``order_id``, ``manufacturer``, ``serial``, ... ``status``)."""
        vehicle = f"{doc['manufacturer']}/{doc['serial']}"
        ins = self._insert(orders).values(
            id=doc["order_id"],
            vehicle=vehicle,
            plan_id=doc["plan_id"],
            created=doc["sent_at"],
            status=doc["status"],
            doc=json.dumps(doc),
        )
        self._write(
            ins.on_conflict_do_update(
                index_elements=["id"], set_={"status": ins.excluded.status, "doc": ins.excluded.doc}
            )
        )

    def delete_order(self, ident: str) -> None:
        """Forget an order record (one that never went out)."""
        self._write(orders.delete().where(orders.c.id == ident))

    def order(self, ident: str) -> dict[str, Any]:
        """An order record."""
        row = self._one(sa.select(orders.c.doc).where(orders.c.id == ident))
        if row is None:
            raise NotFound("order", ident)
        doc: dict[str, Any] = json.loads(row[0])
        return doc

    def list_orders(self, vehicle: str | None, limit: int, offset: int) -> tuple[int, list[dict[str, Any]]]:
        """``(total, page)`` of order records, newest first, of one vehicle (``m/s``) or all."""
        where = [orders.c.vehicle == vehicle] if vehicle is not None else []
        rows = self._all(
            sa.select(orders.c.doc)
            .where(*where)
            .order_by(orders.c.created.desc(), orders.c.id)
            .limit(limit)
            .offset(offset)
        )
        return self._count(orders, *where), [json.loads(r[0]) for r in rows]

    def open_orders(self, final: frozenset[str]) -> list[dict[str, Any]]:
        """Every order record whose status is not in ``final``, oldest first."""
        rows = self._all(
            sa.select(orders.c.doc).where(orders.c.status.not_in(sorted(final))).order_by(orders.c.created)
        )
        return [json.loads(r[0]) for r in rows]

    def recent_order(self, vehicle: str, plan_id: str, since: float) -> dict[str, Any] | None:
        """The newest order of a plan to a vehicle sent at or after ``since``, if any."""
        row = self._one(
            sa.select(orders.c.doc)
            .where(
                (orders.c.vehicle == vehicle) & (orders.c.plan_id == plan_id) & (orders.c.created >= since)
            )
            .order_by(orders.c.created.desc())
            .limit(1)
        )
        return json.loads(row[0]) if row is not None else None

    # -- vehicles ---------------------------------------------------------------
    def save_vehicle(self, vehicle: str, doc: dict[str, Any]) -> None:
        """Insert or replace what is known of a vehicle (``m/s``): its last state, connection, ..."""
        ins = self._insert(vehicles).values(id=vehicle, updated=time.time(), doc=json.dumps(doc))
        self._write(
            ins.on_conflict_do_update(
                index_elements=["id"], set_={"updated": ins.excluded.updated, "doc": ins.excluded.doc}
            )
        )

    def vehicles(self) -> list[tuple[str, dict[str, Any]]]:
        """Every stored vehicle: ``(m/s, doc)``."""
        rows = self._all(sa.select(vehicles.c.id, vehicles.c.doc).order_by(vehicles.c.id))
        return [(i, json.loads(d)) for i, d in rows]

    def counts(self) -> dict[str, int]:
        """How many maps, trains and plans are stored."""
        return {t.name: self._count(t) for t in (maps, trains, plans)}

    # -- background work ----------------------------------------------------------
    def add_work(
        self, kind: str, ident: str, owner: str, request: dict[str, Any], status: str = "queued"
    ) -> WorkRow:
        """Record a new job, batch, audit or matrix, owned by the replica ``owner``.

        Raises:
            ValueError: an unknown kind or status, or the id already taken.
        """
        if kind not in WORK_KINDS:
            raise ValueError(f"work kind {kind!r} is not one of {sorted(WORK_KINDS)}")
        if status not in ACTIVE | FINAL:
            raise ValueError(f"work status {status!r} is not one of {sorted(ACTIVE | FINAL)}")
        now = time.time()
        row = WorkRow(
            id=ident,
            kind=kind,
            status=status,
            owner=owner,
            created=now,
            updated=now,
            finished=now if status in FINAL else None,
            request=request,
            progress={},
            result={},
            cancel_requested=False,
            reason=None,
        )
        try:
            self._write(work.insert().values(**self._work_values(row)))
        except sa.exc.IntegrityError:
            raise ValueError(f"work {ident!r} is already stored") from None
        return row

    @staticmethod
    def _work_values(row: WorkRow) -> dict[str, Any]:
        return {
            "id": row.id,
            "kind": row.kind,
            "status": row.status,
            "owner": row.owner,
            "created": row.created,
            "updated": row.updated,
            "finished": row.finished,
            "request": json.dumps(row.request),
            "progress": json.dumps(row.progress),
            "result": json.dumps(row.result),
            "cancel_requested": row.cancel_requested,
            "reason": row.reason,
        }

    def update_work(
        self,
        ident: str,
        *,
        status: str | None = None,
        progress: dict[str, Any] | None = None,
        result: dict[str, Any] | None = None,
        finished: float | None = None,
        reason: str | None = None,
    ) -> None:
        """Change what is given of one piece of work (the rest stays), and its ``updated`` to now.

        Raises:
            NotFound: no work with that id.
            ValueError: an unknown status.
        """
        values: dict[str, Any] = {"updated": time.time()}
        if status is not None:
            if status not in ACTIVE | FINAL:
                raise ValueError(f"work status {status!r} is not one of {sorted(ACTIVE | FINAL)}")
            values["status"] = status
        if progress is not None:
            values["progress"] = json.dumps(progress)
        if result is not None:
            values["result"] = json.dumps(result)
        if finished is not None:
            values["finished"] = finished
        if reason is not None:
            values["reason"] = reason
        if not self._write(work.update().where(work.c.id == ident).values(**values)):
            raise NotFound("work", ident)

    def heartbeat(self, owner: str) -> int:
        """Say ``owner`` is alive: ``updated`` of its queued and running work, and its pending keys.

        Returns how many pieces of work were touched. A replica that stops
        calling this has its work found by :meth:`interrupt` with ``stale_before``.
        """
        now = time.time()
        with self._tx() as conn:
            count = conn.execute(
                work.update()
                .where((work.c.owner == owner) & work.c.status.in_(sorted(ACTIVE)))
                .values(updated=now)
            ).rowcount
            conn.execute(
                idempotency.update()
                .where((idempotency.c.owner == owner) & idempotency.c.status.is_(None))
                .values(updated=now)
            )
        return int(count)

    def work(self, ident: str, kind: str | None = None) -> WorkRow:
        """One piece of work (of ``kind``, when given).

        Raises:
            NotFound: none with that id (and kind).
        """
        where = [work.c.id == ident] + ([work.c.kind == kind] if kind is not None else [])
        row = self._one(sa.select(work).where(*where))
        if row is None:
            raise NotFound(kind or "work", ident)
        return _work_row(row)

    def list_work(self, kind: str, limit: int, offset: int) -> tuple[int, list[WorkRow]]:
        """``(total, page)`` of one kind of work, newest first."""
        rows = self._all(
            sa.select(work)
            .where(work.c.kind == kind)
            .order_by(work.c.created.desc(), work.c.id)
            .limit(limit)
            .offset(offset)
        )
        return self._count(work, work.c.kind == kind), [_work_row(r) for r in rows]

    def request_cancel(self, ident: str) -> bool:
        """Ask for work to be cancelled (the replica running it polls :meth:`cancel_requested`).

        Returns whether it was still queued or running (``False``: already final).

        Raises:
            NotFound: no work with that id.
        """
        with self._tx() as conn:
            changed = conn.execute(
                work.update()
                .where((work.c.id == ident) & work.c.status.in_(sorted(ACTIVE)))
                .values(cancel_requested=True, updated=work.c.updated)
            ).rowcount
            if changed:
                return True
            if conn.execute(sa.select(work.c.id).where(work.c.id == ident)).first() is None:
                raise NotFound("work", ident)
            return False

    def cancel_requested(self, ident: str) -> bool:
        """Whether cancelling this work was asked for, on any replica.

        Raises:
            NotFound: no work with that id.
        """
        row = self._one(sa.select(work.c.cancel_requested).where(work.c.id == ident))
        if row is None:
            raise NotFound("work", ident)
        return bool(row[0])

    def interrupt(self, *, owner: str | None, stale_before: float | None, reason: str) -> list[WorkRow]:
        """Mark queued and running work ``interrupted`` (finished now, with the reason); returns it.

        The work of ``owner`` (a replica starting again, or stopping), or whose
        last heartbeat is before ``stale_before`` (a replica that died).

        Raises:
            ValueError: neither an owner nor a time given.
        """
        now = time.time()
        which = work.c.status.in_(sorted(ACTIVE)) & self._owned_or_stale(work, owner, stale_before)
        stmt = (
            work.update()
            .where(which)
            .values(status="interrupted", finished=now, updated=now, reason=reason)
            .returning(*work.c)
        )
        with self._tx() as conn:
            return [_work_row(r) for r in conn.execute(stmt).all()]

    def take_interrupted(self, kind: str, owner: str) -> list[WorkRow]:
        """Queue interrupted work of a kind again, owned by ``owner`` now; returns it, oldest first.

        Atomic: of replicas taking at once, each row goes to one (one UPDATE; on
        PostgreSQL the second waits on the row and then no longer matches it).
        The ``reason`` stays, saying why it ran again; ``finished`` and any
        cancel request are cleared.
        """
        now = time.time()
        stmt = (
            work.update()
            .where((work.c.kind == kind) & (work.c.status == "interrupted"))
            .values(status="queued", owner=owner, updated=now, finished=None, cancel_requested=False)
            .returning(*work.c)
        )
        with self._tx() as conn:
            rows = [_work_row(r) for r in conn.execute(stmt).all()]
        return sorted(rows, key=lambda r: (r.created, r.id))

    # -- export and import ----------------------------------------------------------
    def tables(self) -> Iterable[sa.Table]:
        """The store's tables, in the order an import fills them."""
        return (maps, trains, plans, idempotency, vehicle_headers, orders, vehicles, work)


def open_store(url: str, data_dir: Path, field: str) -> Store:
    """Open (and migrate) the store at ``url``, the setting that named it being ``field``.

    Raises:
        InvalidRequestError: the database cannot be opened (the driver's first line, which
            names the host and port, never the password), naming ``field``.
    """
    try:
        return Store(url, data_dir=data_dir)
    except sa.exc.DBAPIError as exc:
        said = str(exc.orig).splitlines()[0] if exc.orig is not None else type(exc).__name__
        raise InvalidRequestError(f"the database cannot be opened: {said}", field=field) from None
    except OSError as exc:
        raise InvalidRequestError(f"the database cannot be opened: {exc.strerror}", field=field) from None
