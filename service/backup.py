"""``trailerplan db export`` and ``db import``: the whole store as JSON lines, and back.

The first line is a header, ``{"format": "trailerplan-db", "version": 1,
"revision": "0002", ...}``; every other line is one row of one table,
``{"table": "plans", "row": {"id": ..., "created": ..., ...}}``, its columns as
the database holds them (a plan's document stays the JSON text it is stored as,
so a plan imported elsewhere is served byte for byte as before). Any store can
be read into any other: SQLite to PostgreSQL is the move to replicas.

Import is idempotent: a row whose primary key is already in the target is kept
as it is there, so importing a file twice, or into a store that has part of it,
adds only what is missing. It is one transaction: a bad line imports nothing.

>>> import io, tempfile
>>> from pathlib import Path
>>> with tempfile.TemporaryDirectory() as tmp:
...     a, b = Store(Path(tmp) / "a.db"), Store(Path(tmp) / "b.db")
...     ident = a.add_train("t", {"name": "t"})
...     dump = io.StringIO()
...     _ = export_store(a, dump)
...     first = import_store(b, io.StringIO(dump.getvalue()), source="dump")
...     again = import_store(b, io.StringIO(dump.getvalue()), source="dump")
...     spec = b.train(ident)
...     a.close(), b.close()
(None, None)
>>> first["trains"], again["trains"], spec
((1, 0), (0, 1), {'name': 't'})
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterable, Iterator
from typing import IO, Any

import sqlalchemy as sa

from trailerplan.errors import InvalidInputError
from trailerplan.service.storage import Store

__all__ = ["FORMAT", "FORMAT_VERSION", "MAX_LINE_BYTES", "export_store", "import_store", "read_lines"]

FORMAT = "trailerplan-db"
# The layout of the lines; a new one is refused by an older trailerplan, never half read.
FORMAT_VERSION = 1
# Longest line read: the largest row is a map's files (an upload is capped at 20 MB by default,
# base64 adds a third); past this the file is not ours.
MAX_LINE_BYTES = 256 * 1024 * 1024
# Rows fetched at a time on export: a few plans' worth in memory, never the table.
_BATCH = 200


def export_store(store: Store, out: IO[str]) -> dict[str, int]:
    """Write the header and every row of every table to ``out``; returns rows written per table.

    Rows are streamed (a server-side cursor on PostgreSQL), never all in memory.
    """
    header = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "revision": store.revision(),
        "exported": time.time(),
        "tables": [t.name for t in store.tables()],
    }
    out.write(json.dumps(header) + "\n")
    counts: dict[str, int] = {}
    for table in store.tables():
        n = 0
        order = list(table.primary_key.columns)
        with store.reading() as conn:
            result = conn.execution_options(yield_per=_BATCH).execute(sa.select(table).order_by(*order))
            for row in result:
                out.write(json.dumps({"table": table.name, "row": dict(row._mapping)}) + "\n")
                n += 1
        counts[table.name] = n
    return counts


def _header(line: str, source: str) -> dict[str, Any]:
    try:
        head = json.loads(line)
    except ValueError:
        head = None
    if not isinstance(head, dict) or head.get("format") != FORMAT:
        raise InvalidInputError(
            f"not a trailerplan db export (its first line is no {FORMAT!r} header)", source=source
        )
    version = head.get("version")
    if version != FORMAT_VERSION:
        shown = repr(version)[:40]
        raise InvalidInputError(
            f"unknown format version {shown} (this trailerplan reads version {FORMAT_VERSION})",
            field="version",
            source=source,
        )
    return head


def _fits(value: Any, python: type) -> bool:
    """Whether a JSON value can go into a column of this Python type (bools are no numbers)."""
    if python is bool or isinstance(value, bool):
        return python is bool and isinstance(value, bool)
    if python is float:
        return isinstance(value, int | float) and math.isfinite(value)
    return isinstance(value, python)


def _row(line: str, number: int, tables: dict[str, sa.Table], source: str) -> tuple[sa.Table, dict[str, Any]]:
    where = f"line {number}"
    try:
        record = json.loads(line)
    except ValueError as exc:
        raise InvalidInputError(f"not JSON ({exc})", field=where, source=source) from None
    if not isinstance(record, dict) or set(record) != {"table", "row"} or not isinstance(record["row"], dict):
        raise InvalidInputError('is not {"table": ..., "row": {...}}', field=where, source=source)
    table = tables.get(record["table"]) if isinstance(record["table"], str) else None
    if table is None:
        raise InvalidInputError(
            f"unknown table {str(record['table'])[:40]!r} (tables: {', '.join(tables)})",
            field=where,
            source=source,
        )
    row: dict[str, Any] = record["row"]
    unknown = sorted(set(row) - set(table.c.keys()))
    if unknown:
        raise InvalidInputError(f"{table.name} has no column {unknown[0][:40]!r}", field=where, source=source)
    for col in table.columns:
        value = row.get(col.name)
        if value is None:
            if col.primary_key or (not col.nullable and col.server_default is None):
                raise InvalidInputError(f"{table.name}.{col.name} is missing", field=where, source=source)
        elif not _fits(value, col.type.python_type):
            kind = col.type.python_type.__name__
            raise InvalidInputError(f"{table.name}.{col.name} must be a {kind}", field=where, source=source)
    return table, row


def read_lines(f: IO[str]) -> Iterator[str]:
    """The lines of an export, each read with a cap (:data:`MAX_LINE_BYTES`), not whole first."""
    number = 0
    while True:
        line = f.readline(MAX_LINE_BYTES + 1)
        number += 1
        if not line:
            return
        if len(line) > MAX_LINE_BYTES:
            raise InvalidInputError(f"is over {MAX_LINE_BYTES} bytes", field=f"line {number}", source=f.name)
        yield line


def import_store(store: Store, lines: Iterable[str], source: str) -> dict[str, tuple[int, int]]:
    """Read an export into ``store``; returns ``(added, already there)`` per table.

    Raises:
        InvalidInputError: not an export, a format version this release does not
            read (named), or a line that is not a row of a known table (its number
            named); nothing is imported then.
    """
    tables = {t.name: t for t in store.tables()}
    added = dict.fromkeys(tables, 0)
    kept = dict.fromkeys(tables, 0)
    it = iter(lines)
    _header(next(it, ""), source)
    # Per table: insert unless the key is there. RETURNING says which rows went in (an
    # INSERT's rowcount is not reliable through every driver).
    inserts = {
        name: store.insert(t)
        .on_conflict_do_nothing(index_elements=[c.name for c in t.primary_key.columns])
        .returning(*t.primary_key.columns)
        for name, t in tables.items()
    }
    with store.writing() as conn:
        for number, line in enumerate(it, start=2):
            if not line.strip():
                continue
            table, row = _row(line, number, tables, source)
            if conn.execute(inserts[table.name].values(**row)).first() is not None:
                added[table.name] += 1
            else:
                kept[table.name] += 1
    return {name: (added[name], kept[name]) for name in tables}
