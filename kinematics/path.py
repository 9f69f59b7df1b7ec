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

__all__ = ["DEFAULT_SAMPLE_SPACING", "Arc", "Line", "Segment", "parse_segments", "sample_segments"]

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
