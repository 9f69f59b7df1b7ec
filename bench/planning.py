"""Planning benchmark on the route-graph witness mission sets (bench/missions/*.json).

Every mission is planned by each variant in the same process, with the same
5 s limit and seed: today's default (``rrt``), the first-solution RRT it
replaced (``rrt-first``, the baseline) and OMPL's control RRT. Every solved
plan is re-checked independently (tests/checks.py: trailers re-rolled from the
tractor path, every body checked against the map at 2 cm); a plan that fails
the re-check counts as a failure. Prints JSON: success, search and total time
percentiles, length against the witness route (``length_ratio``), against
``lower_bound_m`` and against the best of K long runs of the first-solution
planner (bench/references/, made by bench/references.py), turning-direction
changes, and the default's figures as ratios to the baseline's.

The witness sets were built at zero margin (``common.WITNESS_CLEARANCE_M``), and
those are the figures above. ``--at-default`` also plans every mission with the
first variant at the service's default margin (``PlanOptions().clearance_m``,
0.10 m) and reports its success beside the zero-margin success on the same
missions, each solved plan re-checked with every body grown by that margin.
Missions whose start or goal lies within the margin of an obstacle are refused
at it (StartInCollision, GoalInCollision): they are reported as excluded, with
their count and ids, not dropped.

    python bench/planning.py [--quick] [--offset K] [--limit N] [--at-default] [--planners rrt,rrt-first]
        [--maps nav2-depot]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from common import BENCH_DIR, MISSIONS_DIR, WITNESS_CLEARANCE_M, benchmark_train, emit, percentile
from references import load as load_references

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.checks import MapTruth, check_plan
from trailerplan.errors import GoalInCollision, StartInCollision
from trailerplan.maps.bundled import load_map
from trailerplan.maps.geometry import GeometryCache
from trailerplan.planner.heuristic import HeuristicCache
from trailerplan.planner.plan import plan
from trailerplan.planner.problem import Goal, PlanOptions, Start

# Planner variants by name: today's default, the first-solution RRT it replaced
# (no corridor guidance, no anytime restarts: the baseline), and the control baseline.
VARIANTS: dict[str, dict] = {
    "rrt": {"planner": "rrt"},
    "rrt-first": {"planner": "rrt", "restarts": 0, "corridor_bias": 0.0},
    "control-rrt": {"planner": "control-rrt"},
}


def run(
    planner: str,
    missions: list[dict],
    grid_map,
    cache,
    truth,
    time_limit: float,
    seed: int,
    references: dict[str, dict] | None,
    clearance: float = WITNESS_CLEARANCE_M,
) -> dict:
    train = benchmark_train()
    heuristics = HeuristicCache()
    rows = []
    excluded = []
    for m in missions:
        goal = Goal(*m["goal"])
        t = time.perf_counter()
        try:
            result = plan(
                grid_map,
                train,
                Start(*m["start"]),
                goal,
                PlanOptions(time_limit=time_limit, seed=seed, clearance_m=clearance, **VARIANTS[planner]),
                cache=cache,
                heuristics=heuristics,
            )
        except (StartInCollision, GoalInCollision) as exc:
            # Within the margin of an obstacle: refused at it, and counted as such.
            excluded.append({"id": m["id"], "why": str(exc)[:200]})
            print(f"{planner} {m['id']}: excluded at {clearance} m", file=sys.stderr)
            continue
        wall = time.perf_counter() - t
        row = {"id": m["id"], "status": result.status, "wall_s": round(wall, 3)}
        if result.solved:
            problems = check_plan(truth, result, goal, clearance=clearance)
            row.update(
                planning_time_s=result.metrics["planning_time_s"],
                length_m=result.metrics["length_m"],
                length_ratio=round(result.metrics["length_m"] / m["reference_m"], 4),
                total_time_s=result.metrics["total_time_s"],
                over_lower_bound=result.metrics.get("length_over_lower_bound"),
                corridor_width_m=result.metrics["corridor_width_m"],
                turn_changes_per_10m=result.metrics["turn_changes_per_10m"],
                total_turning_rad=result.metrics["total_turning_rad"],
                recheck_ok=not problems,
                problems=problems,
            )
            best = (references or {}).get(m["id"], {}).get("best_m")
            if best:
                row["over_best_of_k"] = round(result.metrics["length_m"] / best, 4)
        rows.append(row)
        print(f"{planner} {m['id']}: {row['status']} {row.get('planning_time_s')}", file=sys.stderr)
    solved = [r for r in rows if r["status"] == "solved"]
    ok = [r for r in solved if r["recheck_ok"]]
    times = [r["planning_time_s"] for r in solved]
    over_best = [r["over_best_of_k"] for r in solved if "over_best_of_k" in r]
    return {
        "planner": planner,
        "clearance_m": clearance,
        "missions": len(rows),
        "excluded": {"count": len(excluded), "missions": excluded},
        "solved": len(solved),
        "success_rate": round(len(ok) / max(1, len(rows)), 4),
        "recheck_failures": len(solved) - len(ok),
        "planning_time_s": {
            "p50": percentile(times, 50),
            "p90": percentile(times, 90),
            "max": round(max(times), 4) if times else None,
        },
        "length_ratio_median": percentile([r["length_ratio"] for r in solved], 50),
        "length_ratio_p90": percentile([r["length_ratio"] for r in solved], 90),
        "total_time_s": {
            "p50": percentile([r["total_time_s"] for r in solved], 50),
            "p90": percentile([r["total_time_s"] for r in solved], 90),
        },
        "length_over_lower_bound_median": percentile(
            [r["over_lower_bound"] for r in solved if r["over_lower_bound"]], 50
        ),
        "length_over_best_of_k": {
            "p50": percentile(over_best, 50),
            "p90": percentile(over_best, 90),
            "missions": len(over_best),
        },
        "turn_changes_per_10m": {
            "p50": percentile([r["turn_changes_per_10m"] for r in solved], 50),
            "p90": percentile([r["turn_changes_per_10m"] for r in solved], 90),
        },
        "total_turning_rad_median": percentile([r["total_turning_rad"] for r in solved], 50),
        "corridor_width_m_median": percentile([r["corridor_width_m"] for r in solved], 50),
        "rows": rows,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="5 missions per map")
    ap.add_argument("--planners", default="rrt,rrt-first,control-rrt", help=f"of {', '.join(VARIANTS)}")
    ap.add_argument("--time-limit", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--rows", action="store_true", help="include per-mission rows")
    ap.add_argument("--maps", default="", help="comma-separated map names (default: every mission set)")
    ap.add_argument("--limit", type=int, default=0, help="at most N missions per map (0: all)")
    ap.add_argument("--offset", type=int, default=0, help="skip each map's first N missions")
    ap.add_argument(
        "--at-default",
        action="store_true",
        help=f"also plan with the first variant at the default margin ({PlanOptions().clearance_m} m)",
    )
    args = ap.parse_args()
    planners = args.planners.split(",")
    out: dict = {"benchmark": "planning", "time_limit_s": args.time_limit, "seed": args.seed, "maps": {}}
    cache = GeometryCache()
    wanted = set(filter(None, args.maps.split(",")))
    for path in sorted(MISSIONS_DIR.glob("*.json")):
        doc = json.loads(path.read_text())
        if wanted and doc["map"] not in wanted:
            continue
        missions = doc["missions"][:5] if args.quick else doc["missions"]
        missions = missions[args.offset :]
        if args.limit:
            missions = missions[: args.limit]
        grid_map = load_map(doc["map"])
        truth = MapTruth(grid_map)
        references = load_references(doc["map"], path)
        results = {
            p: run(p, missions, grid_map, cache, truth, args.time_limit, args.seed, references)
            for p in planners
        }
        entry: dict = {"results": results}
        if args.at_default:
            margin = PlanOptions().clearance_m
            first = planners[0]
            at = run(first, missions, grid_map, cache, truth, args.time_limit, args.seed, references, margin)
            kept = {r["id"] for r in at["rows"]}
            zero = [r for r in results[first]["rows"] if r["id"] in kept]
            zero_ok = sum(r["status"] == "solved" and r["recheck_ok"] for r in zero)
            entry["at_default_margin"] = {
                "planner": first,
                "clearance_m": margin,
                "missions": at["missions"],
                "excluded": at["excluded"],
                "success_rate": at["success_rate"],
                "solved": at["solved"],
                "recheck_failures": at["recheck_failures"],
                "planning_time_s": at["planning_time_s"],
                "length_ratio_median": at["length_ratio_median"],
                "zero_margin_success_rate_same_missions": round(zero_ok / max(1, len(zero)), 4),
                **({"rows": at["rows"]} if args.rows else {}),
            }
        if not args.rows:
            for r in results.values():
                r.pop("rows")
        if len(planners) > 1:
            ours, base = results[planners[0]], results[planners[1]]
            entry["ratios_vs_" + planners[1]] = {
                "success_rate": round(ours["success_rate"] / base["success_rate"], 3)
                if base["success_rate"]
                else None,
                "planning_time_p50": (
                    round(ours["planning_time_s"]["p50"] / base["planning_time_s"]["p50"], 3)
                    if base["planning_time_s"]["p50"] and ours["planning_time_s"]["p50"]
                    else None
                ),
                "length_ratio_median": (
                    round(ours["length_ratio_median"] / base["length_ratio_median"], 3)
                    if base["length_ratio_median"] and ours["length_ratio_median"]
                    else None
                ),
                "total_time_p50": (
                    round(ours["total_time_s"]["p50"] / base["total_time_s"]["p50"], 3)
                    if base["total_time_s"]["p50"] and ours["total_time_s"]["p50"]
                    else None
                ),
            }
        if references is not None:
            entry["best_of_k"] = {
                "runs": 10,
                "missions_with_reference": sum(r["best_m"] is not None for r in references.values()),
                "stamp": json.loads((BENCH_DIR / "references" / f"{doc['map']}.json").read_text())["stamp"],
            }
        out["maps"][doc["map"]] = entry
    if args.at_default:
        ats = [e["at_default_margin"] for e in out["maps"].values()]
        out["summary_at_default_margin"] = {
            "clearance_m": PlanOptions().clearance_m,
            "missions": sum(a["missions"] for a in ats),
            "excluded": sum(a["excluded"]["count"] for a in ats),
            "success_rate": round(
                sum(a["success_rate"] * a["missions"] for a in ats) / max(1, sum(a["missions"] for a in ats)),
                4,
            ),
            "zero_margin_success_rate_same_missions": round(
                sum(a["zero_margin_success_rate_same_missions"] * a["missions"] for a in ats)
                / max(1, sum(a["missions"] for a in ats)),
                4,
            ),
        }
    all_solved = [r for e in out["maps"].values() for r in [e["results"][planners[0]]]]
    out["summary_" + planners[0]] = {
        "missions": sum(r["missions"] for r in all_solved),
        "success_rate": round(
            sum(r["success_rate"] * r["missions"] for r in all_solved)
            / max(1, sum(r["missions"] for r in all_solved)),
            4,
        ),
    }
    emit(out)
    np.seterr(all="ignore")


if __name__ == "__main__":
    main()
