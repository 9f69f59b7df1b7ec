"""The installed package as a user meets it: run from a folder outside the repository.

Every test here starts a fresh interpreter (or the ``trailerplan`` command) in
a temporary directory, so nothing of the checkout is on ``sys.path``: what
imports is what ``pip install`` put into site-packages.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import yaml

from tests.checks import MapTruth, check_plan
from trailerplan.maps.bundled import load_map
from trailerplan.planner.document import plan_from_dict

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"
TRAIN = str(EXAMPLES / "tugger3.yaml")
CLI = str(Path(sys.executable).with_name("trailerplan"))


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return env


def py(code: str, cwd: Path, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=_env()
    )


def cli(*args: str, cwd: Path, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([CLI, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=_env())


def plan_cli(
    map_: str, start: str, goal: str, *extra: str, cwd: Path, train: str = TRAIN
) -> subprocess.CompletedProcess:
    return cli("plan", "--map", map_, "--train", train, "--start", start, "--goal", goal, *extra, cwd=cwd)


def test_one_import_name(tmp_path):
    for name in ("service", "planner", "maps", "kinematics"):
        proc = py(f"import {name}", tmp_path)
        assert proc.returncode != 0 and "ModuleNotFoundError" in proc.stderr, name
    proc = py(
        "import trailerplan, trailerplan.service.app, trailerplan.planner.plan, trailerplan.maps.bundled, "
        "trailerplan.kinematics.rollout; print(trailerplan.__version__, trailerplan.__file__)",
        tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    version, where = proc.stdout.split()
    assert version.count(".") == 2
    assert Path(where).parent.name == "trailerplan"


def test_the_wheel_holds_one_top_level_name_and_every_data_file(tmp_path):
    # A real wheel, built as `pip wheel .` builds it (an editable install records only its finder),
    # from a copy: setuptools writes build/ and egg-info/ into the tree it builds.
    import shutil

    source = tmp_path / "source"
    junk = shutil.ignore_patterns(
        ".git", ".venv", "build", "*.egg-info", "__pycache__", ".*_cache", ".hypothesis"
    )
    shutil.copytree(REPO, source, symlinks=True, ignore=junk)
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(tmp_path), str(source)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    # Every folder is a package setuptools was told of: no "Package would be ignored" per file.
    assert "would be ignored" not in proc.stderr
    (wheel,) = tmp_path.glob("trailerplan-*.whl")
    import zipfile

    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"trailerplan"}, tops
    for package in ("kinematics", "maps", "planner", "fleet", "vda5050", "render", "service"):
        assert f"trailerplan/{package}/__init__.py" in names, package
    wanted = [
        "trailerplan/cli.py",
        "trailerplan/maps/data/nav2-warehouse/warehouse.pgm",
        "trailerplan/maps/data/demo-warehouse/layout.geojson",
        "trailerplan/vda5050/schemas/2.1.0/order.schema.json",
        "trailerplan/vda5050/schemas/3.0.0/factsheet.schema.json",
        "trailerplan/vda5050/schemas/LICENSE.txt",
        "trailerplan/render/static/index.html",
        "trailerplan/render/static/vendor/leaflet/leaflet.js",
        "trailerplan/render/static/vendor/leaflet/images/marker-icon.png",
        "trailerplan/service/trains/tugger3.yaml",
        # The store's migrations, run on open.
        "trailerplan/service/migrations/env.py",
        "trailerplan/service/migrations/script.py.mako",
        "trailerplan/service/migrations/versions/0001_initial.py",
        "trailerplan/service/migrations/versions/0002_work.py",
    ]
    assert not [w for w in wanted if w not in names]
    assert any(n.endswith(".dist-info/licenses/LICENSE") or n.endswith(".dist-info/LICENSE") for n in names)
    # The example trains are links to the bundled ones: one copy of each.
    for train in (REPO / "service" / "trains").glob("*.yaml"):
        link = REPO / "examples" / train.name
        assert link.is_symlink() and link.resolve() == train.resolve(), link


def test_doctests_pass(tmp_path):
    # Every module of the installed package, by its one import name.
    code = (
        "import doctest, importlib, pkgutil, trailerplan\n"
        "names = [m.name for m in pkgutil.walk_packages(trailerplan.__path__, 'trailerplan.')]\n"
        "total = 0\n"
        "for mod in [trailerplan, *map(importlib.import_module, names)]:\n"
        "    r = doctest.testmod(mod, optionflags=doctest.ELLIPSIS)\n"
        "    total += r.attempted\n"
        "    assert r.failed == 0, (mod.__name__, r)\n"
        "print(total)\n"
    )
    proc = py(code, tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert int(proc.stdout.split()[-1]) >= 60  # the examples really ran


def test_python_api_plans_a_bundled_mission(tmp_path):
    code = (
        "import json, trailerplan\n"
        f"p = trailerplan.plan('demo-warehouse', {TRAIN!r}, start=(6, 4, 0), goal=(19.75, 19.5, 1.5708),"
        " straight_train=True, seed=2)\n"
        "assert type(p.poses).__module__ == 'numpy'\n"
        "print(json.dumps({'status': p.status, 'shape': list(p.poses.shape), 'doc': p.to_dict()}))\n"
    )
    proc = py(code, tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["status"] == "solved"
    assert out["shape"][1:] == [4, 3]
    plan = plan_from_dict(out["doc"])
    assert check_plan(MapTruth(load_map("demo-warehouse")), plan) == []
    # The API's JSON is the CLI's JSON for the same inputs.
    ref = plan_cli(
        "demo-warehouse", "6,4,0", "19.75,19.5,1.5708", "--straight-train", "--seed", "2", cwd=tmp_path
    )
    assert ref.returncode == 0, ref.stderr
    assert json.loads(ref.stdout)["poses"] == out["doc"]["poses"]


def test_version_help_and_completion(tmp_path):
    proc = cli("--version", cwd=tmp_path)
    assert proc.returncode == 0 and proc.stdout.startswith("trailerplan 0.")
    proc = cli("plan", "--help", cwd=tmp_path)
    assert "(default: 5.0)" in proc.stdout and "(default: 0.3,0.2)" in proc.stdout
    assert "--start-trailers" in proc.stdout
    proc = cli("completion", "bash", cwd=tmp_path)
    assert proc.returncode == 0 and "complete" in proc.stdout and "batch" in proc.stdout


def test_yaw_in_degrees_is_refused(tmp_path):
    proc = plan_cli("demo-warehouse", "6,4,0", "19.75,19.5,90", cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "--goal" in proc.stderr and "radians" in proc.stderr and "1.5708 rad" in proc.stderr


@pytest.mark.parametrize("flag", ["--png", "--out"])
def test_bad_output_path_fails_before_anything_is_read(tmp_path, flag):
    # The train file does not exist either: the output is checked first, so that is not what fails.
    proc = plan_cli(
        "demo-warehouse",
        "6,4,0",
        "19.75,19.5,1.5708",
        flag,
        "/nonexistent/dir/p.out",
        train=str(tmp_path / "missing.yaml"),
        cwd=tmp_path,
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith(f"trailerplan plan: error: {flag}: cannot write /nonexistent/dir/p.out")
    assert "missing.yaml" not in proc.stderr and proc.stdout == ""


@pytest.mark.parametrize(
    "args",
    [
        ["maps", "render", "demo-warehouse", "--out", "/nonexistent/m.png"],
        [
            "simulate",
            "--train",
            TRAIN,
            "--reference",
            str(EXAMPLES / "four_segments.json"),
            "--png",
            "/nonexistent/s.png",
        ],
        ["export", "factsheet", TRAIN, "--out", "/nonexistent/f.json"],
        ["batch", str(EXAMPLES / "fleet.yaml"), "--out", "/proc/nope/out"],
    ],
)
def test_bad_output_paths_of_every_command(tmp_path, args):
    proc = cli(*args, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1
    assert "--out" in proc.stderr or "--png" in proc.stderr


def test_in_rack_goal_names_the_rack(tmp_path):
    proc = plan_cli("demo-warehouse", "6,4,0", "29,11,0", cwd=tmp_path)
    assert proc.returncode == 2
    assert "goal: the tractor overlaps obstacle 'rack A east'" in proc.stderr


def test_grid_collision_names_cell_and_off_map_gives_bounds(tmp_path):
    import re

    # (-2.5, -8) lies in a rack whose west face is between x = -3.0 (free) and -2.75 (blocked).
    proc = plan_cli("nav2-warehouse", "6,-23.3,0", "-2.5,-8,1.57", cwd=tmp_path)
    assert proc.returncode == 2
    assert "overlaps blocked cell (row " in proc.stderr
    found = re.search(r"free floor is ([0-9.]+) m from its axle", proc.stderr)
    assert found and 0.2 <= float(found.group(1)) <= 0.6, proc.stderr
    proc = plan_cli("nav2-warehouse", "6,-23.3,0", "100,0,0", cwd=tmp_path)
    assert proc.returncode == 2
    assert "lies off the map at (100.00, 0.00); the map spans x -15.10..15.08 m" in proc.stderr


def test_typos_get_suggestions(tmp_path):
    proc = plan_cli("demo-warehous", "6,4,0", "19.75,19.5,1.5708", cwd=tmp_path)
    assert proc.returncode == 2 and "did you mean 'demo-warehouse'?" in proc.stderr
    spec = yaml.safe_load(Path(TRAIN).read_text())
    spec["tractor"]["min_turnin_radius"] = spec["tractor"].pop("min_turning_radius")
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(spec))
    proc = cli("analyze", "--train", str(bad), "--radius", "3", cwd=tmp_path)
    assert proc.returncode == 2
    assert "unknown key 'min_turnin_radius'; did you mean 'min_turning_radius'?" in proc.stderr
    fleet = {
        "map": "demo-warehouse",
        "trains": {"tugger3": TRAIN},
        "defaults": {"time_limt": 3},
        "missions": [
            {"id": "a", "train": "tuger3", "start": [6, 4, 0], "goal": [19.75, 19.5, 1.5708], "gaol": 1}
        ],
    }
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(fleet))
    proc = cli("batch", str(path), "--out", str(tmp_path / "o"), cwd=tmp_path)
    assert proc.returncode == 2
    assert "defaults: unknown key 'time_limt'; did you mean 'time_limit'?" in proc.stderr
    assert "mission a: unknown key 'gaol'; did you mean 'goal'?" in proc.stderr
    assert "mission a.train: unknown train 'tuger3'; did you mean 'tugger3'?" in proc.stderr


def test_yaml_errors_give_line_and_column(tmp_path):
    bad = tmp_path / "t.yaml"
    bad.write_text("tractor:\n  kind: car\n  front: [0.6\nrear: 0.2\n")
    proc = cli("analyze", "--train", str(bad), "--radius", "3", cwd=tmp_path)
    assert proc.returncode == 2
    assert "line 4, column 5" in proc.stderr


def _fleet(tmp_path: Path) -> Path:
    from tests.scenes import WALLED_GOAL, WALLED_ROOM, WALLED_START

    (tmp_path / "room.geojson").write_text(json.dumps(WALLED_ROOM))
    fleet = {
        "map": "room.geojson",
        "trains": {"t": TRAIN},
        "defaults": {"time_limit": 1.5, "seed": 2},
        "missions": [
            {"id": "ok", "train": "t", "start": list(WALLED_START), "goal": [10.0, 14.0, 1.5708]},
            {"id": "walled", "train": "t", "start": list(WALLED_START), "goal": list(WALLED_GOAL)},
        ],
    }
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(fleet))
    return path


def test_batch_exit_codes_no_path_reason_and_vda5050_export(tmp_path):
    fleet = _fleet(tmp_path)
    out = tmp_path / "out"
    proc = cli("batch", str(fleet), "--out", str(out), "--workers", "2", "--vda5050", cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr  # one mission has no path
    assert "1 mission(s) not solved: walled" in proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert {r["id"]: r["status"] for r in summary["missions"]} == {"ok": "solved", "walled": "no_path"}
    # Records are named by a digest of the id (never by the user's text); the summary says which is whose.
    files = {r["id"]: out / r["file"] for r in summary["missions"]}
    assert sorted(p.name for p in (out / "plans").glob("*.json")) == sorted(f.name for f in files.values())
    assert "ok" not in {f.stem for f in files.values()}
    walled = json.loads(files["walled"].read_text())["plan"]
    # The goal (22, 10) lies in the closed room [15, 27] x [5, 15]: answered without a search.
    assert walled["reason"].startswith("the goal is out of reach")
    assert walled["metrics"]["stop_cause"] == "unreachable" and walled["metrics"]["motions_checked"] == 0
    # --vda5050 wrote the solved mission's order, and the batch's plan record exports like a plan.
    schema = json.loads((REPO / "vda5050" / "schemas" / "2.1.0" / "order.schema.json").read_text())
    jsonschema.validate(json.loads((out / "orders" / files["ok"].name).read_text()), schema)
    assert not (out / "orders" / files["walled"].name).exists()
    proc = cli("export", "vda5050", str(files["ok"]), "--out", str(tmp_path / "o.json"), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    order = json.loads((tmp_path / "o.json").read_text())
    jsonschema.validate(order, schema)
    assert order["nodes"][-1]["nodePosition"]["x"] == pytest.approx(10.0, abs=0.3)
    proc = cli("export", "vda5050", str(files["walled"]), cwd=tmp_path)
    assert proc.returncode == 2
    assert f"{files['walled'].name}: plan.status: has no path to export" in proc.stderr
    # An all-solved fleet exits 0; an invalid one exits 2.
    doc = yaml.safe_load(fleet.read_text())
    doc["missions"] = doc["missions"][:1]
    fleet.write_text(yaml.safe_dump(doc))
    assert cli("batch", str(fleet), "--out", str(out), cwd=tmp_path).returncode == 0
    doc["missions"][0]["start"] = [0, 0]
    fleet.write_text(yaml.safe_dump(doc))
    assert cli("batch", str(fleet), "--out", str(out), cwd=tmp_path).returncode == 2


def test_start_trailers_set_the_start_headings(tmp_path):
    out = tmp_path / "p.json"
    proc = plan_cli(
        "demo-warehouse",
        "6,4,0",
        "19.75,19.5,1.5708",
        "--start-trailers",
        "0,0.3,0.6",
        "--out",
        str(out),
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    first = np.array(json.loads(out.read_text())["poses"][0])
    assert first[1:, 2] == pytest.approx([0.0, 0.3, 0.6])
    proc = plan_cli("demo-warehouse", "6,4,0", "19.75,19.5,1.5708", "--start-trailers", "0,0", cwd=tmp_path)
    assert (
        proc.returncode == 2 and "--start-trailers: has 2 headings, the train has 3 trailers" in proc.stderr
    )


def test_footprint_geojson_is_rfc7946_shaped(tmp_path):
    import shapely.geometry

    proc = py(
        "import json, trailerplan\n"
        f"p = trailerplan.plan('demo-warehouse', {TRAIN!r}, start=(6, 4, 0), goal=(12, 4, 0))\n"
        "print(json.dumps(p.to_dict()['footprints']))\n",
        tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    fc = json.loads(proc.stdout)
    assert fc["coordinate_system"]["units"] == "m"
    for f in fc["features"]:
        assert f["properties"]["frame"] == "map" and f["properties"]["units"] == "m"
        polys = (
            f["geometry"]["coordinates"]
            if f["geometry"]["type"] == "MultiPolygon"
            else [f["geometry"]["coordinates"]]
        )
        for rings in polys:
            ring = np.array(rings[0])
            # Shoelace: a counter-clockwise exterior has positive signed area.
            signed = 0.5 * np.sum(ring[:-1, 0] * ring[1:, 1] - ring[1:, 0] * ring[:-1, 1])
            assert signed > 0
            for hole in rings[1:]:
                h = np.array(hole)
                assert 0.5 * np.sum(h[:-1, 0] * h[1:, 1] - h[1:, 0] * h[:-1, 1]) < 0
        assert shapely.geometry.shape(f["geometry"]).is_valid
    vehicles = [f["properties"].get("vehicle") for f in fc["features"] if not f["properties"]["union"]]
    assert vehicles == [0, 1, 2, 3] and all(isinstance(v, int) for v in vehicles)
    union = [f for f in fc["features"] if f["properties"]["union"]]
    assert len(union) == 1 and "vehicle" not in union[0]["properties"]
    assert union[0]["properties"]["vehicles"] == [0, 1, 2, 3]
