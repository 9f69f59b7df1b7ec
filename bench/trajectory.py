"""What continuous curvature costs, and how long the trains take: Dubins vs CC in one run.

    python bench/trajectory.py [--map nav2-warehouse] [--missions 20]

For each route-graph mission (bench/missions/), the benchmark train is
planned twice with the same seed: once keeping the planner's Dubins path
(``smooth_curvature=False``, the baseline) and once driven with continuous
curvature (the default). Printed: how often the CC drive is accepted, its
length and planning time as ratios against the Dubins plan of the same
mission, every plan re-checked (tests/checks.py), and the duration against
length / max_speed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from common import MISSIONS_DIR, WITNESS_CLEARANCE_M, benchmark_train, emit, percentile

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.checks import MapTruth, check_plan
from trailerplan.maps.bundled import load_map
from trailerplan.maps.geometry import GeometryCache
from trailerplan.planner.plan import plan
from trailerplan.planner.problem import Goal, PlanOptions, Start


def main() -> None:
    """Run both variants on every mission and print the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", default="nav2-warehouse")
    ap.add_argument("--missions", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    missions = json.loads((MISSIONS_DIR / f"{args.map}.json").read_text())["missions"][: args.missions]
    grid_map = load_map(args.map)
    truth = MapTruth(grid_map)
    cache = GeometryCache()
    train = benchmark_train()
    rows = []
    for m in missions:
        goal = Goal(*m["goal"])
        row: dict = {"id": m["id"]}
        for name, smooth in (("dubins", False), ("cc", True)):
            t0 = time.perf_counter()
            options = PlanOptions(
                time_limit=5.0, seed=args.seed, smooth_curvature=smooth, clearance_m=WITNESS_CLEARANCE_M
            )
            p = plan(grid_map, train, Start(*m["start"]), goal, options, cache=cache)
            wall = time.perf_counter() - t0
            if p.solved:
                row[name] = {
                    "length_m": p.metrics["length_m"],
                    "total_time_s": round(wall, 4),
                    "duration_s": p.metrics["duration_s"],
                    "continuous": p.metrics["curvature_continuous"],
                    "recheck_ok": check_plan(truth, p, goal) == [],
                }
        rows.append(row)
        print(f"{m['id']}: {row.get('cc', {}).get('continuous')}", file=sys.stderr)
    both = [r for r in rows if "dubins" in r and "cc" in r]
    smooth = [r for r in both if r["cc"]["continuous"]]
    vmax = train.tractor.drive.max_speed
    emit(
        {
            "benchmark": "trajectory",
            "map": args.map,
            "missions": len(rows),
            "solved_both": len(both),
            "cc_accepted": len(smooth),
            "cc_accepted_rate": round(len(smooth) / max(1, len(both)), 4),
            "recheck_failures": sum(not r[k]["recheck_ok"] for r in both for k in ("dubins", "cc")),
            "cc_vs_dubins": {
                "length_ratio_p50": percentile(
                    [r["cc"]["length_m"] / r["dubins"]["length_m"] for r in smooth], 50
                ),
                "length_ratio_p90": percentile(
                    [r["cc"]["length_m"] / r["dubins"]["length_m"] for r in smooth], 90
                ),
                "total_time_ratio_p50": percentile(
                    [r["cc"]["total_time_s"] / r["dubins"]["total_time_s"] for r in smooth], 50
                ),
                "total_time_s_p50": {
                    "dubins": percentile([r["dubins"]["total_time_s"] for r in both], 50),
                    "cc": percentile([r["cc"]["total_time_s"] for r in both], 50),
                },
            },
            "duration_vs_length_over_max_speed_p50": percentile(
                [r["cc"]["duration_s"] / (r["cc"]["length_m"] / vmax) for r in both], 50
            ),
            "duration_s_p50": percentile([r["cc"]["duration_s"] for r in both], 50),
            "max_speed_mps": vmax,
            "not_smoothed": [r["id"] for r in both if not r["cc"]["continuous"]],
            "rows": rows,
        }
    )


if __name__ == "__main__":
    main()
