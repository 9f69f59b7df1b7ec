"""Train specs: a tractor and its passive trailers, front to back.

A spec is a mapping (from YAML or JSON) with ``name`` (optional), ``tractor``
and ``trailers``; see DESIGN §2. Every length is in metres, every angle in
radians. Bodies are rectangles ``[-rear, +front] x [-width/2, +width/2]`` in
the vehicle frame, whose origin is the centre of the vehicle's axle.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from trailerplan._parse import parse_text, read_bytes
from trailerplan.errors import MAX_LABEL, InvalidTrainError, check_label, closest, shown
from trailerplan.errors import unknown as unknown_key

__all__ = [
    "DEFAULT_MAX_HITCH_ANGLE",
    "DEFAULT_STEERING_GAIN",
    "DRIVE_RANGES",
    "HITCH_TYPES",
    "MAX_LENGTH",
    "MAX_NAME",
    "MAX_TRAILERS",
    "MIN_LENGTH",
    "Body",
    "DriveLimits",
    "Tractor",
    "Trailer",
    "Train",
    "as_train",
    "load_train",
    "train_from_mapping",
    "train_to_mapping",
]

HITCH_TYPES = ("off_axle", "on_axle", "three_point")
# Ranges every spec obeys: lengths from 1 mm to 100 m, names of 1 to 64 printable characters.
MIN_LENGTH = 0.001
MAX_LENGTH = 100.0
MAX_NAME = MAX_LABEL
MAX_TRAILERS = 64
TRACTOR_KINDS = ("car", "differential")
DEFAULT_MAX_HITCH_ANGLE = math.pi / 2
DEFAULT_STEERING_GAIN = 0.5
HitchType = Literal["off_axle", "on_axle", "three_point"]
TractorKind = Literal["car", "differential"]


@dataclass(frozen=True, slots=True)
class Body:
    """A vehicle's rectangle in its own frame (metres)."""

    front: float
    rear: float
    width: float

    @property
    def length(self) -> float:
        """Overall length, front + rear (m)."""
        return self.front + self.rear

    @property
    def centre_offset(self) -> float:
        """Distance of the rectangle's centre ahead of the axle (m)."""
        return (self.front - self.rear) / 2

    @property
    def circumradius(self) -> float:
        """Radius of the disc about the rectangle's centre that holds it (m)."""
        return math.hypot(self.length / 2, self.width / 2)

    @property
    def inradius(self) -> float:
        """Radius of the largest disc about the rectangle's centre inside it (m)."""
        return min(self.length, self.width) / 2

    @property
    def reach(self) -> float:
        """Farthest distance of a body point from the axle centre (m)."""
        return math.hypot(max(self.front, self.rear), self.width / 2)


# Defaults suited to an indoor tugger; every limit's range is in DRIVE_RANGES.
DEFAULT_MAX_SPEED = 1.5  # m/s
DEFAULT_MAX_ACCEL = 0.5  # m/s²
DEFAULT_MAX_DECEL = 0.8  # m/s²
DEFAULT_MAX_LATERAL_ACCEL = 0.6  # m/s²
DEFAULT_MAX_CURVATURE_RATE = 1.0  # 1/m², a car's steering-rate limit along the path
DRIVE_RANGES: dict[str, tuple[float, float]] = {
    "max_speed": (0.01, 10.0),
    "max_accel": (0.01, 10.0),
    "max_decel": (0.01, 10.0),
    "max_lateral_accel": (0.01, 10.0),
    "max_curvature_rate": (0.01, 100.0),
}


@dataclass(frozen=True, slots=True)
class DriveLimits:
    """How the tractor may drive: speed, acceleration and steering-rate limits.

    Attributes:
        max_speed: Top speed (m/s).
        max_accel: Largest acceleration (m/s²).
        max_decel: Largest braking deceleration, a positive number (m/s²).
        max_lateral_accel: Largest ``v²κ`` of any vehicle of the train (m/s²).
        max_curvature_rate: Largest ``|dκ/ds|`` of the tractor's path (1/m²):
            the steering-rate limit expressed along the path. ``None`` for
            no limit (a differential tractor steers by its wheel speeds).
    """

    max_speed: float = DEFAULT_MAX_SPEED
    max_accel: float = DEFAULT_MAX_ACCEL
    max_decel: float = DEFAULT_MAX_DECEL
    max_lateral_accel: float = DEFAULT_MAX_LATERAL_ACCEL
    max_curvature_rate: float | None = DEFAULT_MAX_CURVATURE_RATE


@dataclass(frozen=True, slots=True)
class Tractor:
    """The towing vehicle: ``car`` (Ackermann, forward arcs) or ``differential``."""

    kind: TractorKind
    body: Body
    min_turning_radius: float = 0.0
    drive: DriveLimits = DriveLimits()


@dataclass(frozen=True, slots=True)
class Trailer:
    """One passive trailer, described relative to the vehicle in front of it."""

    hitch: HitchType
    link_length: float
    body: Body
    hitch_offset: float = 0.0
    max_hitch_angle: float = DEFAULT_MAX_HITCH_ANGLE
    steering_gain: float = 0.0
    max_speed: float | None = None


@dataclass(frozen=True, slots=True)
class Train:
    """A tractor and its trailers, front to back."""

    tractor: Tractor
    trailers: tuple[Trailer, ...]
    name: str = ""

    @property
    def n_vehicles(self) -> int:
        """Tractor plus trailers."""
        return 1 + len(self.trailers)

    @property
    def bodies(self) -> tuple[Body, ...]:
        """Bodies of vehicles 0..N."""
        return (self.tractor.body, *(t.body for t in self.trailers))

    @property
    def link_lengths(self) -> np.ndarray:
        """``L_i`` for trailers 1..N, shape (N,), metres."""
        return np.array([t.link_length for t in self.trailers], dtype=float)

    @property
    def hitch_offsets(self) -> np.ndarray:
        """``D_i`` for trailers 1..N, shape (N,), metres."""
        return np.array([t.hitch_offset for t in self.trailers], dtype=float)

    @property
    def max_hitch_angles(self) -> np.ndarray:
        """Hitch-angle limits for trailers 1..N, shape (N,), radians."""
        return np.array([t.max_hitch_angle for t in self.trailers], dtype=float)

    @property
    def steered(self) -> bool:
        """Whether any trailer is passively steered (three_point)."""
        return any(t.hitch == "three_point" for t in self.trailers)

    @property
    def length(self) -> float:
        """Straight-train length from the tractor's front to the last trailer's rear (m)."""
        return float(
            self.tractor.body.front
            + sum(t.hitch_offset + t.link_length for t in self.trailers)
            + (self.trailers[-1].body.rear if self.trailers else self.tractor.body.rear)
        )

    @property
    def planning_radius(self) -> float:
        """Smallest tractor path radius the planner may use (m).

        The tractor's own limit, raised to half the link length of every
        off-axle trailer (below it an L = D train zigzags, paper §4.2) and to
        the link length of every trailer hitched at the axle (on_axle,
        three_point: below it the link has no steady state, eq. 14). A
        differential tractor without trailers may turn in place (radius 0).
        """
        bound = max(
            (t.link_length / 2 if t.hitch_offset > 0 else t.link_length for t in self.trailers),
            default=0.0,
        )
        return max(self.tractor.min_turning_radius, bound)


_BODY_KEYS = ("front", "rear", "width")
_TRACTOR_KEYS = {"kind", "min_turning_radius", *_BODY_KEYS, *DRIVE_RANGES}
_TRAILER_KEYS = {
    "hitch",
    "hitch_offset",
    "link_length",
    "max_hitch_angle",
    "steering_gain",
    "max_speed",
    *_BODY_KEYS,
}


def _number(d: Mapping[str, Any], key: str, where: str, source: str | None, **kw: Any) -> float:
    if key not in d:
        if "default" in kw:
            return float(kw["default"])
        raise InvalidTrainError("is required", field=f"{where}.{key}", source=source)
    value = d[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InvalidTrainError(
            f"must be a number, got {shown(value)}", field=f"{where}.{key}", source=source
        )
    try:
        value = float(value)
    except OverflowError:  # an integer of hundreds of digits
        raise InvalidTrainError(
            "must be finite, got a number too large", field=f"{where}.{key}", source=source
        ) from None
    if not math.isfinite(value):
        raise InvalidTrainError(f"must be finite, got {value}", field=f"{where}.{key}", source=source)
    if abs(value) > MAX_LENGTH:
        raise InvalidTrainError(
            f"must be at most {MAX_LENGTH:g}, got {value:g}", field=f"{where}.{key}", source=source
        )
    return value


def _close(value: Any, choices: tuple[str, ...]) -> str:
    match = closest(value, choices)
    return f"; did you mean {match!r}?" if match else ""


def _check_keys(d: Any, allowed: set[str], where: str, source: str | None) -> Mapping[str, Any]:
    if not isinstance(d, Mapping):
        raise InvalidTrainError("must be a mapping", field=where, source=source)
    unknown = sorted(map(str, set(d) - allowed))
    if unknown:
        raise InvalidTrainError(
            unknown_key("key", unknown[0], allowed)
            + (f" (and {len(unknown) - 1} more unknown)" if len(unknown) > 1 else ""),
            field=where,
            source=source,
        )
    return d


def _body(d: Mapping[str, Any], where: str, source: str | None) -> Body:
    values = {}
    for key in _BODY_KEYS:
        value = _number(d, key, where, source)
        if value < MIN_LENGTH:
            raise InvalidTrainError(
                f"must be at least {MIN_LENGTH} m (1 mm), got {value:g}",
                field=f"{where}.{key}",
                source=source,
            )
        values[key] = value
    return Body(**values)


def _limit(d: Mapping[str, Any], key: str, where: str, source: str | None) -> float:
    lo, hi = DRIVE_RANGES[key]
    value = _number(d, key, where, source)
    if not lo <= value <= hi:
        raise InvalidTrainError(
            f"must lie in [{lo:g}, {hi:g}], got {value:g}", field=f"{where}.{key}", source=source
        )
    return value


def _drive(tr: Mapping[str, Any], kind: str, source: str | None) -> DriveLimits:
    given = {key: _limit(tr, key, "tractor", source) for key in DRIVE_RANGES if key in tr}
    # A differential tractor has no steering angle to slew: its curvature may change at
    # once, unless a limit is given.
    default_rate = None if kind == "differential" else DEFAULT_MAX_CURVATURE_RATE
    rate = given.pop("max_curvature_rate", default_rate)
    return DriveLimits(**given, max_curvature_rate=rate)


def train_from_mapping(spec: Any, source: str | None = None, max_trailers: int = MAX_TRAILERS) -> Train:
    """Build and validate a :class:`Train` from a parsed spec.

    Args:
        spec: The parsed YAML/JSON document.
        source: File name used in error messages.
        max_trailers: Most trailers accepted (the service sets its own, lower, limit).

    Raises:
        InvalidTrainError: naming the field and the problem.
    """
    spec = _check_keys(spec, {"name", "tractor", "trailers"}, "train", source)
    if "tractor" not in spec:
        raise InvalidTrainError("is required", field="tractor", source=source)
    tr = _check_keys(spec["tractor"], _TRACTOR_KEYS, "tractor", source)
    kind = tr.get("kind", "car")
    if kind not in TRACTOR_KINDS:
        raise InvalidTrainError(
            f"must be one of {', '.join(TRACTOR_KINDS)}, got {shown(kind)}{_close(kind, TRACTOR_KINDS)}",
            field="tractor.kind",
            source=source,
        )
    radius = _number(tr, "min_turning_radius", "tractor", source, default=0.0)
    # Lengths start at 1 mm, this one too: a radius of 1e-9 m is a turn in place in all but
    # name, and its curvature (1e9 per metre) overflows every bound the planner derives from it.
    # A differential tractor may also give 0, its way of saying it turns in place.
    if kind == "car" and radius < MIN_LENGTH:
        raise InvalidTrainError(
            f"must be at least {MIN_LENGTH} m (1 mm) for a car tractor, got {radius:g}",
            field="tractor.min_turning_radius",
            source=source,
        )
    if radius != 0 and radius < MIN_LENGTH:
        raise InvalidTrainError(
            f"must be 0 (turning in place) or at least {MIN_LENGTH} m (1 mm), got {radius:g}",
            field="tractor.min_turning_radius",
            source=source,
        )
    tractor = Tractor(
        kind=kind,
        body=_body(tr, "tractor", source),
        min_turning_radius=radius,
        drive=_drive(tr, kind, source),
    )

    raw = spec.get("trailers", [])
    if not isinstance(raw, list):
        raise InvalidTrainError("must be a list", field="trailers", source=source)
    if len(raw) > max_trailers:
        raise InvalidTrainError(
            f"has {len(raw)} trailers, over the limit of {max_trailers}", field="trailers", source=source
        )
    trailers = []
    for i, t in enumerate(raw):
        where = f"trailers[{i}]"
        t = _check_keys(t, _TRAILER_KEYS, where, source)
        hitch = t.get("hitch")
        if hitch not in HITCH_TYPES:
            raise InvalidTrainError(
                f"must be one of {', '.join(HITCH_TYPES)}, got {shown(hitch)}{_close(hitch, HITCH_TYPES)}",
                field=f"{where}.hitch",
                source=source,
            )
        link = _number(t, "link_length", where, source)
        if link < MIN_LENGTH:
            raise InvalidTrainError(
                f"must be at least {MIN_LENGTH} m (1 mm), got {link:g}",
                field=f"{where}.link_length",
                source=source,
            )
        offset = _number(t, "hitch_offset", where, source, default=0.0)
        if offset < 0:
            raise InvalidTrainError(
                f"must not be negative, got {offset}", field=f"{where}.hitch_offset", source=source
            )
        if hitch == "on_axle" and offset != 0:
            raise InvalidTrainError(
                f"must be 0 for an on_axle hitch, got {offset}",
                field=f"{where}.hitch_offset",
                source=source,
            )
        limit = _number(t, "max_hitch_angle", where, source, default=DEFAULT_MAX_HITCH_ANGLE)
        if not 0 < limit < math.pi:
            # A limit such as 60 was meant in degrees: say so, as a yaw in degrees is told.
            hint = f" (if that was degrees: {math.radians(limit):.4f} rad)" if math.pi <= limit < 180 else ""
            raise InvalidTrainError(
                f"is in radians and must lie in (0, pi), got {limit:g}{hint}",
                field=f"{where}.max_hitch_angle",
                source=source,
            )
        if "steering_gain" in t and hitch != "three_point":
            raise InvalidTrainError(
                f"applies only to three_point hitches, this one is {hitch}",
                field=f"{where}.steering_gain",
                source=source,
            )
        gain = 0.0
        if hitch == "three_point":
            gain = _number(t, "steering_gain", where, source, default=DEFAULT_STEERING_GAIN)
            if not 0 <= gain < 1:
                raise InvalidTrainError(
                    f"must lie in [0, 1), got {gain}", field=f"{where}.steering_gain", source=source
                )
        speed = _limit(t, "max_speed", where, source) if "max_speed" in t else None
        trailers.append(
            Trailer(
                hitch=hitch,
                link_length=link,
                body=_body(t, where, source),
                hitch_offset=offset,
                max_hitch_angle=limit,
                steering_gain=gain,
                max_speed=speed,
            )
        )
    # Optional; given, it is a label like every other name (a lone surrogate, which no JSON
    # answer and no SQLite row could carry, is refused here).
    name = check_label(spec["name"], "name", error=InvalidTrainError, source=source) if "name" in spec else ""
    return Train(tractor=tractor, trailers=tuple(trailers), name=name)


def train_to_mapping(train: Train) -> dict[str, Any]:
    """The spec mapping of a train; ``train_from_mapping`` inverts it."""

    def body(b: Body) -> dict[str, float]:
        return {"front": b.front, "rear": b.rear, "width": b.width}

    trailers = []
    for t in train.trailers:
        d: dict[str, Any] = {"hitch": t.hitch, "link_length": t.link_length, **body(t.body)}
        d["hitch_offset"] = t.hitch_offset
        d["max_hitch_angle"] = t.max_hitch_angle
        if t.hitch == "three_point":
            d["steering_gain"] = t.steering_gain
        if t.max_speed is not None:
            d["max_speed"] = t.max_speed
        trailers.append(d)
    tractor: dict[str, Any] = {"kind": train.tractor.kind, **body(train.tractor.body)}
    tractor["min_turning_radius"] = train.tractor.min_turning_radius
    drive = train.tractor.drive
    for key in DRIVE_RANGES:
        value = getattr(drive, key)
        if value is not None:
            tractor[key] = value
    out: dict[str, Any] = {"tractor": tractor, "trailers": trailers}
    if train.name:
        out["name"] = train.name
    return out


def load_train(path: str | Path, max_trailers: int = MAX_TRAILERS) -> Train:
    """Load a train spec from a YAML or JSON file (of at most ``max_trailers`` trailers).

    Raises:
        InvalidTrainError: unreadable file, bad syntax, or an invalid field.
    """
    path = Path(path)
    raw = read_bytes(path, InvalidTrainError)
    # YAML reads JSON too, but JSON's own parser gives JSON's messages for a .json file.
    fmt: Literal["json", "yaml"] = "json" if path.suffix.lower() == ".json" else "yaml"
    spec = parse_text(raw, fmt, InvalidTrainError, source=str(path), label="YAML/JSON")
    return train_from_mapping(spec, source=str(path), max_trailers=max_trailers)


def as_train(source: str | Path | Mapping[str, Any] | Train) -> Train:
    """A train from a :class:`Train`, a YAML/JSON spec file, or a spec mapping.

    >>> as_train({"tractor": {"kind": "differential", "front": 0.5, "rear": 0.5, "width": 0.6}}).n_vehicles
    1

    Raises:
        InvalidTrainError: naming the field and the problem.
    """
    if isinstance(source, Train):
        return source
    if isinstance(source, Mapping):
        return train_from_mapping(source, source="train")
    return load_train(source)
