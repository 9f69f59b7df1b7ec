"""Screenshots of the viewer and the batch report for the README, taken in headless Chromium.

    python docs/screenshots.py     # writes docs/figures/viewer.png and report.png

It starts a real server on a free loopback port (a scratch data directory),
plans the README's demo mission through the API, opens ``/?plan=ID`` and
the report of ``examples/fleet.yaml``, and stamps each PNG with the commit and
date (PNG text chunk ``Comment``).
"""

from __future__ import annotations

import math
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
from figures import _stamp  # docs/figures.py, beside this script

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
FLAGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
]


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _save(png: bytes, out: Path) -> None:
    import io

    from PIL import Image, PngImagePlugin

    info = PngImagePlugin.PngInfo()
    info.add_text("Comment", _stamp().replace("docs/figures.py", "docs/screenshots.py"))
    with Image.open(io.BytesIO(png)) as img:
        img.save(out, pnginfo=info)
    print(f"wrote {out.relative_to(ROOT)}")


def main() -> None:
    """Take both screenshots."""
    from playwright.sync_api import sync_playwright

    from trailerplan.fleet.batch import load_fleet, run_batch

    exe = os.environ.get("TRAILERPLAN_CHROMIUM") or shutil.which("chromium")
    if exe is None:
        sys.exit("no chromium: apt-get install -y chromium")
    scratch = Path(tempfile.mkdtemp(prefix="trailerplan-shots-"))
    port = _port()
    cmd = [
        sys.executable,
        "-m",
        "trailerplan.cli",
        "serve",
        "--port",
        str(port),
        "--data-dir",
        str(scratch),
    ]
    server = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(150):
            try:
                httpx.get(url + "/health", timeout=1)
                break
            except httpx.HTTPError:
                time.sleep(0.2)
        train = next(
            t["spec"] for t in httpx.get(url + "/trains/examples").json()["trains"] if t["name"] == "tugger3"
        )
        mission = {
            "map": {"name": "demo-warehouse"},
            "train": train,
            "start": {"x": 6.0, "y": 4.0, "yaw": 0.0},
            "goal": {"x": 19.75, "y": 19.5, "yaw": math.pi / 2, "straight_train": True},
            "options": {"seed": 1},
        }
        doc = httpx.post(url + "/plan", json=mission, timeout=60).json()
        summary_dir = scratch / "fleet"
        run_batch(load_fleet(ROOT / "examples" / "fleet.yaml"), summary_dir, workers=2)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=exe, args=FLAGS)
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(f"{url}/?plan={doc['id']}")
            page.wait_for_selector("body[data-state=ready]", state="attached", timeout=60_000)
            page.fill("#slider", str(doc["s"][len(doc["s"]) // 2]))
            page.dispatch_event("#slider", "input")
            _save(page.screenshot(), HERE / "figures" / "viewer.png")
            page.goto((summary_dir / "report.html").as_uri())
            page.wait_for_selector("body[data-state=ready]", state="attached", timeout=60_000)
            _save(page.screenshot(), HERE / "figures" / "report.png")
            browser.close()
    finally:
        server.terminate()
        server.wait(timeout=20)
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
