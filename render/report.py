"""The batch's ``report.html``: one self-contained page that opens offline from ``file://``.

It inlines the viewer's own drawing code (``static/draw.js``), Leaflet, the
map picture and the missions' data, so it needs no server and no network.

Mission ids and train names are the user's text. The page shows them through
``textContent`` only (``static/report.js``); the data block escapes every
``<``, ``>`` and ``&``, so no name can end it or open a comment in it; and the
page carries its own Content-Security-Policy in a ``<meta>`` tag (which also
holds offline, from ``file://``): its own inline scripts and styles, by hash,
and nothing from the network.
"""

from __future__ import annotations

import base64
import hashlib
import html
import json
import re
from typing import Any

import numpy as np

from trailerplan.maps.model import GridMap
from trailerplan.render import STATIC

__all__ = ["MAX_REPORT_SAMPLES", "batch_report", "csp_hash", "report_policy"]

# Poses kept per mission for the animation; the served footprints stay exact.
MAX_REPORT_SAMPLES = 600

_PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="{policy}">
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
    """The plan with at most ``MAX_REPORT_SAMPLES`` poses (always keeping both ends).

    A tour keeps both ends of every leg too (its stops, and the dwell between two
    legs), its legs' index ranges renumbered to the poses kept.
    """
    n = len(plan["poses"])
    if n <= MAX_REPORT_SAMPLES:
        return plan
    legs = (plan.get("tour") or {}).get("legs", [])
    ends = [k for leg in legs for k in (leg["first"], leg["last"])]
    picked = np.linspace(0, n - 1, MAX_REPORT_SAMPLES).round().astype(int)
    keep = np.unique(np.concatenate([picked, np.asarray(ends, dtype=int)])).tolist()
    out = {**plan, "poses": [plan["poses"][k] for k in keep], "s": [plan["s"][k] for k in keep]}
    if legs:
        where = np.asarray(keep)
        renumbered = [
            {
                **leg,
                "first": int(np.searchsorted(where, leg["first"])),
                "last": int(np.searchsorted(where, leg["last"])),
            }
            for leg in legs
        ]
        out["tour"] = {**plan["tour"], "legs": renumbered}
    if "t" in plan:
        out["t"] = [plan["t"][k] for k in keep]
    cor = plan["corridor"]
    out["corridor"] = {key: [cor[key][k] for k in keep] for key in ("s", "left_m", "right_m")}
    return out


def _inline(text: str) -> str:
    # Nothing inside a <script> or <style> may close it early. "<!--" would put the parser
    # in a script's escaped state, where the closing tag no longer closes it; our own and
    # the vendored files have none, and a new version that does must not slip in.
    if "<!--" in text:
        raise ValueError("an inlined script or style holds '<!--'")
    # The HTML parser turns CR LF into LF before a script's hash is taken: so do we.
    return text.replace("\r\n", "\n").replace("\r", "\n").replace("</", "<\\/")


def _script_json(data: Any) -> str:
    r"""JSON for a ``<script type="application/json">``: no character of it is markup.

    ``<``, ``>`` and ``&`` occur only inside JSON strings, where ``\u003c`` and the
    like mean the same; U+2028 and U+2029 are escaped too (json.dumps does so only while
    ``ensure_ascii`` holds).
    """
    text = json.dumps(data)
    for char, escaped in (("<", "\\u003c"), (">", "\\u003e"), ("&", "\\u0026")):
        text = text.replace(char, escaped)
    return text.replace("\u2028", "\\u2028").replace("\u2029", "\\u2029")


def csp_hash(text: str) -> str:
    """The Content-Security-Policy source that allows an inline script or style of this text."""
    return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode("utf-8")).digest()).decode() + "'"


def _policy(scripts: list[str], styles: list[str]) -> str:
    # Only directives a <meta> policy may carry (no frame-ancestors: the server adds that).
    return (
        "default-src 'none'; "
        f"script-src {' '.join(csp_hash(t) for t in scripts)}; "
        f"style-src {' '.join(csp_hash(t) for t in styles)}; "
        "img-src data:; connect-src 'none'; base-uri 'none'; form-action 'none'"
    )


_META_POLICY = re.compile(r'<meta http-equiv="Content-Security-Policy" content="([^"]*)">')
# A report that carries no policy of its own runs no script at all.
_NO_SCRIPT = (
    "default-src 'none'; img-src data:; style-src 'unsafe-inline'; base-uri 'none'; form-action 'none'"
)


def report_policy(page: str) -> str:
    """The Content-Security-Policy header to serve a report with: its own ``<meta>`` policy.

    A header may say what a ``<meta>`` cannot: the page is framed by nobody.
    """
    found = _META_POLICY.search(page[:4096])
    policy = html.unescape(found.group(1)) if found else _NO_SCRIPT
    return policy + "; frame-ancestors 'none'"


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
    scripts = [parts["leaflet_js"], parts["draw_js"], parts["report_js"]]
    policy = _policy(scripts, [parts["leaflet_css"], parts["viewer_css"]])
    return _PAGE.format(
        title=html.escape(title), policy=html.escape(policy), data=_script_json(data), **parts
    )
