"""Milk runs on demo-warehouse: stations, stops aligning each vehicle, one drive re-checked whole."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.checks import MapTruth, check_plan
from trailerplan.errors import GoalInCollision, InvalidRequestError
from trailerplan.fleet.milkrun import load_tour_file, run_tour_job
from trailerplan.fleet.tours import Stop, Tour, plan_tour, tour_from_doc
from trailerplan.kinematics.train import load_train
from trailerplan.maps.bundled import bundled_dir, load_map
from trailerplan.maps.layout import layout_from_geojson
from trailerplan.maps.stations import Station, stations_from_route_graph
from trailerplan.planner.document import plan_from_dict
from trailerplan.planner.problem import PlanOptions, Start

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="module")
def milk_run():
    job, grid_map = load_tour_file(EXAMPLES / "milkrun.yaml")
    outcome = run_tour_job(job)
    assert outcome.status == "solved", outcome.reason
    return job, grid_map, outcome.document


def test_demo_warehouse_has_a_supermarket_and_five_line_side_stations():
    m = load_map("demo-warehouse")
    names = [s.name for s in m.stations]
    assert names[0] == "supermarket" and len([n for n in names if n.startswith("line-")]) >= 5
    # Stations block nothing and leave the hash alone: the layout without them is the same map.
    doc = json.loads((bundled_dir() / "demo-warehouse" / "layout.geojson").read_text())
    bare = {**doc, "features": [f for f in doc["features"] if f["properties"].get("role") != "station"]}
    plain = layout_from_geojson(bare, name="demo-warehouse")
    assert plain.content_hash == m.content_hash
    assert (plain.blocked == m.blocked).all() and plain.stations == ()


def test_the_milk_run_is_one_valid_drive_with_every_vehicle_aligned(milk_run):
    _job, grid_map, doc = milk_run
    spec = yaml.safe_load((EXAMPLES / "tugger3.yaml").read_text())
    bodies = [spec["tractor"], *spec["trailers"]]
    stops, legs = doc["tour"]["stops"], doc["tour"]["legs"]
    aligned = [s["align"] for s in stops[:-1]]
    assert set(aligned) == {0, 1, 2, 3}
    assert all(a != b for a, b in itertools.pairwise(aligned))
    poses = np.asarray(doc["poses"])
    t = np.asarray(doc["t"])
    # The whole tour re-rolled from its first pose (no resets) and checked against the map.
    plan = plan_from_dict(doc)
    assert check_plan(MapTruth(grid_map), plan) == []
    previous_depart = 0.0
    for k, (stop, leg) in enumerate(zip(stops, legs, strict=True)):
        if k:  # the leg starts in exactly the state the last one ended in
            assert np.array_equal(poses[leg["first"]], poses[legs[k - 1]["last"]])
        end = poses[leg["last"]]
        v = stop["align"]
        body = bodies[v]
        centre = end[v, :2] + (body["front"] - body["rear"]) / 2 * np.array(
            [math.cos(end[v, 2]), math.sin(end[v, 2])]
        )
        station = next(s for s in grid_map.stations if s.name == stop["station"])
        assert math.dist(centre, (station.x, station.y)) <= 0.1, stop
        hitch = np.abs((np.diff(end[:, 2]) + math.pi) % (2 * math.pi) - math.pi)
        assert hitch.max() <= 0.1, stop
        drive = t[leg["last"]] - t[leg["first"]]
        assert stop["arrive_s"] == pytest.approx(previous_depart + drive, abs=2e-3)
        assert stop["depart_s"] == pytest.approx(stop["arrive_s"] + stop["dwell_s"], abs=1e-6)
        previous_depart = stop["depart_s"]
    assert stops[-1]["station"] == "supermarket" and stops[-1]["return"]


def test_a_stop_that_cannot_be_aligned_is_named():
    m = load_map("demo-warehouse")
    train = load_train(EXAMPLES / "tugger3.yaml")
    # Trailer 1 at a station just north of rack A, facing north: trailers 2 and 3 would stand in the rack.
    wall = Station("by-the-rack", 10.0, 12.9, math.pi / 2)
    tour = Tour(Start(8.2, 2.6, 0.0), (Stop(wall, 1),), return_to_start=False)
    with pytest.raises(GoalInCollision) as err:
        plan_tour(m, train, tour, PlanOptions(time_limit=2))
    assert (
        err.value.field == "stops[0]"
        and "'by-the-rack'" in str(err.value)
        and "trailer 1 aligned" in str(err.value)
    )


def test_tours_of_no_stops_or_too_many_and_unknown_stations_are_refused(tmp_path):
    m = load_map("demo-warehouse")
    train = load_train(EXAMPLES / "tugger3.yaml")
    with pytest.raises(InvalidRequestError, match="at least one stop"):
        tour_from_doc({"start": "supermarket", "stops": []}, m.stations, train)
    with pytest.raises(InvalidRequestError, match="200 stops, over the limit"):
        tour_from_doc({"start": "supermarket", "stops": ["line-1"] * 200}, m.stations, train)
    with pytest.raises(InvalidRequestError, match="closest: line-1") as err:
        tour_from_doc({"start": "supermarket", "stops": [{"station": "lin-1"}]}, m.stations, train)
    assert err.value.field == "stops[0].station"
    with pytest.raises(InvalidRequestError, match="trailer's number 1 to 3"):
        tour_from_doc(
            {"start": "supermarket", "stops": [{"station": "line-1", "align": 4}]}, m.stations, train
        )
    bad = tmp_path / "tour.yaml"
    bad.write_text(
        yaml.safe_dump(
            {
                "map": "demo-warehouse",
                "train": str(EXAMPLES / "tugger3.yaml"),
                "start": "supermarket",
                "stops": [],
            }
        )
    )
    proc = subprocess.run(
        [sys.executable, "-m", "trailerplan.cli", "tour", str(bad), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert (
        proc.returncode == 2
        and proc.stderr.count("\n") == 1
        and "stops: a tour needs at least one stop" in proc.stderr
    )


def test_route_graph_nodes_become_stations_heading_along_their_first_edge():
    doc = json.loads((bundled_dir() / "nav2-warehouse" / "graph.geojson").read_text())
    (node0,) = stations_from_route_graph(doc, "graph", [0])
    # Node 0 at (2.0, -19.65); its first edge runs to node 1 at (2.0, -23.5): due south.
    assert (node0.name, node0.x, node0.y) == ("node-0", 2.0, -19.65)
    assert node0.yaw == pytest.approx(-math.pi / 2)


@pytest.mark.parametrize("version", ["2.0.0", "2.1.0", "3.0.0"])
def test_a_tours_order_carries_each_stop_as_a_node_with_its_actions(milk_run, version):
    import jsonschema

    from trailerplan.vda5050.orders import load_schema, order_from_plan

    _, _, doc = milk_run
    order = order_from_plan(doc, version, order_id="milk-1")
    jsonschema.validate(order, load_schema(version))
    stops = doc["tour"]["stops"]
    by_id = [n for n in order["nodes"] if n["actions"]]
    # Every stop with actions is a node named after its station, at the tractor's stop pose.
    wanted = [s for s in stops if s.get("actions")]
    assert [n["nodeId"] for n in by_id] == [s["station"] for s in wanted]
    tractor = np.asarray(doc["poses"])[:, 0]
    for node, stop in zip(by_id, wanted, strict=True):
        at = node["nodePosition"]
        arrive = next(leg["last"] for leg in doc["tour"]["legs"] if leg.get("to_stop") == stop["index"])
        assert math.hypot(at["x"] - tractor[arrive, 0], at["y"] - tractor[arrive, 1]) < 1e-5
        cart = 0 if stop["align"] in (None, "tractor") else stop["align"]
        assert [a["actionType"] for a in node["actions"]] == stop["actions"]
        for action in node["actions"]:
            assert action["blockingType"] == "HARD"
            assert {"key": "cart", "value": cart} in action["actionParameters"]
    assert len({n["sequenceId"] for n in order["nodes"]}) == len(order["nodes"])


def test_a_tour_file_with_a_stop_that_cannot_be_aligned_exits_2_naming_the_stop(tmp_path):
    tour = tmp_path / "tour.yaml"
    tour.write_text(
        yaml.safe_dump(
            {
                "map": "demo-warehouse",
                "train": str(EXAMPLES / "tugger3.yaml"),
                "start": "supermarket",
                "align_tolerance": 0.001,  # trailer 3 within 1 mm: headings no planner can be held to
                "stops": [{"station": "line-1"}, {"station": "line-3", "align": 3}],
                "options": {"time_limit": 5, "seed": 1},
            }
        )
    )
    proc = subprocess.run(
        [sys.executable, "-m", "trailerplan.cli", "tour", str(tour), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "stops[1]" in proc.stderr, proc.stderr
    assert "stop 1 ('line-3'), trailer 3 aligned" in proc.stderr, proc.stderr
    assert not (tmp_path / "o" / "tour.json").exists()
    # Named before any leg is planned: the search of the first leg never started.
    m = load_map("demo-warehouse")
    train = load_train(EXAMPLES / "tugger3.yaml")
    doc = yaml.safe_load(tour.read_text())
    asked, _ = tour_from_doc(doc, m.stations, train)
    searched: list[int] = []
    with pytest.raises(InvalidRequestError, match="trailer 3 aligned") as err:
        plan_tour(m, train, asked, PlanOptions(time_limit=5), should_stop=lambda: bool(searched.append(1)))
    assert err.value.field == "stops[1]" and searched == []
