"""The 56-pair matrix on nav2-warehouse: 8 route-graph nodes, 2 local workers, then the cached call.

Nodes are those whose straight tugger3 train fits there heading along the node's first edge.
Prints JSON: seconds for the first and the cached call, finite and unreachable entries.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np
from common import benchmark_train, emit

from trailerplan.fleet.batch import local_runner
from trailerplan.fleet.matrix import MatrixCache, compute_matrix, station_points
from trailerplan.kinematics.rollout import chain_positions
from trailerplan.maps.bundled import load_map, route_graph_path
from trailerplan.maps.geometry import build_geometry
from trailerplan.maps.refs import BundledMap
from trailerplan.maps.stations import stations_from_route_graph
from trailerplan.planner.collision import CollisionWorld
from trailerplan.planner.problem import PlanOptions

MAP = "nav2-warehouse"


def main() -> None:
    m = load_map(MAP)
    train = benchmark_train()
    graph = route_graph_path(MAP)
    assert graph is not None
    every = stations_from_route_graph(json.loads(graph.read_text()), str(graph))
    world = CollisionWorld(m, build_geometry(m), train, 0.0)
    candidates = station_points(train, every[:40])  # the first 40 nodes, the matrix's cap
    fits = [
        s
        for s, p in zip(every, candidates, strict=False)
        if not world.explain(
            chain_positions(np.array([p.start.x, p.start.y, p.start.yaw]), np.full(3, p.start.yaw), train)
        )
    ]
    chosen = fits[:: max(1, len(fits) // 8)][:8]
    points = station_points(train, chosen)
    options = PlanOptions(seed=1, time_limit=5, restarts=1)
    with tempfile.TemporaryDirectory() as tmp:
        cache = MatrixCache(Path(tmp))
        t = time.perf_counter()
        first = compute_matrix(
            BundledMap(MAP), m.content_hash, train, points, options, local_runner(2), cache=cache
        )
        first_s = time.perf_counter() - t
        t = time.perf_counter()
        again = compute_matrix(
            BundledMap(MAP),
            m.content_hash,
            train,
            points,
            options,
            local_runner(2),
            cache=MatrixCache(Path(tmp)),
        )
        cached_s = time.perf_counter() - t
    finite = [v for r in first.length_m for v in r if v]
    emit(
        {
            "map": MAP,
            "stations": list(first.names),
            "pairs": len(points) * (len(points) - 1),
            "first_call_s": round(first_s, 2),
            "cached_call_s": round(cached_s, 3),
            "cached": again.cached,
            "finite_pairs": len(finite),
            "unreachable_pairs": len(points) * (len(points) - 1) - len(finite),
        }
    )


if __name__ == "__main__":
    main()
