"""Canonical trains, maps and missions shared by the tests."""

from __future__ import annotations

import math
from typing import Any

from kinematics.train import Train, train_from_mapping

TRACTOR = {"kind": "car", "min_turning_radius": 1.2, "front": 0.6, "rear": 0.2, "width": 0.6}
TRAILER_BODY = {"front": 0.3, "rear": 0.35, "width": 0.6}


def trailer(hitch: str, link: float = 0.5, offset: float | None = None, **kw: Any) -> dict:
    d: dict[str, Any] = {"hitch": hitch, "link_length": link, **TRAILER_BODY, **kw}
    if hitch == "off_axle":
        d["hitch_offset"] = link if offset is None else offset
    elif offset is not None:
        d["hitch_offset"] = offset
    return d


def make_train(
    hitch: str,
    n: int = 3,
    link: float = 0.5,
    offset: float | None = None,
    tractor: dict | None = None,
    **kw: Any,
) -> Train:
    if hitch == "three_point":
        kw.setdefault("steering_gain", 0.5)
    return train_from_mapping(
        {"tractor": tractor or TRACTOR, "trailers": [trailer(hitch, link, offset, **kw)] * n}
    )


def benchmark_train() -> Train:
    """The train of issue 4's benchmark."""
    return make_train("off_axle", 3, 0.5, 0.5, max_hitch_angle=1.3)


HITCHES = ("off_axle", "on_axle", "three_point")

# Missions on the bundled maps that a 3-trailer train can drive (tractor poses).
MISSIONS = {
    "nav2-warehouse": [
        ((-6.25, -3.15, math.pi / 2), (-6.25, 6.0, math.pi / 2)),
        ((2.0, -19.65, 0.0), (-6.25, 0.0, math.pi / 2)),
    ],
}
