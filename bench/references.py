"""Best-of-K long runs of the first-solution planner: the length reference of bench/planning.py.

Issue 10 measured the planner of its day against the shortest route that ten
10 s runs of that same planner found: RRT and KPIECE, five seeds each, first
solution then shortcut. This script makes those runs for every mission of
bench/missions/*.json, with a longer shortcut (1000 attempts, up to 5 s) so a
run uses its time, and caches the best length per mission in
bench/references/<map>.json, stamped with commit, date and the digest of the
mission set it belongs to (bench/planning.py ignores a cache whose digest
differs). Every run's plan passes the independent re-check before it counts.

    python bench/references.py [--maps nav2-depot] [--workers 2]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from common import BENCH_DIR, MISSIONS_DIR, benchmark_train, stamp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

REFERENCES_DIR = BENCH_DIR / "references"
SEEDS = (101, 102, 103, 104, 105)
LONG_RUN = {
    "restarts": 0,
    "corridor_bias": 0.0,
    "time_limit": 10.0,
    "optimize_iterations": 1000,
    "optimize_time": 5.0,
}
RUNS = tuple((planner, seed) for planner in ("rrt", "kpiece") for seed in SEEDS)


def digest(path: Path) -> str:
    """The mission set's identity: sha256 of its missions, start, goal and reference."""
    doc = json.loads(path.read_text())
    key = [(m["id"], m["start"], m["goal"], m["reference_m"]) for m in doc["missions"]]
    return hashlib.sha256(json.dumps(key).encode()).hexdigest()[:16]


def load(map_name: str, missions_path: Path) -> dict[str, dict] | None:
    """Cached best-of-K rows by mission id, or None when absent or for another mission set."""
    path = REFERENCES_DIR / f"{map_name}.json"
    if not path.exists():
        return None
    doc = json.loads(path.read_text())
    if doc.get("missions_digest") != digest(missions_path):
        print(f"{path} is for another mission set; run bench/references.py", file=sys.stderr)
        return None
    return {row["id"]: row for row in doc["rows"]}


def _runs(job: tuple[str, dict]) -> dict:
    from tests.checks import MapTruth, check_plan
    from trailerplan.maps.bundled import load_map
    from trailerplan.planner.plan import plan
    from trailerplan.planner.problem import Goal, PlanOptions, Start

    map_name, mission = job
    grid_map = load_map(map_name)
    truth = MapTruth(grid_map)
    train = benchmark_train()
    goal = Goal(*mission["goal"])
    lengths: dict[str, float | None] = {}
    seconds: dict[str, float] = {}
    for planner, seed in RUNS:
        options = PlanOptions(planner=planner, seed=seed, **LONG_RUN)
        t = time.perf_counter()
        result = plan(grid_map, train, Start(*mission["start"]), goal, options)
        seconds[f"{planner}:{seed}"] = round(time.perf_counter() - t, 2)
        ok = result.solved and not check_plan(truth, result, goal)
        lengths[f"{planner}:{seed}"] = round(result.metrics["length_m"], 4) if ok else None
    found = {k: v for k, v in lengths.items() if v is not None}
    best = min(found, key=found.__getitem__) if found else None
    print(f"{mission['id']}: best {found.get(best) if best else None}", file=sys.stderr)
    return {
        "id": mission["id"],
        "best_m": found[best] if best else None,
        "best_run": best,
        "solved_runs": len(found),
        "lengths": lengths,
        "seconds": seconds,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--maps", default="", help="comma-separated map names (default: every mission set)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    wanted = set(filter(None, args.maps.split(",")))
    REFERENCES_DIR.mkdir(exist_ok=True)
    made = stamp()  # the code the runs use: taken before they start
    for path in sorted(MISSIONS_DIR.glob("*.json")):
        doc = json.loads(path.read_text())
        if wanted and doc["map"] not in wanted:
            continue
        with ProcessPoolExecutor(args.workers) as pool:
            rows = list(pool.map(_runs, [(doc["map"], m) for m in doc["missions"]]))
        out = {
            "map": doc["map"],
            "missions_digest": digest(path),
            "runs": [f"{p}:{s}" for p, s in RUNS],
            "options": LONG_RUN,
            "stamp": made,
            "rows": rows,
        }
        (REFERENCES_DIR / f"{doc['map']}.json").write_text(json.dumps(out, indent=1) + "\n")
        solved = sum(r["best_m"] is not None for r in rows)
        print(f"{doc['map']}: {solved}/{len(rows)} missions with a reference", file=sys.stderr)


if __name__ == "__main__":
    main()
