"""Dubins curves in closed form against OMPL's own, the planner's distance."""

import math

import numpy as np
import ompl.base as ob
from hypothesis import given, settings
from hypothesis import strategies as st

from trailerplan.planner.dubins import dubins_words, sample_dubins, shortest_dubins

coord = st.floats(-8.0, 8.0, allow_nan=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False)
pose = st.tuples(coord, coord, angle).map(np.array)
radius = st.sampled_from([0.02, 0.6, 1.2, 3.0])


class _Ompl:
    """OMPL's Dubins spaces by radius; a space outlives the states it allocated (or they crash)."""

    def __init__(self) -> None:
        self._spaces: dict[float, tuple] = {}

    def length(self, a: np.ndarray, b: np.ndarray, r: float) -> float:
        if r not in self._spaces:
            space = ob.DubinsStateSpace(r)
            bounds = ob.RealVectorBounds(2)
            bounds.setLow(-100.0)
            bounds.setHigh(100.0)
            space.setBounds(bounds)
            space.setup()  # without it, distance() crashes
            self._spaces[r] = (space, space.allocState(), space.allocState())
        space, sa, sb = self._spaces[r]
        space.copyFromReals(sa, [float(v) for v in a])
        space.copyFromReals(sb, [float(v) for v in b])
        return float(space.distance(sa, sb))


_ompl = _Ompl()


# Poses a hair apart, where rounding decides between no motion and a loop round.
hair = st.tuples(*[st.floats(-1e-6, 1e-6)] * 3).map(np.array)
nearly = st.tuples(pose, hair).map(lambda p: (p[0], p[0] + p[1]))


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.tuples(pose, pose), nearly), radius)
def test_shortest_word_is_as_long_as_ompls_curve(ab, r):
    a, b = ab
    _, lengths = shortest_dubins(a, b, r)
    # To rounding; a hair apart, the loop's length is only good to about 1e-6 of the radius,
    # but both must agree on no motion against a loop round.
    assert math.isclose(sum(lengths) * r, _ompl.length(a, b, r), rel_tol=1e-9, abs_tol=1e-5 * r)
    # The shortest is the least of all the feasible words.
    assert sum(lengths) == min(sum(w) for _, w in dubins_words(a, b, r))


@settings(max_examples=300, deadline=None)
@given(pose, pose, radius)
def test_samples_run_from_start_to_goal_along_the_curve(a, b, r):
    arc_step, line_step = 0.03, 0.2
    q = sample_dubins(a, b, r, arc_step, line_step)
    assert np.allclose(q[0, :2], a[:2], atol=1e-12)
    assert abs(math.remainder(q[0, 2] - a[2], 2 * math.pi)) < 1e-12
    assert np.allclose(q[-1, :2], b[:2], atol=1e-6)
    assert abs(math.remainder(q[-1, 2] - b[2], 2 * math.pi)) < 1e-6
    step = np.hypot(*np.diff(q[:, :2], axis=0).T)
    turn = np.abs(np.remainder(np.diff(q[:, 2]) + math.pi, 2 * math.pi) - math.pi)
    on_arc = turn > 1e-9
    # Arc steps lie on a circle of the radius (chord 2 r sin(turn / 2)), at most arc_step apart.
    assert np.allclose(step[on_arc], 2 * r * np.sin(turn[on_arc] / 2), atol=1e-9)
    assert (turn[on_arc] <= arc_step / r + 1e-9).all()
    assert (step[~on_arc] <= line_step + 1e-9).all()
    # Arc length plus straight length is the curve's length.
    length = sum(shortest_dubins(a, b, r)[1]) * r
    assert math.isclose(r * turn[on_arc].sum() + step[~on_arc].sum(), length, rel_tol=1e-6, abs_tol=1e-6)
