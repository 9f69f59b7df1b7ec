"""Tractor reference paths made of lines and arcs, sampled densely.

Poses are ``[x, y, yaw]`` in metres and radians; an arc's ``angle`` is
positive for a left turn.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from trailerplan.errors import InvalidRequestError

__all__ = [
    "DEFAULT_SAMPLE_SPACING",
    "Arc",
    "Corner",
    "FilletedPath",
    "Line",
    "Segment",
    "fillet_polyline",
    "parse_segments",
    "sample_segments",
]

DEFAULT_SAMPLE_SPACING = 0.02


@dataclass(frozen=True, slots=True)
class Line:
    """A straight run of ``length`` metres."""

    length: float


@dataclass(frozen=True, slots=True)
class Arc:
    """A circular arc of ``radius`` metres turning ``angle`` radians (left positive)."""

    radius: float
    angle: float

    @property
    def length(self) -> float:
        """Arc length (m)."""
        return self.radius * abs(self.angle)


Segment = Line | Arc


def parse_segments(raw: object, source: str | None = None) -> tuple[Segment, ...]:
    """Parse ``[{"line": 10.0}, {"arc": {"radius": 3, "angle": 1.57}}, ...]``.

    Raises:
        InvalidRequestError: naming the segment and the problem.
    """
    if not isinstance(raw, list) or not raw:
        raise InvalidRequestError("must be a non-empty list", field="segments", source=source)
    out: list[Segment] = []
    for i, seg in enumerate(raw):
        where = f"segments[{i}]"
        if not isinstance(seg, dict) or len(seg) != 1 or next(iter(seg)) not in ("line", "arc"):
            raise InvalidRequestError(
                'must be {"line": LENGTH} or {"arc": {"radius": R, "angle": A}}',
                field=where,
                source=source,
            )
        if "line" in seg:
            length = _finite(seg["line"], f"{where}.line", source)
            if length <= 0:
                raise InvalidRequestError("must be positive", field=f"{where}.line", source=source)
            out.append(Line(length))
        else:
            arc = seg["arc"]
            if not isinstance(arc, dict) or set(arc) != {"radius", "angle"}:
                raise InvalidRequestError(
                    "needs exactly the keys radius and angle", field=f"{where}.arc", source=source
                )
            radius = _finite(arc["radius"], f"{where}.arc.radius", source)
            angle = _finite(arc["angle"], f"{where}.arc.angle", source)
            if radius <= 0:
                raise InvalidRequestError("must be positive", field=f"{where}.arc.radius", source=source)
            if angle == 0:
                raise InvalidRequestError("must not be zero", field=f"{where}.arc.angle", source=source)
            out.append(Arc(radius, angle))
    return tuple(out)


def _finite(v: object, field: str, source: str | None) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise InvalidRequestError(f"must be a finite number, got {v!r}", field=field, source=source)
    return float(v)


def sample_segments(
    segments: Sequence[Segment],
    start: Sequence[float] = (0.0, 0.0, 0.0),
    spacing: float = DEFAULT_SAMPLE_SPACING,
) -> tuple[np.ndarray, np.ndarray]:
    """Sample a line/arc path at most ``spacing`` metres apart.

    Args:
        segments: The path.
        start: Start pose ``[x, y, yaw]``.
        spacing: Largest arc-length step (m).

    Returns:
        ``(poses, s)``: (K, 3) poses and (K,) arc length from the start.
    """
    x, y, yaw = (float(v) for v in start)
    poses = [np.array([[x, y, yaw]])]
    s_all = [np.zeros(1)]
    s0 = 0.0
    for seg in segments:
        n = max(1, math.ceil(seg.length / spacing))
        s = np.linspace(0.0, seg.length, n + 1)[1:]
        if isinstance(seg, Line):
            px = x + s * math.cos(yaw)
            py = y + s * math.sin(yaw)
            pyaw = np.full_like(s, yaw)
        else:
            sign = math.copysign(1.0, seg.angle)
            pyaw = yaw + sign * s / seg.radius
            # Centre of the turn lies a radius to the left (right) of the heading.
            cx = x - sign * seg.radius * math.sin(yaw)
            cy = y + sign * seg.radius * math.cos(yaw)
            px = cx + sign * seg.radius * np.sin(pyaw)
            py = cy - sign * seg.radius * np.cos(pyaw)
        poses.append(np.stack([px, py, pyaw], axis=1))
        s_all.append(s0 + s)
        x, y, yaw = float(px[-1]), float(py[-1]), float(pyaw[-1])
        s0 += seg.length
    out = np.concatenate(poses)
    out[:, 2] = (out[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return out, np.concatenate(s_all)


# A corner turning within this of half a turn is a reversal: no arc of any radius joins its
# two lines within them, so the tractor pivots on the spot (a differential's move, no car's).
_REVERSAL = 1e-6
# Heading step of a pivot's samples (rad).
_PIVOT_STEP = 0.05


@dataclass(frozen=True, slots=True)
class Corner:
    """One interior vertex of a filleted polyline and the arc that rounds it.

    Attributes:
        vertex: The vertex's index in the polyline.
        turn: Heading change at the vertex (rad, left positive; 0 where the line runs straight on).
        radius: The arc's radius (m): the one asked for, or less where the arc had no room
            on the lines beside it (0 for a pivot on the spot, and where the line runs straight on).
        tangent: Distance from the vertex back and ahead to the arc's ends (m).
        s_start: Arc length of the path where the arc begins (m).
        s_end: Where it ends (m); both are the vertex's own station where the line runs straight on.
    """

    vertex: int
    turn: float
    radius: float
    tangent: float
    s_start: float
    s_end: float

    @property
    def s_mid(self) -> float:
        """Arc length at the arc's middle, the path's nearest approach to the vertex (m)."""
        return 0.5 * (self.s_start + self.s_end)


@dataclass(frozen=True, slots=True)
class FilletedPath:
    """A polyline driven with its corners rounded: dense poses, arc length, and each corner."""

    poses: np.ndarray
    s: np.ndarray
    corners: tuple[Corner, ...]
    radius: float

    @property
    def length(self) -> float:
        """Total arc length (m)."""
        return float(self.s[-1])

    @property
    def tight(self) -> tuple[Corner, ...]:
        """Corners whose arc had to be tighter than the radius asked for (or that pivot)."""
        return tuple(c for c in self.corners if c.turn != 0 and c.radius < self.radius * (1 - 1e-9))

    def index_at(self, s: float) -> int:
        """Index of the first sample at or beyond arc length ``s``."""
        return min(len(self.s) - 1, int(np.searchsorted(self.s, s - 1e-9)))


def fillet_polyline(
    points: Sequence[Sequence[float]] | np.ndarray, radius: float, spacing: float = DEFAULT_SAMPLE_SPACING
) -> FilletedPath:
    """Drive a polyline with each corner rounded by a circular arc of ``radius``.

    An arc of radius R at a corner turning by d begins and ends ``R tan(|d|/2)``
    from the vertex. Where the arcs at both ends of a line would need more of it
    than it has, both are tightened in proportion until they fit, so the path
    always follows the polyline's lines; :attr:`FilletedPath.tight` names the
    corners that could not keep the radius. A corner that doubles back (half a
    turn) pivots on the spot.

    Args:
        points: (M, 2) vertices, M >= 2, no two consecutive ones equal.
        radius: Arc radius asked for (m, >= 0).
        spacing: Largest arc-length step between samples (m).

    >>> path = fillet_polyline([(0, 0), (4, 0), (4, 4)], radius=1.0)
    >>> corner = path.corners[0]
    >>> round(corner.tangent, 6), round(corner.s_start, 6), round(path.length, 6)
    (1.0, 3.0, 7.570796)
    >>> path.poses[-1].round(6).tolist()
    [4.0, 4.0, 1.570796]
    >>> [round(c.radius, 3) for c in fillet_polyline([(0, 0), (1, 0), (1, 1)], 1.0).corners]
    [1.0]
    >>> [round(c.radius, 3) for c in fillet_polyline([(0, 0), (2, 0), (2, 1), (0, 1)], 1.0).corners]
    [0.5, 0.5]

    Raises:
        InvalidRequestError: fewer than two points, a repeated point, or a bad radius.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2 or not np.isfinite(pts).all():
        raise InvalidRequestError("needs at least two finite (x, y) points", field="points")
    if not (math.isfinite(radius) and radius >= 0):
        raise InvalidRequestError(f"must be a non-negative number, got {radius}", field="radius")
    d = np.diff(pts, axis=0)
    lengths = np.hypot(d[:, 0], d[:, 1])
    if (lengths <= 1e-9).any():
        k = int(np.argmax(lengths <= 1e-9))
        raise InvalidRequestError(f"points {k} and {k + 1} coincide", field="points")
    headings = np.arctan2(d[:, 1], d[:, 0])
    turns = (np.diff(headings) + np.pi) % (2 * np.pi) - np.pi
    reversal = np.abs(turns) > np.pi - _REVERSAL
    straight = np.abs(turns) < 1e-12
    # Runs straight on (up to rounding): no corner at all, not a zero-radius one.
    turns = np.where(straight, 0.0, turns)
    asked = np.where(reversal | straight, 0.0, radius * np.tan(np.abs(turns) / 2))
    # Per line: the share of what its two arcs ask for that it can give.
    need = np.concatenate([[0.0], asked]) + np.concatenate([asked, [0.0]])
    room = np.minimum(1.0, lengths / np.maximum(need, 1e-300))
    scale = np.minimum(room[:-1], room[1:])
    tangent = asked * scale
    radii = np.where(reversal | straight, 0.0, radius * scale)

    parts = [pts[:1]]
    yaws = [headings[:1]]
    stations = [np.zeros(1)]
    corners: list[Corner] = []
    s_done = 0.0
    x, y = pts[0]
    for j, (h, length) in enumerate(zip(headings, lengths, strict=True)):
        start_cut = tangent[j - 1] if j > 0 else 0.0
        end_cut = tangent[j] if j < len(turns) else 0.0
        run = max(0.0, float(length - start_cut - end_cut))
        if run > 1e-12:
            line, along = sample_segments([Line(run)], (x, y, h), spacing)
            parts.append(line[1:, :2])
            yaws.append(np.full(len(line) - 1, h))
            stations.append(s_done + along[1:])
            x, y = line[-1, :2]
            s_done += run
        if j == len(turns):
            break
        turn = float(turns[j])
        if straight[j] or reversal[j]:
            s0 = s_done
            if reversal[j]:
                n = max(1, math.ceil(abs(turn) / _PIVOT_STEP))
                spin = h + turn * np.arange(1, n + 1) / n
                parts.append(np.tile([x, y], (n, 1)))
                yaws.append(spin)
                stations.append(np.full(n, s0))
            corners.append(Corner(j + 1, turn, 0.0, 0.0, s0, s0))
            continue
        arc, along = sample_segments([Arc(float(radii[j]), turn)], (x, y, h), spacing)
        parts.append(arc[1:, :2])
        yaws.append(h + turn * np.linspace(0.0, 1.0, len(arc))[1:])
        stations.append(s_done + along[1:])
        x, y = arc[-1, :2]
        length_arc = float(radii[j]) * abs(turn)
        corners.append(Corner(j + 1, turn, float(radii[j]), float(tangent[j]), s_done, s_done + length_arc))
        s_done += length_arc
    xy = np.concatenate(parts)
    yaw = np.concatenate(yaws)
    s = np.concatenate(stations)
    poses = np.column_stack([xy, (yaw + np.pi) % (2 * np.pi) - np.pi])
    return FilletedPath(poses, s, tuple(corners), float(radius))
