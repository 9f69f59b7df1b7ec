"""Hostile input against a real server: every answer is a clear JSON 4xx naming the field, never a 500."""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import threading
import time
from collections.abc import Iterator

import httpx
import pytest

from tests.scenes import HOPELESS_GOAL, TRACTOR, TRAILER_BODY, WALLED_ROOM, WALLED_START
from tests.service.server import Server

TRAIN = {
    "tractor": TRACTOR,
    "trailers": [{"hitch": "off_axle", "hitch_offset": 0.5, "link_length": 0.5, **TRAILER_BODY}] * 2,
}


def body(**over) -> dict:
    doc = {
        "map": {"name": "demo-warehouse"},
        "train": TRAIN,
        "start": {"x": 6, "y": 4, "yaw": 0},
        "goal": {"x": 19.75, "y": 19.5, "yaw": 1.5708},
        "options": {"time_limit": 3},
    }
    doc.update(over)
    return doc


def _warm(srv: Server) -> None:
    """Wait until a worker answers: /health is up before the workers have warmed up."""
    r = httpx.post(srv.url + "/maps", files={"yaml": ("m.yaml", b"[]"), "image": ("m.pgm", b"")}, timeout=120)
    assert r.status_code == 422 and "must be a YAML mapping" in r.text


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("hostile"), workers=2, max_body_bytes=2_000_000).start()
    _warm(srv)
    yield srv
    srv.stop()


def _fields(r: httpx.Response) -> list[str | None]:
    detail = r.json()["detail"]
    items = detail if isinstance(detail, list) else [detail]
    for item in items:
        assert set(item) >= {"field", "message", "request_id"}, item
        assert "Traceback" not in item["message"] and "/tmp/" not in item["message"]
    return [i["field"] for i in items]


RAW_PLAN_CASES = [
    # (description, raw JSON text, field expected in the answer)
    ("goal yaw 1e308", json.dumps(body(goal={"x": 19.75, "y": 19.5, "yaw": 1e308})), "goal.yaw"),
    ("goal yaw 90 (degrees)", json.dumps(body(goal={"x": 19.75, "y": 19.5, "yaw": 90})), "goal.yaw"),
    ("NaN start", json.dumps(body()).replace('"x": 6', '"x": NaN'), "start.x"),
    ("Infinity goal", json.dumps(body()).replace('"y": 19.5', '"y": Infinity'), "goal.y"),
    (
        "1e400 option",
        json.dumps(body()).replace('"time_limit": 3', '"time_limit": 1e400'),
        "options.time_limit",
    ),
    ("time limit over the maximum", json.dumps(body(options={"time_limit": 3000})), "options.time_limit"),
    (
        "300-digit train length",
        json.dumps(body()).replace('"link_length": 0.5', '"link_length": ' + "9" * 300, 1),
        "trailers[0].link_length",
    ),
    (
        "size 1e308",
        json.dumps(body(train={**TRAIN, "tractor": {**TRACTOR, "width": 1e308}})),
        "tractor.width",
    ),
    ("start far off the map", json.dumps(body(start={"x": 1e300, "y": 4, "yaw": 0})), "start.x"),
    ("lone surrogate name", json.dumps(body(train={**TRAIN, "name": "\ud800"})), "name"),
    (
        "10,000 trailers",
        json.dumps(body(train={**TRAIN, "trailers": TRAIN["trailers"][:1] * 10_000})),
        "trailers",
    ),
    ("a 1 MB name", json.dumps(body(train={**TRAIN, "name": "n" * 1_000_000})), "name"),
    ("clearance 5 m", json.dumps(body(options={"clearance_m": 5})), "options.clearance_m"),
    ("unknown planner", json.dumps(body(options={"planner": "astar"})), "options.planner"),
]


@pytest.mark.parametrize("case,raw,field", RAW_PLAN_CASES, ids=[c[0] for c in RAW_PLAN_CASES])
def test_plan_rejects_hostile_input(server, case, raw, field):
    r = httpx.post(
        server.url + "/plan", content=raw, headers={"content-type": "application/json"}, timeout=60
    )
    assert r.status_code == 422, (case, r.status_code, r.text[:300])
    fields = _fields(r)
    assert any(f is not None and f.endswith(field) for f in fields), (case, fields)


def _geojson_upload(server, raw: str) -> httpx.Response:
    return httpx.post(
        server.url + "/maps", content=raw, headers={"content-type": "application/json"}, timeout=60
    )


@pytest.mark.parametrize(
    "case,raw",
    [
        ("100,000-deep nesting", "[" * 100_000 + "]" * 100_000),
        ("5,000-digit integer", '{"type": "FeatureCollection", "features": [], "n": ' + "9" * 5000 + "}"),
        (
            "coordinates near 1e308",
            json.dumps(
                {
                    "type": "FeatureCollection",
                    "features": [
                        {
                            "type": "Feature",
                            "properties": {},
                            "geometry": {
                                "type": "Polygon",
                                "coordinates": [[[0, 0], [1e308, 0], [1e308, 1e308], [0, 1e308], [0, 0]]],
                            },
                        }
                    ],
                }
            ),
        ),
        ("not JSON", "{not json"),
        (
            "110,000 vertices",
            json.dumps(
                {
                    "type": "FeatureCollection",
                    "features": [
                        {
                            "type": "Feature",
                            "properties": {},
                            "geometry": {
                                "type": "Polygon",
                                "coordinates": [[[i, i % 2] for i in range(110_000)] + [[0, 0]]],
                            },
                        }
                    ],
                }
            ),
        ),
    ],
)
def test_map_upload_rejects_hostile_json(server, case, raw):
    r = _geojson_upload(server, raw)
    assert r.status_code == 422, (case, r.status_code, r.text[:300])
    assert _fields(r)[0] is not None


def _ros_upload(
    server, yaml_text: str, image: bytes, filename: str = "m.pgm", timeout: float = 60
) -> httpx.Response:
    return httpx.post(
        server.url + "/maps",
        files={"yaml": ("m.yaml", yaml_text.encode()), "image": (filename, image)},
        timeout=timeout,
    )


PGM = b"P5\n4 4\n255\n" + bytes([254] * 16)
YAML = (
    "image: m.pgm\nresolution: {res}\norigin: {origin}\n"
    "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
)


@pytest.mark.parametrize(
    "case,yaml_text,image,field",
    [
        ("resolution 1e300", YAML.format(res="1.0e+300", origin="[0, 0, 0]"), PGM, "resolution"),
        ("origin 1e308", YAML.format(res="0.05", origin="[1e308, -1e308, 0]"), PGM, "origin"),
        ("resolution of 300 digits", YAML.format(res="9" * 300, origin="[0, 0, 0]"), PGM, "resolution"),
        ("5000-digit origin", YAML.format(res="0.05", origin="[" + "9" * 5000 + ", 0, 0]"), PGM, None),
        ("100 kB of YAML", YAML.format(res="0.05", origin="[0, 0, 0]") + "#" * 100_000 + "\n", PGM, "yaml"),
        (
            "PGM bomb 100000x100000",
            YAML.format(res="0.05", origin="[0, 0, 0]"),
            b"P5\n100000 100000\n255\n",
            "image",
        ),
    ],
)
def test_ros_upload_rejects_hostile_maps(server, case, yaml_text, image, field):
    r = _ros_upload(server, yaml_text, image)
    assert r.status_code == 422, (case, r.status_code, r.text[:300])
    if field is not None:
        assert _fields(r)[0] == field, (case, r.json())
    assert "/tmp" not in r.text


def test_png_bomb_is_refused_from_its_header(server):
    import io

    from PIL import Image

    # A 20000 x 20000 PNG of one colour compresses to a few hundred kB.
    buf = io.BytesIO()
    Image.new("L", (20000, 20000), 254).save(buf, format="PNG", compress_level=9)
    assert len(buf.getvalue()) < 1_000_000  # the declared size, not the byte count, sets the cost
    r = _ros_upload(server, YAML.format(res="0.05", origin="[0, 0, 0]"), buf.getvalue(), "m.png")
    assert r.status_code == 422 and _fields(r)[0] == "image"


def _laughs(levels: int = 8) -> str:
    """A list whose last item is 9 ** levels leaves, in a few hundred bytes of YAML aliases."""
    names = "abcdefghij"
    items = ["&a [" + ",".join(["lol"] * 9) + "]"]
    items += [f"&{names[k]} [" + ",".join([f"*{names[k - 1]}"] * 9) + "]" for k in range(1, levels)]
    return "[" + ",".join(items) + "]"


@pytest.mark.parametrize("field", ["mode", "negate"])
def test_billion_laughs_map_yaml_is_refused_at_once(server, field):
    # Before: the message's repr expanded 43 million leaves (64-97 s and 3-4 GB in `mode`).
    text = YAML.format(res="0.05", origin="[0, 0, 0]").replace("negate: 0\n", "") + f"{field}: {_laughs()}\n"
    assert len(text) < 400
    t0 = time.monotonic()
    r = _ros_upload(server, text, PGM, timeout=10)
    assert r.status_code == 422 and time.monotonic() - t0 < 2, (r.status_code, r.text[:300])
    detail = r.json()["detail"]
    assert detail["message"] == "yaml: its YAML aliases (*name) expand it to over 200000 values"
    assert len(r.content) < 500 and "lol" not in r.text


def _png(w: int, h: int, rows: list[bytes]) -> bytes:
    """An 8-bit grey PNG of the given filtered rows (each with its filter byte), in one zlib stream."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    z = zlib.compressobj(9)
    data = b"".join(z.compress(r) for r in rows) + z.flush()
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", data) + chunk(b"IEND", b"")


def _checkerboard(n: int) -> bytes:
    a, b = b"\0" + bytes([0, 254] * (n // 2)), b"\0" + bytes([254, 0] * (n // 2))
    return _png(n, n, [a if r % 2 else b for r in range(n)])


@contextlib.contextmanager
def _health_watch(server) -> Iterator[list[float]]:
    """Poll /health every 50 ms while the block runs; yields the latencies."""
    latencies: list[float] = []
    done = threading.Event()

    def poll() -> None:
        with httpx.Client(timeout=5) as c:
            while not done.is_set():
                t0 = time.perf_counter()
                c.get(server.url + "/health")
                latencies.append(time.perf_counter() - t0)
                time.sleep(0.05)

    t = threading.Thread(target=poll)
    t.start()
    try:
        yield latencies
    finally:
        done.set()
        t.join()


def test_checkerboard_png_bombs_are_refused_from_the_header_and_planning_goes_on(server):
    # 42 kB declaring 6000 x 6000. Before: 45-61 s then a MemoryError per upload, and two
    # of them took both workers, so no plan was answered meanwhile.
    png = _checkerboard(6000)
    assert len(png) < 50_000
    yaml_text = YAML.format(res="0.05", origin="[0, 0, 0]")
    with _health_watch(server) as latencies:
        for _ in range(2):
            t0 = time.monotonic()
            r = _ros_upload(server, yaml_text, png, "m.png", timeout=10)
            assert r.status_code == 422 and time.monotonic() - t0 < 2, (r.status_code, r.text[:300])
            assert r.json()["detail"]["field"] == "image"
            assert (
                "has 6000 x 6000 = 36000000 cells, over the limit of 10000000"
                in r.json()["detail"]["message"]
            )
        t0 = time.monotonic()
        r = httpx.post(server.url + "/plan", json=body(options={"time_limit": 2}), timeout=30)
        assert r.status_code == 200 and r.json()["status"] == "solved"
        assert time.monotonic() - t0 < 10
    assert len(latencies) >= 2 and max(latencies) < 0.2, latencies


@pytest.mark.parametrize(
    ("side", "message"),
    [(6000, "over the limit of 10000000"), (3000, "is truncated: its data holds 1 of the 3000 rows")],
)
def test_png_carrying_one_row_is_refused_naming_image(server, side, message):
    # Before: accepted (201) as a map of 36 million cells, all but one row black.
    png = _png(side, side, [b"\0" + bytes([254] * side)])
    r = _ros_upload(server, YAML.format(res="0.05", origin="[0, 0, 0]"), png, "m.png", timeout=10)
    assert r.status_code == 422, (r.status_code, r.text[:300])
    assert r.json()["detail"]["field"] == "image" and message in r.json()["detail"]["message"]


@pytest.mark.parametrize("filename", ["..", "x" * 300, "a\x00b.pgm", "../../etc/passwd"])
def test_odd_image_filenames_are_harmless(server, filename):
    # The image is valid whatever its name: the name is replaced, never used as a path.
    r = _ros_upload(server, YAML.format(res="0.05", origin="[0, 0, 0]"), PGM, filename)
    assert r.status_code == 201, (filename, r.status_code, r.text[:200])
    assert r.json()["size_cells"] == {"width": 4, "height": 4}
    assert httpx.delete(server.url + f"/maps/{r.json()['id']}", timeout=10).status_code == 204


def test_chunked_body_over_the_limit_is_413(server):
    def chunks():
        for _ in range(30):
            yield b"x" * 100_000

    r = httpx.post(
        server.url + "/plan", content=chunks(), headers={"content-type": "application/json"}, timeout=30
    )
    assert r.status_code == 413
    assert r.json()["detail"]["field"] == "body"


def test_a_bad_request_does_not_harm_the_next(server):
    for _, raw, _ in RAW_PLAN_CASES[:4]:
        httpx.post(
            server.url + "/plan", content=raw, headers={"content-type": "application/json"}, timeout=60
        )
    r = httpx.post(server.url + "/plan", json=body(), timeout=60)
    assert r.status_code == 200 and r.json()["status"] == "solved"
    ident = r.json()["id"]
    assert httpx.delete(server.url + f"/plans/{ident}", timeout=10).status_code == 204
    assert httpx.get(server.url + f"/plans/{ident}", timeout=10).status_code == 404


def test_empty_api_key_is_refused_at_start(tmp_path):
    srv = Server(tmp_path, workers=1, api_key="")
    with pytest.raises(RuntimeError, match="empty"):
        srv.start()
    srv.stop()


def test_killed_worker_gives_json_503_and_the_pool_recovers(tmp_path):
    srv = Server(tmp_path, workers=1).start()
    try:
        pids = httpx.get(srv.url + "/health", timeout=5).json()["pool"]["worker_pids"]
        assert len(pids) == 1
        # An unreachable goal keeps the one worker busy for the whole time limit.
        hopeless = body(
            map={"geojson": WALLED_ROOM},
            start=dict(zip(("x", "y", "yaw"), WALLED_START, strict=True)),
            goal=HOPELESS_GOAL,
            options={"time_limit": 30},
        )
        answer: dict = {}

        def post() -> None:
            answer["r"] = httpx.post(srv.url + "/plan", json=hopeless, timeout=60)

        t = threading.Thread(target=post)
        t.start()
        time.sleep(2.0)
        os.kill(pids[0], signal.SIGKILL)
        t.join(timeout=30)
        r = answer["r"]
        assert r.status_code == 503 and r.headers["retry-after"]
        assert r.json()["detail"]["message"].startswith("the planning worker died")
        t0 = time.monotonic()
        r = httpx.post(srv.url + "/plan", json=body(), timeout=60)
        assert r.status_code == 200 and r.json()["status"] == "solved"
        assert time.monotonic() - t0 < 10
        health = httpx.get(srv.url + "/health", timeout=5).json()
        assert health["pool"]["state"] == "ok" and health["pool"]["restarts"] == 1
        assert health["pool"]["worker_pids"] != pids
    finally:
        srv.stop()


def test_nothing_outlives_a_killed_server(tmp_path):
    # The workers and multiprocessing's resource tracker: every process the server started,
    # counted by its session. (No manager any more: cancels and progress go over the
    # workers' own pipes.)
    srv = Server(tmp_path, workers=2).start()
    pids = httpx.get(srv.url + "/health", timeout=5).json()["pool"]["worker_pids"]
    assert len(pids) == 2
    assert srv.proc is not None
    started = srv.leftovers(wait_s=0)
    assert len(started) >= 4, started  # server, 2 workers, resource tracker
    os.kill(srv.proc.pid, signal.SIGKILL)  # the server alone, not its process group
    srv.proc.wait(timeout=10)
    left = srv.leftovers(wait_s=10)
    if left:
        os.killpg(srv.proc.pid, signal.SIGKILL)  # do not leak them into later tests
    assert left == []


def _square_layout(side: float) -> dict:
    return {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {"role": "boundary"},
                "geometry": {
                    "type": "Polygon",
                    "coordinates": [[[0, 0], [side, 0], [side, side], [0, side], [0, 0]]],
                },
            }
        ],
    }


def test_large_layout_upload_does_not_block_health(server):
    # 120 m square: 5.8 million cells to rasterise, about 1.5 s of CPU, all in a worker.
    with _health_watch(server) as latencies:
        t0 = time.perf_counter()
        r = httpx.post(server.url + "/maps", json=_square_layout(120), timeout=120)
        upload_s = time.perf_counter() - t0
    assert r.status_code == 201, r.text[:300]
    assert r.json()["size_cells"] == {"width": 2400, "height": 2400}  # 120 m / 0.05 m
    assert (
        upload_s > 0.5 and len(latencies) >= 5
    )  # the upload was real work, and health was polled through it
    assert max(latencies) < 0.2, max(latencies)


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:")) / 1024


def test_an_upload_over_its_cpu_budget_is_a_422_and_the_worker_serves_on(tmp_path):
    srv = Server(tmp_path, workers=1, upload_cpu_s=0.3).start()
    try:
        _warm(srv)
        pids = httpx.get(srv.url + "/health", timeout=5).json()["pool"]["worker_pids"]
        before = _rss_mb(pids[0])
        from PIL import Image

        scan = io.BytesIO()
        Image.new("L", (3000, 3000), 254).save(scan, format="PNG")  # 9 million free cells
        uploads = [
            # (what, how it is sent, the field named): each needs over a second of CPU
            ("layout", lambda: httpx.post(srv.url + "/maps", json=_square_layout(120), timeout=60), "body"),
            (
                "scan",
                lambda: _ros_upload(
                    srv, YAML.format(res="0.05", origin="[0, 0, 0]"), scan.getvalue(), "m.png"
                ),
                "image",
            ),
        ]
        with _health_watch(srv) as latencies:
            for what, send, field in uploads:
                t0 = time.monotonic()
                r = send()
                assert r.status_code == 422, (what, r.status_code, r.text[:300])
                assert time.monotonic() - t0 < 3, what
                detail = r.json()["detail"]
                assert detail["field"] == field, (what, detail)
                assert (
                    "needs more than the 0.3 s of CPU an upload may use (TRAILERPLAN_UPLOAD_CPU_S)"
                    in detail["message"]
                ), (what, detail)
        assert max(latencies) < 0.2, latencies
        # The worker was not replaced, and holds no more than it did before.
        health = httpx.get(srv.url + "/health", timeout=5).json()["pool"]
        assert health["worker_pids"] == pids and health["restarts"] == 0 and health["state"] == "ok"
        assert _rss_mb(pids[0]) < before + 150, (before, _rss_mb(pids[0]))
        r = httpx.post(srv.url + "/plan", json=body(), timeout=60)
        assert r.status_code == 200 and r.json()["status"] == "solved"
        # A small upload fits the budget.
        r = _ros_upload(srv, YAML.format(res="0.05", origin="[0, 0, 0]"), PGM)
        assert r.status_code == 201, r.text[:300]
    finally:
        srv.stop()


def test_default_time_limit_is_capped_and_a_larger_one_refused(tmp_path):
    srv = Server(tmp_path, workers=1, max_time_limit=0.5).start()
    try:
        hopeless = body(
            map={"geojson": WALLED_ROOM},
            start=dict(zip(("x", "y", "yaw"), WALLED_START, strict=True)),
            goal=HOPELESS_GOAL,
        )
        hopeless.pop("options")
        # No limit given: the server's default (5 s) is cut to its maximum, 0.5 s.
        r = httpx.post(srv.url + "/plan", json=hopeless, timeout=60)
        assert r.status_code == 200 and r.json()["status"] == "no_path"
        assert r.json()["inputs"]["options"]["time_limit"] == 0.5
        assert r.json()["reason"].startswith("no path within the time limit of 0.5 s")
        r = httpx.post(srv.url + "/plan", json={**hopeless, "options": {"time_limit": 1.0}}, timeout=60)
        assert r.status_code == 422
        assert r.json()["detail"]["field"] == "options.time_limit" and "0.5" in r.json()["detail"]["message"]
    finally:
        srv.stop()


def test_docs_can_be_put_behind_the_key(tmp_path):
    srv = Server(tmp_path, workers=1, api_key="s3cret", docs_require_key="true").start()
    try:
        assert httpx.get(srv.url + "/openapi.json", timeout=10).status_code == 401
        r = httpx.get(srv.url + "/openapi.json", headers={"x-api-key": "s3cret"}, timeout=10)
        assert r.status_code == 200 and "/plan" in r.json()["paths"]
        assert httpx.get(srv.url + "/docs", timeout=10).status_code == 404
        assert httpx.get(srv.url + "/maps", headers={"x-api-key": "wrong"}, timeout=10).status_code == 401
        assert httpx.get(srv.url + "/health", timeout=10).status_code == 200  # never behind the key
    finally:
        srv.stop()
    # Without the setting the documentation stays open, even with a key.
    srv = Server(tmp_path, workers=1, api_key="s3cret").start()
    try:
        assert httpx.get(srv.url + "/openapi.json", timeout=10).status_code == 200
        assert httpx.get(srv.url + "/docs", timeout=10).status_code == 200
    finally:
        srv.stop()


def _stored_plans(data_dir) -> int:
    import sqlite3

    with sqlite3.connect(data_dir / "trailerplan.db") as db:
        return int(db.execute("SELECT COUNT(*) FROM plans").fetchone()[0])


def test_a_cancelled_plan_is_not_stored(tmp_path):
    srv = Server(tmp_path, workers=1).start()
    try:
        hopeless = body(
            map={"geojson": WALLED_ROOM},
            start=dict(zip(("x", "y", "yaw"), WALLED_START, strict=True)),
            goal=HOPELESS_GOAL,
            options={"time_limit": 20},
        )
        with pytest.raises(httpx.ReadTimeout):
            httpx.post(srv.url + "/plan", json=hopeless, timeout=1.5)  # hang up mid-search
        deadline = time.monotonic() + 10
        while (
            httpx.get(srv.url + "/health", timeout=5).json()["pool"]["in_flight"]
            and time.monotonic() < deadline
        ):
            time.sleep(0.1)
        assert httpx.get(srv.url + "/health", timeout=5).json()["pool"]["in_flight"] == 0
        assert _stored_plans(tmp_path) == 0
        assert httpx.post(srv.url + "/plan", json=body(), timeout=60).status_code == 200
        assert _stored_plans(tmp_path) == 1
    finally:
        srv.stop()


def test_plan_retention_keeps_the_newest(tmp_path):
    srv = Server(tmp_path, workers=1, plan_retention=2).start()
    try:
        ids = [httpx.post(srv.url + "/plan", json=body(), timeout=60).json()["id"] for _ in range(3)]
        assert _stored_plans(tmp_path) == 2
        assert httpx.get(srv.url + f"/plans/{ids[0]}", timeout=10).status_code == 404
        assert all(httpx.get(srv.url + f"/plans/{i}", timeout=10).status_code == 200 for i in ids[1:])
    finally:
        srv.stop()


def test_a_request_over_the_memory_cap_is_a_422_and_the_worker_lives_on(tmp_path):
    # A 316 m layout needs about 2.2 GB to rasterise (measured); the cap here is 1 GiB. The
    # cell and CPU limits are raised so that memory is what stops it.
    srv = Server(
        tmp_path, workers=1, worker_memory_mb=1024, max_map_cells=40_000_000, upload_cpu_s=120
    ).start()
    try:
        pids = httpx.get(srv.url + "/health", timeout=5).json()["pool"]["worker_pids"]
        r = httpx.post(srv.url + "/maps", json=_square_layout(316), timeout=120)
        assert r.status_code == 422 and r.json()["detail"]["field"] == "body"
        assert r.json()["detail"]["message"] == (
            "body: decoding and checking this map needs more memory than a worker may use "
            "(1024 MiB: TRAILERPLAN_WORKER_MEMORY_MB)"
        )
        assert httpx.post(srv.url + "/plan", json=body(), timeout=60).json()["status"] == "solved"
        health = httpx.get(srv.url + "/health", timeout=5).json()["pool"]
        assert health["worker_pids"] == pids and health["restarts"] == 0
    finally:
        srv.stop()
