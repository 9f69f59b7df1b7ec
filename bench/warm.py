"""Warm plans: repeated queries on one map, the one-shot ``plan()`` against a ``Planner``.

All plan the same witness missions (bench/missions/*.json) with the same seed in
the same process, by turns, so the machine's noise falls on all alike. The
baseline is the one-shot form (``trailerplan.plan``: the map's geometry, the
heuristic's graphs and the collision world rebuilt per call); the new method is
:class:`trailerplan.Planner`, which keeps them; the third is a ``Planner`` whose
long missions' restarts are shared with a forked helper (``restart_processes=2``,
the service's default). All give the same poses (the caches and the helper change
no verdict): the script checks it. Prints JSON: per-call time percentiles of
each, their ratio, and the median seconds per stage (``metrics.timings_s``) of the
warm plans, with the plan's JSON text (``to_json``: ``json.dumps(plan.to_dict())``,
what the service sends) after them; ``stage_table`` has the same medians as the
README's table, a row per stage and a column per map.

    python bench/warm.py [--maps nav2-warehouse,nav2-depot] [--missions 12]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from common import MISSIONS_DIR, WITNESS_CLEARANCE_M, benchmark_train, emit, percentile

import trailerplan
from trailerplan.planner.plan import STAGES, warm_up
from trailerplan.planner.problem import Goal, PlanOptions, Start


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--maps", default="nav2-warehouse,nav2-depot")
    ap.add_argument("--missions", type=int, default=12)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    train = benchmark_train()
    warm_up()
    out: dict = {"bench": "warm", "seed": args.seed, "maps": {}}
    for name in args.maps.split(","):
        doc = json.loads((MISSIONS_DIR / f"{name}.json").read_text())
        missions = doc["missions"][: args.missions]
        grid_map = trailerplan.load_map(name)
        options = PlanOptions(seed=args.seed, clearance_m=WITNESS_CLEARANCE_M)
        planner = trailerplan.Planner(grid_map, train, options)
        # The same, its long missions' restarts shared with a forked helper (the service's way).
        forked = trailerplan.Planner(grid_map, train, options, restart_processes=2)
        # One plan first, so that neither side pays for building the compiled kernels.
        planner.plan(Start(*missions[0]["start"]), Goal(*missions[0]["goal"]))
        forked.plan(Start(*missions[0]["start"]), Goal(*missions[0]["goal"]))
        cold, warm, helped, stages, same, texts = [], [], [], [], 0, []
        same_forked = 0
        for m in missions:
            start, goal = Start(*m["start"]), Goal(*m["goal"])
            t = time.perf_counter()
            a = trailerplan.plan(
                grid_map, train, start=start, goal=goal, seed=args.seed, clearance_m=WITNESS_CLEARANCE_M
            )
            cold.append(time.perf_counter() - t)
            t = time.perf_counter()
            b = planner.plan(start, goal)
            warm.append(time.perf_counter() - t)
            t = time.perf_counter()
            c = forked.plan(start, goal)
            helped.append(time.perf_counter() - t)
            same += bool(a.status == b.status == c.status and np.array_equal(a.poses, b.poses))
            same_forked += bool(np.array_equal(b.poses, c.poses))
            if b.solved:
                stages.append(b.metrics["timings_s"])
                t = time.perf_counter()
                json.dumps(b.to_dict())
                texts.append(time.perf_counter() - t)
        out["maps"][name] = {
            "missions": len(missions),
            "same_plans": same,
            "one_shot_s": {"p50": percentile(cold, 50), "p90": percentile(cold, 90)},
            "planner_s": {"p50": percentile(warm, 50), "p90": percentile(warm, 90)},
            "planner_forked_restarts_s": {"p50": percentile(helped, 50), "p90": percentile(helped, 90)},
            "same_plans_forked": same_forked,
            "ratio_p50": round(percentile(warm, 50) / max(1e-9, percentile(cold, 50)), 3),
            "stage_p50_s": {k: round(float(np.median([s[k] for s in stages])), 4) for k in STAGES}
            | {"to_json": round(float(np.median(texts)), 4)}
            if stages
            else {},
        }
    names = list(out["maps"])
    out["stage_table"] = {
        "unit": "s, median over the solved warm plans",
        "columns": ["stage", *names],
        "rows": [
            [stage, *(out["maps"][n]["stage_p50_s"].get(stage) for n in names)]
            for stage in (*STAGES, "to_json")
        ]
        + [["plan (Planner.plan, whole call)", *(out["maps"][n]["planner_s"]["p50"] for n in names)]],
    }
    emit(out)


if __name__ == "__main__":
    main()
