"""Drivable trajectories: rate-limited curvature, speed profiles and arrival times.

Pure numpy. Paths are sampled at arc lengths ``s`` (K,) metres; poses are
``[x, y, yaw]`` (metres, radians). Curvature ``kappa`` is in 1/m, its rate
``dkappa/ds`` in 1/m², speeds in m/s, accelerations in m/s², times in s.

Continuous curvature (the clothoid transitions of Fraichard & Scheuer's CC
paths, done as a smoothing pass): every jump of a path's piecewise-constant
curvature is replaced by a linear ramp (a clothoid) centred on the jump and
as long as the jump needs at the rate limit. A centred ramp takes away on one
side of the jump exactly the heading it adds on the other. That ramped
curvature is fed forward to a steering controller that drives the path
(:func:`track_path`) with feedback on its lateral and heading errors, so the
new path cannot drift away: it leaves the old one near joints, by
centimetres, and rejoins it. That is why the planner rolls the trailers out
again behind it and re-checks the train.

Speeds follow the standard forward-backward pass: a per-sample limit (top
speed, lateral acceleration of every vehicle, trailer speed limits), then
acceleration forwards and braking backwards, with ``v²`` linear in ``s``
within each interval (constant acceleration).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from trailerplan.kinematics.rollout import wrap_angle

__all__ = [
    "arrival_times",
    "lateral_demand",
    "rate_limited_curvature",
    "speed_limits",
    "speed_profile",
    "track_path",
    "vertex_curvature",
]

# Jumps smaller than this (1/m) are sampling noise on an arc, not joints.
_JUMP_EPS = 1e-9


def vertex_curvature(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arc length and curvature of a polyline at its vertices.

    The curvature at an interior vertex is its turning angle over the mean
    of its two edges; the end vertices take their neighbour's value. It is
    read from the positions alone, so integrating it back
    gives the same polyline.

    Args:
        xy: (K, 2) points (m), K >= 2.

    Returns:
        ``(s, kappa)``, each (K,): chord arc length (m) and curvature (1/m).

    Examples:
        >>> import numpy as np
        >>> th = np.linspace(0, np.pi, 7)
        >>> s, k = vertex_curvature(np.stack([np.sin(th), 1 - np.cos(th)], axis=1))
        >>> bool(np.allclose(k, (np.pi / 6) / (2 * np.sin(np.pi / 12))))  # a unit circle's chords
        True
    """
    xy = np.asarray(xy, dtype=float)
    d = np.diff(xy, axis=0)
    ds = np.hypot(d[:, 0], d[:, 1])
    s = np.concatenate([[0.0], np.cumsum(ds)])
    kappa = np.zeros(len(xy))
    if len(xy) > 2:
        heading = np.arctan2(d[:, 1], d[:, 0])
        # A repeated sample (a zero-length edge) has no heading of its own: it keeps the last one.
        real = ds > 1e-9
        if real.any() and not real.all():
            last = np.maximum.accumulate(np.where(real, np.arange(len(ds)), -1))
            first = int(np.argmax(real))
            heading = heading[np.where(last >= 0, last, first)]
        turn = wrap_angle(np.diff(heading))
        kappa[1:-1] = turn / np.maximum(0.5 * (ds[:-1] + ds[1:]), 1e-12)
        kappa[0], kappa[-1] = kappa[1], kappa[-2]
    return s, kappa


def _ramp(w: float, d: float, half: float, s0: float, s1: float) -> tuple[float, float, float, float]:
    """``(a, b, va, vb)``: the ramp replacing a jump ``d`` at ``w``, heading kept, within ``[s0, s1]``.

    Centred (``w ± half``, 0 to ``d``) where it fits; cut at an end with the
    value there chosen so the area under the ramp equals the step's.
    """
    a, b = w - half, w + half
    if b > s1 and a >= s0:
        span = s1 - a
        return a, s1, 0.0, 2 * d * (s1 - w) / max(span, 1e-12)
    if a < s0 and b <= s1:
        span = b - s0
        return s0, b, d - 2 * d * (w - s0) / max(span, 1e-12), d
    return a, b, 0.0, d


def rate_limited_curvature(s: np.ndarray, kappa: np.ndarray, max_rate: float) -> np.ndarray:
    """(K,) continuous curvature at the samples, ``|dkappa/ds| <= max_rate``.

    ``kappa`` (K,) is read as piecewise constant, changing halfway between
    samples. Each jump ``d`` becomes a ramp of length ``|d| / rate`` centred
    on it; ramps that overlap add. Where overlapping ramps would exceed the
    limit, all ramps are lengthened by the excess and built again. A ramp
    that would end after ``s[-1]`` ends there instead, at the value that keeps
    the heading change (the train stops with its steering where it is); one
    that would start before ``s[0]`` starts there, part-way (a train at rest
    may set its steering anywhere). Both stay within the rate.

    Args:
        s: (K,) arc length (m).
        kappa: (K,) curvature (1/m).
        max_rate: Largest ``|dkappa/ds|`` (1/m²).

    Examples:
        >>> import numpy as np
        >>> s = np.linspace(0, 4, 401)
        >>> k = rate_limited_curvature(s, np.where(s < 2, 0.0, 1.0), 1.0)
        >>> float(k[0]), float(k[-1]), bool(np.abs(np.diff(k) / np.diff(s)).max() <= 1 + 1e-6)
        (0.0, 1.0, True)
    """
    s = np.asarray(s, dtype=float)
    k = np.asarray(kappa, dtype=float)
    if k.size < 2:
        return k.copy()
    jumps = np.diff(k)
    at = np.flatnonzero(np.abs(jumps) > _JUMP_EPS)
    where = 0.5 * (s[at] + s[at + 1])
    size = jumps[at]
    rate = float(max_rate)
    out = np.full(len(s), k[0])
    for _ in range(8):
        out = np.full(len(s), k[0])
        for w, d in zip(where, size, strict=True):
            a, b, va, vb = _ramp(w, float(d), abs(d) / rate / 2, s[0], s[-1])
            out += va + (vb - va) * np.clip((s - a) / max(b - a, 1e-12), 0.0, 1.0)
        steepest = float(np.max(np.abs(np.diff(out)) / np.maximum(np.diff(s), 1e-12), initial=0.0))
        if steepest <= max_rate * (1 + 1e-6):
            break
        rate *= max_rate / steepest * 0.98
    return out


def track_path(
    ref: np.ndarray,
    feedforward: np.ndarray,
    max_rate: float,
    max_curvature: float,
    step: float,
    gains: tuple[float, float, float] = (1.414, 2.701, 2.367),
) -> tuple[np.ndarray, np.ndarray]:
    """Drive a reference path with rate-limited curvature, as a steering controller would.

    The steering *rate* is the control: the feed-forward's own rate (the
    reference's curvature with its jumps ramped, :func:`rate_limited_curvature`)
    plus state feedback on the lateral error ``e``, the heading error and the
    curvature's difference from the feed-forward, ``-(k_e e + k_th e_th + k_k
    (kappa - kappa_ff))``, the LQR gains of that triple integrator. The rate
    is then limited to ``max_rate`` and the curvature to ``max_curvature``.
    Being closed loop, the path cannot drift: it leaves the reference near
    joints and rejoins it. Each step integrates an arc of the mean curvature.

    Args:
        ref: (K, 3) reference poses, K >= 2; its chords are the path, the
            first pose's heading is the start's.
        feedforward: (K,) curvature to feed forward at the samples (1/m).
        max_rate: Largest ``|dkappa/ds|`` (1/m²).
        max_curvature: Largest ``|kappa|`` (1/m).
        step: Integration step (m).
        gains: ``(k_e, k_th, k_k)`` in 1/m³, 1/m² and 1/m.

    Returns:
        ``(poses, kappa)``: (M, 3) poses every ``step`` metres from the
        reference's first pose until the reference's end is passed, and (M,)
        their curvature.

    Examples:
        >>> import numpy as np
        >>> s = np.linspace(0, 6, 601)
        >>> ref = np.stack([s, np.zeros_like(s), np.zeros_like(s)], axis=1)
        >>> poses, k = track_path(ref, np.zeros_like(s), 1.0, 0.8, 0.01)
        >>> bool(np.abs(poses[:, 1]).max() < 1e-12 and abs(poses[-1, 0] - 6) < 0.011)
        True
    """
    ref = np.asarray(ref, dtype=float)
    d = np.diff(ref[:, :2], axis=0)
    seg = np.hypot(d[:, 0], d[:, 1])
    tx, ty = d[:, 0] / np.maximum(seg, 1e-12), d[:, 1] / np.maximum(seg, 1e-12)
    ff = np.asarray(feedforward, dtype=float)
    ff_rate = np.diff(ff) / np.maximum(seg, 1e-12)
    k_e, k_th, k_k = (float(g) for g in gains)
    poses, kappa = _track(
        ref, seg, tx, ty, ff, ff_rate, float(max_rate), float(max_curvature), float(step), k_e, k_th, k_k
    )
    poses[:, 2] = wrap_angle(poses[:, 2])
    return poses, kappa


# The controller's loop, compiled: thousands of steps per drive, each a few scalar operations.
@numba.njit(cache=True)
def _track(
    ref: np.ndarray,
    seg: np.ndarray,
    tx: np.ndarray,
    ty: np.ndarray,
    ff: np.ndarray,
    ff_rate: np.ndarray,
    max_rate: float,
    max_curvature: float,
    step: float,
    k_e: float,
    k_th: float,
    k_k: float,
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    x, y, th = ref[0, 0], ref[0, 1], ref[0, 2]
    kap = min(max(ff[0], -max_curvature), max_curvature)
    j = 0
    last = len(seg) - 1
    n = int(3 * seg.sum() / step) + 10
    out = np.empty((n + 1, 3))
    kout = np.empty(n + 1)
    out[0, 0], out[0, 1], out[0, 2] = x, y, th
    kout[0] = kap
    m = 1
    for _ in range(n):
        # Nearest point of the reference, searching forwards from the last one.
        while j < last:
            if (x - ref[j + 1, 0]) * tx[j + 1] + (y - ref[j + 1, 1]) * ty[j + 1] < 0:
                break
            j += 1
        u = (x - ref[j, 0]) * tx[j] + (y - ref[j, 1]) * ty[j]
        if j == last and u >= seg[j]:
            break
        f = min(max(u / max(seg[j], 1e-12), 0.0), 1.0)
        e = -(x - ref[j, 0]) * ty[j] + (y - ref[j, 1]) * tx[j]  # left of the path is positive
        e_th = (th - math.atan2(ty[j], tx[j]) + math.pi) % (2 * math.pi) - math.pi
        kff = ff[j] + f * (ff[j + 1] - ff[j])
        rate = ff_rate[j] - (k_e * e + k_th * e_th + k_k * (kap - kff))
        new = kap + min(max(rate, -max_rate), max_rate) * step
        new = min(max(new, -max_curvature), max_curvature)
        mean = 0.5 * (kap + new)
        x += step * math.cos(th + 0.5 * mean * step)
        y += step * math.sin(th + 0.5 * mean * step)
        th += mean * step
        kap = new
        out[m, 0], out[m, 1], out[m, 2] = x, y, th
        kout[m] = kap
        m += 1
    return out[:m].copy(), kout[:m].copy()


def lateral_demand(poses: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each vehicle's lateral-acceleration factor and speed ratio per sample.

    A vehicle whose axle moves ``ds_i`` and turns ``dyaw_i`` while the tractor
    moves ``ds`` has speed ``v f_i`` with ``f_i = ds_i / ds`` and lateral
    acceleration ``v² f_i |dyaw_i / ds|``. Interval values go to both of an
    interval's samples, the larger winning.

    Args:
        poses: (K, V, 3) every vehicle's poses.
        s: (K,) tractor arc length (m).

    Returns:
        ``(g, f)``, each (K, V): ``a_lat = v² g`` and ``v_i = v f``.
    """
    poses = np.asarray(poses, dtype=float)
    ds = np.maximum(np.diff(np.asarray(s, dtype=float)), 1e-12)[:, None]
    step = np.hypot(*np.moveaxis(np.diff(poses[..., :2], axis=0), -1, 0))
    f = step / ds
    g = f * np.abs(wrap_angle(np.diff(poses[..., 2], axis=0))) / ds

    def to_samples(a: np.ndarray) -> np.ndarray:
        if len(a) == 0:
            return np.zeros((1, poses.shape[1]))
        return np.maximum(np.concatenate([a[:1], a]), np.concatenate([a, a[-1:]]))

    return to_samples(g), to_samples(f)


def speed_limits(
    demand: np.ndarray, ratio: np.ndarray, max_speed: float, max_lateral: float, vehicle_max: np.ndarray
) -> np.ndarray:
    """(K,) the tractor's speed limit at every sample (m/s).

    Args:
        demand: (K, V) lateral factor ``g`` of :func:`lateral_demand`.
        ratio: (K, V) speed ratio ``f`` of :func:`lateral_demand`.
        max_speed: The tractor's top speed (m/s).
        max_lateral: Largest lateral acceleration of any vehicle (m/s²).
        vehicle_max: (V,) each vehicle's own top speed (``inf`` for none).
    """
    g = np.max(demand, axis=1)
    lateral = np.sqrt(max_lateral / np.maximum(g, 1e-12))
    own = np.min(np.asarray(vehicle_max, dtype=float)[None, :] / np.maximum(ratio, 1e-12), axis=1)
    return np.asarray(np.minimum(np.minimum(lateral, own), max_speed))


def speed_profile(
    s: np.ndarray,
    limit: np.ndarray,
    max_accel: float,
    max_decel: float,
    v_start: float = 0.0,
    v_end: float = 0.0,
) -> np.ndarray:
    """(K,) speeds under ``limit`` (K,) that accelerate and brake within bounds (m/s).

    Forward pass: ``v[k+1]² <= v[k]² + 2 a ds``; backward pass: ``v[k]² <=
    v[k+1]² + 2 d ds``. ``v_start`` and ``v_end`` are the boundary speeds
    (rest by default), each capped by its sample's limit.

    Examples:
        >>> import numpy as np
        >>> v = speed_profile(np.linspace(0, 10, 11), np.full(11, 2.0), 0.5, 0.5)
        >>> v.round(3).tolist()
        [0.0, 1.0, 1.414, 1.732, 2.0, 2.0, 2.0, 1.732, 1.414, 1.0, 0.0]
    """
    s = np.asarray(s, dtype=float)
    v = np.array(limit, dtype=float)
    v[0] = min(v[0], v_start)
    v[-1] = min(v[-1], v_end)
    ds = np.diff(s)
    for i in range(len(ds)):
        v[i + 1] = min(v[i + 1], np.sqrt(v[i] ** 2 + 2 * max_accel * ds[i]))
    for i in range(len(ds) - 1, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * max_decel * ds[i]))
    return v


def arrival_times(s: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(K,) time of every sample from departure (s), ``v²`` linear in ``s`` within each interval.

    Under constant acceleration an interval of length ``ds`` takes
    ``2 ds / (v_a + v_b)``, the exact integral of ``ds / v``.
    """
    ds = np.diff(np.asarray(s, dtype=float))
    v = np.asarray(v, dtype=float)
    dt = 2 * ds / np.maximum(v[:-1] + v[1:], 1e-12)
    return np.concatenate([[0.0], np.cumsum(dt)])
