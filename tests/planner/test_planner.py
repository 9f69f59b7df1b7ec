"""The Planner: repeated plans on one map reuse its precomputation and give the one-shot plans."""

from __future__ import annotations

import math

import numpy as np
import pytest

import trailerplan
from tests.checks import MapTruth, check_plan
from tests.scenes import make_train
from trailerplan.planner.plan import STAGES

DEMO_START = (6.0, 4.0, 0.0)
GOALS = [(19.75, 19.5, math.pi / 2), (12.0, 4.0, 0.0)]


@pytest.fixture(scope="module")
def planner():
    return trailerplan.Planner("demo-warehouse", make_train("off_axle", n=2, link=0.5), seed=3, time_limit=10)


def test_warm_plans_are_the_one_shot_plans(planner):
    for goal in GOALS:
        warm = planner.plan(DEMO_START, goal)
        once = trailerplan.plan(
            "demo-warehouse", planner.train, start=DEMO_START, goal=goal, seed=3, time_limit=10
        )
        assert warm.status == once.status == "solved"
        assert np.array_equal(warm.poses, once.poses)
        assert check_plan(MapTruth(planner.map), warm, trailerplan.Goal(*goal)) == []


def test_the_second_plan_builds_nothing_per_map(planner):
    planner.plan(DEMO_START, GOALS[1])
    again = planner.plan(DEMO_START, GOALS[1])
    # Everything per map (the distance transform, the heuristic graph, the FCL world) is kept:
    # what is left of setup and heuristic is a few look-ups, against tenths of a second cold.
    cold = trailerplan.plan("demo-warehouse", planner.train, start=DEMO_START, goal=GOALS[1], seed=3)
    t_warm, t_cold = again.metrics["timings_s"], cold.metrics["timings_s"]
    assert t_warm["setup"] + t_warm["heuristic"] < 0.5 * (t_cold["setup"] + t_cold["heuristic"])
    assert len(planner.caches.geometry) == 1


def test_timings_name_every_stage_and_add_up_to_at_most_the_total(planner):
    result = planner.plan(DEMO_START, GOALS[0], straight_train=True)
    timings = result.metrics["timings_s"]
    assert list(timings) == list(STAGES)
    assert all(v >= 0 for v in timings.values())
    assert timings["search"] > 0 and timings["assemble"] > 0
    assert sum(timings.values()) <= result.metrics["total_time_s"] + 1e-3


def test_settings_per_plan_and_errors(planner):
    result = planner.plan(DEMO_START, GOALS[1], seed=5, tolerance_xy=0.2)
    assert result.inputs["options"]["seed"] == 5 and result.inputs["goal"]["tolerance_xy"] == 0.2
    assert planner.options.seed == 3  # a plan's own settings do not stick
    with pytest.raises(trailerplan.InvalidRequestError, match="did you mean 'seed'"):
        planner.plan(DEMO_START, GOALS[1], sed=5)
    with pytest.raises(trailerplan.InvalidMapError):
        trailerplan.Planner("demo-warehous", planner.train)


def test_the_caches_are_bounded():
    from trailerplan.planner.plan import WorldCache

    worlds = WorldCache(capacity=2)
    grid_map = trailerplan.load_map("nav2-depot")
    from trailerplan.maps.geometry import build_geometry

    geometry = build_geometry(grid_map)
    train = make_train("off_axle", n=1)
    a = worlds.get(grid_map, geometry, train, 0.0)
    assert worlds.get(grid_map, geometry, train, 0.0) is a
    worlds.get(grid_map, geometry, train, 0.1)
    worlds.get(grid_map, geometry, train, 0.2)
    assert worlds.get(grid_map, geometry, train, 0.0) is not a  # the oldest went first
