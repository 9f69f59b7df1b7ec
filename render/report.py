"""The batch's ``report.html``: one self-contained page that opens offline from ``file://``.

It inlines the viewer's own drawing code (``static/draw.js``), Leaflet, the
map picture and the missions' data, so it needs no server and no network.
"""

from __future__ import annotations

import base64
import html
import json
from typing import Any

import numpy as np

from trailerplan.maps.model import GridMap
from trailerplan.render import STATIC

__all__ = ["MAX_REPORT_SAMPLES", "batch_report"]

# Poses kept per mission for the animation; the served footprints stay exact.
MAX_REPORT_SAMPLES = 600

_PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}</title><link rel="icon" href="data:,">
<style>{leaflet_css}</style><style>{viewer_css}</style>
</head><body class="report" data-state="loading">
<div id="app"><aside id="panel">
<header><h1>{title}</h1><span id="state-line" role="status">loading…</span></header>
<p id="summary-line"></p>
<h2>Conflicts in time</h2><ul id="conflicts" class="conflict-list"></ul>
<div class="player"><button type="button" id="fleet-play">Play fleet</button>
<input id="fleet-slider" type="range" min="0" max="1" step="0.1" value="0" aria-label="fleet clock">
<span id="fleet-label"></span></div>
<h2>Shared floor <small>(at any time)</small></h2><ul id="shared" class="conflict-list"></ul>
<h2>Missions <small>(click one to inspect it)</small></h2>
<table class="report-table"><thead><tr><th>mission</th><th>status</th><th>departs (s)</th>
<th>drives (s)</th><th>length (m)</th><th>planning (s)</th><th>total (s)</th><th>error</th></tr></thead>
<tbody id="missions"></tbody></table>
<section id="result" hidden><h2>Mission <span id="mission-name"></span></h2>
<table id="metrics" class="tp-metrics"></table><h3>Layers</h3><div id="legend"></div>
<h3>Drive</h3><div class="player"><button type="button" id="play">Play</button>
<input id="slider" type="range" min="0" max="1" step="0.01" value="0" aria-label="position along the plan">
<span id="slider-label"></span></div></section>
</aside><main id="map" aria-label="map"></main></div>
<script type="application/json" id="report-data">{data}</script>
<script>{leaflet_js}</script><script>{draw_js}</script><script>{report_js}</script>
</body></html>
"""


def _thin(plan: dict[str, Any]) -> dict[str, Any]:
    """The plan with at most ``MAX_REPORT_SAMPLES`` poses (always keeping both ends)."""
    n = len(plan["poses"])
    if n <= MAX_REPORT_SAMPLES:
        return plan
    keep = np.unique(np.linspace(0, n - 1, MAX_REPORT_SAMPLES).round().astype(int)).tolist()
    out = {**plan, "poses": [plan["poses"][k] for k in keep], "s": [plan["s"][k] for k in keep]}
    if "t" in plan:
        out["t"] = [plan["t"][k] for k in keep]
    cor = plan["corridor"]
    out["corridor"] = {key: [cor[key][k] for k in keep] for key in ("s", "left_m", "right_m")}
    return out


def _inline(text: str) -> str:
    # Nothing inside a <script> or <style> may close it early.
    return text.replace("</", "<\\/")


def batch_report(
    grid_map: GridMap,
    summary: dict[str, Any],
    records: list[dict[str, Any]],
    overlaps: list[tuple[str, str, Any]],
) -> str:
    """The report page's HTML for a batch's summary, mission records and overlaps.

    ``overlaps`` are :func:`trailerplan.fleet.batch.mission_conflicts`' pairs.
    """
    import shapely.geometry

    from trailerplan.planner.document import geojson_polygon
    from trailerplan.render.mapimage import map_png

    missions = []
    for row, rec in zip(summary["missions"], records, strict=True):
        missions.append({**row, "plan": _thin(rec["plan"]) if "plan" in rec else None})
    shared = [
        {
            "missions": [a, b],
            "overlap_m2": round(float(g.area), 4),
            "geometry": geojson_polygon(g)
            if g.geom_type in ("Polygon", "MultiPolygon")
            else shapely.geometry.mapping(g),
        }
        for a, b, g in overlaps
    ]
    data = {
        "fleet": summary["fleet"],
        "map": {
            "name": grid_map.name,
            "extent": [float(v) for v in grid_map.extent],
            "image": "data:image/png;base64," + base64.b64encode(map_png(grid_map)).decode(),
        },
        "counts": summary["counts"],
        "missions": missions,
        "conflicts": summary["conflicts"],
        "time_margin_s": summary["time_margin_s"],
        "shared_floor": shared,
    }
    title = f"trailerplan batch: {summary['fleet']}"
    parts = {
        name: _inline((STATIC / path).read_text(encoding="utf-8"))
        for name, path in {
            "leaflet_css": "vendor/leaflet/leaflet.css",
            "viewer_css": "viewer.css",
            "leaflet_js": "vendor/leaflet/leaflet.js",
            "draw_js": "draw.js",
            "report_js": "report.js",
        }.items()
    }
    return _PAGE.format(title=html.escape(title), data=_inline(json.dumps(data)), **parts)
