"""Generate the benchmark's mission sets from the maps' Nav2 route graphs (run once; output committed).

A mission starts and ends at route-graph nodes, the tractor heading along an
edge leaving (start) or entering (goal) the node, with a straight train that
fits at both ends. Its reference length is the route-graph distance. Only
missions that the planner solves with a generous limit (30 s, seeds other
than the benchmark's) are kept: a set of feasible missions, fixed on disk.

    python bench/make_missions.py nav2-warehouse 40
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np
from common import MISSIONS_DIR, benchmark_train, load_graph, route_distances, straight_pose

from trailerplan.maps.bundled import load_map
from trailerplan.maps.geometry import GeometryCache
from trailerplan.planner.collision import CollisionWorld
from trailerplan.planner.plan import plan
from trailerplan.planner.problem import Goal, PlanOptions, Start


def main(map_name: str, count: int, seed: int = 2026) -> None:
    train = benchmark_train()
    grid_map = load_map(map_name)
    cache = GeometryCache()
    world = CollisionWorld(grid_map, cache.get(grid_map), train)
    nodes, edges = load_graph(map_name)
    incoming: dict[int, list[int]] = {}
    for a, outs in edges.items():
        for b, _ in outs:
            incoming.setdefault(b, []).append(a)

    def heading(a: int, b: int) -> float:
        d = nodes[b] - nodes[a]
        return math.atan2(d[1], d[0])

    starts = [(n, heading(n, b)) for n, outs in edges.items() for b, _ in outs]
    goals = [(n, heading(a, n)) for n, ins in incoming.items() for a in ins]
    fits = lambda n, yaw: bool(world.valid(straight_pose(*nodes[n], yaw, train)[None])[0])  # noqa: E731
    starts = [s for s in starts if fits(*s)]
    goals = [g for g in goals if fits(*g)]
    rng = np.random.default_rng(seed)
    missions = []
    tried = 0
    while len(missions) < count and tried < 20 * count:
        tried += 1
        s = starts[rng.integers(len(starts))]
        g = goals[rng.integers(len(goals))]
        ref = route_distances(edges, s[0]).get(g[0])
        if ref is None or ref < 8.0:
            continue
        start = Start(*nodes[s[0]], s[1])
        goal = Goal(*nodes[g[0]], g[1])
        result = plan(
            grid_map,
            train,
            start,
            goal,
            PlanOptions(time_limit=30, seed=97, optimize_iterations=0),
            cache=cache,
        )
        print(f"{len(missions)}/{count} tried {tried}: {result.status}", file=sys.stderr)
        if result.solved:
            missions.append(
                {
                    "id": f"{map_name}-{len(missions):02d}",
                    "start": [round(float(v), 4) for v in (*nodes[s[0]], s[1])],
                    "goal": [round(float(v), 4) for v in (*nodes[g[0]], g[1])],
                    "reference_m": round(ref, 4),
                    "nodes": [s[0], g[0]],
                }
            )
    MISSIONS_DIR.mkdir(exist_ok=True)
    out = MISSIONS_DIR / f"{map_name}.json"
    out.write_text(
        json.dumps({"map": map_name, "seed": seed, "tried": tried, "missions": missions}, indent=1)
    )
    print(f"{len(missions)} missions of {tried} tried -> {out}", file=sys.stderr)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
