"""``trailerplan plan`` as a user runs it: exit codes 0 / 1 / 2, negative coordinates."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.checks import check_plan
from tests.scenes import WALLED_ROOM
from trailerplan.maps.bundled import load_map
from trailerplan.planner.document import plan_from_dict
from trailerplan.planner.problem import Goal

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "trailerplan.cli", *args], capture_output=True, text=True, timeout=180
    )


@pytest.mark.parametrize("form", ["split", "joined"])
def test_plan_solved_with_negative_coordinates(tmp_path, form, truths):
    out, png = tmp_path / "plan.json", tmp_path / "plan.png"
    poses = {"--start": "6,-23.3,0", "--goal": "-5.5,-8,1.5708"}
    pose_args = [a for k, v in poses.items() for a in ([k, v] if form == "split" else [f"{k}={v}"])]
    proc = run(
        "plan",
        "--map",
        "nav2-warehouse",
        "--train",
        str(EXAMPLES / "tugger3.yaml"),
        *pose_args,
        "--straight-train",
        "--seed",
        "3",
        "--out",
        str(out),
        "--png",
        str(png),
    )
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["status"] == "solved" and summary["out"] == str(out)
    doc = json.loads(out.read_text())
    assert doc["inputs"]["start"]["y"] == -23.3
    goal = Goal(-5.5, -8.0, 1.5708, straight_train=True)
    assert check_plan(truths("nav2-warehouse"), plan_from_dict(doc), goal) == []
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert load_map("nav2-warehouse").name == doc["inputs"]["map"]["name"]


def test_plan_no_path_exits_1(tmp_path):
    layout = tmp_path / "room.geojson"
    layout.write_text(json.dumps(WALLED_ROOM))
    proc = run(
        "plan",
        "--map",
        str(layout),
        "--train",
        str(EXAMPLES / "tugger3.yaml"),
        "--start",
        "6,3,0",
        "--goal",
        "22,10,0",
        "--time-limit",
        "1",
    )
    assert proc.returncode == 1, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["status"] == "no_path" and "out of reach" in doc["reason"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--start", "6,-23.3"], "--start: expected 3 comma-separated numbers"),
        (["--start", "a,b,c"], "--start: expected numbers"),
        (["--start", "10,-18,0"], "start: not a valid train pose"),
        (["--goal-tolerance", "0,0.2"], "--goal-tolerance: must be positive"),
        (["--time-limit", "-2"], "--time-limit: must be positive"),
        (["--map", "nowhere.yaml"], "nowhere.yaml: cannot read file"),
    ],
)
def test_plan_invalid_input_exits_2(args, message):
    base = {
        "--map": "nav2-warehouse",
        "--train": str(EXAMPLES / "tugger3.yaml"),
        "--start": "6,-23.3,0",
        "--goal": "-5.5,-8,1.5708",
    }
    for k, v in zip(args[::2], args[1::2], strict=True):
        base[k] = v
    proc = run("plan", *[a for kv in base.items() for a in kv])
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_plan_with_a_zone_overlay_and_a_bad_one(tmp_path):
    entry = [[18, 10.5], [21.5, 10.5], [21.5, 11.7], [18, 11.7], [18, 10.5]]
    zones = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "geometry": {"type": "Polygon", "coordinates": [entry]},
                "properties": {"role": "one_way", "yaw": -1.5708},
            }
        ],
    }
    (tmp_path / "zones.geojson").write_text(json.dumps(zones))
    args = [
        "--map",
        "demo-warehouse",
        "--train",
        str(EXAMPLES / "tugger3.yaml"),
        "--start",
        "6,4,0",
        "--goal",
        "30,13.45,0",
        "--seed",
        "2",
        "--out",
        str(tmp_path / "p.json"),
    ]
    proc = run("plan", *args, "--zones", str(tmp_path / "zones.geojson"))
    assert proc.returncode == 0, proc.stderr
    poses = np.array(json.loads((tmp_path / "p.json").read_text())["poses"])
    inside = (
        (poses[:, 0, 0] > 18) & (poses[:, 0, 0] < 21.5) & (poses[:, 0, 1] > 10.5) & (poses[:, 0, 1] < 11.7)
    )
    assert not (inside & (np.sin(poses[:, 0, 2]) > 0)).any()  # nobody heads north through the entry
    zones["features"][0]["properties"]["yaw"] = 270
    (tmp_path / "zones.geojson").write_text(json.dumps(zones))
    proc = run("plan", *args, "--zones", str(tmp_path / "zones.geojson"))
    assert proc.returncode == 2 and "features[0].properties.yaw" in proc.stderr and "degrees" in proc.stderr
