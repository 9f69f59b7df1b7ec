"""The route audit of nav2-warehouse's graph with the benchmark train, and the hitch_offset sweep.

    python bench/audit.py            # the audit on 2 local workers (issue 29's target: <= 60 s)
    python bench/audit.py --sweep    # also the sweep of hitch_offset 0.1..0.9 m (9 audits)

Prints JSON: the audit's wall time, its counts and shares, and with ``--sweep``
the sweep's rows (and how far the measured steady state is from the paper's formula).
"""

from __future__ import annotations

import resource
import sys
import time

from common import benchmark_train, emit

from trailerplan.fleet.audit import AuditOptions, run_audit
from trailerplan.fleet.sweep import parse_vary, run_sweep
from trailerplan.maps.bundled import route_graph_path
from trailerplan.maps.refs import BundledMap
from trailerplan.maps.routegraph import load_route_graph

WORKERS = 2


def _cpu() -> float:
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def os_load() -> float:
    import os

    return os.getloadavg()[0]


def main(argv: list[str]) -> None:
    train = benchmark_train()
    ref = BundledMap("nav2-warehouse")
    graph = load_route_graph(route_graph_path("nav2-warehouse"))
    t0, cpu0 = time.monotonic(), _cpu()
    audit = run_audit(ref, train, graph, AuditOptions(fallback_time_s=2.0), workers=WORKERS)
    wall, cpu = time.monotonic() - t0, _cpu() - cpu0
    s = audit.summary()
    doc: dict = {
        "map": "nav2-warehouse",
        "train": train.name,
        "workers": WORKERS,
        "audit_wall_s": round(wall, 2),
        # CPU seconds of this process and its finished workers: the shared machine's load
        # stretches the wall time, not this.
        "audit_cpu_s": round(cpu, 2),
        "load_average_1min": round(os_load(), 2),
        "summary": {k: v for k, v in s.items() if k != "failures"},
        "failures": len(s["failures"]),
        "planner_fallbacks": {
            status: sum(1 for r in audit.results if r.fallback and r.fallback.status == status)
            for status in ("solved", "no_path", "start_blocked", "invalid")
        },
    }
    if "--sweep" in argv:
        t0 = time.monotonic()
        sweep = run_sweep(ref, train, graph, parse_vary("hitch_offset=0.1:0.9:0.1"), workers=WORKERS)
        d = sweep.to_dict()
        doc["sweep_wall_s"] = round(time.monotonic() - t0, 2)
        doc["sweep_tightest_turn"] = d["tightest_turn"]
        doc["sweep_rows"] = d["rows"]
        doc["sweep_worst_formula_gap_m"] = max(
            abs(r["steady_offtracking_m"] - r["formula_offtracking_m"])
            for r in d["rows"]
            if r["steady_offtracking_m"] is not None
        )
    emit(doc)


if __name__ == "__main__":
    main(sys.argv[1:])
