"""Roll a passive trailer chain out behind a given tractor motion.

Vehicle 0 is the tractor, 1..N the trailers. Poses are ``[x, y, yaw]``
(metres, radians, map frame); a trailer's pose is its axle centre. A trailer's
heading is the only state: positions follow from the rigid chain
``P_i = P_{i-1} - D_i u(theta_{i-1}) - L_i u(theta_i)``.

Two integrators, one model (DESIGN §1, paper eqs. 1-7):

* Unsteered chains (off_axle, on_axle): between two samples the hitch point is
  taken to move along the straight chord joining its two positions; along a
  straight hitch motion of length ``s`` the trailer obeys the tractrix law
  ``tan(psi/2) <- tan(psi/2) exp(-s/L)`` exactly (``psi`` = trailer heading
  minus chord direction). This is eqs. 1-2 integrated exactly for a polygonal
  hitch path; the only error is the chord's departure from the true hitch
  curve, O(ds^2 kappa). Unconditionally stable.
* Chains with a three_point trailer: the chain is coupled both ways (a steered
  trailer looks at its follower), so all headings are integrated together with
  one classical RK4 step per sample interval, the tractor's heading varying
  linearly within the interval (an arc).

Accuracy: input intervals longer than ``max_step`` (default 0.025 m) are
subdivided along constant-curvature arcs; at that step both integrators stay
within 1e-3 rad of a tolerance-1e-10 reference integration of the paper's
equations on paths whose radius is at least the link length
(``tests/kinematics/test_rollout.py`` checks it).

The tractrix recurrence is compiled with numba (the planner's inner loop: one
motion of ~100 samples costs tens of microseconds instead of milliseconds);
:func:`_tractrix` is the same recurrence in plain Python, kept as the
readable reference the tests compare the kernel with. The RK4 step code is
written once against a math backend: Python floats with :mod:`math` for one
motion, numpy columns for a batch.
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import numba
import numpy as np

from trailerplan.kinematics.train import Train

__all__ = [
    "DEFAULT_MAX_STEP",
    "chain_positions",
    "rollout",
    "rollout_headings",
    "subdivide",
    "wrap_angle",
]

# Internal step bound (m) that keeps headings within 1e-3 rad of the exact solution.
DEFAULT_MAX_STEP = 0.025


def wrap_angle(a: np.ndarray | float) -> Any:
    """Wrap angles to [-pi, pi). Any shape, radians."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _tractrix(m: ModuleType, X: list, Y: list, T: list, th: list, L: list, D: list) -> list:
    """Exact-per-chord rollout of an unsteered chain; returns per-trailer heading lists."""
    n = len(L)
    out = [[t] for t in th]
    # Hitch positions at the first sample.
    hx, hy = [], []
    px, py, pt = X[0], Y[0], T[0]
    for i in range(n):
        hxi = px - D[i] * m.cos(pt)
        hyi = py - D[i] * m.sin(pt)
        hx.append(hxi)
        hy.append(hyi)
        px = hxi - L[i] * m.cos(th[i])
        py = hyi - L[i] * m.sin(th[i])
        pt = th[i]
    sin, cos, atan2, exp, hypot = m.sin, m.cos, m.atan2, m.exp, m.hypot
    for k in range(1, len(X)):
        px, py, pt = X[k], Y[k], T[k]
        c, s = cos(pt), sin(pt)
        for i in range(n):
            nhx = px - D[i] * c
            nhy = py - D[i] * s
            cx = nhx - hx[i]
            cy = nhy - hy[i]
            alpha = atan2(cy, cx)
            psi = th[i] - alpha
            half = 0.5 * atan2(sin(psi), cos(psi))
            t = alpha + 2.0 * atan2(sin(half) * exp(-hypot(cx, cy) / L[i]), cos(half))
            c, s = cos(t), sin(t)
            px = nhx - L[i] * c
            py = nhy - L[i] * s
            hx[i], hy[i], th[i] = nhx, nhy, t
            out[i].append(t)
    return out


@numba.njit(cache=True, fastmath=False)
def _tractrix_kernel(
    X: np.ndarray, Y: np.ndarray, T: np.ndarray, th0: np.ndarray, L: np.ndarray, D: np.ndarray
) -> np.ndarray:  # pragma: no cover - compiled
    """Compiled :func:`_tractrix` over a batch: X, Y, T (B, K); th0 (B, N) -> (B, K, N)."""
    b_count, k_count = X.shape
    n = L.shape[0]
    out = np.empty((b_count, k_count, n))
    hx = np.empty(n)
    hy = np.empty(n)
    th = np.empty(n)
    for b in range(b_count):
        px, py, pt = X[b, 0], Y[b, 0], T[b, 0]
        for i in range(n):
            th[i] = th0[b, i]
            hx[i] = px - D[i] * math.cos(pt)
            hy[i] = py - D[i] * math.sin(pt)
            px = hx[i] - L[i] * math.cos(th[i])
            py = hy[i] - L[i] * math.sin(th[i])
            pt = th[i]
            out[b, 0, i] = th[i]
        for k in range(1, k_count):
            px, py = X[b, k], Y[b, k]
            c, s = math.cos(T[b, k]), math.sin(T[b, k])
            for i in range(n):
                nhx = px - D[i] * c
                nhy = py - D[i] * s
                cx = nhx - hx[i]
                cy = nhy - hy[i]
                alpha = math.atan2(cy, cx)
                psi = th[i] - alpha
                psi -= 2.0 * math.pi * math.floor((psi + math.pi) / (2.0 * math.pi))
                # tan(psi/2) shrinks by exp(-s/L): the tractrix law, psi in [-pi, pi).
                t = alpha + 2.0 * math.atan(
                    math.tan(0.5 * psi) * math.exp(-math.sqrt(cx * cx + cy * cy) / L[i])
                )
                c, s = math.cos(t), math.sin(t)
                px = nhx - L[i] * c
                py = nhy - L[i] * s
                hx[i], hy[i], th[i] = nhx, nhy, t
                out[b, k, i] = t
    return out


def _chain_rates(m: ModuleType, th: list, th0: Any, v0: Any, w0: Any, L: list, D: list, mu: list) -> list:
    """Heading rates of every trailer for the general (possibly steered) chain."""
    n = len(L)
    sin, cos, atan2 = m.sin, m.cos, m.atan2
    vx, vy = v0 * cos(th0), v0 * sin(th0)
    prev, w = th0, w0
    rates = []
    for i in range(n):
        dhx = vx + D[i] * w * sin(prev)
        dhy = vy - D[i] * w * cos(prev)
        ci, si = cos(th[i]), sin(th[i])
        along = ci * dhx + si * dhy
        across = ci * dhy - si * dhx
        if mu[i]:
            if i + 1 < n:
                d = th[i + 1] - th[i]
                beta = mu[i] * atan2(sin(d), cos(d))
            else:
                beta = 0.0 * th[i]
            vi = along / cos(beta)
            wi = (across - vi * sin(beta)) / L[i]
            vx, vy = vi * cos(th[i] + beta), vi * sin(th[i] + beta)
        else:
            wi = across / L[i]
            vx, vy = along * ci, along * si
        rates.append(wi)
        prev, w = th[i], wi
    return rates


def _rk4(m: ModuleType, X: list, Y: list, T: list, th: list, L: list, D: list, mu: list) -> list:
    """RK4 rollout of the general chain, one step per sample interval."""
    out = [[t] for t in th]
    sin, cos, atan2, hypot = m.sin, m.cos, m.atan2, m.hypot
    for k in range(1, len(X)):
        dx, dy = X[k] - X[k - 1], Y[k] - Y[k - 1]
        dt = T[k] - T[k - 1]
        dt = atan2(sin(dt), cos(dt))
        chord = hypot(dx, dy)
        half = 0.5 * dt
        # Arc length from the chord of a constant-curvature interval; sign from direction.
        sinc = _sinc(m, half)
        mid = T[k - 1] + half
        v0 = chord / sinc * _sign(m, dx * cos(mid) + dy * sin(mid))
        t0 = T[k - 1]
        k1 = _chain_rates(m, th, t0, v0, dt, L, D, mu)
        s1 = [a + 0.5 * b for a, b in zip(th, k1, strict=True)]
        k2 = _chain_rates(m, s1, t0 + half, v0, dt, L, D, mu)
        s2 = [a + 0.5 * b for a, b in zip(th, k2, strict=True)]
        k3 = _chain_rates(m, s2, t0 + half, v0, dt, L, D, mu)
        s3 = [a + b for a, b in zip(th, k3, strict=True)]
        k4 = _chain_rates(m, s3, t0 + dt, v0, dt, L, D, mu)
        th = [a + (b + 2 * c + 2 * d + e) / 6.0 for a, b, c, d, e in zip(th, k1, k2, k3, k4, strict=True)]
        for i, t in enumerate(th):
            out[i].append(t)
    return out


def _sinc(m: ModuleType, x: Any) -> Any:
    if m is math:
        return math.sin(x) / x if abs(x) > 1e-9 else 1.0
    return np.sinc(x / np.pi)


def _sign(m: ModuleType, x: Any) -> Any:
    if m is math:
        return 1.0 if x >= 0 else -1.0
    return np.where(x >= 0, 1.0, -1.0)


class _NumpyMath:
    """The slice of :mod:`math` the step code uses, over numpy arrays."""

    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    atan2 = staticmethod(np.arctan2)
    exp = staticmethod(np.exp)
    hypot = staticmethod(np.hypot)


def subdivide(tractor_poses: np.ndarray, factor: int) -> np.ndarray:
    """Insert ``factor - 1`` poses into every interval, along a constant-curvature arc.

    Args:
        tractor_poses: (..., K, 3) poses.
        factor: Parts per interval (>= 1).

    Returns:
        (..., (K-1)*factor + 1, 3) poses; every ``factor``-th is an input pose.
    """
    poses = np.asarray(tractor_poses, dtype=float)
    if factor <= 1 or poses.shape[-2] < 2:
        return poses
    a, b = poses[..., :-1, :], poses[..., 1:, :]
    d = b[..., :2] - a[..., :2]
    dth = wrap_angle(b[..., 2] - a[..., 2])
    chord = np.hypot(d[..., 0], d[..., 1])
    chord_dir = np.arctan2(d[..., 1], d[..., 0])
    arc = chord / np.sinc(dth / (2 * np.pi))
    tau = np.arange(factor) / factor
    # (..., K-1, factor)
    t = tau * np.ones_like(dth)[..., None]
    ang = (chord_dir - dth / 2)[..., None] + t * dth[..., None] / 2
    r = arc[..., None] * t * np.sinc(t * dth[..., None] / (2 * np.pi))
    x = a[..., 0:1] + r * np.cos(ang)
    y = a[..., 1:2] + r * np.sin(ang)
    yaw = a[..., 2:3] + t * dth[..., None]
    inner = np.stack([x, y, yaw], axis=-1)  # (..., K-1, factor, 3)
    inner = inner.reshape(*inner.shape[:-3], -1, 3)
    return np.concatenate([inner, poses[..., -1:, :]], axis=-2)


def _substeps(poses: np.ndarray, train: Train, max_step: float) -> int:
    d = np.diff(poses, axis=-2)
    dth = np.abs(wrap_angle(d[..., 2]))
    reach = max((t.hitch_offset for t in train.trailers), default=0.0)
    motion = np.hypot(d[..., 0], d[..., 1]) + dth * reach
    worst = float(motion.max()) if motion.size else 0.0
    return max(1, math.ceil(worst / max_step - 1e-9))


def rollout_headings(
    tractor_poses: np.ndarray,
    train: Train,
    trailer_yaws: np.ndarray | None = None,
    max_step: float = DEFAULT_MAX_STEP,
) -> np.ndarray:
    """Trailer headings along a tractor motion.

    Args:
        tractor_poses: (K, 3) or (B, K, 3) tractor poses ``[x, y, yaw]``.
        train: The train.
        trailer_yaws: (N,) or (B, N) headings at the first sample, radians;
            default: every trailer straight behind the tractor.
        max_step: Largest internal step (m of tractor travel, plus heading
            change times the largest hitch offset): intervals longer than this
            are subdivided along constant-curvature arcs, which is what keeps
            the result within 1e-3 rad of the exact solution.

    Returns:
        (K, N) or (B, K, N) headings at the input samples, radians, continuous
        (not wrapped).
    """
    poses = np.asarray(tractor_poses, dtype=float)
    factor = _substeps(poses, train, max_step)
    if factor > 1:
        fine = rollout_headings(subdivide(poses, factor), train, trailer_yaws, math.inf)
        return fine[..., ::factor, :]
    batch = poses.ndim == 3
    n = len(train.trailers)
    if trailer_yaws is None:
        trailer_yaws = np.repeat(poses[..., 0, 2:3], n, axis=-1)
    yaws = np.asarray(trailer_yaws, dtype=float)
    if n == 0:
        return np.zeros((*poses.shape[:-1], 0))
    if not train.steered:
        b3 = poses if batch else poses[None]
        th0 = np.ascontiguousarray(np.broadcast_to(yaws, (b3.shape[0], n)), dtype=float)
        got = _tractrix_kernel(
            np.ascontiguousarray(b3[..., 0]),
            np.ascontiguousarray(b3[..., 1]),
            np.ascontiguousarray(b3[..., 2]),
            th0,
            train.link_lengths,
            train.hitch_offsets,
        )
        return got if batch else got[0]
    L = [t.link_length for t in train.trailers]
    D = [t.hitch_offset for t in train.trailers]
    mu = [t.steering_gain if t.hitch == "three_point" else 0.0 for t in train.trailers]
    th: list[Any]
    cols: list[list[Any]]
    if batch:
        yaws = np.broadcast_to(yaws, (poses.shape[0], n))
        cols = [list(poses[:, :, j].T) for j in range(3)]
        th = [yaws[:, i].copy() for i in range(n)]
        m: Any = _NumpyMath
    else:
        cols = [poses[:, j].tolist() for j in range(3)]
        th = [float(v) for v in yaws]
        m = math
    out = _rk4(m, cols[0], cols[1], cols[2], th, L, D, mu)
    arr = np.array(out, dtype=float)  # (N, K) or (N, K, B)
    return np.moveaxis(arr, 0, -1) if not batch else np.transpose(arr, (2, 1, 0))


def chain_positions(tractor_poses: np.ndarray, headings: np.ndarray, train: Train) -> np.ndarray:
    """Every vehicle's pose from the tractor pose and the trailer headings.

    Args:
        tractor_poses: (..., 3) tractor poses.
        headings: (..., N) trailer headings, radians.
        train: The train.

    Returns:
        (..., N+1, 3) poses of vehicles 0..N, yaw wrapped to [-pi, pi).
    """
    tractor_poses = np.asarray(tractor_poses, dtype=float)
    headings = np.asarray(headings, dtype=float)
    if tractor_poses.ndim == 2 and headings.ndim == 2:
        # The planner's case, once per motion: one compiled pass instead of a dozen array operations.
        return _chain_kernel(tractor_poses, headings, train.hitch_offsets, train.link_lengths)
    yaw = np.concatenate([tractor_poses[..., 2:3], headings], axis=-1)  # (..., N+1)
    u = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)  # (..., N+1, 2)
    D = train.hitch_offsets[:, None]
    L = train.link_lengths[:, None]
    step = D * u[..., :-1, :] + L * u[..., 1:, :]  # (..., N, 2)
    # The tractor's own offset is zero; built explicitly so a train without trailers works.
    origin = np.zeros((*step.shape[:-2], 1, 2))
    xy = tractor_poses[..., None, :2] - np.concatenate([origin, np.cumsum(step, axis=-2)], axis=-2)
    return np.concatenate([xy, wrap_angle(yaw)[..., None]], axis=-1)


@numba.njit(cache=True)
def _chain_kernel(
    tractor: np.ndarray, headings: np.ndarray, hitch: np.ndarray, link: np.ndarray
) -> np.ndarray:  # pragma: no cover - compiled
    k, n = headings.shape
    out = np.empty((k, n + 1, 3))
    for i in range(k):
        x, y = tractor[i, 0], tractor[i, 1]
        yaw = tractor[i, 2]
        out[i, 0, 0], out[i, 0, 1] = x, y
        out[i, 0, 2] = (yaw + np.pi) % (2 * np.pi) - np.pi
        for j in range(n):
            nxt = headings[i, j]
            x -= hitch[j] * math.cos(yaw) + link[j] * math.cos(nxt)
            y -= hitch[j] * math.sin(yaw) + link[j] * math.sin(nxt)
            out[i, j + 1, 0], out[i, j + 1, 1] = x, y
            out[i, j + 1, 2] = (nxt + np.pi) % (2 * np.pi) - np.pi
            yaw = nxt
    return out


def rollout(
    tractor_poses: np.ndarray,
    train: Train,
    trailer_yaws: np.ndarray | None = None,
    max_step: float = DEFAULT_MAX_STEP,
) -> np.ndarray:
    """Every vehicle's pose at every sample of a tractor motion.

    Args:
        tractor_poses: (K, 3) or (B, K, 3) tractor poses, metres and radians.
        train: The train.
        trailer_yaws: (N,) or (B, N) trailer headings at the first sample;
            default straight behind.
        max_step: Largest internal integration step, see :func:`rollout_headings`.

    Returns:
        (K, N+1, 3) or (B, K, N+1, 3) poses ``[x, y, yaw]`` of vehicles 0..N.
    """
    poses = np.asarray(tractor_poses, dtype=float)
    return chain_positions(poses, rollout_headings(poses, train, trailer_yaws, max_step), train)
