"""A real trailerplan server on a loopback port, for the tests."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO

import httpx


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    """``trailerplan serve`` in a subprocess; ``kill()`` is a SIGKILL, like a crash."""

    def __init__(
        self,
        data_dir: Path,
        workers: int = 2,
        args: Sequence[str] = (),
        log_dir: Path | None = None,
        **env: str,
    ):
        self.data_dir = data_dir
        self.workers = workers
        self.args = list(args)  # more flags for ``trailerplan serve``
        self.env = {**os.environ, **{f"TRAILERPLAN_{k.upper()}": str(v) for k, v in env.items()}}
        self.port = free_port()
        self.proc: subprocess.Popen | None = None
        self.url = f"http://127.0.0.1:{self.port}"
        # A file, not a pipe: nobody reads a pipe while the server runs, and a full one
        # (64 kB of access log) would block the server on its next log line.
        # Elsewhere than the data dir where that is to be filled up (a full-disk test).
        self.log_path = (log_dir or data_dir) / f"server-{self.port}.log"

    def start(self) -> Server:
        self.data_dir.mkdir(parents=True, exist_ok=True)
        with self.log_path.open("wb") as log:  # the child keeps its own descriptor
            self.proc = self._spawn(log)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if httpx.get(self.url + "/health", timeout=1).status_code == 200:
                    return self
            except httpx.HTTPError:
                time.sleep(0.2)
            if self.proc.poll() is not None:
                raise RuntimeError(self.log())
        raise RuntimeError("server did not come up")

    def _spawn(self, log: IO[bytes]) -> subprocess.Popen:
        return subprocess.Popen(
            [
                sys.executable,
                "-m",
                "trailerplan.cli",
                "serve",
                "--port",
                str(self.port),
                "--data-dir",
                str(self.data_dir),
                "--workers",
                str(self.workers),
                *self.args,
            ],
            env=self.env,
            stdout=subprocess.DEVNULL,
            stderr=log,
            start_new_session=True,
        )

    def log(self) -> str:
        """What the server wrote to stderr so far."""
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def leftovers(self, wait_s: float = 10.0) -> list[str]:
        """The processes of the server's session still alive after ``wait_s`` (its workers,
        its manager, multiprocessing's resource tracker...), as ``pid command`` lines.

        The server leads its own session (``start_new_session``), so whatever it
        started, however deep, carries the server's pid as its session id.
        """
        if self.proc is None:
            return []
        deadline = time.monotonic() + wait_s
        while True:
            alive = session_processes(self.proc.pid)
            if not alive or time.monotonic() > deadline:
                return alive
            time.sleep(0.1)

    def kill(self) -> None:
        if self.proc and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=10)

    def stop(self) -> None:
        """Stop the server (SIGTERM), and fail if anything it started outlives it."""
        if self.proc and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.kill()
        left = self.leftovers()
        if left and self.proc is not None:
            os.killpg(self.proc.pid, signal.SIGKILL)  # do not leak them into later tests
            raise AssertionError(f"processes outlived the server: {left}")


def session_processes(sid: int) -> list[str]:
    """Live (not zombie) processes of session ``sid``, as ``pid command`` lines."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes()
        except OSError:
            continue  # exited while we looked
        # Fields after the parenthesised command: state, ppid, pgrp, session, ...
        state, _ppid, _pgrp, session = stat.rsplit(")", 1)[1].split()[:4]
        if int(session) == sid and state not in ("Z", "X"):
            shown = cmd.replace(b"\0", b" ").decode(errors="replace")[:100]
            found.append(f"{entry} {shown}")
    return found
