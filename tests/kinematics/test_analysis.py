import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.scenes import make_train
from trailerplan.errors import InvalidRequestError
from trailerplan.kinematics.analysis import steady_state
from trailerplan.kinematics.path import Arc, Line
from trailerplan.planner.simulate import simulate

DIFF = {"kind": "differential", "front": 0.4, "rear": 0.4, "width": 0.5}


def test_six_on_axle_links_on_r3_leave_last_trailer_1_27_inside():
    train = make_train("on_axle", n=6, link=1.0, tractor=DIFF)
    states = steady_state(train, 3.0)
    assert states[-1].offtracking == pytest.approx(1.27, abs=0.005)
    # eq. 16 per link: R_i = sqrt(R_{i-1}^2 - L^2)
    assert states[-1].radius == pytest.approx(math.sqrt(9 - 6), rel=1e-9)
    assert states[0].hitch_angle == pytest.approx(math.asin(1 / 3), rel=1e-9)  # eq. 14


@pytest.mark.parametrize("radius", [1.0, 3.0, 7.5])
def test_l_equals_d_has_zero_offtracking_and_angle_2atan(radius):
    states = steady_state(make_train("off_axle", n=4, link=0.8, offset=0.8), radius)
    for s in states:
        assert s.offtracking == pytest.approx(0, abs=1e-12)
        assert s.hitch_angle == pytest.approx(2 * math.atan(0.8 / radius), rel=1e-9)  # eq. 12
        assert s.stable
        assert not s.equilibria[1].stable


@pytest.mark.parametrize(("link", "offset"), [(0.9, 0.4), (0.4, 0.9)])
def test_sum_of_squares_rule(link, offset):
    states = steady_state(make_train("off_axle", n=3, link=link, offset=offset), 3.0)
    r = 3.0
    for s in states:
        r = math.sqrt(r**2 + offset**2 - link**2)
        assert s.radius == pytest.approx(r, rel=1e-12)
        # eq. 10 holds at the stable root
        phi = s.hitch_angle
    assert (states[-1].offtracking > 0) == (link > offset)
    assert abs(offset * math.cos(phi) - states[-2].radius * math.sin(phi) + link) < 1e-9


def test_eq10_residual_for_both_equilibria():
    L, D, R = 0.9, 0.4, 2.0
    (s,) = steady_state(make_train("off_axle", n=1, link=L, offset=D), R)
    for eq in s.equilibria:
        assert abs(D * math.cos(eq.hitch_angle) - R * math.sin(eq.hitch_angle) + L) < 1e-9
    assert [e.stable for e in s.equilibria] == [True, False]


@pytest.mark.parametrize(
    ("hitch", "link", "offset"), [("off_axle", 0.5, 0.5), ("off_axle", 0.9, 0.4), ("on_axle", 0.8, None)]
)
def test_simulation_converges_to_analytic_steady_state(hitch, link, offset):
    train = make_train(hitch, n=3, link=link, offset=offset)
    R = 2.5
    sim = simulate(train, {"segments": [Line(3.0), Arc(R, 6 * math.pi)], "start": [0, 0, 0]})
    centre = np.array([3.0, R])
    for i, s in enumerate(steady_state(train, R), start=1):
        r = np.hypot(*(sim.poses[-1, i, :2] - centre))
        assert r == pytest.approx(s.radius, abs=2e-3)
        hitch_angle = sim.poses[-1, i - 1, 2] - sim.poses[-1, i, 2]
        assert math.remainder(hitch_angle - s.hitch_angle, 2 * math.pi) == pytest.approx(0, abs=2e-3)


def test_too_small_radius_is_a_clear_error():
    with pytest.raises(InvalidRequestError, match="too small for a steady state: trailer 3"):
        steady_state(make_train("on_axle", n=6, link=1.0, tractor=DIFF), 1.5)
    with pytest.raises(InvalidRequestError, match="radius"):
        steady_state(make_train("on_axle", n=1), -1.0)


def _four_segment_path():
    q = math.pi / 2
    return [Line(4), Arc(1.0, q), Line(4), Arc(1.0, -q), Line(4), Arc(1.0, -q), Line(4)]


def test_paper_ranking_on_four_segment_path():
    """Paper §4.2: off_axle L=D tracks best, three_point next, on_axle worst; narrowest corridor."""
    ref = {"segments": _four_segment_path(), "start": [0.0, 0.0, 0.0]}
    trains = {
        "off_axle": make_train("off_axle", n=4, link=0.5, offset=0.5),
        "three_point": make_train("three_point", n=4, link=1.0),
        "on_axle": make_train("on_axle", n=4, link=1.0),
    }
    sims = {k: simulate(t, ref) for k, t in trains.items()}
    err = {k: float(s.errors.max()) for k, s in sims.items()}
    width = {k: s.corridor.width for k, s in sims.items()}
    assert err["off_axle"] < err["three_point"] < err["on_axle"], err
    assert width["off_axle"] < width["three_point"] < width["on_axle"], width


@settings(max_examples=20, deadline=None)
@given(radius=st.floats(1.5, 10.0), link=st.floats(0.2, 1.0), n=st.integers(1, 5))
def test_offtracking_grows_with_number_of_on_axle_links(radius, link, n):
    if radius**2 <= (n + 1) * link**2:
        return
    off = [s.offtracking for s in steady_state(make_train("on_axle", n=n + 1, link=link), radius)]
    assert all(b > a for a, b in itertools.pairwise(off))


def test_path_measures_tolerate_repeated_points():
    from trailerplan.kinematics.analysis import lateral_offsets

    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    np.testing.assert_allclose(lateral_offsets(np.array([[1.0, 0.5], [1.5, -0.25]]), path), [0.5, -0.25])


def _hairpin(gap: float = 0.5, step: float = 0.03) -> np.ndarray:
    """A path out along x, round a half circle and back, its two legs ``gap`` apart."""
    out = np.column_stack([np.arange(0.0, 4.0, step), np.zeros(int(np.ceil(4.0 / step)))])
    a = np.arange(0.0, math.pi, step / (gap / 2))
    turn = np.column_stack([4.0 + gap / 2 * np.sin(a), gap / 2 - gap / 2 * np.cos(a)])
    back = np.column_stack([np.arange(4.0, -0.01, -step), np.full(int(np.ceil(4.01 / step)), gap)])
    return np.vstack([out, turn, back])


def test_nearest_points_are_exact_where_the_path_doubles_back():
    """Against shapely's nearest point, with each point's first guess on the wrong leg."""
    import shapely

    from trailerplan.kinematics.analysis import path_coordinates

    path = _hairpin()
    rng = np.random.default_rng(5)
    # (K, 2, 2): sample k's two points lie nearer one leg, then the other, in turns, so a walk
    # from the same point's nearest segment one sample before starts on the far leg.
    x = np.linspace(0.2, 3.8, 400)
    y = np.where(np.arange(400) % 2 == 0, 0.2, 0.3) + rng.normal(0, 0.02, 400)
    pts = np.stack([np.column_stack([x, y]), np.column_stack([x + 0.01, 0.5 - y + 0.1])], axis=1)
    pts = np.concatenate([pts, rng.uniform([-1, -1], [5, 1.5], (400, 2, 2))])
    station, offset = path_coordinates(pts, path)
    line, points = shapely.LineString(path), shapely.points(pts.reshape(-1, 2))
    np.testing.assert_allclose(np.abs(offset).ravel(), shapely.distance(line, points), atol=1e-9)
    np.testing.assert_allclose(station.ravel(), shapely.line_locate_point(line, points), atol=1e-9)
    # The hairpin turns left: between its legs is left of both, beside them right of either.
    along = (pts[..., 0] > 0.1) & (pts[..., 0] < 3.9)
    inside = along & (pts[..., 1] > 0.01) & (pts[..., 1] < 0.49)
    outside = along & ((pts[..., 1] < -0.01) | (pts[..., 1] > 0.51))
    assert inside.sum() > 800 and outside.sum() > 100
    assert (offset[inside] > 0).all() and (offset[outside] < 0).all()
    assert ((station[inside] < 4.0) == (pts[inside][:, 1] < 0.25)).mean() > 0.95  # which leg is nearer


@pytest.mark.parametrize("hitch", ["off_axle", "on_axle"])
def test_corridor_profile_against_brute_force(hitch):
    """Left and right reaches per sample against shapely's nearest points of every body point."""
    from tests.checks import corridor_reference
    from trailerplan.kinematics.analysis import corridor_profile, extended_path
    from trailerplan.kinematics.path import sample_segments
    from trailerplan.kinematics.rollout import rollout

    train = make_train(hitch, n=3, link=0.6)
    segments = [Line(1.0), Arc(1.5, 1.4), Line(0.5), Arc(1.8, -2.6), Arc(1.4, 1.0), Line(2.0)]
    tractor, s = sample_segments(segments, (2.0, 1.0, 0.3), spacing=0.03)
    poses = rollout(tractor, train, np.full(3, 0.3))
    left, right = corridor_profile(poses, s, train, extended_path(tractor, train))
    want_left, want_right = corridor_reference(poses, s, train)
    np.testing.assert_allclose(left, want_left, atol=1e-9)
    np.testing.assert_allclose(right, want_right, atol=1e-9)
    # Each side reaches at least half a body's width somewhere, and the trailers cut in on the turns.
    assert left.max() > 0.3 and right.max() > 0.3
