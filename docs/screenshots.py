"""Screenshots of the viewer and the batch report for the README, taken in headless Chromium.

    python docs/screenshots.py          # docs/figures/viewer.png, report.png and docs/tour.png
    python docs/screenshots.py tour     # only docs/tour.png (the milk run)

It starts a real server on a free loopback port (a scratch data directory),
plans the README's demo mission through the API, opens ``/?plan=ID`` and
the report of ``examples/fleet.yaml``, and stamps each PNG with the commit and
date (PNG text chunk ``Comment``). The milk run (``examples/milkrun.yaml``) is
planned through ``POST /tours`` and opened in the viewer, the train standing at
its third stop; its stamp is also written beside it (``docs/tour.png.stamp``).
"""

from __future__ import annotations

import argparse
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


def _tour(url: str, browser: object) -> None:
    """The demo-warehouse milk run in the viewer: stops numbered, legs coloured, dwells on the timeline."""
    import yaml

    spec = yaml.safe_load((ROOT / "examples" / "milkrun.yaml").read_text())
    train = yaml.safe_load((ROOT / "examples" / spec.pop("train")).read_text())
    body = {"map": {"name": spec.pop("map")}, "train": train, "tour": spec}
    r = httpx.post(url + "/tours", json=body, timeout=600)
    r.raise_for_status()
    doc = r.json()
    if doc["status"] != "solved":
        sys.exit(f"the milk run was not solved: {doc.get('reason')}")
    page = browser.new_page(viewport={"width": 1280, "height": 900})  # type: ignore[attr-defined]
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url + "/")
    page.wait_for_selector("body[data-state=ready]", state="attached", timeout=60_000)
    page.evaluate("(doc) => window.viewer.showPlan(doc)", doc)
    page.wait_for_selector(".tp-stop", timeout=60_000)
    stop = doc["tour"]["stops"][2]
    page.evaluate("(t) => window.viewer.player().seek(t)", (stop["arrive_s"] + stop["depart_s"]) / 2)
    # The panel scrolled to the legend (a colour per leg) and the drive's timeline (a band per dwell).
    page.evaluate("() => document.querySelector('.tp-timeline').scrollIntoView({block: 'end'})")
    if errors:
        sys.exit(f"the viewer failed: {errors}")
    out = HERE / "tour.png"
    _save(page.screenshot(), out)
    stamp = _stamp().replace("docs/figures.py", "docs/screenshots.py")
    (HERE / "tour.png.stamp").write_text(
        f"{stamp}: examples/milkrun.yaml through POST /tours, "
        f"{doc['metrics']['length_m']:.1f} m, {doc['metrics']['duration_s']:.1f} s, "
        f"{len(doc['tour']['stops'])} stops\n"
    )
    page.close()


def main() -> None:
    """Take the screenshots (all, or the ones named)."""
    from playwright.sync_api import sync_playwright

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("which", nargs="*", choices=["viewer", "report", "tour"], help="default: all three")
    which = set(ap.parse_args().which or ["viewer", "report", "tour"])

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
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=exe, args=FLAGS)
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            if "viewer" in which:
                doc = httpx.post(url + "/plan", json=mission, timeout=60).json()
                page.goto(f"{url}/?plan={doc['id']}")
                page.wait_for_selector("body[data-state=ready]", state="attached", timeout=60_000)
                page.fill("#slider", str(doc["s"][len(doc["s"]) // 2]))
                page.dispatch_event("#slider", "input")
                _save(page.screenshot(), HERE / "figures" / "viewer.png")
            if "report" in which:
                summary_dir = scratch / "fleet"
                run_batch(load_fleet(ROOT / "examples" / "fleet.yaml"), summary_dir, workers=2)
                page.goto((summary_dir / "report.html").as_uri())
                page.wait_for_selector("body[data-state=ready]", state="attached", timeout=60_000)
                _save(page.screenshot(), HERE / "figures" / "report.png")
            if "tour" in which:
                _tour(url, browser)
            browser.close()
    finally:
        server.terminate()
        server.wait(timeout=20)
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
