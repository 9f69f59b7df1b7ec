"""A real PostgreSQL server for the tests: Debian's ``initdb`` and ``pg_ctl`` in a temporary directory.

One server per test session (the ``postgres`` fixture in conftest.py), on a free
loopback port, trusting local connections (nothing but this machine can reach it).
Each test takes a database of its own (:meth:`Postgres.database`), so tests never
see each other's rows. ``initdb`` refuses to run as root: as root the server runs
as the ``postgres`` user, its directory chowned to it.
"""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import subprocess
import tempfile
import time
import uuid
from pathlib import Path

import pytest

from tests.service.server import free_port

__all__ = ["Postgres", "postgres_bin"]


def postgres_bin() -> Path | None:
    """The directory of ``initdb`` and ``pg_ctl``: Debian's versioned one (newest first), or the PATH's."""
    for initdb in sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), reverse=True):
        return Path(initdb).parent
    found = shutil.which("initdb")
    return Path(found).parent if found else None


def required() -> Path:
    """The PostgreSQL binaries, or a skip (a failure under ``TRAILERPLAN_REQUIRE_SYSTEM=1``)."""
    where = postgres_bin()
    if where is None or not (where / "pg_ctl").exists():
        hint = "apt-get install -y postgresql"
        if os.environ.get("TRAILERPLAN_REQUIRE_SYSTEM"):
            pytest.fail(f"TRAILERPLAN_REQUIRE_SYSTEM is set but PostgreSQL is missing ({hint})")
        pytest.skip(f"PostgreSQL (initdb, pg_ctl) is missing ({hint})")
    return where


class Postgres:
    """A PostgreSQL server of its own in a temporary directory; :meth:`stop` removes it all."""

    def __init__(self, bindir: Path):
        self.bindir = bindir
        self.port = free_port()
        self.root = Path(tempfile.mkdtemp(prefix="trailerplan-pg-"))
        self.data = self.root / "data"
        self.log = self.root / "server.log"
        # initdb and the server refuse root; then they run as the postgres user, owner of the dir.
        self._as: list[str] = []
        if os.geteuid() == 0:
            user = pwd.getpwnam("postgres")
            os.chown(self.root, user.pw_uid, user.pw_gid)
            self._as = ["runuser", "-u", "postgres", "--"]
        self.started = False

    def _run(self, *args: str, timeout: float = 120) -> None:
        subprocess.run([*self._as, *args], check=True, capture_output=True, timeout=timeout)

    def start(self) -> Postgres:
        self._run(
            str(self.bindir / "initdb"),
            "-D",
            str(self.data),
            "-U",
            "postgres",
            "--auth=trust",
            "--encoding=UTF8",
            "--no-instructions",
        )
        self.start_server()
        return self

    def start_server(self) -> None:
        """Start the server on its data directory (again, after :meth:`stop_server`)."""
        # Loopback only; the socket in our dir (not /run/postgresql, which may not exist);
        # fsync off: a test server's crash-safety is not under test, its SQL is. Small buffers:
        # the machine is shared.
        options = (
            f"-p {self.port} -c listen_addresses=127.0.0.1 -k {self.root} -c fsync=off "
            "-c synchronous_commit=off -c full_page_writes=off -c shared_buffers=32MB -c max_connections=200"
        )
        try:
            self._run(
                str(self.bindir / "pg_ctl"),
                "-D",
                str(self.data),
                "-l",
                str(self.log),
                "-o",
                options,
                "-w",
                "start",
            )
        except subprocess.CalledProcessError as exc:
            log = self.log.read_text() if self.log.exists() else ""
            raise RuntimeError(f"PostgreSQL did not start: {exc.stderr!r}\n{log}") from None
        self.started = True

    def stop_server(self) -> None:
        """Stop the server (fast shutdown, then immediate), keeping its data."""
        for mode in ("fast", "immediate"):
            try:
                self._run(
                    str(self.bindir / "pg_ctl"), "-D", str(self.data), "-m", mode, "-w", "stop", timeout=30
                )
                break
            except (subprocess.CalledProcessError, subprocess.TimeoutExpired):
                time.sleep(0.5)
        self.started = False

    def url(self, database: str = "postgres") -> str:
        """A ``postgresql://`` URL of one database on this server."""
        return f"postgresql://postgres@127.0.0.1:{self.port}/{database}"

    def database(self) -> str:
        """A new, empty database; its URL."""
        import psycopg

        name = "t_" + uuid.uuid4().hex[:12]
        with psycopg.connect(self.url(), autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def stop(self) -> None:
        """Stop the server and remove its directory."""
        try:
            if self.started:
                self.stop_server()
        finally:
            shutil.rmtree(self.root, ignore_errors=True)
