"""Draw the README's route-audit figures and write the audit example's results.

    python docs/audit_figures.py     # docs/figures/audit*.png and examples/audit/*, stamped

The audit of nav2-warehouse's bundled route graph with the benchmark train
(examples/tugger3.yaml), and the sweep of its hitch offset from 0.1 to 0.9 m,
both run by the package itself (the same functions as ``trailerplan audit``),
so a change of the model shows when they are drawn again.
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
from pathlib import Path

from figures import _stamp

from trailerplan import load_train
from trailerplan.fleet.audit import AuditOptions, run_audit, write_audit
from trailerplan.fleet.sweep import parse_vary, run_sweep, write_sweep
from trailerplan.maps.bundled import load_map, route_graph_path
from trailerplan.maps.refs import BundledMap
from trailerplan.maps.routegraph import load_route_graph

HERE = Path(__file__).resolve().parent
EXAMPLES = HERE.parent / "examples"


def main() -> int:
    stamp = _stamp().replace("docs/figures.py", "docs/audit_figures.py")
    train = load_train(EXAMPLES / "tugger3.yaml")
    ref = BundledMap("nav2-warehouse")
    graph = load_route_graph(route_graph_path("nav2-warehouse"))
    out = EXAMPLES / "audit"
    out.mkdir(exist_ok=True)
    audit = run_audit(ref, train, graph, AuditOptions(fallback_time_s=2.0), workers=2)
    with tempfile.TemporaryDirectory() as tmp:
        doc = write_audit(audit, Path(tmp), load_map("nav2-warehouse"), png=True, stamp=stamp)
        shutil.copy(Path(tmp) / "audit.png", HERE / "figures" / "audit.png")
        shutil.copy(Path(tmp) / "audit.csv", out / "nav2-warehouse-audit.csv")
    summary = {**doc["summary"], "stamp": stamp}
    (out / "nav2-warehouse-summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(HERE / "figures" / "audit.png")
    sweep = run_sweep(ref, train, graph, parse_vary("hitch_offset=0.1:0.9:0.1"), workers=2)
    with tempfile.TemporaryDirectory() as tmp:
        sdoc = write_sweep(sweep, Path(tmp), stamp)
        shutil.copy(Path(tmp) / "sweep.png", HERE / "figures" / "audit-sweep.png")
        for name in ("sweep.md", "sweep.csv"):
            shutil.copy(Path(tmp) / name, out / f"hitch-offset-{name}")
    (out / "hitch-offset-sweep.json").write_text(json.dumps({**sdoc, "stamp": stamp}, indent=1) + "\n")
    print(HERE / "figures" / "audit-sweep.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
