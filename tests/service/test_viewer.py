"""The viewer (``/``) and the batch report, driven in a real headless Chromium.

Pixels are checked, not only the DOM: the plan's own path points and
footprint polygons (from the API, read with shapely here) are projected to
the screen and the screenshot is read there.
"""

from __future__ import annotations

import io
import json
import math
import os
import shutil
from pathlib import Path

import httpx
import numpy as np
import pytest
import shapely
import shapely.geometry

from tests.checks import check_plan
from tests.scenes import make_train
from tests.service.server import Server
from trailerplan.kinematics.train import train_to_mapping
from trailerplan.planner.document import plan_from_dict
from trailerplan.planner.problem import Goal

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

PATH_RGB = (0x0B, 0x1F, 0x66)
CHROMIUM_FLAGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
DEMO = {
    "map": {"name": "demo-warehouse"},
    "train": train_to_mapping(make_train("off_axle", 3)),
    "start": {"x": 6.0, "y": 4.0, "yaw": 0.0},
    "goal": {"x": 19.75, "y": 19.5, "yaw": math.pi / 2},
    "options": {"seed": 1, "time_limit": 5},
}


def _chromium() -> str | None:
    return (
        os.environ.get("TRAILERPLAN_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    )


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("viewer"), workers=2, max_time_limit="30").start()
    yield srv
    srv.stop()


class Page:
    """A Chromium page that records console errors and every request it makes."""

    def __init__(self, browser, width: int = 1280, height: int = 800):
        self.page = browser.new_page(viewport={"width": width, "height": height})
        self.errors: list[str] = []
        self.requests: list[str] = []
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("request", lambda r: self.requests.append(r.url))

    def wait(self, state: str, timeout: float = 60_000) -> None:
        self.page.wait_for_selector(f"body[data-state={state}]", state="attached", timeout=timeout)

    def pixels(self) -> np.ndarray:
        from PIL import Image

        with Image.open(io.BytesIO(self.page.screenshot())) as img:
            return np.asarray(img.convert("RGB")).astype(int)

    def to_pixel(self, xy: np.ndarray) -> np.ndarray:
        pts = self.page.evaluate("(pts) => pts.map(p => window.viewer.toPixel(p[0], p[1]))", xy.tolist())
        return np.round(np.asarray(pts)).astype(int)

    def set_layers(self, on: set[str]) -> None:
        for box in self.page.query_selector_all("#legend input[type=checkbox]"):
            if (box.get_attribute("data-layer") in on) != box.is_checked():
                box.click()

    def close(self) -> None:
        self.page.close()


@pytest.fixture(scope="module")
def stored_plan(server):
    r = httpx.post(server.url + "/plan", json=DEMO, timeout=60)
    assert r.status_code == 200, r.text
    assert r.json()["status"] == "solved"
    return r.json()


def _colour_near(
    img: np.ndarray, px: np.ndarray, rgb: tuple[int, int, int], tol: int = 40, reach: int = 1
) -> np.ndarray:
    """Per point: whether a pixel of that colour lies within ``reach`` px (Leaflet rounds layer offsets)."""
    h, w, _ = img.shape
    inside = (px[:, 0] >= reach) & (px[:, 0] < w - reach) & (px[:, 1] >= reach) & (px[:, 1] < h - reach)
    px = px[inside]
    found = np.zeros(len(px), dtype=bool)
    for dx in range(-reach, reach + 1):
        for dy in range(-reach, reach + 1):
            found |= np.abs(img[px[:, 1] + dy, px[:, 0] + dx] - np.array(rgb)).max(axis=1) <= tol
    return found


def test_viewer_loads_with_no_console_errors_and_talks_only_to_the_service(server, page):
    r = httpx.get(server.url + "/")
    assert r.status_code == 200 and "text/html" in r.headers["content-type"]
    assert "default-src 'self'" in r.headers["content-security-policy"]
    page.page.goto(server.url + "/")
    page.wait("ready")
    assert page.errors == []
    outside = [u for u in page.requests if not u.startswith(server.url + "/") and not u.startswith("blob:")]
    assert outside == []
    assert any(u.endswith("/static/vendor/leaflet/leaflet.js") for u in page.requests)
    # The map picture is drawn: on screen, each cell class covers about the share
    # of the map that the served picture gives it (on a layout of big blocks, so
    # that no class is thinner than a screen pixel).
    from PIL import Image

    page.page.select_option("#map-select", "demo-warehouse")
    page.wait("ready")
    first = next(m for m in httpx.get(server.url + "/maps").json()["maps"] if m["id"] == "demo-warehouse")
    raw = httpx.get(f"{server.url}/maps/{first['id']}/image.png").content
    with Image.open(io.BytesIO(raw)) as picture:
        assert picture.mode == "P"
        index = np.asarray(picture)
        palette = np.asarray(picture.getpalette()[: 3 * 5]).reshape(5, 3)
    img = page.pixels()
    ex = first["extent"]
    (x0, y1), (x1, y0) = page.to_pixel(np.array([[ex[0], ex[1]], [ex[2], ex[3]]]))
    region = img[max(0, y0) : y1, max(0, x0) : x1]
    for k in np.unique(index):
        expected = (index == k).mean()
        on_screen = (np.abs(region - palette[k]).max(axis=2) <= 6).mean()
        if expected > 0.01:
            assert 0.6 * expected < on_screen < 1.5 * expected, (k, expected, on_screen)


def test_stored_plan_is_drawn_path_and_footprints_on_screen(server, page, stored_plan):
    page.page.goto(f"{server.url}/?plan={stored_plan['id']}")
    page.wait("ready")
    assert page.errors == []
    text = page.page.inner_text("#metrics")
    assert f"{stored_plan['metrics']['length_m']:.2f} m" in text
    assert "off-tracking trailer 3" in text
    legend = {b.get_attribute("data-layer") for b in page.page.query_selector_all("#legend input")}
    assert legend >= {
        "path",
        "footprint-0",
        "footprint-1",
        "footprint-2",
        "footprint-3",
        "union",
        "corridor",
        "start",
        "goal",
        "train",
    }

    # The tractor path: its own points, projected, are the path's colour on screen.
    page.set_layers({"path"})
    path = np.asarray(stored_plan["poses"])[:, 0, :2]
    on_path = _colour_near(page.pixels(), page.to_pixel(path[::10]), PATH_RGB)
    assert on_path.mean() > 0.9, on_path.mean()

    # Footprints: with only them shown, points inside the swept area are coloured and
    # change when they are switched off; points well outside them do not change.
    feet = {f"footprint-{v}" for v in range(4)}
    page.set_layers(feet)
    with_feet = page.pixels()
    page.set_layers(set())
    without = page.pixels()
    union = next(f for f in stored_plan["footprints"]["features"] if f["properties"]["union"])
    swept = shapely.geometry.shape(union["geometry"])
    rng = np.random.default_rng(0)
    lo, hi = np.array(swept.bounds[:2]), np.array(swept.bounds[2:])
    pts = lo + rng.random((4000, 2)) * (hi - lo)
    inner = pts[shapely.contains_xy(shapely.buffer(swept, -0.08), pts[:, 0], pts[:, 1])][:300]
    outer = pts[~shapely.intersects_xy(shapely.buffer(swept, 0.6), pts[:, 0], pts[:, 1])][:300]
    assert len(inner) > 50 and len(outer) > 50
    pi, po = page.to_pixel(inner), page.to_pixel(outer)
    changed_in = np.abs(with_feet[pi[:, 1], pi[:, 0]] - without[pi[:, 1], pi[:, 0]]).max(axis=1) > 20
    changed_out = np.abs(with_feet[po[:, 1], po[:, 0]] - without[po[:, 1], po[:, 0]]).max(axis=1) > 20
    assert changed_in.mean() > 0.95, changed_in.mean()
    assert changed_out.mean() < 0.02, changed_out.mean()


def test_animation_moves_the_train_along_the_path(server, page, stored_plan):
    page.page.goto(f"{server.url}/?plan={stored_plan['id']}")
    page.wait("ready")
    # The slider runs over time now that plans carry it: to the end.
    assert "t " in page.page.inner_text("#slider-label")
    page.page.fill("#slider", str(stored_plan["t"][-1]))
    page.page.dispatch_event("#slider", "input")
    # At the end the tractor's body is at the goal, and no longer at the start.
    goal_xy = np.asarray(stored_plan["poses"][-1][0][:2])
    start_xy = np.asarray(stored_plan["poses"][0][0][:2])
    page.set_layers({"train"})
    img = page.pixels()
    red = (0xD6, 0x27, 0x28)  # the tractor's colour, under the body's 85 % fill
    near_goal = _colour_near(img, page.to_pixel(goal_xy[None]), red, tol=60)
    near_start = _colour_near(img, page.to_pixel(start_xy[None]), red, tol=60)
    assert near_goal.all() and not near_start.any()
    page.page.click("#play")  # from the end, play starts over from s = 0
    page.page.wait_for_timeout(800)
    # Real time: 0.8 s of play is about 0.8 s of the plan's clock.
    assert 0.3 < float(page.page.input_value("#slider")) < 2.0
    assert page.page.inner_text("#play") == "Pause"


def _drag(page: Page, button: str, frm: tuple[float, float], to: tuple[float, float]) -> None:
    page.page.click(button)
    (ax, ay), (bx, by) = page.to_pixel(np.array([frm, to])).tolist()
    page.page.mouse.move(ax, ay)
    page.page.mouse.down()
    page.page.mouse.move((ax + bx) / 2, (ay + by) / 2)
    page.page.mouse.move(bx, by)
    page.page.mouse.up()


def test_planning_from_the_page_by_dragging_start_and_goal(server, page, truths):
    page.page.goto(server.url + "/")
    page.wait("ready")
    page.page.select_option("#map-select", "demo-warehouse")
    page.wait("ready")
    page.page.select_option("#train-select", "example:tugger3")
    _drag(page, "#set-start", (6.0, 4.0), (8.0, 4.0))
    _drag(page, "#set-goal", (19.75, 19.5), (19.75, 21.5))
    assert abs(float(page.page.input_value("#start-x")) - 6.0) < 0.15
    # Yaw in radians, as everywhere else (the API, the CLI, the plan document).
    assert abs(float(page.page.input_value("#goal-yaw")) - math.pi / 2) < 0.09
    before = httpx.get(server.url + "/plans").json()["total"]
    page.page.click("#plan-button")
    page.wait("ready", timeout=90_000)
    assert page.errors == []
    plan_id = page.page.url.split("plan=")[1]
    doc = httpx.get(f"{server.url}/plans/{plan_id}").json()
    assert httpx.get(server.url + "/plans").json()["total"] == before + 1
    assert doc["status"] == "solved"
    start, goal = doc["inputs"]["start"], doc["inputs"]["goal"]
    assert abs(start["x"] - 6.0) < 0.15 and abs(start["y"] - 4.0) < 0.15 and abs(start["yaw"]) < 0.09
    assert abs(goal["yaw"] - math.pi / 2) < 0.09
    assert doc["inputs"]["train"]["name"] == "tugger3"
    plan = plan_from_dict(doc)
    g = Goal(x=goal["x"], y=goal["y"], yaw=goal["yaw"])
    assert check_plan(truths("demo-warehouse"), plan, g) == []
    # ... and it is on screen.
    page.set_layers({"path"})
    path = np.asarray(doc["poses"])[:, 0, :2]
    assert _colour_near(page.pixels(), page.to_pixel(path[::10]), PATH_RGB).mean() > 0.9


def _fill_mission(page: Page) -> None:
    for k, v in {
        "start-x": 6,
        "start-y": 4,
        "start-yaw": 0,
        "goal-x": 19.75,
        "goal-y": 19.5,
        "goal-yaw": 1.5708,
    }.items():
        page.page.fill(f"#{k}", str(v))


def test_a_422_is_shown_beside_the_field_it_names(server, page):
    page.page.goto(server.url + "/")
    page.wait("ready")
    page.page.select_option("#map-select", "demo-warehouse")
    page.wait("ready")
    _fill_mission(page)
    page.page.fill("#time-limit", "100000")
    before = httpx.get(server.url + "/plans").json()["total"]
    page.page.click("#plan-button")
    page.wait("error")
    slot = page.page.inner_text('[data-error-for="options.time_limit"]')
    assert "at most 30" in slot
    assert page.page.eval_on_selector("#time-limit", "el => el.classList.contains('invalid')")
    # A pasted train with a bad width: the message sits by the train.
    page.page.fill("#time-limit", "5")
    page.page.select_option("#train-select", "paste")
    bad = {**DEMO["train"], "tractor": {**DEMO["train"]["tractor"], "width": -1}}
    page.page.fill("#train-spec", json.dumps(bad))
    page.page.click("#plan-button")
    page.page.wait_for_selector('[data-error-for="train"]:not(:empty)', timeout=30_000)
    assert page.page.get_attribute("body", "data-state") == "error"
    assert page.page.inner_text('[data-error-for="options.time_limit"]') == ""
    assert "width" in page.page.inner_text('[data-error-for="train"]')
    assert httpx.get(server.url + "/plans").json()["total"] == before


def test_the_status_line_follows_the_poses_set(server, page):
    page.page.goto(server.url + "/")
    page.wait("ready")
    page.page.select_option("#map-select", "demo-warehouse")
    page.wait("ready")
    assert page.page.inner_text("#state-line") == "pick a start and a goal"
    _drag(page, "#set-start", (6.0, 4.0), (8.0, 4.0))
    assert page.page.inner_text("#state-line") == "start set: now pick a goal"
    _drag(page, "#set-goal", (19.75, 19.5), (19.75, 21.5))
    assert page.page.inner_text("#state-line") == "start and goal set: press Plan"
    page.page.fill("#start-x", "")
    assert page.page.inner_text("#state-line") == "goal set: now pick a start"


def test_a_refused_plan_clears_the_old_one_and_shows_its_error(server, page, stored_plan):
    # A small screen, so the form is longer than the panel and the error box scrolls.
    page.page.set_viewport_size({"width": 800, "height": 420})
    page.page.goto(f"{server.url}/?plan={stored_plan['id']}")
    page.wait("ready")
    assert page.page.is_visible("#result")
    page.page.evaluate("document.getElementById('plan-button').scrollIntoView()")
    page.page.fill("#goal-x", "60")  # off the map: a 422 naming the goal
    page.page.click("#plan-button")
    page.wait("error")
    assert not page.page.is_visible("#result")  # the old plan's layers and table are gone
    drawn = page.page.evaluate(
        "() => { let n = 0; window.viewer.map.eachLayer(l => { if (l instanceof L.Polygon) n++; });"
        " return n; }"
    )
    assert drawn == 0, drawn
    shown = page.page.query_selector('[data-error-for="goal"]:not(:empty), #error-box:not([hidden])')
    assert shown is not None, page.page.inner_text("#panel")
    assert "off the map" in shown.inner_text(), shown.inner_text()
    box = shown.bounding_box()
    assert box is not None and box["y"] >= 0 and box["y"] + box["height"] <= 420, box


def test_a_pasted_yaml_train_is_stored_and_planned_with(server, page):
    page.page.goto(server.url + "/")
    page.wait("ready")
    page.page.select_option("#map-select", "demo-warehouse")
    page.wait("ready")
    _fill_mission(page)
    page.page.select_option("#train-select", "paste")
    page.page.fill("#train-spec", (EXAMPLES / "tugger3.yaml").read_text())
    trains = len(httpx.get(server.url + "/trains").json()["trains"])
    page.page.click("#plan-button")
    page.wait("ready", timeout=90_000)
    assert page.errors == []
    stored = httpx.get(server.url + "/trains").json()["trains"]
    assert len(stored) == trains + 1 and stored[-1]["name"] == "tugger3"
    doc = httpx.get(f"{server.url}/plans/{page.page.url.split('plan=')[1]}").json()
    assert doc["status"] == "solved" and doc["inputs"]["train"]["name"] == "tugger3"
    # YAML with a bad width: the message sits by the train box, under the spec's own key.
    bad = (EXAMPLES / "tugger3.yaml").read_text().replace("width: 0.6", "width: -1", 1)
    assert bad != (EXAMPLES / "tugger3.yaml").read_text()
    page.page.fill("#train-spec", bad)
    page.page.click("#plan-button")
    page.page.wait_for_selector('[data-error-for="train"]:not(:empty)', timeout=30_000)
    assert "width" in page.page.inner_text('[data-error-for="train"]')


def test_racks_are_labelled_and_a_coordinate_grid_is_drawn(server, page):
    page.page.goto(server.url + "/")
    page.wait("ready")
    page.page.select_option("#map-select", "demo-warehouse")
    page.wait("ready")
    labels = page.page.evaluate(
        "() => Array.from(document.querySelectorAll('.tp-map-label')).map(e => {"
        " const r = e.getBoundingClientRect();"
        " return [e.textContent, r.x + r.width / 2, r.y + r.height / 2]; })"
    )
    by_name = {name: (x, y) for name, x, y in labels}
    # demo-warehouse's layout: every named rack and zone, each label on its own shape.
    assert {"rack A west", "rack C east", "column 2", "charging bay"} <= set(by_name), by_name
    assert "building walls" not in by_name  # the boundary is no rack
    (x0, y0), (x1, y1) = page.to_pixel(np.array([[4.0, 10.5], [18.0, 11.7]]))  # rack A west
    cx, cy = by_name["rack A west"]
    assert x0 <= cx <= x1 and y1 - 3 <= cy <= y0 + 3, (cx, cy, x0, x1, y0, y1)
    # The grid: a 1-2-5 step, and each x label stands over the x it names.
    step = page.page.evaluate("window.viewer.map.tpGrid.step")
    mantissa = step / 10 ** math.floor(math.log10(step))
    assert any(abs(mantissa - m) < 1e-9 for m in (1, 2, 5)), step
    xs = page.page.evaluate(
        "() => Array.from(document.querySelectorAll('.tp-grid-x')).map(e => {"
        " const r = e.getBoundingClientRect(); return [e.textContent, r.x + r.width / 2]; })"
    )
    assert len(xs) >= 3, xs
    for text, px in xs:
        value = float(text.split()[1])
        assert abs(value / step - round(value / step)) < 1e-6, (text, step)
        assert abs(px - page.to_pixel(np.array([[value, 13.0]]))[0][0]) <= 2, (text, px)


def test_an_unknown_plan_reaches_error_with_the_reason(server, page):
    page.page.goto(server.url + "/?plan=no-such-plan")
    page.wait("error")
    assert "no plan with id 'no-such-plan'" in page.page.inner_text("#error-box")


def test_stored_plans_are_listed_newest_first_and_open(server, page, stored_plan):
    newest = httpx.post(server.url + "/plan", json={**DEMO, "options": {"seed": 2}}, timeout=60).json()
    listed = httpx.get(server.url + "/plans?limit=2").json()
    assert next(p["id"] for p in listed["plans"]) == newest["id"]
    assert listed["next_offset"] == 2 or listed["total"] <= 2
    page.page.goto(server.url + "/")
    page.wait("ready")
    first = page.page.query_selector("#plan-list a")
    assert first.get_attribute("data-plan") == newest["id"]
    first.click()
    page.wait("ready")
    assert page.page.url.endswith(f"?plan={newest['id']}")
    assert f"{newest['metrics']['length_m']:.2f} m" in page.page.inner_text("#metrics")


def test_viewer_fits_a_tablet_screen(server, browser, stored_plan):
    p = Page(browser, width=768, height=1024)
    try:
        p.page.goto(f"{server.url}/?plan={stored_plan['id']}")
        p.wait("ready")
        box = p.page.eval_on_selector("#map", "el => el.getBoundingClientRect().toJSON()")
        assert box["width"] >= 760 and box["height"] >= 400
        assert p.page.evaluate("() => document.documentElement.scrollWidth") <= 768
        assert p.page.is_visible("#plan-button")
    finally:
        p.close()


def test_batch_report_opens_offline_and_names_every_mission_and_conflict(tmp_path, page):
    from trailerplan.fleet.batch import load_fleet, run_batch

    fleet = Path(__file__).resolve().parents[2] / "examples" / "fleet.yaml"
    summary = run_batch(load_fleet(fleet), tmp_path / "out", workers=2)
    assert summary["conflicts"] and summary["shared_floor"], "the example fleet's missions cross"
    report = tmp_path / "out" / "report.html"
    page.page.goto(report.as_uri())
    page.wait("ready")
    assert page.errors == []
    assert set(page.requests) == {report.as_uri()}
    rows = [r.get_attribute("data-mission") for r in page.page.query_selector_all("tr.mission")]
    assert rows == [m["id"] for m in summary["missions"]]
    # Every mission's label is readable: no two overlap (each is moved along its corridor).
    boxes = page.page.evaluate(
        "() => Array.from(document.querySelectorAll('.tp-label')).map(e => {"
        " const r = e.getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom]; })"
    )
    assert len(boxes) == len([m for m in summary["missions"] if m["status"] == "solved"]), boxes

    # Where every spot along a corridor is taken the placement settles for the least overlap
    # (report.js placeLabels), so a crowded pair may touch; it must never hide a label.
    def area(r):
        return (r[2] - r[0]) * (r[3] - r[1])

    for i, a in enumerate(boxes):
        for b in boxes[:i]:
            w = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
            h = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
            assert w * h <= 0.3 * min(area(a), area(b)), (a, b)
    listed = page.page.inner_text("#conflicts")
    for c in summary["conflicts"]:
        a, b = c["missions"]
        w0, w1 = c["window_s"]
        assert f"{a} × {b}: {c['overlap_m2']:.2f} m² at" in listed and f"{w0:.1f}–{w1:.1f} s" in listed
    shared = page.page.inner_text("#shared")
    for c in summary["shared_floor"]:
        a, b = c["missions"]
        assert f"{a} and {b} share {c['overlap_m2']:.2f} m²" in shared
    # The whole fleet on one clock: the slider spans the last arrival.
    last = max(m["arrive_at"] for m in summary["missions"])
    assert float(page.page.get_attribute("#fleet-slider", "max")) == pytest.approx(last, abs=0.01)
    page.page.click("#fleet-play")
    page.page.wait_for_timeout(600)
    assert float(page.page.input_value("#fleet-slider")) > 0.2
    labels = page.page.inner_text("#map")
    assert all(m["id"] in labels for m in summary["missions"])
    page.page.click(f"tr[data-mission={summary['missions'][1]['id']}]")
    assert "tractor path" in page.page.inner_text("#legend")
    page.page.click("#play")
    page.page.wait_for_timeout(600)
    assert float(page.page.input_value("#slider")) > 0


def test_the_page_follows_the_jobs_events_and_can_cancel(server, page):
    page.page.goto(server.url + "/")
    page.wait("ready")
    page.page.select_option("#map-select", "demo-warehouse")
    page.wait("ready")
    page.page.select_option("#train-select", "example:tugger3")
    # A goal no drive reaches, with a long limit: the search runs its whole limit, so the job is
    # surely still running when it is cancelled (a far goal once solved before the click). Straight
    # near the west wall: the search finds no way in (no_path at its time limit, checked with this
    # train and seed), yet the goal is not refused before the search either.
    hopeless = {"start-x": 6, "start-y": 4, "start-yaw": 0, "goal-x": 4.5, "goal-y": 8.2, "goal-yaw": 0}
    for k, v in hopeless.items():
        page.page.fill(f"#{k}", str(v))
    page.page.check("#straight")
    page.page.fill("#time-limit", "30")
    page.page.fill("#seed", "3")
    page.page.click("#plan-button")
    # Progress from the event stream: the stage and the motions tried so far.
    page.page.wait_for_selector("#state-line:has-text('motions')", timeout=30_000)
    assert page.page.get_attribute("body", "data-state") == "working"
    assert page.page.inner_text("#plan-button") == "Cancel"
    job = next(u for u in reversed(page.requests) if "/jobs/" in u and u.endswith("/events"))
    page.page.click("#plan-button")
    page.page.wait_for_selector("#state-line:has-text('cancelled')", timeout=15_000)
    job_id = job.split("/jobs/")[1].split("/")[0]
    assert httpx.get(f"{server.url}/jobs/{job_id}").json()["status"] == "cancelled"
    assert page.page.inner_text("#plan-button") == "Plan"
    assert page.errors == []


def test_the_viewer_draws_a_maps_zones_with_their_rules(server, page):
    def box(x0, y0, x1, y1, **props):
        ring = [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]
        return {
            "type": "Feature",
            "properties": props,
            "geometry": {"type": "Polygon", "coordinates": [ring]},
        }

    layout = {
        "type": "FeatureCollection",
        "features": [
            box(0, 0, 30, 20, role="boundary"),
            box(8, 8, 22, 12, name="rack"),
            box(8, 2, 22, 7, role="one_way", yaw=0.0, name="<b>lower</b> aisle"),
            box(8, 13, 22, 18, role="speed_limit", max_speed_mps=0.5, name="crossing"),
        ],
    }
    r = httpx.post(server.url + "/maps", json=layout, timeout=60)
    assert r.status_code == 201, r.text
    ident = r.json()["id"]
    zones = httpx.get(f"{server.url}/maps/{ident}/zones", timeout=30).json()
    assert [(f["properties"]["role"], f["properties"].get("yaw")) for f in zones["features"]] == [
        ("one_way", 0.0),
        ("speed_limit", None),
    ]
    page.page.goto(server.url + "/")
    page.wait("ready")
    page.page.select_option("#map-select", ident)
    page.page.wait_for_selector("body[data-zones='2']", state="attached", timeout=15000)
    assert page.page.inner_text(".tp-speed-sign") == "0.5 m/s"
    # Near the zone's corner, away from its arrows.
    page.page.hover(".leaflet-overlay-pane path.leaflet-interactive >> nth=0", position={"x": 8, "y": 8})
    tip = page.page.wait_for_selector(".tp-zone-label", timeout=5000)
    assert tip is not None and tip.inner_text() in ("one way: <b>lower</b> aisle", "crossing: 0.5 m/s")
    assert page.errors == []


def test_a_long_plan_shows_its_explanation_and_marks_the_place(server, page):
    from tests.scenes import LANE_GOAL, LANE_START, lane_hall

    body = {
        "map": {"geojson": lane_hall()},
        "train": train_to_mapping(make_train("off_axle", 4)),
        "start": dict(zip(("x", "y", "yaw"), LANE_START, strict=True)),
        "goal": {**dict(zip(("x", "y", "yaw"), LANE_GOAL, strict=True)), "straight_train": True},
        "options": {"seed": 1},
    }
    r = httpx.post(server.url + "/plan", json=body, timeout=60)
    assert r.status_code == 200 and r.json()["explanation"]["kind"] == "goal_lane", r.text
    page.page.goto(f"{server.url}/?plan={r.json()['id']}")
    page.wait("ready")
    shown = page.page.inner_text("#explanation")
    assert "4.0 m of straight lane" in shown and "'R3'" in shown
    assert page.page.is_visible("#explanation")
    # The ring sits at the lane's entry, (18, 10): on screen where the map's point is.
    ring = page.page.evaluate(
        "() => { var p = null; window.viewer.map.eachLayer(function (l) {"
        " var tip = l.getTooltip && l.getTooltip();"
        " var c = tip && tip.getContent();"
        # A text node (TP.text), never a string, which Leaflet would set as HTML.
        " if (c && c.nodeType && c.textContent === 'goal_lane') p = l.getLatLng(); });"
        " return p && [p.lng, p.lat]; }"
    )
    assert ring == [18.0, 10.0]
