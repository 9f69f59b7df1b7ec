"""Filleted polylines: the arcs sit where geometry puts them, and tighten only when they must."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.checks import fillet_route
from trailerplan.errors import InvalidRequestError
from trailerplan.kinematics.path import fillet_polyline
from trailerplan.kinematics.rollout import wrap_angle


def test_a_right_angle_is_rounded_by_a_quarter_circle_tangent_to_both_lines():
    path = fillet_polyline([(0, 0), (5, 0), (5, 5)], radius=2.0, spacing=0.01)
    (corner,) = path.corners
    assert corner.radius == 2.0 and corner.tangent == pytest.approx(2.0)
    assert corner.s_start == pytest.approx(3.0) and corner.s_end == pytest.approx(3.0 + math.pi)
    on_arc = (path.s > corner.s_start + 1e-9) & (path.s < corner.s_end - 1e-9)
    # Every arc sample is 2 m from the centre (3, 2), heading along the tangent.
    xy = path.poses[on_arc, :2]
    assert np.hypot(xy[:, 0] - 3, xy[:, 1] - 2) == pytest.approx(np.full(len(xy), 2.0), abs=1e-9)
    mid = path.poses[path.index_at(corner.s_mid)]
    assert mid[:2] == pytest.approx([3 + 2 * math.sin(math.pi / 4), 2 - 2 * math.cos(math.pi / 4)], abs=0.01)
    assert path.length == pytest.approx(3 + math.pi + 3)
    assert not path.tight


def test_two_corners_sharing_a_short_line_tighten_in_proportion():
    # Both 90° corners ask for 1 m of the 1.5 m line between them: each gets 0.75 m.
    path = fillet_polyline([(0, 0), (3, 0), (3, 1.5), (6, 1.5)], radius=1.0)
    assert [c.tangent for c in path.corners] == pytest.approx([0.75, 0.75])
    assert [c.radius for c in path.corners] == pytest.approx([0.75, 0.75])
    assert path.tight == path.corners
    # The same corners on lines with room keep the radius.
    roomy = fillet_polyline([(0, 0), (3, 0), (3, 3), (6, 3)], radius=1.0)
    assert [c.radius for c in roomy.corners] == [1.0, 1.0] and not roomy.tight


def test_straight_on_and_doubling_back():
    path = fillet_polyline([(0, 0), (2, 0), (4, 0)], radius=1.0)
    assert path.corners[0].turn == 0 and path.corners[0].s_start == pytest.approx(2.0)
    back = fillet_polyline([(0, 0), (2, 0), (0, 0)], radius=1.0)
    (pivot,) = back.corners
    assert abs(pivot.turn) == pytest.approx(math.pi) and pivot.radius == 0 and back.tight == (pivot,)
    # The pivot turns on the spot: samples at (2, 0) sweep the heading by half a turn.
    at = np.hypot(back.poses[:, 0] - 2, back.poses[:, 1]) < 1e-9
    assert abs(wrap_angle(back.poses[at][-1, 2] - back.poses[at][0, 2])) == pytest.approx(math.pi)


@pytest.mark.parametrize(
    ("points", "radius"), [([(0, 0)], 1.0), ([(0, 0), (0, 0)], 1.0), ([(0, 0), (1, 0)], -1.0)]
)
def test_bad_input_is_refused(points, radius):
    with pytest.raises(InvalidRequestError):
        fillet_polyline(points, radius)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(1.5, 6.0), st.floats(-2.6, 2.6)),  # (line length, turn at its end)
        min_size=2,
        max_size=6,
    ),
    st.floats(0.2, 2.0),
)
def test_it_agrees_with_the_tests_own_construction_wherever_the_arcs_fit(legs, radius):
    heading, p = 0.0, np.zeros(2)
    points = [p.copy()]
    for length, turn in legs:
        p = p + length * np.array([math.cos(heading), math.sin(heading)])
        points.append(p.copy())
        heading += turn
    ours = fillet_polyline(points, radius, spacing=0.005)
    theirs, s, arcs = fillet_route(points, radius, step=0.005)
    if theirs is None:  # some arc has no room: exactly those corners are tightened
        assert ours.tight
        return
    assert not ours.tight
    assert ours.length == pytest.approx(s[-1], abs=1e-9)
    for c, (a, b) in zip(ours.corners, arcs, strict=True):
        assert (c.s_start, c.s_end) == pytest.approx((a, b), abs=1e-9)
    # Pose by pose at the same arc length, within a sampling step's chord error.
    x = np.interp(s, ours.s, ours.poses[:, 0])
    y = np.interp(s, ours.s, ours.poses[:, 1])
    assert np.hypot(x - theirs[:, 0], y - theirs[:, 1]).max() < 1e-4
    # No heading jump anywhere: the path is smooth, its curvature at most 1/radius.
    dyaw = np.abs(wrap_angle(np.diff(ours.poses[:, 2])))
    assert (dyaw <= np.diff(ours.s) / radius + 1e-9).all()
