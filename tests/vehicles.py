"""Real parts for the vehicle tests: a Mosquitto broker that can be killed and started again on its
port, and the third-party virtual AGV (vda-5050-lib's stock ``AgvController`` + ``VirtualAgvAdapter``,
VDA 5050 2.0.0) run with Node."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest

AGV_DIR = Path(__file__).resolve().parent / "vda5050" / "agv"


def _required(what: str, hint: str) -> None:
    if os.environ.get("TRAILERPLAN_REQUIRE_SYSTEM"):
        pytest.fail(f"TRAILERPLAN_REQUIRE_SYSTEM is set but {what} is missing ({hint})")
    pytest.skip(f"{what} is missing ({hint})")


def mosquitto_exe() -> str:
    exe = shutil.which("mosquitto") or (
        "/usr/sbin/mosquitto" if Path("/usr/sbin/mosquitto").exists() else None
    )
    if exe is None:
        _required("mosquitto", "apt-get install -y mosquitto")
    assert exe is not None
    return exe


def _listening(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
        return True
    except OSError:
        return False


class Mosquitto:
    """``mosquitto`` on a loopback port; ``kill()`` is a SIGKILL, ``start()`` brings it back there."""

    def __init__(self, folder: Path, port: int):
        self.port = port
        self.url = f"mqtt://127.0.0.1:{port}"
        self.conf = folder / f"mosquitto-{port}.conf"
        self.conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\npersistence false\n")
        self.exe = mosquitto_exe()
        self.proc: subprocess.Popen | None = None

    def start(self) -> Mosquitto:
        self.proc = subprocess.Popen(
            [self.exe, "-c", str(self.conf)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            if _listening(self.port):
                return self
            time.sleep(0.05)
        raise RuntimeError(f"mosquitto did not listen on {self.port}")

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=10)


class VirtualAgv:
    """The stock virtual AGV of vda-5050-lib 1.4.0 (``npm ci`` in tests/vda5050/agv first)."""

    def __init__(
        self,
        broker_url: str,
        manufacturer: str,
        serial: str,
        x: float,
        y: float,
        theta: float,
        map_id: str,
        time_lapse: float = 1.0,
        log: Path | None = None,
    ):
        node = shutil.which("node")
        if node is None:
            _required("node", "apt-get install -y nodejs npm")
        if not (AGV_DIR / "node_modules" / "vda-5050-lib").is_dir():
            _required("vda-5050-lib", f"run npm ci in {AGV_DIR}")
        assert node is not None
        self.args = [
            node,
            str(AGV_DIR / "virtual_agv.js"),
            "--broker",
            broker_url,
            "--manufacturer",
            manufacturer,
            "--serial",
            serial,
            "--x",
            repr(x),
            "--y",
            repr(y),
            "--theta",
            repr(theta),
            "--map",
            map_id,
            "--time-lapse",
            repr(time_lapse),
        ]
        self.log = log
        self.proc: subprocess.Popen | None = None

    def start(self) -> VirtualAgv:
        log = self.log or Path(os.devnull)
        with log.open("wb") as err:  # the child keeps its own descriptor
            self.proc = subprocess.Popen(
                self.args, cwd=AGV_DIR, stdout=subprocess.PIPE, stderr=err, start_new_session=True
            )
        assert self.proc.stdout is not None
        with self.proc.stdout:
            line = self.proc.stdout.readline()  # "ready", once it is connected and ONLINE
        if line.strip() != b"ready":
            raise RuntimeError(f"the virtual AGV did not start: {line!r}")
        return self

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=10)
