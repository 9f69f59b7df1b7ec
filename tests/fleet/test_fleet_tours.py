"""Tours in fleet files: validated as tour files, planned as one drive, in the conflicts in time.

The expected conflict is derived here from the two plans' own poses and times:
every sample's bodies as rectangles (from the train's front, rear and width), each
held from its time to the next sample's, a tour's last pose through its last dwell.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely
import yaml

from tests.checks import MapTruth, check_plan
from trailerplan.fleet.batch import BatchOptions, FleetError, load_fleet, run_batch
from trailerplan.maps.bundled import load_map
from trailerplan.planner.document import plan_from_dict

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
MARGIN_S = 5.0

# West along y = 7.5, through line-1 (26.0, 7.5), where the tour's train stands for its dwell.
MISSION = {
    "id": "aisle-west",
    "train": "t3",
    "start": [36.0, 7.5, math.pi],
    "goal": [14.0, 7.5, math.pi],
    "depart_at": 30,
}
TOUR = {
    "id": "line-1-run",
    "train": "t3",
    "start": "supermarket",
    "return_to_start": False,
    "stops": [{"station": "line-1", "align": 1, "dwell_s": 60, "actions": ["drop"]}],
}


def fleet_file(tmp_path: Path, missions=(MISSION,), tours=(TOUR,)) -> Path:
    doc = {
        "map": "demo-warehouse",
        "trains": {"t3": str(EXAMPLES / "tugger3.yaml")},
        "missions": list(missions),
        "tours": list(tours),
        "defaults": {"time_limit": 5, "seed": 1},
        "time_margin_s": MARGIN_S,
    }
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def held(plan: dict, depart: float) -> tuple[list, np.ndarray, np.ndarray]:
    """Each sample's train footprint and the time span it holds it (the fleet's clock)."""
    spec = plan["inputs"]["train"]
    bodies = [spec["tractor"], *spec["trailers"]]
    poses, t = np.asarray(plan["poses"]), np.asarray(plan["t"]) + depart
    shapes = []
    for pose in poses:
        rects = []
        for (x, y, yaw), b in zip(pose, bodies, strict=True):
            c, s, hw = math.cos(yaw), math.sin(yaw), b["width"] / 2
            pts = [(-b["rear"], -hw), (b["front"], -hw), (b["front"], hw), (-b["rear"], hw)]
            rects.append(shapely.Polygon([(x + c * u - s * v, y + s * u + c * v) for u, v in pts]))
        shapes.append(shapely.union_all(rects))
    end = np.append(t[1:], t[-1])
    if "tour" in plan:  # the train stands at its last stop until it departs from it
        end[-1] = max(end[-1], plan["tour"]["stops"][-1]["depart_s"] + depart)
    return shapes, t, end


def contacts(a: dict, da: float, b: dict, db: float) -> list[tuple[float, float, float, float]]:
    """``(a from, a to, b from, b to)`` of every pair of samples sharing floor within the margin."""
    sa, a0, a1 = held(a, da)
    sb, b0, b1 = held(b, db)
    tree = shapely.STRtree(sb)
    ia, ib = tree.query(sa, predicate="intersects")
    out = []
    for i, j in zip(ia.tolist(), ib.tolist(), strict=True):
        if (
            shapely.intersection(sa[i], sb[j]).area > 1e-6
            and a0[i] < b1[j] + MARGIN_S
            and b0[j] < a1[i] + MARGIN_S
        ):
            out.append((a0[i], a1[i], b0[j], b1[j]))
    return out


def test_a_tour_standing_at_its_stop_conflicts_with_a_mission_passing_it_and_a_delay_resolves_it(tmp_path):
    fleet = load_fleet(fleet_file(tmp_path))
    assert [m.id for m in fleet.missions] == ["aisle-west"] and [t.id for t in fleet.tours] == ["line-1-run"]
    out = tmp_path / "out"
    summary = run_batch(fleet, out, workers=2)
    rows = {r["id"]: r for r in summary["missions"]}
    assert summary["counts"] == {"solved": 2, "no_path": 0, "error": 0}
    assert rows["line-1-run"]["kind"] == "tour" and rows["aisle-west"]["kind"] == "mission"
    records = {r["id"]: r for r in (json.loads(p.read_text()) for p in (out / "plans").glob("*.json"))}
    mission, tour = records["aisle-west"]["plan"], records["line-1-run"]["plan"]
    # The tour's record is its one plan document, valid as a plan is.
    assert check_plan(MapTruth(load_map("demo-warehouse")), plan_from_dict(tour)) == []
    stop = tour["tour"]["stops"][0]
    assert stop["depart_s"] == pytest.approx(stop["arrive_s"] + 60)
    # The tour is on the floor until it departs from its last stop, dwell included.
    assert rows["line-1-run"]["arrive_at"] == pytest.approx(stop["depart_s"], abs=1e-3)

    found = contacts(mission, 30.0, tour, 0.0)
    assert found, "the mission is built to pass the standing train"
    # The mission meets the train while it stands at line-1: every contact of the
    # mission's lies inside the dwell (widened by the margin).
    assert all(stop["arrive_s"] - MARGIN_S <= m0 <= stop["depart_s"] + MARGIN_S for m0, _, _, _ in found)
    lo = min(min(a0, b0) for a0, _, b0, _ in found)
    hi = max(max(a1, b1) for _, a1, _, b1 in found)
    (conflict,) = summary["conflicts"]
    assert conflict["missions"] == ["aisle-west", "line-1-run"]
    # The schedule's pieces are up to a second long: its window is the samples' to within one.
    assert conflict["window_s"][0] == pytest.approx(lo, abs=1.0)
    assert conflict["window_s"][1] == pytest.approx(hi, abs=1.0)
    assert math.dist(conflict["place"], (stop["x"], stop["y"])) < 3.0

    # Resolved: the tour (after the mission by priority) waits the least; nothing is re-planned.
    resolved = run_batch(fleet, out, workers=2, options=BatchOptions(resolve=True))
    assert resolved["kept_from_earlier_run"] == 2 and resolved["conflicts"] == []
    rows = {r["id"]: r for r in resolved["missions"]}
    delay = rows["line-1-run"]["delay_s"]
    assert rows["aisle-west"]["delay_s"] == 0 and delay > 0
    # Re-derived from the samples: with that delay no two samples share floor within the margin.
    assert contacts(mission, 30.0, tour, delay) == []
    # And the least: a tenth of it less still meets the mission.
    assert contacts(mission, 30.0, tour, delay - 0.1 * delay - 1.0)


def test_tours_in_a_fleet_are_validated_as_tour_files_naming_the_tour_and_field(tmp_path):
    bad = [
        {**TOUR, "id": "typo", "stops": [{"station": "lin-1"}]},
        {**TOUR, "id": "none", "stops": []},
        {**TOUR, "id": "many", "stops": ["line-1"] * 200},
        {**TOUR, "id": "cart", "stops": [{"station": "line-2", "align": 7}]},
        {**TOUR, "id": "train", "train": "t4"},
        {**TOUR, "id": "key", "dwell": 3},
        {**TOUR, "id": "aisle-west"},
    ]
    with pytest.raises(FleetError) as err:
        load_fleet(fleet_file(tmp_path, tours=bad))
    said = {p.field: p.message for p in err.value.problems}
    assert "closest: line-1" in said["tour typo.stops[0].station"]
    assert "at least one stop" in said["tour none.stops"]
    assert "200 stops, over the limit" in said["tour many.stops"]
    assert "trailer's number 1 to 3" in said["tour cart.stops[0].align"]
    assert "unknown train 't4'" in said["tour train.train"]
    assert "unknown key 'dwell'" in said["tour key"]
    assert "duplicate id" in said["tour aisle-west"]
    # The CLI: exit 2, one line per problem naming the tour and field.
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "trailerplan.cli",
            "batch",
            str(tmp_path / "fleet.yaml"),
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "tour typo.stops[0].station: no station 'lin-1'" in proc.stderr
    assert proc.stderr.count("\n") == len(bad)


def test_a_fleet_of_only_tours_is_a_fleet(tmp_path):
    fleet = load_fleet(fleet_file(tmp_path, missions=()))
    assert fleet.missions == () and len(fleet.tours) == 1
    with pytest.raises(FleetError, match="missions: must be a non-empty list"):
        load_fleet(fleet_file(tmp_path, missions=(), tours=()))
