"""Every route's real answers, valid against the response schema the service publishes.

schemathesis fuzzes requests but rarely reaches a stored plan, map or train;
here real ones are made first, so the success bodies of every route are
checked too, with jsonschema against ``/openapi.json`` (OpenAPI 3.1 schemas
are JSON Schema 2020-12).
"""

from __future__ import annotations

import httpx
import jsonschema
import pytest
from referencing import Registry, Resource
from referencing.jsonschema import DRAFT202012

from tests.scenes import TRACTOR, TRAILER_BODY, WALLED_GOAL, WALLED_ROOM, WALLED_START
from tests.service.server import Server

TRAIN = {
    "name": "two carts",
    "tractor": TRACTOR,
    "trailers": [{"hitch": "off_axle", "hitch_offset": 0.5, "link_length": 0.5, **TRAILER_BODY}] * 2,
}
ROOM = {"geojson": WALLED_ROOM}


@pytest.fixture(scope="module")
def api(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("responses"), workers=2).start()
    spec = httpx.get(srv.url + "/openapi.json", timeout=10).json()
    yield srv, spec
    srv.stop()


def check(spec: dict, method: str, template: str, r: httpx.Response) -> None:
    """Validate one answer against the schema declared for its route, status and media type."""
    op = spec["paths"][template][method]
    declared = op["responses"].get(str(r.status_code))
    assert declared is not None, f"{method.upper()} {template}: status {r.status_code} is not declared"
    media = r.headers.get("content-type", "").split(";")[0]
    content = declared.get("content", {})
    if r.status_code == 204:
        assert r.content == b""
        return
    assert media in content, f"{method.upper()} {template}: {media} not declared ({list(content)})"
    schema = content[media].get("schema")
    if media == "image/png":
        assert r.content.startswith(b"\x89PNG")
        return
    assert schema, f"{method.upper()} {template} {r.status_code}: no schema"
    root = Resource.from_contents(spec, default_specification=DRAFT202012)
    registry = Registry().with_resource("root", root)
    resolved = {"$ref": "root#/" + schema["$ref"].lstrip("#/")} if "$ref" in schema else schema
    jsonschema.Draft202012Validator(resolved, registry=registry).validate(r.json())


def test_every_route_answers_within_its_schema(api):
    srv, spec = api
    url = srv.url
    checks = 0

    def call(method: str, template: str, path: str, **kw) -> httpx.Response:
        nonlocal checks
        r = httpx.request(method, url + path, timeout=60, **kw)
        check(spec, method.lower(), template, r)
        checks += 1
        return r

    r = call("GET", "/health", "/health")
    assert r.status_code == 200
    train = call("POST", "/trains", "/trains", json=TRAIN)
    assert train.status_code == 201
    tid = train.json()["id"]
    call("GET", "/trains", "/trains")
    call("GET", "/trains/{train_id}", f"/trains/{tid}")
    stored = call("POST", "/maps", "/maps", json=WALLED_ROOM)
    assert stored.status_code == 201
    mid = stored.json()["id"]
    call("GET", "/maps", "/maps")
    call("GET", "/maps/{map_id}", f"/maps/{mid}")
    call("GET", "/maps/{map_id}", "/maps/nav2-depot")
    solved = call(
        "POST",
        "/plan",
        "/plan",
        json={
            "map": {"id": mid},
            "train": {"id": tid},
            "start": dict(zip(("x", "y", "yaw"), WALLED_START, strict=True)),
            "goal": {"x": 10.0, "y": 14.0, "yaw": 1.5708},
            "options": {"time_limit": 10},
        },
    )
    assert solved.json()["status"] == "solved"
    no_path = call(
        "POST",
        "/plan",
        "/plan",
        json={
            "map": ROOM,
            "train": TRAIN,
            "start": dict(zip(("x", "y", "yaw"), WALLED_START, strict=True)),
            "goal": dict(zip(("x", "y", "yaw"), WALLED_GOAL, strict=True)),
            "options": {"time_limit": 0.5},
        },
    )
    assert no_path.json()["status"] == "no_path"
    pid = solved.json()["id"]
    for template in ("/plans/{plan_id}", "/plans/{plan_id}/footprints.geojson", "/plans/{plan_id}/plan.png"):
        assert call("GET", template, template.replace("{plan_id}", pid)).status_code == 200
    for version in ("2.0.0", "2.1.0", "3.0.0"):
        r = call("GET", "/plans/{plan_id}/vda5050", f"/plans/{pid}/vda5050", params={"version": version})
        assert r.json()["version"] == version
    # A stored no-path plan draws too (the map and the start and goal, no path).
    assert call("GET", "/plans/{plan_id}", f"/plans/{no_path.json()['id']}").status_code == 200
    # Error answers are within the schema as well.
    assert call("GET", "/plans/{plan_id}", "/plans/nope").status_code == 404
    assert call("POST", "/plan", "/plan", json={"map": {"name": "x"}}).status_code == 422
    assert call("DELETE", "/maps/{map_id}", "/maps/nav2-depot").status_code == 403
    assert call("POST", "/trains", "/trains", json={"tractor": {}}).status_code == 422
    # And deleting answers 204, after which the object is gone.
    for template, ident in (("/plans/{plan_id}", pid), ("/maps/{map_id}", mid), ("/trains/{train_id}", tid)):
        path = template.split("{")[0] + ident
        assert call("DELETE", template, path).status_code == 204
        assert call("GET", template, path).status_code == 404
    assert checks == 27  # every call above was checked
