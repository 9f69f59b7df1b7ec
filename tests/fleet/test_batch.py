"""``trailerplan batch``: real missions, a local pool and a Dask cluster, resume, conflicts, errors."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.checks import check_plan
from trailerplan.fleet.batch import FleetError, fleet_from_doc, load_fleet, run_batch
from trailerplan.planner.document import plan_from_dict
from trailerplan.planner.problem import Goal

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

MISSIONS = [
    # Built to cross: east along the main aisle, and north from the dock into the cross aisle.
    {"id": "east", "train": "t3", "start": [6.0, 8.2, 0.0], "goal": [33.0, 8.2, 0.0]},
    {"id": "north", "train": "t3", "start": [14.5, 2.2, 0.0], "goal": [19.75, 19.5, math.pi / 2]},
    # Far from both: along the back aisle behind rack row C.
    {"id": "back", "train": "t3", "start": [26.0, 24.2, 0.0], "goal": [34.0, 24.2, 0.0]},
]


def fleet_file(tmp_path: Path, missions=MISSIONS, **extra) -> Path:
    doc = {
        "map": "demo-warehouse",
        "trains": {"t3": str(EXAMPLES / "tugger3.yaml")},
        "missions": missions,
        "defaults": {"time_limit": 8, "seed": 2},
        **extra,
    }
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def plans(out: Path) -> dict[str, dict]:
    """The batch's records by mission id (the id is inside each record; files are named by a digest)."""
    records = [json.loads(p.read_text()) for p in (out / "plans").glob("*.json")]
    return {r["id"]: r for r in records}


def test_local_batch_outputs_conflicts_and_resume(tmp_path, truths):
    fleet = load_fleet(fleet_file(tmp_path))
    out = tmp_path / "out"
    summary = run_batch(fleet, out, workers=2)
    assert summary["counts"] == {"solved": 3, "no_path": 0, "error": 0}
    got = plans(out)
    for m in MISSIONS:
        plan = plan_from_dict(got[m["id"]]["plan"])
        assert check_plan(truths("demo-warehouse"), plan, Goal(*m["goal"])) == [], m["id"]
    pairs = {tuple(sorted(c["missions"])) for c in summary["conflicts"]}
    assert ("east", "north") in pairs
    assert not any("back" in p for p in pairs)
    csv_rows = (out / "summary.csv").read_text().strip().splitlines()
    assert csv_rows[0].startswith("id,status") and len(csv_rows) == 4
    fp = json.loads((out / "footprints.geojson").read_text())
    assert sorted(f["properties"]["mission"] for f in fp["features"]) == ["back", "east", "north"]
    # Same inputs: nothing re-planned, same summary.
    mtimes = {p.name: p.stat().st_mtime_ns for p in (out / "plans").glob("*.json")}
    again = run_batch(fleet, out, workers=2)
    assert again["kept_from_earlier_run"] == 3
    assert {p.name: p.stat().st_mtime_ns for p in (out / "plans").glob("*.json")} == mtimes
    assert again["missions"] == summary["missions"] and again["conflicts"] == summary["conflicts"]
    # One mission changed: only it is planned again.
    changed = [dict(m) for m in MISSIONS]
    changed[2]["goal"] = [36.0, 24.2, 0.0]
    third = run_batch(load_fleet(fleet_file(tmp_path, changed)), out, workers=2)
    assert third["kept_from_earlier_run"] == 2
    assert plans(out)["back"]["plan"]["inputs"]["goal"]["x"] == 36.0


def test_dask_cluster_gives_identical_plans(tmp_path):
    from distributed import LocalCluster

    fleet = load_fleet(fleet_file(tmp_path, MISSIONS[:2]))
    run_batch(fleet, tmp_path / "local", workers=2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        summary = run_batch(fleet, tmp_path / "dask", cluster=cl.scheduler_address)
    assert summary["counts"]["solved"] == 2
    local, dask = plans(tmp_path / "local"), plans(tmp_path / "dask")
    for ident in local:
        np.testing.assert_array_equal(
            np.array(local[ident]["plan"]["poses"]), np.array(dask[ident]["plan"]["poses"])
        )


def test_killed_batch_loses_no_finished_plan(tmp_path):
    path = fleet_file(tmp_path)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "trailerplan.cli",
            "batch",
            str(path),
            "--out",
            str(out),
            "--workers",
            "1",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + 120
    while not list((out / "plans").glob("*.json")) and time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = plans(out)
    assert 1 <= len(finished) < 3
    for rec in finished.values():
        assert rec["plan"]["status"] == "solved"  # whole files only
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "trailerplan.cli",
            "batch",
            str(path),
            "--out",
            str(out),
            "--workers",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["kept_from_earlier_run"] == len(finished)
    assert doc["counts"]["solved"] == 3
    assert not list((out / "plans").glob(".*.tmp"))


def test_failed_missions_are_recorded_and_batch_goes_on(tmp_path):
    missions = [
        MISSIONS[0],
        {"id": "into-rack", "train": "t3", "start": [10.0, 11.0, 0.0], "goal": [30.0, 8.2, 0.0]},
    ]
    summary = run_batch(load_fleet(fleet_file(tmp_path, missions)), tmp_path / "out", workers=2)
    rows = {r["id"]: r for r in summary["missions"]}
    assert rows["east"]["status"] == "solved"
    assert rows["into-rack"]["status"] == "error"
    assert "vehicle 0 (tractor)" in rows["into-rack"]["error"]


def test_fleet_errors_are_each_reported(tmp_path):
    missions = [
        MISSIONS[0],
        dict(MISSIONS[0]),  # duplicate id
        {"id": "ghost", "train": "t9", "start": [0, 0, 0], "goal": [1, 1, 0]},
        {"id": "badpose", "train": "t3", "start": [0, 0], "goal": [1, 1, 0]},
        {"id": "badopt", "train": "t3", "start": [6, 8.2, 0], "goal": [9, 8.2, 0], "options": {"seed": -1}},
        {"id": "late", "train": "t3", "start": [6, 8.2, 0], "goal": [9, 8.2, 0], "depart_at": -3},
        {"id": "rank", "train": "t3", "start": [6, 8.2, 0], "goal": [9, 8.2, 0], "priority": "high"},
    ]
    path = fleet_file(tmp_path, missions, time_margin_s=1e9)
    with pytest.raises(FleetError) as info:
        load_fleet(path)
    text = "\n".join(map(str, info.value.problems))
    for needle in [
        "mission east: duplicate id",
        "mission ghost.train: unknown train 't9'",
        "mission badpose.start: must be [x, y, yaw]",
        "mission badopt.options.seed: must be a positive integer",
        "mission late.depart_at: must be a number of seconds in [0, 604800], got -3",
        "mission rank.priority: must be an integer",
        "time_margin_s: must be a number of seconds in [0, 3600]",
    ]:
        assert needle in text
    proc = subprocess.run(
        [sys.executable, "-m", "trailerplan.cli", "batch", str(path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 7 and "Traceback" not in proc.stderr


def test_mission_ids_are_labels_and_never_name_files(tmp_path):
    # Starts inside a rack: each mission is an error at once, no search needed.
    into_rack = {"train": "t3", "start": [10.0, 11.0, 0.0], "goal": [30.0, 8.2, 0.0]}
    ids = ["../../outside", ".hidden one", "m" * 64]
    out = tmp_path / "out"
    summary = run_batch(
        load_fleet(fleet_file(tmp_path, [{"id": i, **into_rack} for i in ids])), out, workers=1
    )
    assert [r["status"] for r in summary["missions"]] == ["error"] * 3
    # Every record is in plans/, named by a digest, with its id inside.
    assert sorted(str(p.relative_to(out).parent) for p in out.rglob("*.json")) == [
        ".",
        "plans",
        "plans",
        "plans",
    ]
    assert not (tmp_path / "outside.json").exists() and not list(tmp_path.glob("*.json"))
    assert sorted(plans(out)) == sorted(ids)
    assert {r["file"] for r in summary["missions"]} == {f"plans/{p.name}" for p in (out / "plans").glob("*")}
    # Not labels: a NUL, a lone surrogate, 65 characters (before, 300 gave "File name too long").
    bad = ["a\x00b", "\ud800", "m" * 65]
    with pytest.raises(FleetError) as info:
        fleet_from_doc(
            {
                "map": "demo-warehouse",
                "trains": {"t3": str(EXAMPLES / "tugger3.yaml")},
                "missions": [{"id": i, **into_rack} for i in bad],
            },
            "fleet",
            tmp_path,
        )
    assert [p.field for p in info.value.problems] == ["missions[0].id", "missions[1].id", "missions[2].id"]
    assert all("1 to 64 printable characters" in p.message for p in info.value.problems)


HEAD_ON = [
    # Both ways along the main aisle: at the same time they meet head-on.
    {"id": "eastbound", "train": "t3", "start": [8.0, 8.2, 0.0], "goal": [33.0, 8.2, 0.0]},
    {"id": "westbound", "train": "t3", "start": [33.0, 8.2, math.pi], "goal": [8.0, 8.2, math.pi]},
]


def _bodies_over_time(plan: dict, depart: float, every: int = 4) -> tuple[list, np.ndarray]:
    """Each sample's train as one shapely geometry (rectangles built here from the spec), and its time."""
    import shapely

    spec = plan["inputs"]["train"]
    dims = [spec["tractor"], *spec["trailers"]]
    poses = np.asarray(plan["poses"])[::every]
    out = []
    for pose in poses:
        rects = []
        for (x, y, yaw), b in zip(pose, dims, strict=True):
            local = np.array(
                [
                    [-b["rear"], -b["width"] / 2],
                    [b["front"], -b["width"] / 2],
                    [b["front"], b["width"] / 2],
                    [-b["rear"], b["width"] / 2],
                ]
            )
            c, s = math.cos(yaw), math.sin(yaw)
            rects.append(shapely.Polygon(local @ np.array([[c, s], [-s, c]]) + [x, y]))
        out.append(shapely.union_all(rects))
    return out, np.asarray(plan["t"])[::every] + depart


def _meet(a: dict, da: float, b: dict, db: float, margin: float) -> bool:
    """Whether the two trains ever overlap within ``margin`` seconds of each other (brute force)."""
    import shapely

    pa, ta = _bodies_over_time(a, da)
    pb, tb = _bodies_over_time(b, db)
    tree = shapely.STRtree(pb)
    i, j = tree.query(pa, predicate="intersects")
    close = np.abs(ta[i] - tb[j]) < margin
    i, j = i[close], j[close]
    return bool(
        len(i) and (shapely.area(shapely.intersection(np.array(pa)[i], np.array(pb)[j])) > 1e-6).any()
    )


def test_conflicts_are_in_time_and_resolve_delays_the_least(tmp_path):
    margin = 5.0
    out = tmp_path / "out"
    same = run_batch(load_fleet(fleet_file(tmp_path, HEAD_ON)), out, workers=2)
    assert same["counts"]["solved"] == 2
    got = {k: v["plan"] for k, v in plans(out).items()}
    east, west = got["eastbound"], got["westbound"]
    # At the same departure the trains meet (checked sample by sample here), and the summary says so.
    assert _meet(east, 0.0, west, 0.0, margin)
    (conflict,) = same["conflicts"]
    assert conflict["missions"] == ["eastbound", "westbound"]
    assert 8.0 < conflict["place"][0] < 33.0 and abs(conflict["place"][1] - 8.2) < 1.0
    assert 0 <= conflict["window_s"][0] < conflict["window_s"][1] <= west["t"][-1] + 1
    assert same["shared_floor"]  # the same floor, spatially, whatever the times

    # Westbound leaves once eastbound has arrived, plus the margin: no conflict, and nothing re-planned.
    later = east["t"][-1] + margin + 2.0
    timed = [HEAD_ON[0], {**HEAD_ON[1], "depart_at": later}]
    apart = run_batch(load_fleet(fleet_file(tmp_path, timed)), out, workers=2)
    assert apart["kept_from_earlier_run"] == 2
    assert apart["conflicts"] == [] and apart["shared_floor"]
    assert not _meet(east, 0.0, west, later, margin)
    rows = {r["id"]: r for r in apart["missions"]}
    assert rows["westbound"]["depart_at"] == pytest.approx(later, abs=1e-3)
    assert rows["westbound"]["arrive_at"] == pytest.approx(later + west["t"][-1], abs=1e-3)

    # --resolve from the same departures: westbound (second in fleet order) waits the least it must.
    cli = subprocess.run(
        [
            sys.executable,
            "-m",
            "trailerplan.cli",
            "batch",
            str(fleet_file(tmp_path, HEAD_ON)),
            "--out",
            str(out),
            "--resolve",
            "--time-margin",
            str(margin),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert cli.returncode == 0, cli.stderr
    shown = json.loads(cli.stdout)
    assert shown["conflicts"] == []
    delay = shown["delays_s"]["westbound"]
    assert "eastbound" not in shown["delays_s"]
    assert not _meet(east, 0.0, west, delay, margin - 0.01)  # the delay is rounded to the millisecond
    assert _meet(east, 0.0, west, delay - 2.5, margin)  # pieces are about a second: nearly the least
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resolved"] is True
    assert {r["id"]: r["delay_s"] for r in summary["missions"]}["westbound"] == delay


def test_writes_of_one_file_from_many_threads_at_once_all_land(tmp_path):
    # The server writes a batch's summary from one thread per finishing mission; with one
    # temporary name per process, a thread's rename took another's file away (a failed batch).
    import threading

    from trailerplan.fleet.batch import atomic_write

    target = tmp_path / "summary.json"
    texts = [f'{{"writer": {i}}}' * 200 for i in range(8)]
    errors: list[BaseException] = []
    start = threading.Barrier(len(texts))

    def writer(text: str) -> None:
        start.wait()
        try:
            for _ in range(300):
                atomic_write(target, text)
        except BaseException as exc:  # any failure is the finding
            errors.append(exc)

    threads = [threading.Thread(target=writer, args=(t,)) for t in texts]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert target.read_text() in texts  # one writer's whole text, never a mix
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]  # no temporary left behind


def test_conflicts_in_time_use_the_speed_zones_slowed_times(tmp_path):
    # The main aisle with and without a 0.3 m/s zone; westbound leaves when eastbound has
    # long arrived at full speed, but not when the zone holds eastbound back.
    from trailerplan.maps.bundled import bundled_dir

    layout = json.loads((bundled_dir() / "demo-warehouse" / "layout.geojson").read_text())
    ring = [[12, 6.5], [28, 6.5], [28, 9.9], [12, 9.9], [12, 6.5]]
    zone = {
        "type": "Feature",
        "properties": {"role": "speed_limit", "max_speed_mps": 0.3, "name": "aisle"},
        "geometry": {"type": "Polygon", "coordinates": [ring]},
    }
    results = {}
    for name, features in (("free", layout["features"]), ("slow", [*layout["features"], zone])):
        (tmp_path / f"{name}.geojson").write_text(json.dumps({**layout, "features": features}))
    free = run_batch(
        load_fleet(fleet_file(tmp_path, HEAD_ON[:1], map="free.geojson")), tmp_path / "f", workers=2
    )
    east_free = free["missions"][0]["duration_s"]
    timed = [HEAD_ON[0], {**HEAD_ON[1], "depart_at": round(east_free + 8, 1)}]
    for name in ("free", "slow"):
        results[name] = run_batch(
            load_fleet(fleet_file(tmp_path, timed, map=f"{name}.geojson")), tmp_path / name, workers=2
        )
    fast, slow = results["free"], results["slow"]
    east_slow = slow["missions"][0]["duration_s"]
    assert east_slow > east_free + 30  # 16 m at 0.3 m/s instead of about 1.5
    assert slow["missions"][0]["arrive_at"] == pytest.approx(east_slow, abs=0.01)
    assert fast["conflicts"] == []
    assert [c["missions"] for c in slow["conflicts"]] == [["eastbound", "westbound"]]
