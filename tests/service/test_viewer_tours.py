"""A milk run in the viewer (``/``) and in the batch report, in a real headless Chromium.

One tour of demo-warehouse is planned for real (a fleet of that one tour, through
``run_batch``): its document is opened in the viewer from a file, as a user opens
``trailerplan tour``'s ``tour.json``, and its batch's ``report.html`` is opened offline.
Checked on the page: a numbered marker per stop, at its station on screen; a colour
per leg in the legend and on the map; a band per dwell on the timeline; the drawn
train standing still through a dwell (and moving through a leg); no console errors.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from tests.service.server import Server
from trailerplan.fleet.batch import load_fleet, run_batch

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
TOUR = {
    "id": "short-run",
    "train": "t3",
    "start": "supermarket",
    "return_to_start": True,
    "stops": [
        {"station": "line-1", "align": 1, "dwell_s": 20, "actions": ["drop"]},
        {"station": "line-4", "align": "tractor", "dwell_s": 15, "actions": ["pick"]},
    ],
}


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("viewer-tours")
    fleet = tmp / "fleet.yaml"
    fleet.write_text(
        yaml.safe_dump(
            {
                "map": "demo-warehouse",
                "trains": {"t3": str(EXAMPLES / "tugger3.yaml")},
                "tours": [TOUR],
                "defaults": {"time_limit": 10, "seed": 1},
            }
        )
    )
    out = tmp / "out"
    summary = run_batch(load_fleet(fleet), out, workers=2)
    assert summary["counts"]["solved"] == 1, summary
    (record,) = [json.loads(p.read_text()) for p in (out / "plans").glob("*.json")]
    doc = record["plan"]
    path = tmp / "tour.json"
    path.write_text(json.dumps(doc))
    return doc, path, out / "report.html"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("viewer-tours-server"), workers=1).start()
    yield srv
    srv.stop()


def _bodies(page) -> list[str]:
    """The drawn train: each vehicle's SVG path, as the screen has it."""
    return page.page.eval_on_selector_all("path.tp-train-body", "els => els.map(e => e.getAttribute('d'))")


def _check_tour_on_page(page, doc, player_js: str) -> None:
    stops, legs = doc["tour"]["stops"], doc["tour"]["legs"]
    # A numbered marker per stop, each labelled with its station and vehicle.
    markers = page.page.query_selector_all(".tp-stop")
    assert len(markers) == len(stops) == 3
    texts = [m.inner_text().replace("\n", " ") for m in markers]
    for k, (text, stop) in enumerate(zip(texts, stops, strict=True)):
        assert text.startswith(str(k + 1)) and stop["station"] in text and stop["vehicle"] in text, text
    # Each marker's number sits on its station (projected by the map, not by the page's code).
    for marker, stop in zip(markers, stops, strict=True):
        box = marker.query_selector("b").bounding_box()
        at = page.page.evaluate(
            "(p) => (window.viewer || window.report).toPixel(p[0], p[1])", [stop["x"], stop["y"]]
        )
        centre = (box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
        assert abs(centre[0] - at[0]) <= 2 and abs(centre[1] - at[1]) <= 2, (centre, at)
    # One legend entry and one colour per leg, drawn on the map in that colour.
    rows = page.page.query_selector_all("#legend input[data-layer^=leg-]")
    assert len(rows) == len(legs)
    swatches = page.page.eval_on_selector_all(
        "#legend .tp-legend-row",
        "rows => rows.filter(r => r.querySelector('input').dataset.layer.startsWith('leg-'))"
        ".map(r => getComputedStyle(r.querySelector('.tp-swatch')).backgroundColor)",
    )
    drawn = page.page.eval_on_selector_all("path.tp-leg", "els => els.map(e => getComputedStyle(e).stroke)")
    assert len(set(swatches)) == len(legs) and sorted(drawn) == sorted(swatches)
    # The timeline: a band per dwell, where the dwell is on the clock.
    bands = page.page.query_selector_all(".tp-timeline .tp-dwell")
    dwelling = [s for s in stops if s["depart_s"] > s["arrive_s"]]
    assert len(bands) == len(dwelling) == 2
    bar = page.page.query_selector(".tp-timeline").bounding_box()
    end = stops[-1]["depart_s"]
    for band, stop in zip(bands, dwelling, strict=True):
        b = band.bounding_box()
        assert b["x"] - bar["x"] == pytest.approx(bar["width"] * stop["arrive_s"] / end, abs=2.5)
        assert b["width"] == pytest.approx(bar["width"] * stop["dwell_s"] / end, abs=2.5)
    # The drive stands through a dwell: two moments inside it draw the same train ...
    first = stops[0]
    seek = f"(t) => {player_js}.seek(t)"
    page.page.evaluate(seek, first["arrive_s"] + 0.25 * first["dwell_s"])
    early = _bodies(page)
    page.page.evaluate(seek, first["arrive_s"] + 0.75 * first["dwell_s"])
    late = _bodies(page)
    assert len(early) == 4 and early == late
    # ... and two moments inside a leg do not.
    page.page.evaluate(seek, 0.3 * first["arrive_s"])
    a = _bodies(page)
    page.page.evaluate(seek, 0.6 * first["arrive_s"])
    assert a != _bodies(page)
    # Played, the clock holds the train at the stop: a moment of the animation inside the
    # dwell moves nothing.
    page.page.evaluate(seek, first["arrive_s"] + 1.0)
    page.page.evaluate(f"() => {player_js}.play()")
    before = _bodies(page)
    for _ in range(10):
        # Headless Chromium draws a frame only when asked (nothing on screen changes while the
        # train stands): ask for one, as a screen would, and let the player's clock run between.
        page.page.evaluate("() => new Promise(r => requestAnimationFrame(r))")
        page.page.wait_for_timeout(30)
    key = page.page.evaluate(f"() => {player_js}.key")
    assert first["arrive_s"] + 1.0 < key < first["depart_s"]
    assert _bodies(page) == before
    page.page.evaluate(f"() => {player_js}.pause()")


def test_a_tour_opened_in_the_viewer_shows_its_stops_legs_dwells_and_stands_at_each_stop(
    server, page, planned
):
    doc, path, _ = planned
    page.page.goto(server.url + "/")
    page.wait("ready")
    page.page.set_input_files("#open-file", str(path))
    page.page.wait_for_selector(".tp-stop", timeout=30_000)
    page.wait("ready")
    assert "tour from tour.json: solved" in page.page.inner_text("#state-line")
    _check_tour_on_page(page, doc, "window.viewer.player()")
    assert page.errors == []


def test_a_tour_in_the_batch_report_shows_the_same_offline(page, planned):
    doc, _, report = planned
    page.page.goto(report.as_uri())
    page.wait("ready")
    page.page.click("tr.mission")
    page.page.wait_for_selector(".tp-stop")
    assert set(page.requests) == {report.as_uri()}
    _check_tour_on_page(page, doc, "window.report.player()")
    assert page.errors == []
