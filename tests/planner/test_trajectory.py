"""Drivable trajectories: continuous curvature, speed limits, times; every number re-derived here.

Curvature, speeds and accelerations are computed in the tests from the output
poses and times alone (finite differences, and scipy's quadrature for the
travel time), never from the planner's own ``kappa`` or limits tables.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from tests.checks import check_plan
from tests.scenes import make_train
from trailerplan.kinematics.rollout import wrap_angle
from trailerplan.kinematics.train import train_from_mapping, train_to_mapping
from trailerplan.maps.bundled import load_map
from trailerplan.planner.plan import plan
from trailerplan.planner.problem import Goal, PlanOptions, Start

DEMO_START = Start(6.0, 4.0, 0.0)
DEMO_GOAL = Goal(19.75, 19.5, math.pi / 2)
HITCHES = ("off_axle", "on_axle", "three_point")


def _train(hitch: str, **drive):
    spec = train_to_mapping(make_train(hitch, 3))
    spec["tractor"].update(drive)
    return train_from_mapping(spec)


def _intervals(poses: np.ndarray, vehicle: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Chord length and heading change of every interval of one vehicle's poses."""
    d = np.diff(poses[:, vehicle, :2], axis=0)
    return np.hypot(d[:, 0], d[:, 1]), wrap_angle(np.diff(poses[:, vehicle, 2]))


@pytest.fixture(scope="module")
def demo(truths):
    m = load_map("demo-warehouse")
    out = {}
    for hitch in HITCHES:
        train = _train(hitch)
        out[hitch] = (train, plan(m, train, DEMO_START, DEMO_GOAL, PlanOptions(seed=1)))
    return out


@pytest.mark.parametrize("hitch", HITCHES)
def test_curvature_is_continuous_and_within_the_steering_rate(demo, truths, hitch):
    train, p = demo[hitch]
    assert p.status == "solved" and p.metrics["curvature_continuous"] is True
    assert check_plan(truths("demo-warehouse"), p, DEMO_GOAL) == []
    ds, dyaw = _intervals(p.poses)
    kappa = dyaw / ds  # per interval, from the poses alone
    rate = train.tractor.drive.max_curvature_rate
    mid = 0.5 * (ds[:-1] + ds[1:])
    steps = np.abs(np.diff(kappa))
    # Continuous: no step bigger than the rate allows over one sample spacing (plus the
    # finite-difference noise of a few microradians per interval).
    assert steps.max() <= rate * mid.max() * 1.05 + 2e-3, steps.max()
    assert (steps / mid).max() <= rate * 1.05 + 0.1
    # Never tighter than the tractor can turn.
    assert np.abs(kappa).max() <= 1 / train.planning_radius * 1.01


def test_the_dubins_path_has_jumps_that_the_smoothing_removes(truths):
    m = load_map("demo-warehouse")
    train = _train("off_axle")
    raw = plan(m, train, DEMO_START, DEMO_GOAL, PlanOptions(seed=1, smooth_curvature=False))
    ds, dyaw = _intervals(raw.poses)
    kappa = dyaw / ds
    # A line meets a 1.2 m arc: a jump of 1/1.2 within one sample.
    assert np.abs(np.diff(kappa)).max() > 0.5
    assert raw.metrics["curvature_continuous"] is False
    assert check_plan(truths("demo-warehouse"), raw, DEMO_GOAL) == []


@pytest.mark.parametrize("hitch", HITCHES)
def test_speed_profile_respects_every_limit_for_every_vehicle(demo, hitch):
    train, p = demo[hitch]
    lim = train.tractor.drive
    v, t, s = p.v, p.t, p.s
    assert v[0] == 0 and v[-1] == 0
    assert v.max() <= lim.max_speed + 1e-9
    ds = np.diff(s)
    accel = (v[1:] ** 2 - v[:-1] ** 2) / (2 * ds)
    assert accel.max() <= lim.max_accel * (1 + 1e-6) and accel.min() >= -lim.max_decel * (1 + 1e-6)
    dt = np.diff(t)
    assert (dt > 0).all()
    for vehicle in range(train.n_vehicles):
        step, turn = _intervals(p.poses, vehicle)
        # This vehicle's own mean speed over each interval and its own curvature: a = v² κ.
        lateral = (step / dt) ** 2 * np.abs(turn) / np.maximum(step, 1e-12)
        assert lateral.max() <= lim.max_lateral_accel * 1.01, (vehicle, lateral.max())
    assert p.metrics["max_lateral_accel_mps2"] <= lim.max_lateral_accel + 1e-9


@pytest.mark.parametrize("hitch", HITCHES)
def test_times_are_the_integral_of_ds_over_v(demo, hitch):
    _, p = demo[hitch]
    v, s = p.v, p.s

    def interval(k: int) -> float:
        a, b, L = v[k] ** 2, v[k + 1] ** 2, s[k + 1] - s[k]
        # Constant acceleration within a sample interval: v² linear in s.
        return quad(lambda x: 1 / math.sqrt(max(a + (b - a) * x / L, 1e-300)), 0, L)[0]

    total = sum(interval(k) for k in range(len(s) - 1))
    assert p.t[-1] == pytest.approx(total, rel=1e-6)
    assert p.metrics["duration_s"] == pytest.approx(total, abs=1e-3)
    # No faster than driving the whole length at top speed.
    assert total > p.metrics["length_m"] / p.train.tractor.drive.max_speed


def test_a_slow_trailer_slows_the_train():
    m = load_map("demo-warehouse")
    spec = train_to_mapping(make_train("off_axle", 3))
    spec["trailers"][2]["max_speed"] = 0.4
    train = train_from_mapping(spec)
    p = plan(m, train, DEMO_START, DEMO_GOAL, PlanOptions(seed=1))
    step, _ = _intervals(p.poses, 3)
    assert (step / np.diff(p.t)).max() <= 0.4 * 1.001
    free = plan(m, _train("off_axle"), DEMO_START, DEMO_GOAL, PlanOptions(seed=1))
    assert p.metrics["duration_s"] > 1.5 * free.metrics["duration_s"]


def test_same_seed_same_trajectory(demo):
    train, p = demo["off_axle"]
    again = plan(load_map("demo-warehouse"), train, DEMO_START, DEMO_GOAL, PlanOptions(seed=1))
    assert np.array_equal(again.poses, p.poses) and np.array_equal(again.t, p.t)


def test_plan_json_carries_t_v_kappa(demo):
    _, p = demo["off_axle"]
    doc = p.to_dict()
    assert len(doc["t"]) == len(doc["v"]) == len(doc["kappa"]) == len(doc["s"])
    assert doc["metrics"]["duration_s"] == pytest.approx(doc["t"][-1], abs=1e-3)
