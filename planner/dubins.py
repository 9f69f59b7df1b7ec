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


# OMPL's DUBINS_EPS: two poses closer than this (in radii and radians) are one; and its
# DUBINS_ZERO, how far below zero a word's discriminant may fall and still count.
_EPS = 1e-6
_ZERO = -1e-7
# The six words in the order their formulas are given (ties go to the first).
_WORDS = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")
# Each word's turn per piece: +1 left, -1 right, 0 straight.
_TURNS = np.array([[1.0 if c == "L" else (-1.0 if c == "R" else 0.0) for c in w] for w in _WORDS])


@numba.njit(cache=True)
def _mod(a: float) -> float:  # pragma: no cover - compiled
    """``a`` modulo 2π, with OMPL's snapping: within a hair of 0 or of 2π is 0."""
    if _ZERO < a < 0:
        return 0.0
    m = a % _TAU
    return 0.0 if _TAU - m < 0.5 * _EPS else m


@numba.njit(cache=True)
def _words(
    ax: float, ay: float, ath: float, bx: float, by: float, bth: float, radius: float
) -> np.ndarray:  # pragma: no cover - compiled
    """(6, 3) piece lengths (radii) of every word in :data:`_WORDS` order; ``nan`` rows are infeasible."""
    out = np.full((6, 3), np.nan)
    dx, dy = bx - ax, by - ay
    d = math.hypot(dx, dy) / radius
    th = math.atan2(dy, dx) if d > 0 else 0.0
    al, be = _mod(ath - th), _mod(bth - th)
    if d < _EPS and abs(al - be) < _EPS:
        # As OMPL does: poses this close are joined by a straight, not by a loop round.
        out[0, 0], out[0, 1], out[0, 2] = 0.0, d, 0.0
        return out
    sa, sb, ca, cb = math.sin(al), math.sin(be), math.cos(al), math.cos(be)
    cab = math.cos(al - be)
    tmp = 2 + d * d - 2 * cab + 2 * d * (sa - sb)
    if tmp >= _ZERO:
        ang = math.atan2(cb - ca, d + sa - sb)
        out[0, 0], out[0, 1], out[0, 2] = _mod(-al + ang), math.sqrt(max(tmp, 0.0)), _mod(be - ang)
    tmp = 2 + d * d - 2 * cab + 2 * d * (sb - sa)
    if tmp >= _ZERO:
        ang = math.atan2(ca - cb, d - sa + sb)
        out[1, 0], out[1, 1], out[1, 2] = _mod(al - ang), math.sqrt(max(tmp, 0.0)), _mod(-be + ang)
    tmp = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
    if tmp >= _ZERO:
        p = math.sqrt(max(tmp, 0.0))
        ang = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        out[2, 0], out[2, 1], out[2, 2] = _mod(-al + ang), p, _mod(-_mod(be) + ang)
    tmp = -2 + d * d + 2 * cab - 2 * d * (sa + sb)
    if tmp >= _ZERO:
        p = math.sqrt(max(tmp, 0.0))
        ang = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        out[3, 0], out[3, 1], out[3, 2] = _mod(al - ang), p, _mod(be - ang)
    tmp = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8
    if abs(tmp) <= 1:
        p = _mod(_TAU - math.acos(tmp))
        t = _mod(al - math.atan2(ca - cb, d - sa + sb) + p / 2)
        out[4, 0], out[4, 1], out[4, 2] = t, p, _mod(al - be - t + p)
    tmp = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8
    if abs(tmp) <= 1:
        p = _mod(_TAU - math.acos(tmp))
        t = _mod(-al - math.atan2(ca - cb, d + sa - sb) + p / 2)
        out[5, 0], out[5, 1], out[5, 2] = t, p, _mod(_mod(be) - al - t + p)
    return out


@numba.njit(cache=True)
def _shortest(words: np.ndarray) -> int:  # pragma: no cover - compiled
    """Row of the shortest feasible word (the first of equals)."""
    best, which = np.inf, -1
    for k in range(words.shape[0]):
        total = words[k, 0] + words[k, 1] + words[k, 2]
        if total < best:  # nan rows never are
            best, which = total, k
    return which


def dubins_words(a: np.ndarray, b: np.ndarray, radius: float) -> list[tuple[str, tuple[float, float, float]]]:
    """Every feasible word ``(letters, (t, p, q))`` from pose ``a`` to ``b``; lengths in radii.

    >>> import numpy as np
    >>> [w for w, _ in dubins_words(np.zeros(3), np.array([6.0, 0.0, 0.0]), 1.0)]  # too far for RLR, LRL
    ['LSL', 'RSR', 'LSR', 'RSL']
    """
    words = _words(float(a[0]), float(a[1]), float(a[2]), float(b[0]), float(b[1]), float(b[2]), radius)
    return [
        (name, (float(w[0]), float(w[1]), float(w[2])))
        for name, w in zip(_WORDS, words, strict=True)
        if not np.isnan(w[0])
    ]


def shortest_dubins(a: np.ndarray, b: np.ndarray, radius: float) -> tuple[str, tuple[float, float, float]]:
    """The shortest forward word from ``a`` to ``b`` (lengths in radii).

    >>> import numpy as np
    >>> shortest_dubins(np.zeros(3), np.array([4.0, 0.0, 0.0]), 1.0)
    ('LSL', (0.0, 4.0, 0.0))
    """
    words = _words(float(a[0]), float(a[1]), float(a[2]), float(b[0]), float(b[1]), float(b[2]), radius)
    k = _shortest(words)
    return _WORDS[k], (float(words[k, 0]), float(words[k, 1]), float(words[k, 2]))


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
    return _sample_shortest(
        float(a[0]),
        float(a[1]),
        float(a[2]),
        float(b[0]),
        float(b[1]),
        float(b[2]),
        radius,
        _TURNS,
        arc_step,
        line_step,
    )


@numba.njit(cache=True)
def _sample_shortest(
    ax: float,
    ay: float,
    ath: float,
    bx: float,
    by: float,
    bth: float,
    radius: float,
    turns: np.ndarray,
    arc_step: float,
    line_step: float,
) -> np.ndarray:  # pragma: no cover - compiled
    words = _words(ax, ay, ath, bx, by, bth, radius)
    k = _shortest(words)
    return _sample_word(ax, ay, ath, turns[k], words[k] * radius, radius, arc_step, line_step)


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
