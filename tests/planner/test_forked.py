"""Restarts in a forked helper: the same plan as one process makes, and no process left behind."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from tests.checks import MapTruth, check_plan
from tests.scenes import benchmark_train
from trailerplan.maps.bundled import load_map
from trailerplan.planner.forked import Forked, Split
from trailerplan.planner.plan import PlanCaches, plan
from trailerplan.planner.problem import Goal, PlanOptions, Start

# Two long route-graph missions of bench/missions/nav2-warehouse.json (08 and 13): their
# lower bounds (26.6 m, 30.8 m) are over SHORT_MISSION_M, so their restarts are forked.
MISSIONS = [
    ((-6.25, -6.3, 1.5708), (-8.5, 20.5, 3.1416)),
    ((8.75, -3.15, 3.1416), (-8.5, 20.5, 3.1416)),
]


def _children() -> set[int]:
    """This process's live child processes, from /proc (a reaped child is gone from it)."""
    out: set[int] = set()
    for task in Path(f"/proc/{os.getpid()}/task").iterdir():
        text = (task / "children").read_text().split()
        out |= {int(p) for p in text}
    return out


@pytest.fixture(scope="module")
def scene():
    return load_map("nav2-warehouse"), benchmark_train(), PlanCaches()


def test_a_forked_child_answers_and_is_reaped():
    before = _children()
    child = Forked.start(lambda: {"sum": sum(range(100))})
    assert child is not None
    assert child.result(lambda: False) == (True, {"sum": 4950})
    assert _children() == before


def test_a_child_that_fails_answers_nothing_and_a_killed_one_is_gone():
    failing = Forked.start(lambda: 1 / 0)
    assert failing is not None and failing.result(lambda: False) == (False, None)
    slow = Forked.start(lambda: time.sleep(30))
    assert slow is not None
    t = time.perf_counter()
    assert slow.result(lambda: time.perf_counter() - t > 0.2) == (False, None)
    assert time.perf_counter() - t < 5 and slow.pid not in _children()
    assert failing.pid not in _children()


@pytest.mark.parametrize("mission", MISSIONS)
def test_forked_restarts_give_the_plan_one_process_gives(scene, mission):
    grid_map, train, caches = scene
    start, goal = Start(*mission[0]), Goal(*mission[1])
    options = PlanOptions(seed=1, clearance_m=0.0)
    before = _children()  # other tests' servers and brokers may run beside this one
    one = plan(grid_map, train, start, goal, options, caches=caches)
    two = plan(grid_map, train, start, goal, options, caches=caches, restart_processes=2)
    assert one.status == two.status == "solved"
    assert one.metrics["lower_bound_m"] > 15.0  # a long mission: the helper took part
    assert np.array_equal(one.poses, two.poses)
    for key in ("length_m", "motions_checked", "candidates"):
        assert one.metrics[key] == two.metrics[key]
    # The helper made some or all of the restarts taken (the worker those left after its
    # own first search).
    assert "restarts_forked" not in one.metrics
    assert 1 <= two.metrics["restarts_forked"] <= two.metrics["restarts"]
    assert check_plan(MapTruth(grid_map), two, goal) == []
    assert _children() <= before


def test_a_cancelled_plan_leaves_no_helper(scene):
    grid_map, train, caches = scene
    start, goal = Start(*MISSIONS[0][0]), Goal(*MISSIONS[0][1])
    before = _children()
    t0 = time.perf_counter()
    # Cancelled a little into the plan: while the helper is still making its restarts.
    out = plan(
        grid_map,
        train,
        start,
        goal,
        PlanOptions(seed=1, clearance_m=0.0),
        caches=caches,
        restart_processes=2,
        should_stop=lambda: time.perf_counter() - t0 > 0.15,
    )
    assert out.status in ("solved", "no_path")
    assert _children() <= before


def test_a_split_gives_every_item_once_to_whichever_end_asks_first():
    # The child takes from the front in a forked process while the parent takes from the back.
    split = Split.of(40)
    child = Forked.start(lambda: list(iter(split.front, None)))
    mine = list(iter(split.back, None))
    assert child is not None
    ok, theirs = child.result(lambda: False)
    split.close()
    assert ok and sorted(theirs + mine) == list(range(1, 41))
    assert theirs == sorted(theirs) and mine == sorted(mine, reverse=True)
