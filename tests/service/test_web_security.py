"""The pages and the API against a hostile web (issue 30), on a real server and a real Chromium.

Stored names reach the viewer and the batch report as text, never as HTML; every
page has a strict Content-Security-Policy; a request body is accepted only with
the content type its route declares, and a page of another site cannot post to
the service from the user's browser; and a server without an API key does not
listen beyond loopback unless told to.
"""

from __future__ import annotations

import http.server
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest
import yaml

from tests.scenes import WALLED_ROOM, WALLED_START
from tests.service.server import Server, free_port
from tests.service.test_hostile import PGM, YAML
from tests.service.test_viewer import Page

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

# Printable, at most 64 characters and without '/' (what a mission id may be).
IMG = "<img src=x onerror=document.body.setAttribute('data-xss','ran')>"
QUOTES = "\"'><svg onload=document.body.setAttribute('data-xss','quote')>"
# "<!--<script" puts the HTML parser in a <script>'s double-escaped state: a page that
# escapes only "</" in its inlined data loses every script after that block.
COMMENT = "<!--<script>x"
# Train names may hold '/' (mission ids may not): the classic way out of an inline script.
# A name that closes the script it is inlined in (names are at most 64 characters).
SCRIPT = "</script><script>document.body.dataset.xss='script'</script>"
HOSTILE = (IMG, QUOTES, COMMENT)
# A tractor alone: it plans in a moment.
_TRAIN = {
    "tractor": {"kind": "car", "min_turning_radius": 1.2, "front": 0.6, "rear": 0.2, "width": 0.6},
    "trailers": [],
}

# Tries to run script in a page the way an injection would; the page's CSP must stop both.
INJECT = """() => {
  document.body.insertAdjacentHTML('beforeend', '<img src=x onerror="document.body.dataset.csp=1">');
  const s = document.createElement('script');
  s.textContent = 'document.body.dataset.csp2 = 1';
  document.body.appendChild(s);
}"""
# Opens every tooltip on the report's map: hover-only ones are filled only when they open.
OPEN_TOOLTIPS = """() => {
  window.report.map.eachLayer(l => {
    if (!l.getTooltip || !l.getTooltip() || l.isTooltipOpen()) return;
    l.openTooltip(l.getLatLng ? l.getLatLng() : l.getBounds().getCenter());
  });
  return Array.from(document.querySelectorAll('.leaflet-tooltip')).map(t => t.textContent);
}"""


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("websec"), workers=2, max_body_bytes=2_000_000).start()
    yield srv
    srv.stop()


def _poll(url: str, until: set[str], timeout: float) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        doc = httpx.get(url, timeout=10).json()
        if doc["status"] in until:
            return doc
        time.sleep(0.3)
    raise AssertionError(f"{url} did not reach {until}: {doc}")


@pytest.fixture(scope="module")
def hostile_batch(server):
    """The example fleet (its missions cross) with hostile mission ids and a hostile train name."""
    assert all(len(i) <= 64 and i.isprintable() and "/" not in i for i in HOSTILE)
    assert len(SCRIPT) <= 64
    doc = yaml.safe_load((EXAMPLES / "fleet.yaml").read_text())
    train = {**yaml.safe_load((EXAMPLES / "tugger3.yaml").read_text()), "name": SCRIPT}
    doc["trains"] = {SCRIPT: train}
    for m, ident in zip(doc["missions"], HOSTILE, strict=True):
        m["id"], m["train"] = ident, SCRIPT
    r = httpx.post(server.url + "/batches", json=doc, timeout=30)
    assert r.status_code == 202, r.text
    batch = _poll(server.url + r.headers["location"], {"done", "failed"}, timeout=180)
    assert batch["status"] == "done", batch
    assert batch["summary"]["conflicts"], "the renamed example missions still cross"
    return batch


def _no_script_ran(page: Page) -> None:
    # An onerror fires once its image fails to load: give it the time.
    page.page.wait_for_timeout(500)
    marks = page.page.evaluate(
        "() => Array.from(document.querySelectorAll('[data-xss], [data-csp], [data-csp2]')).length"
    )
    assert marks == 0


def _csp(r: httpx.Response) -> dict[str, list[str]]:
    policy = r.headers["content-security-policy"]
    out = {}
    for part in policy.split(";"):
        words = part.split()
        if words:
            out[words[0]] = words[1:]
    return out


def _check_report_page(page: Page, ids: tuple[str, ...]) -> None:
    page.wait("ready")
    tips = page.page.evaluate(OPEN_TOOLTIPS)
    _no_script_ran(page)
    assert page.errors == []  # nothing in the report is refused by its own policy
    table = page.page.inner_text("#missions")
    labels = page.page.inner_text("#map")
    conflicts = page.page.inner_text("#conflicts")
    for ident in ids:
        assert ident in table and ident in labels, ident
        assert any(ident in t for t in tips), ident
    assert any(a in conflicts for a in ids)
    page.page.click("tr.mission")  # the first mission's panel names it
    assert page.page.inner_text("#mission-name") == ids[0]
    _no_script_ran(page)


def test_hostile_mission_ids_are_text_in_the_served_report(server, page, hostile_batch):
    url = f"{server.url}/batches/{hostile_batch['id']}/report.html"
    r = httpx.get(url, timeout=30)
    assert r.status_code == 200
    assert r.headers["x-content-type-options"] == "nosniff"
    policy = _csp(r)
    assert policy["default-src"] == ["'none'"] and policy["connect-src"] == ["'none'"]
    assert policy["frame-ancestors"] == ["'none'"]
    scripts = policy["script-src"]
    assert scripts and all(s.startswith("'sha256-") for s in scripts), scripts
    # The data block escapes every '<': no name comes through as markup, not even in JSON.
    for raw in (*HOSTILE, SCRIPT):
        assert raw not in r.text, raw
    page.page.goto(url)
    _check_report_page(page, HOSTILE)
    # The policy stops what escaping might miss: injected markup and scripts do not run.
    page.page.evaluate(INJECT)
    _no_script_ran(page)
    assert any("Content Security Policy" in e for e in page.errors), page.errors


def test_hostile_mission_ids_are_text_in_the_report_opened_offline(server, page, hostile_batch, tmp_path):
    # The same file saved and opened from disk: its <meta> policy allows its own scripts only.
    raw = httpx.get(f"{server.url}/batches/{hostile_batch['id']}/report.html", timeout=30).content
    report = tmp_path / "report.html"
    report.write_bytes(raw)
    page.page.goto(report.as_uri())
    _check_report_page(page, HOSTILE)
    assert set(page.requests) == {report.as_uri()}
    page.page.evaluate(INJECT)
    _no_script_ran(page)


def test_hostile_names_in_the_viewer_are_text(server, page):
    stored = httpx.post(server.url + "/maps", json={**WALLED_ROOM, "name": IMG}, timeout=60)
    assert stored.status_code == 201 and stored.json()["name"] == IMG
    train = httpx.post(server.url + "/trains", json={**_TRAIN, "name": SCRIPT}, timeout=30)
    assert train.status_code == 201 and train.json()["name"] == SCRIPT
    plan = httpx.post(
        server.url + "/plan",
        json={
            "map": {"id": stored.json()["id"]},
            "train": {"id": train.json()["id"]},
            "start": dict(zip(("x", "y", "yaw"), WALLED_START, strict=True)),
            "goal": {"x": 10.0, "y": 14.0, "yaw": 1.5708},
            "options": {"time_limit": 10},
        },
        timeout=60,
    )
    assert plan.status_code == 200, plan.text
    r = httpx.get(server.url + "/", timeout=10)
    assert r.headers["x-content-type-options"] == "nosniff"
    assert _csp(r)["script-src"] == ["'self'"]

    page.page.goto(server.url + "/")
    page.wait("ready")
    options = page.page.eval_on_selector_all(
        "#map-select option, #train-select option", "os => os.map(o => o.text)"
    )
    assert f"{IMG} (stored)" in options and any(o.startswith(SCRIPT) for o in options)
    listed = page.page.inner_text("#plan-list")
    assert IMG in listed and SCRIPT in listed
    _no_script_ran(page)
    # The stored plan opens on its hostile-named map with its hostile-named train.
    page.page.goto(f"{server.url}/?plan={plan.json()['id']}")
    page.wait("ready")
    assert page.page.input_value("#map-select") == stored.json()["id"]
    _no_script_ran(page)
    assert page.errors == []
    # A hostile plan id in the address comes back in the error as text.
    page.page.goto(f"{server.url}/?plan={IMG}")
    page.wait("error")
    assert IMG in page.page.inner_text("#error-box")
    _no_script_ran(page)
    page.page.evaluate(INJECT)
    _no_script_ran(page)


def _chunks():
    # Streamed, so the limit is found while reading (2.1 MB against the server's 2 MB).
    for _ in range(21):
        yield b"x" * 100_000


def test_every_answer_says_nosniff_and_every_page_has_a_policy(server, hostile_batch):
    u = server.url
    answers = {
        "health": httpx.get(u + "/health"),
        "viewer": httpx.get(u + "/"),
        "asset": httpx.get(u + "/static/viewer.js"),
        "list": httpx.get(u + "/maps"),
        "picture": httpx.get(u + "/maps/demo-warehouse/image.png"),
        "404": httpx.get(u + "/plans/nope"),
        "422": httpx.post(u + "/plan", json={}),
        "413": httpx.post(u + "/plan", content=_chunks(), headers={"content-type": "application/json"}),
        "report": httpx.get(f"{u}/batches/{hostile_batch['id']}/report.html"),
        "docs": httpx.get(u + "/docs"),
        "redoc": httpx.get(u + "/redoc"),
        "schema": httpx.get(u + "/openapi.json"),
    }
    for name, r in answers.items():
        assert r.headers.get("x-content-type-options") == "nosniff", name
        assert r.headers.get("referrer-policy") == "no-referrer", name
        assert r.headers.get("x-frame-options") == "DENY", name
        if r.headers.get("content-type", "").startswith("text/html"):
            policy = _csp(r)
            assert "'unsafe-inline'" not in policy["script-src"], name
            assert policy["frame-ancestors"] == ["'none'"] and policy["base-uri"] == ["'none'"], name
    assert answers["413"].status_code == 413 and answers["422"].status_code == 422


def test_the_api_docs_pages_render_offline_under_their_policy(server, page):
    # Every request off the server's origin is cut, as on an offline plant network: Swagger
    # UI and ReDoc must come from the server and draw the API, and the policy refuse nothing.
    outside: list[str] = []

    def cut(route) -> None:
        outside.append(route.request.url)
        route.abort()

    page.page.route(lambda url: not url.startswith(server.url), cut)
    drawn = {"/docs": ".opblock-summary-path[data-path='/plan']", "/redoc": "[data-section-id='tag/plans']"}
    for path, selector in drawn.items():
        page.errors.clear()
        r = httpx.get(server.url + path)
        assert "'unsafe-inline'" not in _csp(r)["script-src"], path
        assert all(s == "'self'" or s.startswith("'sha256-") for s in _csp(r)["script-src"]), path
        page.page.goto(server.url + path)
        page.page.wait_for_selector(selector, timeout=15_000)
        # ReDoc's own "API docs by Redocly" logo is the one thing off-site, refused by design.
        logo = "https://cdn.redoc.ly/redoc/logo-mini.svg"
        refused = [e for e in page.errors if "Content Security Policy" in e and logo not in e]
        assert refused == [], (path, refused)
        assert [e for e in page.errors if logo not in e] == [], (path, page.errors)
    assert outside == []
    assert httpx.get(server.url + "/static/docs/swagger-ui-bundle.js").status_code == 200
    assert httpx.get(server.url + "/static/viewer.js").status_code == 200  # /static still serves


def test_our_scripts_never_hand_text_to_the_browser_as_html():
    # The browser tests above try the names we know of; this keeps new code to the rule:
    # no HTML from strings, and every Leaflet tooltip or popup is given a DOM node.
    import re

    static = Path(__file__).resolve().parents[2] / "render" / "static"
    calls = 0
    for name in ("viewer.js", "draw.js", "report.js"):
        code = (static / name).read_text()
        for sink in ("innerHTML", "outerHTML", "insertAdjacentHTML", "document.write", "DOMParser"):
            assert sink not in code, (name, sink)
        for arg in re.findall(r"\.(?:bindTooltip|bindPopup|setContent|setTooltipContent)\(([^,)]*)", code):
            # draw.js defines the helper itself, so there it is plain text(...).
            assert arg.startswith("TP.text(") or (name == "draw.js" and arg.startswith("text(")), (name, arg)
            calls += 1
    assert calls >= 3  # the report's mission labels, shared floor and conflicts


# -- content types -------------------------------------------------------------------------


def _body_routes(server) -> list[tuple[str, str]]:
    """Every (method, path) of the published API that takes a request body."""
    spec = httpx.get(server.url + "/openapi.json", timeout=10).json()
    out = []
    for template, ops in spec["paths"].items():
        for method, op in ops.items():
            if "requestBody" in op:
                out.append((method.upper(), template.replace("{plan_id}", "some-plan")))
    return out


def _stored(server) -> tuple[int, ...]:
    u = server.url
    batches = server.data_dir / "batches"
    return (
        len(httpx.get(u + "/maps").json()["maps"]),
        len(httpx.get(u + "/trains").json()["trains"]),
        httpx.get(u + "/plans").json()["total"],
        len(list(batches.iterdir())) if batches.exists() else 0,
        httpx.get(u + "/health").json()["pool"]["in_flight"],
    )


def test_a_body_is_accepted_only_with_its_declared_content_type(server):
    routes = _body_routes(server)
    assert {p for _, p in routes} >= {"/plan", "/jobs", "/batches", "/maps", "/trains"}
    before = _stored(server)
    # A body each route would otherwise take: a real layout, train, plan and fleet.
    text = json.dumps({**WALLED_ROOM, **_TRAIN, "map": "demo-warehouse"})
    for method, path in routes:
        for ctype in ("text/plain", "text/plain;charset=UTF-8", "application/x-www-form-urlencoded", None):
            headers = {"content-type": ctype} if ctype else {}
            r = httpx.request(method, server.url + path, content=text, headers=headers, timeout=30)
            assert r.status_code == 415, (path, ctype, r.status_code, r.text[:200])
            detail = r.json()["detail"]
            assert detail["field"] == "Content-Type" and detail["request_id"], (path, detail)
            assert "application/json" in detail["message"], detail
    assert _stored(server) == before
    # The declared types go through, a charset and a GeoJSON type included.
    utf8 = {"content-type": "application/json; charset=utf-8"}
    ok = httpx.post(server.url + "/trains", content=json.dumps(_TRAIN), headers=utf8)
    assert ok.status_code == 201, ok.text
    geojson = {"content-type": "application/geo+json"}
    geo = httpx.post(server.url + "/maps", content=json.dumps(WALLED_ROOM), headers=geojson, timeout=60)
    assert geo.status_code == 201, geo.text
    for made in (f"/trains/{ok.json()['id']}", f"/maps/{geo.json()['id']}"):
        assert httpx.delete(server.url + made).status_code == 204


ROS_YAML = YAML.format(res="0.05", origin="[0, 0, 0]")

# The other site's page: three posts the browser sends without asking the server first.
ATTACKER = """<!doctype html><html><body><script>
const target = %s;
const layout = %s;
const pgm = new Uint8Array(%s);
window.done = Promise.allSettled([
  fetch(target + "/maps", {method: "POST", mode: "no-cors", body: JSON.stringify(layout)}),
  fetch(target + "/maps", {method: "POST", mode: "no-cors", body: new Blob([JSON.stringify(layout)])}),
  fetch(target + "/maps", {method: "POST", mode: "no-cors",
    body: new URLSearchParams({"x": JSON.stringify(layout)})}),
  (() => { const f = new FormData();
    f.append("yaml", new Blob([%s]), "m.yaml"); f.append("image", new Blob([pgm]), "m.pgm");
    f.append("name", "csrf");
    return fetch(target + "/maps", {method: "POST", mode: "no-cors", body: f}); })(),
]).then(() => "sent");
</script></body></html>"""


def test_a_page_of_another_site_cannot_store_a_map(server, page):
    # The multipart upload is a valid map: sent by a client that is not a browser, it is stored.
    files = {"yaml": ("m.yaml", ROS_YAML.encode()), "image": ("m.pgm", PGM)}
    r = httpx.post(server.url + "/maps", files=files, timeout=30)
    assert r.status_code == 201, r.text
    assert httpx.delete(server.url + f"/maps/{r.json()['id']}").status_code == 204
    before = _stored(server)
    html = ATTACKER % (
        json.dumps(server.url),
        json.dumps({**WALLED_ROOM, "name": "csrf"}),
        json.dumps(list(PGM)),
        json.dumps(ROS_YAML),
    )
    answers: list[int] = []

    class Attacker(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            body = html.encode()
            self.send_response(200)
            self.send_header("content-type", "text/html")
            self.send_header("content-length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args: object) -> None:
            pass

    site = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Attacker)
    threading.Thread(target=site.serve_forever, daemon=True).start()
    try:
        # The browser sees the answers even though the page may not read them.
        page.page.on("response", lambda a: answers.append(a.status) if a.url.startswith(server.url) else None)
        # "localhost" is another site than "127.0.0.1", as any web page is.
        page.page.goto(f"http://localhost:{site.server_address[1]}/")
        assert page.page.evaluate("() => window.done") == "sent"
    finally:
        site.shutdown()
        site.server_close()
    # Three bodies of a type no route declares; the multipart upload, marked cross-site.
    assert sorted(answers) == [403, 415, 415, 415], answers
    assert _stored(server) == before
    names = [m["name"] for m in httpx.get(server.url + "/maps").json()["maps"]]
    assert "csrf" not in names


# -- binding ---------------------------------------------------------------------------------


def _serve(tmp_path: Path, *args: str, **env: str) -> subprocess.CompletedProcess:
    import os

    clean = {k: v for k, v in os.environ.items() if not k.startswith("TRAILERPLAN_")}
    cmd = [sys.executable, "-m", "trailerplan.cli", "serve", "--data-dir", str(tmp_path), "--workers", "1"]
    return subprocess.run(
        [*cmd, *args],
        env={**clean, **env},
        capture_output=True,
        text=True,
        timeout=30,
    )


@pytest.mark.parametrize(
    "args,env",
    [
        pytest.param(["--host", "0.0.0.0"], {}, id="all-ipv4"),
        pytest.param(["--host", "::"], {}, id="all-ipv6"),
        pytest.param([], {"TRAILERPLAN_HOST": "192.0.2.1"}, id="address-from-env"),
        pytest.param(["--host", "plant-server.example"], {}, id="a-name"),
        pytest.param(["--host", "192.0.2.1"], {}, id="an-address"),
    ],
)
def test_without_a_key_the_server_refuses_a_non_loopback_host(tmp_path, args, env):
    port = str(free_port())
    done = _serve(tmp_path, *args, "--port", port, **env)
    assert done.returncode == 2, (done.returncode, done.stderr[-500:])
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert "API key" in lines[0] and "--insecure-no-key" in lines[0], lines[0]
    assert not (tmp_path / "trailerplan.db").exists()  # refused before anything started


def test_with_a_key_it_listens_beyond_loopback(tmp_path):
    srv = Server(tmp_path, workers=1, args=["--host", "0.0.0.0"], api_key="s3cret").start()
    try:
        assert httpx.get(srv.url + "/health", timeout=10).status_code == 200
        assert httpx.get(srv.url + "/maps", timeout=10).status_code == 401
    finally:
        srv.stop()


@pytest.mark.parametrize(
    "args,env",
    [
        pytest.param(["--insecure-no-key"], {}, id="flag"),
        pytest.param([], {"TRAILERPLAN_ALLOW_UNAUTHENTICATED": "1"}, id="setting"),
    ],
)
def test_told_so_it_serves_beyond_loopback_without_a_key(tmp_path, args, env):
    # 192.0.2.1 (TEST-NET-1) is no address of this machine: the server gets past the check,
    # starts, and fails only to bind. Nothing is ever open to the network, even for a moment.
    done = _serve(tmp_path, "--host", "192.0.2.1", "--port", str(free_port()), *args, **env)
    assert "no API key is set" not in done.stderr
    assert "Started server process" in done.stderr and "192.0.2.1" in done.stderr, done.stderr[-800:]


def test_on_localhost_it_serves_without_a_key(tmp_path):
    srv = Server(tmp_path, workers=1, args=["--host", "localhost"]).start()
    try:
        assert httpx.get(srv.url + "/maps", timeout=10).status_code == 200
    finally:
        srv.stop()
