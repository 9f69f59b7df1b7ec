"""bench/planning.py --at-default: success at the 0.10 m default beside zero margin, exclusions counted."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import shapely

from tests.checks import MapTruth
from tests.scenes import benchmark_train
from trailerplan.kinematics.geometry import body_corners
from trailerplan.kinematics.rollout import chain_positions
from trailerplan.maps.bundled import load_map

ROOT = Path(__file__).resolve().parents[1]


def _overlaps(truth: MapTruth, pose: list[float], margin: float) -> bool:
    train = benchmark_train()
    chain = chain_positions(np.array(pose[:3]), np.full(len(train.trailers), pose[2]), train)
    bodies = shapely.polygons(body_corners(chain[None], train)[0])
    return bool(truth.overlapping(bodies, margin).any())


def test_default_margin_mode_counts_the_missions_it_must_exclude():
    # nav2-depot's missions 8 and 9: the 10th starts within 0.10 m of a rack.
    proc = subprocess.run(
        [sys.executable, "planning.py", "--offset", "8", "--limit", "2", "--at-default", "--planners", "rrt",
         "--maps", "nav2-depot", "--time-limit", "1", "--rows"],
        cwd=ROOT / "bench", capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    at = doc["maps"]["nav2-depot"]["at_default_margin"]
    assert at["clearance_m"] == 0.1 and at["missions"] == 1
    assert at["excluded"]["count"] == 1 and at["excluded"]["missions"][0]["id"] == "nav2-depot-09"
    assert doc["summary_at_default_margin"]["excluded"] == 1
    assert 0 <= at["success_rate"] <= 1 and "zero_margin_success_rate_same_missions" in at
    # Independently: that mission's start overlaps the map once grown by 0.10 m, and not at 0.
    missions = json.loads((ROOT / "bench" / "missions" / "nav2-depot.json").read_text())["missions"]
    start = next(m for m in missions if m["id"] == "nav2-depot-09")["start"]
    truth = MapTruth(load_map("nav2-depot"))
    assert _overlaps(truth, start, 0.1) and not _overlaps(truth, start, 0.0)
    # The zero-margin figures are still there, over both missions.
    assert doc["maps"]["nav2-depot"]["results"]["rrt"]["missions"] == 2
