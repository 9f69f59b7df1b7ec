"""Shared pieces of the benchmarks: the benchmark train, missions from route graphs, JSON output."""

from __future__ import annotations

import heapq
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from trailerplan.kinematics.rollout import chain_positions
from trailerplan.kinematics.train import Train, train_from_mapping
from trailerplan.maps.bundled import route_graph_path

BENCH_DIR = Path(__file__).resolve().parent
# The margin the witness mission sets were built and referenced at (bench/make_missions.py,
# bench/references/): zero. Some of their starts stand within 0.10 m of a rack, so at the
# service's 0.10 m default they would be refused; the benches plan at this margin, so that
# their figures compare with earlier runs (the default's own figures need sets built at it).
WITNESS_CLEARANCE_M = 0.0
MISSIONS_DIR = BENCH_DIR / "missions"


def benchmark_train() -> Train:
    """Issue 4's benchmark train (examples/tugger3.yaml)."""
    body = {"front": 0.3, "rear": 0.35, "width": 0.6}
    trailer = {"hitch": "off_axle", "hitch_offset": 0.5, "link_length": 0.5, "max_hitch_angle": 1.3, **body}
    return train_from_mapping(
        {
            "name": "tugger3",
            "tractor": {"kind": "car", "min_turning_radius": 1.2, "front": 0.6, "rear": 0.2, "width": 0.6},
            "trailers": [trailer] * 3,
        }
    )


def load_graph(map_name: str) -> tuple[dict[int, np.ndarray], dict[int, list[tuple[int, float]]]]:
    """Nodes and directed weighted edges of a bundled Nav2 route graph."""
    path = route_graph_path(map_name)
    if path is None:
        raise SystemExit(f"{map_name} has no route graph")
    doc = json.loads(path.read_text())
    nodes: dict[int, np.ndarray] = {}
    edges: dict[int, list[tuple[int, float]]] = {}
    for f in doc["features"]:
        if f["geometry"]["type"] == "Point":
            nodes[int(f["properties"]["id"])] = np.array(f["geometry"]["coordinates"][:2], dtype=float)
    for f in doc["features"]:
        if f["geometry"]["type"] == "LineString":
            a, b = int(f["properties"]["startid"]), int(f["properties"]["endid"])
            coords = np.asarray(f["geometry"]["coordinates"], dtype=float)[:, :2]
            length = float(np.hypot(*np.diff(coords, axis=0).T).sum())
            edges.setdefault(a, []).append((b, length))
    return nodes, edges


def route_distances(edges: dict[int, list[tuple[int, float]]], source: int) -> dict[int, float]:
    """Dijkstra over the directed route graph."""
    return _dijkstra(edges, source)[0]


def shortest_route(edges: dict[int, list[tuple[int, float]]], source: int, target: int) -> list[int] | None:
    """The nodes of the shortest directed route from source to target, or None if there is none."""
    dist, previous = _dijkstra(edges, source)
    if target not in dist:
        return None
    route = [target]
    while route[-1] != source:
        route.append(previous[route[-1]])
    return route[::-1]


def _dijkstra(
    edges: dict[int, list[tuple[int, float]]], source: int
) -> tuple[dict[int, float], dict[int, int]]:
    dist = {source: 0.0}
    previous: dict[int, int] = {}
    heap = [(0.0, source)]
    while heap:
        d, u = heapq.heappop(heap)
        if d > dist.get(u, math.inf):
            continue
        for v, w in edges.get(u, []):
            if d + w < dist.get(v, math.inf):
                dist[v] = d + w
                previous[v] = u
                heapq.heappush(heap, (d + w, v))
    return dist, previous


def straight_pose(x: float, y: float, yaw: float, train: Train) -> np.ndarray:
    """(N+1, 3) a straight train with its tractor at (x, y, yaw)."""
    return chain_positions(np.array([x, y, yaw]), np.full(len(train.trailers), yaw), train)


def stamp() -> dict[str, str]:
    """The commit and date a benchmark ran at, so a saved result says where it came from."""
    import datetime
    import subprocess

    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True, cwd=BENCH_DIR
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    return {"commit": commit, "date": datetime.date.today().isoformat()}


def emit(doc: dict[str, Any]) -> None:
    """Print the benchmark's figures as one JSON document, stamped with commit and date."""
    json.dump({**doc, "stamp": stamp()}, sys.stdout, indent=2)
    sys.stdout.write("\n")


def percentile(values: list[float], q: float) -> float | None:
    """The q-th percentile, or None for no values."""
    return round(float(np.percentile(values, q)), 4) if values else None
