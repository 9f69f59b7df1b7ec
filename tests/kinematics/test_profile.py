"""Properties of the profile functions (Hypothesis), each against an independent computation."""

from __future__ import annotations

import numpy as np
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from trailerplan.kinematics.profile import (
    arrival_times,
    rate_limited_curvature,
    speed_profile,
    track_path,
    vertex_curvature,
)

_steps = st.lists(st.tuples(st.floats(0.3, 5.0), st.sampled_from([-0.8, 0.0, 0.8])), min_size=2, max_size=8)


def _piecewise(pieces: list[tuple[float, float]], h: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    s = np.arange(0, sum(length for length, _ in pieces) + 1e-9, h)
    edges = np.cumsum([0.0] + [length for length, _ in pieces])
    k = np.array([pieces[min(np.searchsorted(edges, x, side="right") - 1, len(pieces) - 1)][1] for x in s])
    return s, k


@settings(max_examples=60, deadline=None)
@given(_steps, st.floats(0.3, 3.0))
def test_ramps_keep_the_rate(pieces, rate):
    s, k = _piecewise(pieces)
    out = rate_limited_curvature(s, k, rate)
    assert np.abs(np.diff(out) / np.diff(s)).max() <= rate * (1 + 1e-6)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 0.8), _steps, st.floats(1.0, 3.0), st.sampled_from([-0.8, 0.0, 0.8]))
def test_ramps_keep_the_heading_change(first, middle, rate, last):
    # Ramps of at most 1.6 / rate <= 1.6 m: with 2 m at both ends no ramp overruns both ends.
    s, k = _piecewise([(2.0, first), *middle, (2.0, last)])
    out = rate_limited_curvature(s, k, rate)
    # Heading change, against the trapezoid of the steps themselves (one sample of slack per jump).
    jumps = int((np.abs(np.diff(k)) > 0).sum())
    assert abs(np.trapezoid(out, s) - np.trapezoid(k, s)) <= 1.6 * 0.01 * (jumps + 1)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.05, 3.0), min_size=3, max_size=60), st.floats(0.1, 2.0), st.floats(0.1, 2.0))
def test_speed_profile_obeys_limits_and_ends_at_rest(limits, accel, decel):
    s = np.cumsum([0.0] + [0.2] * (len(limits) - 1))
    v = speed_profile(s, np.array(limits), accel, decel)
    assert v[0] == 0 and v[-1] == 0
    assert (v <= np.array(limits) + 1e-12).all()
    a = (v[1:] ** 2 - v[:-1] ** 2) / (2 * np.diff(s))
    assert a.max() <= accel * (1 + 1e-9) and a.min() >= -decel * (1 + 1e-9)
    t = arrival_times(s, v)
    assert (np.diff(t) > 0).all()


def test_speed_profile_is_the_fastest_such_profile():
    # Bang-bang on a long straight: accelerate at a, cruise, brake at d.
    s = np.linspace(0, 20, 2001)
    v = speed_profile(s, np.full(len(s), 1.5), 0.5, 0.8)
    expect = np.minimum.reduce([np.full(len(s), 1.5), np.sqrt(2 * 0.5 * s), np.sqrt(2 * 0.8 * (20 - s))])
    assert np.allclose(v, expect, atol=1e-9)
    # t: accelerate 3 s (2.25 m), brake 1.875 s (1.40625 m), cruise the rest at 1.5 m/s.
    assert abs(arrival_times(s, v)[-1] - (3 + 1.875 + (20 - 2.25 - 1.40625) / 1.5)) < 1e-3


def test_vertex_curvature_of_a_circle():
    th = np.linspace(0, np.pi, 181)
    s, k = vertex_curvature(np.stack([2 * np.sin(th), 2 - 2 * np.cos(th)], axis=1))
    assert np.allclose(k, 0.5, rtol=1e-4) and abs(s[-1] - 2 * np.pi) < 1e-3


def test_tracking_a_right_angle_rejoins_the_line_and_keeps_the_rate():
    # Straight east 5 m, a quarter circle of radius 1.25 m to the left, straight north 5 m.
    h = 0.01
    a = np.arange(0, 5, h)
    arc = np.arange(0, np.pi / 2 * 1.25, h) / 1.25
    b = np.arange(h, 5, h)
    xy = np.concatenate(
        [
            np.stack([a, 0 * a], 1),
            np.stack([5 + 1.25 * np.sin(arc), 1.25 - 1.25 * np.cos(arc)], 1),
            np.stack([6.25 + 0 * b, 1.25 + b], 1),
        ]
    )
    d = np.diff(xy, axis=0)
    yaw = np.concatenate([[0.0], np.arctan2(d[:, 1], d[:, 0])])
    ref = np.column_stack([xy, yaw])
    s, k = vertex_curvature(xy)
    poses, kappa = track_path(ref, rate_limited_curvature(s, k, 0.85), 1.0, 0.8, h / 2)
    rate = np.abs(np.diff(kappa)) / (h / 2)
    assert rate.max() <= 1.0 + 1e-9 and np.abs(kappa).max() <= 0.8 + 1e-12
    # Never far from the reference, and back on the line x = 6.25, heading north, by the end.
    line = shapely.LineString(xy)
    # A turn at the tightest radius is cut by about a tenth of a metre: clothoids need room.
    assert shapely.distance(line, shapely.points(poses[:, :2])).max() < 0.15
    tail = poses[poses[:, 1] > 5.75]
    assert np.abs(tail[:, 0] - 6.25).max() < 0.01 and np.abs(tail[:, 2] - np.pi / 2).max() < 0.02
