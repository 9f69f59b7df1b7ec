import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from tests.scenes import HITCHES, make_train
from trailerplan.kinematics.path import Arc, Line, sample_segments
from trailerplan.kinematics.rollout import rollout, wrap_angle


def _curvature_profile(segments):
    """Piecewise-constant curvature kappa(s) of a line/arc path and its total length."""
    edges, kappas, s = [0.0], [], 0.0
    for seg in segments:
        s += seg.length
        edges.append(s)
        kappas.append(0.0 if isinstance(seg, Line) else math.copysign(1 / seg.radius, seg.angle))
    return np.array(edges), np.array(kappas)


def reference_headings(train, segments, s_eval):
    """The paper's equations (1)-(7) integrated independently with a tight tolerance.

    Tractor speed 1 in arc length; state = [theta_0, theta_1..theta_N].
    """
    edges, kappas = _curvature_profile(segments)
    L = [t.link_length for t in train.trailers]
    D = [t.hitch_offset for t in train.trailers]
    kinds = [t.hitch for t in train.trailers]
    mu = [t.steering_gain for t in train.trailers]
    n = len(L)

    def rhs(s, th):
        j = min(np.searchsorted(edges, s, side="right") - 1, len(kappas) - 1)
        w = [kappas[j]]
        v = [1.0]
        if all(k != "three_point" for k in kinds):
            for i in range(1, n + 1):
                d = th[i - 1] - th[i]
                w.append((math.sin(d) * v[i - 1] - math.cos(d) * w[i - 1] * D[i - 1]) / L[i - 1])
                v.append(math.cos(d) * v[i - 1] + math.sin(d) * w[i - 1] * D[i - 1])
            return w
        # DESIGN §1, eqs. 5-7 with absolute steering directions phi.
        phi = [th[0]] + [th[i] + mu[i - 1] * (th[i + 1] - th[i]) if i < n else th[i] for i in range(1, n + 1)]
        for i in range(1, n + 1):
            vi = math.cos(phi[i - 1] - th[i]) / math.cos(phi[i] - th[i]) * v[i - 1]
            w.append((math.sin(phi[i - 1] - th[i]) * v[i - 1] - math.sin(phi[i] - th[i]) * vi) / L[i - 1])
            v.append(vi)
        return w

    sol = solve_ivp(
        rhs, (0, s_eval[-1]), np.zeros(n + 1), t_eval=s_eval, rtol=1e-10, atol=1e-12, max_step=0.01
    )
    return sol.y.T  # (K, N+1)


@pytest.mark.parametrize("hitch", HITCHES)
@pytest.mark.parametrize("link", [0.5, 1.0])
def test_rollout_matches_reference_integration(hitch, link):
    train = make_train(hitch, n=4, link=link)
    segments = [Line(2.0), Arc(1.5, 1.8), Line(1.0), Arc(2.0, -2.5), Line(3.0)]
    poses, s = sample_segments(segments, spacing=0.05)
    got = rollout(poses, train)[:, :, 2]
    ref = reference_headings(train, segments, s)
    err = np.abs(wrap_angle(got - ref)).max()
    assert err < 1e-3, f"{hitch}: max heading error {err:.2e} rad"
    # Not trivially zero: the trailers really turned.
    assert np.abs(ref[:, -1]).max() > 0.5


@pytest.mark.parametrize("hitch", HITCHES)
def test_batch_equals_single(hitch):
    train = make_train(hitch, n=3)
    rng = np.random.default_rng(7)
    segs = [[Line(1.0), Arc(1.5 + rng.random(), rng.uniform(-2, 2))] for _ in range(5)]
    single = [
        sample_segments(sg, start=(rng.uniform(-5, 5), 0, rng.uniform(-3, 3)), spacing=0.05)[0] for sg in segs
    ]
    k = min(len(p) for p in single)
    batch = np.stack([p[:k] for p in single])
    yaws = rng.uniform(-0.3, 0.3, size=(5, 3)) + batch[:, :1, 2]
    got = rollout(batch, train, yaws)
    for b in range(5):
        np.testing.assert_allclose(got[b], rollout(batch[b], train, yaws[b]), atol=1e-9)


def test_rigid_chain_geometry_is_kept():
    train = make_train("off_axle", n=3, link=0.7, offset=0.4)
    poses, _ = sample_segments([Line(1), Arc(1.3, 2.0)], spacing=0.05)
    out = rollout(poses, train)
    for i in range(1, 4):
        hitch = out[:, i - 1, :2] - 0.4 * np.stack([np.cos(out[:, i - 1, 2]), np.sin(out[:, i - 1, 2])], -1)
        np.testing.assert_allclose(np.hypot(*(hitch - out[:, i, :2]).T), 0.7, atol=1e-9)


poses_st = st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-math.pi, math.pi))


@settings(max_examples=30, deadline=None)
@given(start=poses_st, length=st.floats(0.5, 20), hitch=st.sampled_from(HITCHES), n=st.integers(1, 5))
def test_straight_path_keeps_straight_train_straight(start, length, hitch, n):
    train = make_train(hitch, n=n)
    poses, _ = sample_segments([Line(length)], start=start, spacing=0.05)
    out = rollout(poses, train)
    assert np.abs(wrap_angle(out[:, :, 2] - start[2])).max() < 1e-9


@settings(max_examples=25, deadline=None)
@given(
    shift=poses_st,
    hitch=st.sampled_from(HITCHES),
    radius=st.floats(1.0, 5.0),
    angle=st.floats(-3, 3).filter(lambda a: abs(a) > 0.05),
)
def test_rollout_is_invariant_under_rigid_motions(shift, hitch, radius, angle):
    train = make_train(hitch, n=3)
    segs = [Line(1.0), Arc(radius, angle), Line(1.0)]
    base, _ = sample_segments(segs, start=(0, 0, 0), spacing=0.05)
    moved, _ = sample_segments(segs, start=shift, spacing=0.05)
    a = rollout(base, train)
    b = rollout(moved, train)
    c, s = math.cos(shift[2]), math.sin(shift[2])
    xy = a[..., :2] @ np.array([[c, s], [-s, c]]) + np.array(shift[:2])
    np.testing.assert_allclose(b[..., :2], xy, atol=1e-6)
    np.testing.assert_allclose(wrap_angle(b[..., 2] - a[..., 2] - shift[2]), 0, atol=1e-6)


def test_compiled_tractrix_matches_reference_recurrence():
    import math as m

    from trailerplan.kinematics.rollout import _tractrix

    train = make_train("off_axle", n=3, link=0.6, offset=0.4)
    poses, _ = sample_segments([Line(1), Arc(1.3, 2.0), Arc(2.0, -1.0)], spacing=0.04)
    yaws = [0.1, -0.2, 0.3]
    ref = np.array(
        _tractrix(m, *[poses[:, j].tolist() for j in range(3)], list(yaws), [0.6] * 3, [0.4] * 3)
    ).T
    from trailerplan.kinematics.rollout import rollout_headings

    got = rollout_headings(poses, train, np.array(yaws), max_step=np.inf)
    np.testing.assert_allclose(got, ref, atol=1e-12)


def test_tractor_without_trailers():
    from tests.scenes import TRACTOR
    from trailerplan.kinematics.rollout import chain_positions
    from trailerplan.kinematics.train import train_from_mapping

    train = train_from_mapping({"tractor": TRACTOR, "trailers": []})
    poses, _ = sample_segments([Line(1.0), Arc(2.0, 1.0)], spacing=0.05)
    out = rollout(poses, train)
    assert out.shape == (len(poses), 1, 3)
    np.testing.assert_allclose(out[:, 0], np.column_stack([poses[:, :2], wrap_angle(poses[:, 2])]))
    assert chain_positions(np.zeros((5, 3)), np.zeros((5, 0)), train).shape == (5, 1, 3)
