"""Forward Dubins curves in closed form: the six words, their lengths, and samples along them.

OMPL's ``DubinsStateSpace`` gives the planner its distances and its search;
this module samples the same curves without OMPL's per-sample
``interpolate`` calls, and lets each piece have its own spacing: a straight
piece moves every body point by exactly its length, so it needs far fewer
samples than an arc of a tight radius (a differential tractor's turn in place
is an arc of 2 cm radius).

Formulas: Shkel & Lumelsky, "Classification of the Dubins set" (2001), in the
normalised frame where the start is at the origin heading along the line to
the goal, and lengths are in units of the radius.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["dubins_words", "sample_dubins", "shortest_dubins"]

_TAU = 2 * math.pi


def _mod(a: float) -> float:
    return a % _TAU


def dubins_words(a: np.ndarray, b: np.ndarray, radius: float) -> list[tuple[str, tuple[float, float, float]]]:
    """Every feasible word ``(letters, (t, p, q))`` from pose ``a`` to ``b``; lengths in radii."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    d = math.hypot(dx, dy) / radius
    th = math.atan2(dy, dx) if d > 0 else 0.0
    al, be = _mod(a[2] - th), _mod(b[2] - th)
    sa, sb, ca, cb = math.sin(al), math.sin(be), math.cos(al), math.cos(be)
    cab = math.cos(al - be)
    out = []
    tmp = 2 + d * d - 2 * cab + 2 * d * (sa - sb)
    if tmp >= 0:
        ang = math.atan2(cb - ca, d + sa - sb)
        out.append(("LSL", (_mod(-al + ang), math.sqrt(tmp), _mod(be - ang))))
    tmp = 2 + d * d - 2 * cab + 2 * d * (sb - sa)
    if tmp >= 0:
        ang = math.atan2(ca - cb, d - sa + sb)
        out.append(("RSR", (_mod(al - ang), math.sqrt(tmp), _mod(-be + ang))))
    tmp = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
    if tmp >= 0:
        p = math.sqrt(tmp)
        ang = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        out.append(("LSR", (_mod(-al + ang), p, _mod(-_mod(be) + ang))))
    tmp = -2 + d * d + 2 * cab - 2 * d * (sa + sb)
    if tmp >= 0:
        p = math.sqrt(tmp)
        ang = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        out.append(("RSL", (_mod(al - ang), p, _mod(be - ang))))
    tmp = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8
    if abs(tmp) <= 1:
        p = _mod(_TAU - math.acos(tmp))
        t = _mod(al - math.atan2(ca - cb, d - sa + sb) + p / 2)
        out.append(("RLR", (t, p, _mod(al - be - t + p))))
    tmp = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8
    if abs(tmp) <= 1:
        p = _mod(_TAU - math.acos(tmp))
        t = _mod(-al - math.atan2(ca - cb, d + sa - sb) + p / 2)
        out.append(("LRL", (t, p, _mod(_mod(be) - al - t + p))))
    return out


def shortest_dubins(a: np.ndarray, b: np.ndarray, radius: float) -> tuple[str, tuple[float, float, float]]:
    """The shortest forward word from ``a`` to ``b`` (lengths in radii)."""
    words = dubins_words(a, b, radius)
    return min(words, key=lambda w: sum(w[1]))


def sample_dubins(
    a: np.ndarray, b: np.ndarray, radius: float, arc_step: float, line_step: float
) -> np.ndarray:
    """(K, 3) poses along the shortest Dubins curve from ``a`` to ``b``, both ends included.

    Arcs are sampled every ``arc_step`` metres, straights every ``line_step``.

    Examples:
        >>> import numpy as np
        >>> q = sample_dubins(np.zeros(3), np.array([0.0, 2.0, np.pi]), 1.0, 0.01, 0.05)
        >>> bool(np.allclose(q[-1, :2], [0.0, 2.0])), bool(np.isclose(abs(q[-1, 2]), np.pi))
        (True, True)
        >>> len(q)   # a half circle, every 1 cm
        316
    """
    letters, lengths = shortest_dubins(a, b, radius)
    turns = np.array([0.0 if c == "S" else (1.0 if c == "L" else -1.0) for c in letters])
    return _sample_word(
        float(a[0]),
        float(a[1]),
        float(a[2]),
        turns,
        np.asarray(lengths) * radius,
        radius,
        arc_step,
        line_step,
    )


@numba.njit(cache=True)
def _sample_word(
    x: float,
    y: float,
    th: float,
    turns: np.ndarray,
    lengths: np.ndarray,
    radius: float,
    arc_step: float,
    line_step: float,
) -> np.ndarray:  # pragma: no cover - compiled
    """(K, 3) samples of a word: pieces turning ``turns`` (+1 left, -1 right, 0 straight), ``lengths`` m."""
    counts = np.zeros(3, dtype=np.int64)
    for k in range(3):
        if lengths[k] > 0:
            counts[k] = max(1, math.ceil(lengths[k] / (line_step if turns[k] == 0 else arc_step)))
    out = np.empty((1 + counts.sum(), 3))
    out[0, 0], out[0, 1], out[0, 2] = x, y, th
    row = 1
    for k in range(3):
        n = counts[k]
        for i in range(1, n + 1):
            d = lengths[k] * i / n
            if turns[k] == 0:
                out[row, 0] = x + d * math.cos(th)
                out[row, 1] = y + d * math.sin(th)
                out[row, 2] = th
            else:
                sign = turns[k]
                t = th + sign * d / radius
                out[row, 0] = x + sign * radius * (math.sin(t) - math.sin(th))
                out[row, 1] = y - sign * radius * (math.cos(t) - math.cos(th))
                out[row, 2] = t
            row += 1
        if n:
            x, y, th = out[row - 1, 0], out[row - 1, 1], out[row - 1, 2]
    for i in range(out.shape[0]):
        out[i, 2] = (out[i, 2] + math.pi) % _TAU - math.pi
    return out
