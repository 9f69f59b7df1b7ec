"""Canonical trains, maps and missions shared by the tests."""

from __future__ import annotations

from typing import Any

from trailerplan.kinematics.train import Train, train_from_mapping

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

# A hall with a closed room in it: the room's floor is free, but no door leads in.
WALLED_ROOM = {
    "type": "FeatureCollection",
    "features": [
        {
            "type": "Feature",
            "properties": {"role": "boundary"},
            "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [30, 0], [30, 20], [0, 20], [0, 0]]]},
        },
        {
            "type": "Feature",
            "properties": {"role": "obstacle"},
            "geometry": {
                "type": "Polygon",
                "coordinates": [
                    [[15, 5], [27, 5], [27, 15], [15, 15], [15, 5]],
                    [[15.3, 5.3], [15.3, 14.7], [26.7, 14.7], [26.7, 5.3], [15.3, 5.3]],
                ],
            },
        },
    ],
}
# Start in the hall, goal inside the room: unreachable, and answered before any search.
WALLED_START = (6.0, 3.0, 0.0)
WALLED_GOAL = (22.0, 10.0, 0.0)
# On the hall's connected floor, but out of the search's reach for a two-trailer train: it fits
# straight there with its last trailer 1.15 m off the west wall, too little room behind to have
# driven in straight and settled, yet more than plan() refuses at once (the benchmark train's
# three trailers would stand 0.15 m off the wall: refused before any search). A search for it
# runs its whole time limit.
HOPELESS_GOAL = {"x": 3.5, "y": 10.0, "yaw": 0.0, "straight_train": True}


def tractor_in_hall(hall: tuple[float, float, float, float], *obstacles: tuple[float, float, float, float]):
    """A trailer-less benchmark tractor's motion model on a layout hall with box obstacles.

    Layouts keep their exact polygons, so an obstacle's faces lie exactly where
    its box says. Built through JSON, as a client sends it.
    """
    import json

    import shapely

    from trailerplan.maps.geometry import build_geometry
    from trailerplan.maps.layout import layout_from_geojson
    from trailerplan.planner.collision import CollisionWorld
    from trailerplan.planner.motion import MotionModel

    parts = [("boundary", hall), *(("obstacle", b) for b in obstacles)]
    features = [
        {"type": "Feature", "properties": {"role": r}, "geometry": shapely.geometry.mapping(shapely.box(*b))}
        for r, b in parts
    ]
    m = layout_from_geojson(json.loads(json.dumps({"type": "FeatureCollection", "features": features})))
    train = train_from_mapping({"tractor": TRACTOR, "trailers": []})
    return MotionModel(CollisionWorld(m, build_geometry(m), train, 0.0), 0.05)


# A hall for the route audit (tests/fleet/test_audit.py): a one-way loop road round it, a spur
# east to a dead end near the wall, a pillar 0.2 m off the south lane's line (the train is 0.6 m
# wide, so it hits it), and a stub north whose corner has 1 m where the train needs 1.2 m.
AUDIT_HALL = (0.0, 0.0, 28.0, 20.0)
AUDIT_PILLAR = (10.0, 3.2, 11.0, 4.2)
AUDIT_NODES = {
    1: (3, 3), 2: (20, 3), 3: (20, 15), 4: (3, 15), 5: (26, 9), 6: (20, 9), 8: (20, 16), 9: (14, 16)
}  # fmt: skip
AUDIT_EDGES = {
    10: (1, 2), 11: (2, 6), 12: (6, 3), 13: (3, 4), 14: (4, 1), 15: (6, 5), 16: (5, 6), 17: (3, 8), 18: (8, 9)
}  # fmt: skip


def audit_layout() -> dict:
    """The audit hall as a GeoJSON layout (exact polygons), through JSON as a client sends it."""
    import json

    import shapely
    import shapely.geometry

    return json.loads(
        json.dumps(
            {
                "type": "FeatureCollection",
                "features": [
                    {
                        "type": "Feature",
                        "properties": {"role": role, "name": name},
                        "geometry": shapely.geometry.mapping(shapely.box(*box)),
                    }
                    for role, name, box in (
                        ("boundary", "hall", AUDIT_HALL),
                        ("obstacle", "pillar", AUDIT_PILLAR),
                    )
                ],
            }
        )
    )


def audit_graph(edges: dict | None = None, nodes: dict | None = None) -> dict:
    """The audit hall's route graph in Nav2's route-server GeoJSON."""
    nodes = AUDIT_NODES if nodes is None else nodes
    edges = AUDIT_EDGES if edges is None else edges
    feats = [
        {"type": "Feature", "properties": {"id": k}, "geometry": {"type": "Point", "coordinates": list(p)}}
        for k, p in nodes.items()
    ]
    for k, (a, b) in edges.items():
        line = [list(nodes.get(a, (0, 0))), list(nodes.get(b, (1, 1)))]
        feats.append(
            {
                "type": "Feature",
                "properties": {"id": k, "startid": a, "endid": b},
                "geometry": {"type": "LineString", "coordinates": line},
            }
        )
    return {"type": "FeatureCollection", "features": feats}


# Issue 28's hall: a rack R3 south of the goal's lane, between it and the start. A straight
# 4-trailer train needs 4 m of straight lane behind the goal, whose entry (18, 10) lies just
# north of R3's east end: it can be entered only heading east, from the west, so the train
# loops north of the lane and comes back (26.4 m at seed 1); a 2-trailer train's 2 m lane starts
# past R3, and it drives there directly (17.2 m).
LANE_HALL = (0.0, 0.0, 30.0, 16.0)
LANE_RACK = (6.0, 5.5, 17.5, 9.0)
LANE_START = (10.0, 3.0, 0.0)
LANE_GOAL = (22.0, 10.0, 0.0)


def boxes_layout(hall: tuple[float, float, float, float], **racks: tuple[float, float, float, float]) -> dict:
    """A GeoJSON layout: a boundary box and named obstacle boxes, through JSON as a client sends it."""
    import json

    import shapely
    import shapely.geometry

    parts = [("boundary", "hall", hall), *(("obstacle", name, box) for name, box in racks.items())]
    return json.loads(json.dumps({
        "type": "FeatureCollection",
        "features": [
            {"type": "Feature", "properties": {"role": role, "name": name},
             "geometry": shapely.geometry.mapping(shapely.box(*box))}
            for role, name, box in parts
        ],
    }))  # fmt: skip


def lane_hall() -> dict:
    """Issue 28's hall (:data:`LANE_HALL`, rack ``R3``) as a GeoJSON layout."""
    return boxes_layout(LANE_HALL, R3=LANE_RACK)


# A wall across a hall with one 0.75 m gap: the 0.6 m wide train fits through with a 0.05 m
# margin (0.7 m), not with the default 0.10 m (0.8 m).
GAP_HALL = (0.0, 0.0, 16.0, 10.0)
GAP_WALLS = {"south": (7.5, 0.0, 8.5, 4.625), "north": (7.5, 5.375, 8.5, 10.0)}
GAP_START = (3.0, 5.0, 0.0)
GAP_GOAL = (13.0, 5.0, 0.0)

# A straight train whose last trailer stands 0.1 m (the default margin) off the hall's west
# wall: no forward drive can have brought it in straight.
WALLED_GOAL_X = 0.1 + 0.35 + 3.0  # margin + last trailer's rear + tugger3's axle-to-last-axle
