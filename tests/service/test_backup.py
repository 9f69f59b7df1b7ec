"""``trailerplan db export`` and ``db import``: a SQLite server's data into PostgreSQL, the same plans."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from tests.scenes import WALLED_ROOM
from tests.service import missions
from tests.service.server import Server, free_port
from trailerplan.cli import main
from trailerplan.service.backup import FORMAT, FORMAT_VERSION
from trailerplan.service.storage import Store

# The service tests' quick mission (solved in well under a second) and its train, named.
TRAIN = {**missions.TRAIN, "name": "tugger2"}
DEMO = {**missions.QUICK, "train": TRAIN, "options": {"time_limit": 10}}


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "trailerplan.cli", "db", *args], capture_output=True, text=True, timeout=120
    )


def test_export_from_sqlite_then_import_into_postgresql_serves_the_same_plans(postgres, tmp_path):
    data = tmp_path / "sqlite"
    srv = Server(data, workers=1).start()
    try:
        map_id = httpx.post(srv.url + "/maps", json={**WALLED_ROOM, "name": "room"}).json()["id"]
        train_id = httpx.post(srv.url + "/trains", json=TRAIN).json()["id"]
        key = {"Idempotency-Key": "moved-with-the-data"}
        plan_ids, answers = [], []
        for req, headers in ((DEMO, key), ({**DEMO, "train": {"id": train_id}}, {})):
            r = httpx.post(srv.url + "/plan", json=req, headers=headers, timeout=60)
            assert r.status_code == 200 and r.json()["status"] == "solved", r.text
            plan_ids.append(r.json()["id"])
            answers.append(r.content)
        paths = [f"/plans/{i}" for i in plan_ids] + [
            f"/maps/{map_id}",
            f"/trains/{train_id}",
            "/plans",
            "/trains",
        ]
        served = {p: httpx.get(srv.url + p).content for p in paths}
    finally:
        srv.stop()

    dump = tmp_path / "backup.jsonl"
    out = cli("export", str(dump), "--data-dir", str(data))
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)["rows"]
    assert (rows["plans"], rows["maps"], rows["trains"], rows["idempotency"]) == (2, 1, 1, 1)
    lines = dump.read_text().splitlines()
    assert json.loads(lines[0])["format"] == FORMAT and json.loads(lines[0])["version"] == FORMAT_VERSION
    assert len(lines) == 1 + sum(rows.values())
    assert not dump.with_name(dump.name + ".part").exists()

    url = postgres.database()
    first = cli("import", str(dump), "--database-url", url)
    assert first.returncode == 0, first.stderr
    assert json.loads(first.stdout)["rows"]["plans"] == {"added": 2, "kept": 0}
    again = cli("import", str(dump), "--database-url", url)  # idempotent: the same ids are kept
    assert again.returncode == 0, again.stderr
    assert json.loads(again.stdout)["rows"]["plans"] == {"added": 0, "kept": 2}
    store = Store(url)
    try:
        assert store.counts() == {"maps": 1, "trains": 1, "plans": 2}
    finally:
        store.close()

    replica = Server(tmp_path / "pg", workers=1, database_url=url).start()
    try:
        for path, body in served.items():
            r = httpx.get(replica.url + path)
            assert r.status_code == 200, (path, r.text)
            assert r.content == body, path  # byte for byte
        # The key came along: a retry on the new store gets the first answer, and plans nothing.
        r = httpx.post(replica.url + "/plan", json=DEMO, headers=key, timeout=60)
        assert r.status_code == 200 and r.content == answers[0]
        assert httpx.get(replica.url + "/plans").json()["total"] == 2
    finally:
        replica.stop()


def _dump(tmp_path: Path, *rows: dict, version: object = FORMAT_VERSION) -> Path:
    path = tmp_path / "in.jsonl"
    head = {"format": FORMAT, "version": version}
    path.write_text("\n".join(json.dumps(r) for r in (head, *rows)) + "\n")
    return path


TRAIN_ROW = {"table": "trains", "row": {"id": "t1", "name": "a", "created": 1.5, "spec": "{}"}}


@pytest.mark.parametrize(
    ("rows", "version", "said"),
    [
        ((TRAIN_ROW,), 99, "version: unknown format version 99 (this trailerplan reads version 1)"),
        ((TRAIN_ROW, {"table": "secrets", "row": {}}), 1, "line 3: unknown table 'secrets'"),
        (
            (TRAIN_ROW, {"table": "trains", "row": {"id": "t2", "name": 5}}),
            1,
            "line 3: trains.name must be a str",
        ),
        ((TRAIN_ROW, {"table": "trains", "row": {"id": "t2", "colour": "red"}}), 1, "no column 'colour'"),
        (
            (TRAIN_ROW, {"table": "plans", "row": {"id": "p", "created": 1e999}}),
            1,
            "plans.created must be a float",
        ),
        ((TRAIN_ROW, {"table": "trains", "row": {"name": "x"}}), 1, "line 3: trains.id is missing"),
    ],
)
def test_import_refuses_a_bad_file_naming_what_and_imports_nothing(tmp_path, capsys, rows, version, said):
    path = _dump(tmp_path, *rows, version=version)
    db = tmp_path / "t.db"
    # The CLI's own entry point, in this process (a subprocess per case costs seconds here).
    assert main(["db", "import", str(path), "--database-url", f"sqlite:///{db}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and said in err and str(path) in err
    store = Store(db)
    try:
        assert store.counts()["trains"] == 0  # one transaction: the good line before it did not go in
    finally:
        store.close()


def test_import_of_something_else_is_exit_2(tmp_path, capsys):
    other = tmp_path / "notes.txt"
    other.write_text("hello\n")
    db = f"sqlite:///{tmp_path / 't.db'}"
    assert main(["db", "import", str(other), "--database-url", db]) == 2
    assert "not a trailerplan db export" in capsys.readouterr().err
    assert main(["db", "import", str(tmp_path / "missing.jsonl"), "--database-url", db]) == 2
    assert "cannot be read" in capsys.readouterr().err
    assert main(["db", "export", str(tmp_path / "x.jsonl"), "--database-url", "mysql://h/db"]) == 2
    err = capsys.readouterr().err
    assert "TRAILERPLAN_DATABASE_URL" in err and "mysql" in err
    assert not (tmp_path / "x.jsonl").exists() and not (tmp_path / "x.jsonl.part").exists()


def test_a_database_that_cannot_be_opened_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # Nothing listens on a port just freed: the connection is refused.
    url = f"postgresql://tp:sekrit@127.0.0.1:{free_port()}/x"
    for argv in (
        ["serve", "--port", str(free_port()), "--database-url", url],
        ["db", "export", "x", "--database-url", url],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "TRAILERPLAN_DATABASE_URL: the database cannot be opened" in err, err
        assert "sekrit" not in err and "Traceback" not in err
    assert not (tmp_path / "x").exists() and not (tmp_path / "x.part").exists()
