"""VDA 5050 orders: official schemas, NURBS within 0.02 m of the plan, the train inside the corridors."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import shapely

from tests.scenes import benchmark_train
from trailerplan.kinematics.geometry import body_corners
from trailerplan.maps.bundled import load_map
from trailerplan.planner.document import plan_to_dict
from trailerplan.planner.plan import plan
from trailerplan.planner.problem import Goal, PlanOptions, Start
from trailerplan.vda5050.actions import cancel_order
from trailerplan.vda5050.orders import FIT_TOLERANCE, VERSIONS, load_schema, order_from_plan

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def basis(i: int, k: int, u: float, t: list[float]) -> float:
    """Cox-de Boor recursion, with the last knot span closed at u = 1."""
    if k == 0:
        if t[i] <= u < t[i + 1] or (u == t[-1] and t[i] < t[i + 1] == t[-1]):
            return 1.0
        return 0.0
    out = 0.0
    if t[i + k] > t[i]:
        out += (u - t[i]) / (t[i + k] - t[i]) * basis(i, k - 1, u, t)
    if t[i + k + 1] > t[i + 1]:
        out += (t[i + k + 1] - u) / (t[i + k + 1] - t[i + 1]) * basis(i + 1, k - 1, u, t)
    return out


def evaluate(traj: dict, u: float) -> np.ndarray:
    """A point of a rational NURBS curve (weights default to 1)."""
    p = traj.get("degree", 1)
    t = traj["knotVector"]
    pts = traj["controlPoints"]
    num = np.zeros(2)
    den = 0.0
    for i, c in enumerate(pts):
        b = basis(i, p, u, t) * c.get("weight", 1.0)
        num += b * np.array([c["x"], c["y"]])
        den += b
    return num / den


def test_evaluator_on_known_curves():
    # A quarter of the unit circle is a rational quadratic NURBS.
    w = math.sqrt(2) / 2
    arc = {
        "degree": 2,
        "knotVector": [0, 0, 0, 1, 1, 1],
        "controlPoints": [
            {"x": 1, "y": 0, "weight": 1},
            {"x": 1, "y": 1, "weight": w},
            {"x": 0, "y": 1, "weight": 1},
        ],
    }
    for u in np.linspace(0, 1, 21):
        assert np.hypot(*evaluate(arc, u)) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(evaluate(arc, 0.0), [1, 0])
    np.testing.assert_allclose(evaluate(arc, 1.0), [0, 1], atol=1e-12)
    line = {"degree": 1, "knotVector": [0, 0, 1, 1], "controlPoints": [{"x": 0, "y": 0}, {"x": 4, "y": 2}]}
    np.testing.assert_allclose(evaluate(line, 0.25), [1, 0.5])


@pytest.fixture(scope="module")
def plan_doc(geometry_cache):
    result = plan(
        load_map("nav2-warehouse"),
        benchmark_train(),
        Start(6.0, -23.3, 0.0),
        Goal(-5.5, -8.0, math.pi / 2, straight_train=True),
        PlanOptions(seed=5),
        cache=geometry_cache,
    )
    assert result.solved
    return plan_to_dict(result), result


@pytest.mark.parametrize("version", VERSIONS)
def test_orders_validate_against_official_schemas(plan_doc, version):
    order = order_from_plan(plan_doc[0], version, order_id="o-1")
    jsonschema.validate(order, load_schema(version))
    assert order["version"] == version
    assert len(order["nodes"]) == len(order["edges"]) + 1 >= 2
    assert [n["sequenceId"] for n in order["nodes"]] == list(range(0, 2 * len(order["nodes"]), 2))
    last = order["nodes"][-1]["nodePosition"]
    assert math.hypot(last["x"] + 5.5, last["y"] + 8.0) <= 0.3


def test_every_edge_stays_within_tolerance_of_the_plan(plan_doc):
    doc, _ = plan_doc
    order = order_from_plan(doc, "2.1.0")
    tractor = np.asarray(doc["poses"])[:, 0, :2]
    planned = shapely.LineString(tractor)
    curve_pts = []
    for e in order["edges"]:
        pts = np.array([evaluate(e["trajectory"], u) for u in np.linspace(0, 1, 200)])
        curve_pts.append(pts)
        # The curve stays near the planned path...
        assert shapely.distance(planned, shapely.points(pts)).max() <= FIT_TOLERANCE
        start = next(n for n in order["nodes"] if n["nodeId"] == e["startNodeId"])["nodePosition"]
        np.testing.assert_allclose(pts[0], [start["x"], start["y"]], atol=1e-5)
        seg_len = float(np.hypot(*np.diff(pts, axis=0).T).sum())
        assert seg_len == pytest.approx(e["length"], rel=0.01, abs=0.01)
    # ... and the planned path stays near the curves.
    curves = shapely.MultiLineString([c for c in curve_pts if len(c) > 1])
    assert shapely.distance(curves, shapely.points(tractor)).max() <= FIT_TOLERANCE


def test_train_footprint_lies_within_the_corridors(plan_doc):
    doc, result = plan_doc
    order = order_from_plan(doc, "2.1.0")
    tractor = np.asarray(doc["poses"])[:, 0]
    s = np.asarray(doc["s"])
    bands = []
    for e in order["edges"]:
        start = next(n for n in order["nodes"] if n["nodeId"] == e["startNodeId"])["nodePosition"]
        end = next(n for n in order["nodes"] if n["nodeId"] == e["endNodeId"])["nodePosition"]
        a = int(np.argmin(np.hypot(tractor[:, 0] - start["x"], tractor[:, 1] - start["y"])))
        b = int(np.argmin(np.hypot(tractor[:, 0] - end["x"], tractor[:, 1] - end["y"])))
        line = shapely.LineString(tractor[a : b + 1, :2])
        c = e["corridor"]
        bands.append(line.buffer(c["leftWidth"], single_sided=True, cap_style="flat"))
        bands.append(line.buffer(-c["rightWidth"], single_sided=True, cap_style="flat"))
    # Before it moves the train stands straight behind its first node: give that the first edge's widths.
    x, y, yaw = tractor[0]
    back = shapely.LineString([(x - 10 * math.cos(yaw), y - 10 * math.sin(yaw)), (x, y)])
    c0 = order["edges"][0]["corridor"]
    bands += [
        back.buffer(c0["leftWidth"], single_sided=True),
        back.buffer(-c0["rightWidth"], single_sided=True),
    ]
    # Ends: the tractor's front reaches past the last node by its body's front.
    x1, y1, _yaw1 = tractor[-1]
    bands.append(shapely.Point(x1, y1).buffer(math.hypot(0.6, 0.3) + 1e-3))
    region = shapely.union_all(bands).buffer(0.01)  # 1 cm: the bands' polygonal approximation
    corners = body_corners(result.poses, result.train).reshape(-1, 4, 2)
    outside = ~shapely.covers(region, shapely.polygons(corners))
    assert not outside.any(), f"{outside.sum()} bodies outside the corridors"
    assert s[-1] > 10


def test_cli_export_and_errors(tmp_path, plan_doc):
    doc, _ = plan_doc
    p = tmp_path / "plan.json"
    p.write_text(json.dumps(doc))
    out = tmp_path / "order.json"
    run = [sys.executable, "-m", "trailerplan.cli", "export", "vda5050"]
    proc = subprocess.run(
        [*run, str(p), "--version", "3.0.0", "--order-id", "x", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    jsonschema.validate(json.loads(out.read_text()), load_schema("3.0.0"))
    bad = tmp_path / "nopath.json"
    bad.write_text(json.dumps({**doc, "status": "no_path", "poses": [], "s": []}))
    proc = subprocess.run([*run, str(bad)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "no path to export" in proc.stderr
    proc = subprocess.run([*run, str(tmp_path / "none.json")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "cannot read file" in proc.stderr


@pytest.mark.parametrize("version", VERSIONS)
def test_factsheet_validates_and_carries_the_envelopes(tmp_path, version):
    from trailerplan.vda5050.orders import load_factsheet_schema

    out = tmp_path / "fs.json"
    train = str(EXAMPLES / "tugger3.yaml")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "trailerplan.cli",
            "export",
            "factsheet",
            train,
            "--version",
            version,
            "--speed-max",
            "1.2",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    sheet = json.loads(out.read_text())
    jsonschema.validate(sheet, load_factsheet_schema(version))
    spec = sheet["typeSpecification"]
    assert spec.get("agvClass", spec.get("mobileRobotClass")) == "TUGGER"
    geometry = sheet.get("agvGeometry") or sheet["mobileRobotGeometry"]
    envs = geometry["envelopes2d"]
    assert len(envs) == 5  # tractor, three trailers, the train's outline
    key = "vertices" if version == "3.0.0" else "polygonPoints"
    areas = [shapely.Polygon([(p["x"], p["y"]) for p in e[key]]).area for e in envs]
    assert areas[:4] == pytest.approx([0.8 * 0.6, 0.65 * 0.6, 0.65 * 0.6, 0.65 * 0.6])
    assert areas[4] == pytest.approx(3.95 * 0.6)  # front of the tractor to the last trailer's rear
    phys = sheet["physicalParameters"]
    assert phys.get("speedMax", phys.get("maximumSpeed")) == 1.2
    bad = subprocess.run(
        [sys.executable, "-m", "trailerplan.cli", "export", "factsheet", train, "--speed-max", "-1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and "--speed-max: must be a positive number" in bad.stderr


def test_every_edge_carries_the_speed_profiles_top_speed(plan_doc):
    doc, _ = plan_doc
    order = order_from_plan(doc, "2.1.0")
    s, v = np.asarray(doc["s"]), np.asarray(doc["v"])
    limit = doc["inputs"]["train"]["tractor"]["max_speed"]
    seen = 0.0
    for e in order["edges"]:
        assert 0 < e["maxSpeed"] <= limit + 1e-9
        seen = max(seen, e["maxSpeed"])
    # The fastest edge is as fast as the profile gets, and no edge claims more than it.
    assert seen == pytest.approx(v.max(), abs=1e-3)
    assert len(s) == len(v)


def _keys(doc, found=None):
    """Every key anywhere in a JSON document."""
    found = set() if found is None else found
    if isinstance(doc, dict):
        for k, v in doc.items():
            found.add(k)
            _keys(v, found)
    elif isinstance(doc, list):
        for v in doc:
            _keys(v, found)
    return found


def test_each_version_has_its_own_field_names(plan_doc):
    v20, v21, v30 = (order_from_plan(plan_doc[0], v, order_id="o-1") for v in VERSIONS)
    # 2.0.0's released schema spells the deviation with a small y and knows no corridors.
    assert "allowedDeviationXy" in _keys(v20) and "allowedDeviationXY" not in _keys(v20)
    assert "corridor" not in _keys(v20)
    assert "allowedDeviationXY" in _keys(v21) and "corridorRefPoint" in _keys(v21)
    assert "corridorReferencePoint" in _keys(v30) and "startNodeId" not in _keys(v30)
    schema20 = load_schema("2.0.0")["properties"]["nodes"]["items"]["properties"]["nodePosition"]
    assert "allowedDeviationXy" in schema20["properties"]
    # The same path in all three: the same nodes at the same places.
    xs = [n["nodePosition"]["x"] for n in v20["nodes"]]
    for other in (v21, v30):
        assert xs == [n["nodePosition"]["x"] for n in other["nodes"]]


@pytest.mark.parametrize("version", VERSIONS)
def test_cancel_messages_validate_against_official_schemas(version):
    msg = cancel_order(version, "acme", "tug-7", "cancel-1", 7)
    jsonschema.validate(msg, load_schema(version, "instantActions"))
    (action,) = msg["actions"]
    assert action["actionType"] == "cancelOrder" and action["actionId"] == "cancel-1"
    assert msg["headerId"] == 7 and msg["version"] == version and msg["timestamp"].endswith("Z")
    if version == "2.0.0":
        # The released 2.0.0 schema names it actionName; 2.0 vehicles on the 1.1 layout read
        # instantActions/actionType. Both are there, and the released schema holds them to it.
        assert action["actionName"] == "cancelOrder" and msg["instantActions"] == msg["actions"]
        broken = {**msg, "actions": [{k: v for k, v in action.items() if k != "actionName"}]}
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(broken, load_schema(version, "instantActions"))


def test_unknown_versions_and_topics_are_named():
    from trailerplan.errors import InvalidRequestError

    with pytest.raises(InvalidRequestError, match="version"):
        load_schema("1.1.0")
    with pytest.raises(InvalidRequestError, match="topic"):
        load_schema("2.0.0", "../order")
