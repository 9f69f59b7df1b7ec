"""Generate the benchmark's mission sets from route-graph witnesses (run once; output committed).

A mission starts on a route-graph edge leaving a node and ends on an edge
entering another, the tractor at the node and heading along the edge, the
train straight behind it at the start. It is kept when a *witness* proves it
feasible without our planner: the graph route between the two edges, its
corners filleted with arcs of a radius no tighter than the tractor's, and the
trailers rolled out behind it, must pass the independent re-check
(tests/checks.py: every body at 2 cm against the map, hitch limits,
self-overlap, the goal). Several fillet radii are tried and the shortest
passing witness is the mission's reference length, an upper bound on the
shortest drivable route. Missions are never filtered by whether our planner
solves them, so the hard ones stay in the set.

    python bench/make_missions.py nav2-warehouse 40
"""

from __future__ import annotations

import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np
from common import MISSIONS_DIR, benchmark_train, load_graph, shortest_route, stamp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.checks import MapTruth, check_bodies
from trailerplan.kinematics.rollout import rollout
from trailerplan.kinematics.train import Train
from trailerplan.maps.bundled import load_map
from trailerplan.planner.problem import Goal

# Fillet radii tried, as multiples of the tractor's tightest radius; the shortest passing one wins.
RADIUS_FACTORS = (1.0, 1.25, 1.6, 2.0, 2.5, 3.2)
STEP_M = 0.02
MIN_ROUTE_M = 8.0


def filleted(points: np.ndarray, radius: float, step: float = STEP_M) -> np.ndarray | None:
    """(K, 3) tractor poses along a polyline whose corners are circular arcs of ``radius``.

    None when a corner's arc does not fit between its neighbours (or the route reverses).
    """
    d = np.diff(points, axis=0)
    lengths = np.hypot(d[:, 0], d[:, 1])
    if (lengths < 1e-9).any():
        return None
    headings = np.arctan2(d[:, 1], d[:, 0])
    turns = (np.diff(headings) + math.pi) % (2 * math.pi) - math.pi
    if (np.abs(turns) > math.radians(170)).any():
        return None
    tangents = radius * np.tan(np.abs(turns) / 2)
    before = np.concatenate([[0.0], tangents])  # cut from each segment's start
    after = np.concatenate([tangents, [0.0]])  # ... and from its end
    if (before + after > lengths + 1e-9).any():
        return None
    pieces = []
    for i, (h, length) in enumerate(zip(headings, lengths, strict=True)):
        a = points[i] + (points[i + 1] - points[i]) * (before[i] / length)
        run = length - before[i] - after[i]
        s = np.linspace(0.0, run, max(2, math.ceil(run / step) + 1))
        pieces.append(np.column_stack([a[0] + s * math.cos(h), a[1] + s * math.sin(h), np.full_like(s, h)]))
        if i < len(turns) and abs(turns[i]) > 1e-9:
            turn = turns[i]
            side = math.copysign(1.0, turn)
            end = pieces[-1][-1]
            centre = end[:2] + radius * side * np.array([-math.sin(h), math.cos(h)])
            arc = np.linspace(h, h + turn, max(2, math.ceil(radius * abs(turn) / step) + 1))
            pieces.append(
                np.column_stack(
                    [
                        centre[0] + radius * side * np.sin(arc),
                        centre[1] - radius * side * np.cos(arc),
                        arc,
                    ]
                )
            )
    poses = np.concatenate(pieces)
    keep = np.concatenate([[True], np.hypot(*np.diff(poses[:, :2], axis=0).T) > 1e-9])
    return poses[keep]


def witness(points: np.ndarray, truth: MapTruth, train: Train, goal: Goal) -> tuple[float, float] | None:
    """(length m, fillet radius m) of the shortest filleted route that passes the re-check, or None."""
    best = None
    for factor in RADIUS_FACTORS:
        radius = train.tractor.min_turning_radius * factor
        tractor = filleted(points, radius)
        if tractor is None:
            continue
        fine = rollout(tractor, train, max_step=0.002)
        problems, _ = check_bodies(truth, fine, train, goal)
        if not problems:
            length = float(np.hypot(*np.diff(tractor[:, :2], axis=0).T).sum())
            if best is None or length < best[0]:
                best = (length, radius)
    return best


def main(map_name: str, count: int, seed: int = 2026) -> None:
    train = benchmark_train()
    grid_map = load_map(map_name)
    truth = MapTruth(grid_map)
    nodes, edges = load_graph(map_name)
    weight = {(a, b): w for a, outs in edges.items() for b, w in outs}
    pairs = sorted(weight)
    rng = np.random.default_rng(seed)
    missions = []
    tried = 0
    rejected = {"short": 0, "no_route": 0, "no_witness": 0}
    while len(missions) < count and tried < 50 * count:
        tried += 1
        s, b = pairs[rng.integers(len(pairs))]
        a, g = pairs[rng.integers(len(pairs))]
        middle = shortest_route(edges, b, a)
        if middle is None or s == g:
            rejected["no_route"] += 1
            continue
        route = [s, *middle, g]
        graph_m = sum(weight[u, v] for u, v in itertools.pairwise(route))
        if graph_m < MIN_ROUTE_M:
            rejected["short"] += 1
            continue
        points = np.array([nodes[n] for n in route])
        start_yaw = math.atan2(*(nodes[b] - nodes[s])[::-1])
        goal_yaw = math.atan2(*(nodes[g] - nodes[a])[::-1])
        goal = Goal(*nodes[g], goal_yaw)
        found = witness(points, truth, train, goal)
        print(f"{len(missions)}/{count} tried {tried}: {'witness' if found else 'none'}", file=sys.stderr)
        if found is None:
            rejected["no_witness"] += 1
            continue
        missions.append(
            {
                "id": f"{map_name}-{len(missions):02d}",
                "start": [round(float(v), 4) for v in (*nodes[s], start_yaw)],
                "goal": [round(float(v), 4) for v in (*nodes[g], goal_yaw)],
                "reference_m": round(found[0], 4),
                "route_graph_m": round(graph_m, 4),
                "witness_radius_m": round(found[1], 4),
                "route": route,
            }
        )
    MISSIONS_DIR.mkdir(exist_ok=True)
    out = MISSIONS_DIR / f"{map_name}.json"
    doc = {
        "map": map_name,
        "seed": seed,
        "built_by": "bench/make_missions.py (route-graph witnesses)",
        "stamp": stamp(),
        "tried": tried,
        "rejected": rejected,
        "missions": missions,
    }
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"{len(missions)} missions of {tried} tried -> {out}", file=sys.stderr)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
