"""The audit's report page in a real headless Chromium: it runs under its own CSP, offline, names as text."""

from __future__ import annotations

import os

import pytest

from tests.scenes import audit_graph, audit_layout, make_train
from tests.service.test_viewer import CHROMIUM_FLAGS, _chromium
from trailerplan.fleet.audit import AuditOptions, run_audit, serial_runner, write_audit
from trailerplan.kinematics.train import train_from_mapping, train_to_mapping
from trailerplan.maps.layout import layout_from_geojson
from trailerplan.maps.refs import InlineLayout
from trailerplan.maps.routegraph import route_graph_from_doc

HOSTILE = "<img src=x onerror=\"document.title='pwned'\">"


@pytest.fixture(scope="module")
def page_file(tmp_path_factory):
    spec = {**train_to_mapping(make_train("off_axle", 3, 0.5, 0.5, max_hitch_angle=1.3)), "name": HOSTILE}
    layout = audit_layout()
    layout["features"][1]["properties"]["name"] = "</script><b>pillar</b>"
    ref = InlineLayout(layout, "hall")
    audit = run_audit(
        ref,
        train_from_mapping(spec),
        route_graph_from_doc(audit_graph(), "hall"),
        AuditOptions(fallback_time_s=0),
        serial_runner,
    )
    out = tmp_path_factory.mktemp("report")
    write_audit(audit, out, layout_from_geojson(layout, name="hall"))
    return out / "report.html", audit


def test_the_report_runs_offline_under_its_policy_and_lists_the_failures(page_file):
    exe = _chromium()
    if exe is None:
        if os.environ.get("TRAILERPLAN_REQUIRE_BROWSER"):
            pytest.fail("TRAILERPLAN_REQUIRE_BROWSER is set but no chromium is installed")
        pytest.skip("no Chromium found")
    from playwright.sync_api import sync_playwright

    path, audit = page_file
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=exe, args=CHROMIUM_FLAGS)
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        errors, requests = [], []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("request", lambda r: requests.append(r.url))
        page.goto(path.as_uri())
        page.wait_for_selector("body[data-state=ready]", timeout=20_000)
        rows = page.locator("#failures tr")
        assert rows.count() == len(audit.summary()["failures"]) == 5
        # One line per move on the map, one circle per first contact.
        assert page.locator("svg polyline").count() == 18
        assert page.locator("svg circle").count() == 3
        # Hostile names are text: no element made of them, no script run.
        assert HOSTILE in page.locator("#inputs").inner_text()
        assert page.locator("#side img, #side b").count() == 0 and page.title() != "pwned"
        rows.filter(has_text="edge:10").first.click()
        detail = page.locator("#detail").inner_text()
        assert "edge:10" in detail and "</script><b>pillar</b>" in detail
        assert page.locator("svg polyline").count() == 19  # the picked move drawn on top
        browser.close()
    assert errors == []  # a blocked inline script or style would be a CSP error here
    assert all(u.startswith(("file:", "data:")) for u in requests), requests
