"""The route audit's ``report.html``: one self-contained page that opens offline from ``file://``.

The map picture, every move and the page's own script are inlined; the page
loads nothing, and its Content-Security-Policy (a meta tag) lets it load
nothing and run only its own script and style, by their hashes. Names from the
graph and findings are set with ``textContent`` only, never parsed as HTML.
The map shows every edge and turn coloured by its clearance (failures red and
purple), the first contacts, and a list of the failures, worst first; click a
row to find the move on the map.
"""

from __future__ import annotations

import base64
import hashlib
import html
import json
from collections.abc import Mapping
from typing import Any

from trailerplan.maps.model import GridMap

__all__ = ["CLEARANCE_BINS", "VERDICT_COLOURS", "audit_report", "clearance_colour"]

# Clearance bands of drivable moves (m, lower ends) and their colours, shared with the PNG.
CLEARANCE_BINS: tuple[tuple[float, str, str], ...] = (
    (0.5, "#1a7f3c", "clearance ≥ 0.5 m"),
    (0.25, "#7cc46a", "0.25–0.5 m"),
    (0.1, "#e3c21b", "0.1–0.25 m"),
    (0.0, "#f07f16", "under 0.1 m"),
)
VERDICT_COLOURS = {"blocked": "#d1141b", "limit": "#8e3fbf"}


def clearance_colour(verdict: str, clearance: float) -> str:
    """The colour a move is drawn in: by verdict for failures, by clearance band otherwise."""
    if verdict in VERDICT_COLOURS:
        return VERDICT_COLOURS[verdict]
    return next(c for low, c, _ in CLEARANCE_BINS if clearance >= low)


_STYLE = """
body{margin:0;font:14px/1.4 system-ui,sans-serif;color:#1d1d1f;display:flex;height:100vh}
#side{width:44%;max-width:720px;overflow:auto;padding:12px 16px;box-sizing:border-box;
border-right:1px solid #ccc}
#view{flex:1;position:relative;background:#eef1f5}
svg{width:100%;height:100%;cursor:grab;display:block}
h1{font-size:18px;margin:0 0 6px}h2{font-size:15px;margin:14px 0 6px}
table{border-collapse:collapse;width:100%;font-size:12px}
td,th{border-bottom:1px solid #e2e2e2;padding:3px 4px;text-align:left;vertical-align:top}
tr.pick{background:#fff3c4}tbody tr{cursor:pointer}
.legend span{display:inline-block;margin-right:10px;font-size:12px}
.legend i{display:inline-block;width:18px;height:5px;margin-right:4px;vertical-align:middle}
#detail{font-size:12px;white-space:pre-wrap;background:#f6f6f6;padding:6px;border-radius:4px}
.muted{color:#666;font-size:12px}
"""

_SCRIPT = r"""
(function () {
  "use strict";
  var NS = "http://www.w3.org/2000/svg";
  var data = JSON.parse(document.getElementById("audit-data").textContent);
  function $(id) { return document.getElementById(id); }
  function el(tag, attrs, parent) {
    var e = document.createElementNS(NS, tag);
    Object.keys(attrs).forEach(function (k) { e.setAttribute(k, String(attrs[k])); });
    if (parent) parent.appendChild(e);
    return e;
  }
  function cell(row, text) {
    var td = document.createElement("td");
    td.textContent = text;
    row.appendChild(td);
  }
  function num(v, d) { return v === null || v === undefined ? "–" : Number(v).toFixed(d); }
  var s = data.summary;
  $("summary").textContent = s.drivable + " of " + s.moves + " moves drivable (" +
    (100 * s.share_drivable).toFixed(1) + " %): edges " + (100 * s.share_drivable_edges).toFixed(1) +
    " %, turns " + (s.share_drivable_turns === null ? "–" : (100 * s.share_drivable_turns).toFixed(1)) +
    " %. Worst clearance " + num(s.worst_clearance_m, 3) + " m (" + (s.worst_clearance_move || "–") +
    "), widest corridor " + num(s.widest_corridor_m, 3) + " m; " + s.reversals_skipped +
    " reversals not audited; arcs of " + num(s.fillet_radius_m, 2) + " m.";
  $("inputs").textContent = "map " + data.map.name + ", graph " + data.graph.source + " (" +
    data.graph.nodes + " nodes, " + data.graph.edges + " edges), train " + (data.train.name || "unnamed") +
    " with " + data.train.trailers.length + " trailers.";
  data.legend.forEach(function (b) {
    var span = document.createElement("span");
    var i = document.createElement("i");
    i.style.background = b[0];
    span.appendChild(i);
    span.appendChild(document.createTextNode(b[1]));
    $("legend").appendChild(span);
  });

  var m = data.image;
  var svg = $("map");
  var w = m.extent[2] - m.extent[0], h = m.extent[3] - m.extent[1];
  var view = [m.extent[0], -m.extent[3], w, h];
  function setView() { svg.setAttribute("viewBox", view.join(" ")); }
  setView();
  var root = el("g", { transform: "scale(1,-1)" }, svg);
  el("image", { href: m.href, x: m.extent[0], y: -m.extent[3], width: w, height: h,
    transform: "scale(1,-1)", preserveAspectRatio: "none" }, root);
  var layers = { edge: el("g", {}, root), turn: el("g", {}, root), bad: el("g", {}, root),
    contact: el("g", {}, root), pick: el("g", {}, root) };
  var lines = {};
  data.moves.forEach(function (mv) {
    if (!mv.path.length) return;
    var pts = mv.path.map(function (p) { return p[0] + "," + p[1]; }).join(" ");
    var bad = mv.verdict !== "drivable";
    var line = el("polyline", { points: pts, fill: "none", stroke: mv.colour,
      "stroke-width": bad ? 0.22 : (mv.kind === "edge" ? 0.18 : 0.1), "stroke-linecap": "round",
      "stroke-opacity": bad ? 0.95 : 0.8 }, bad ? layers.bad : layers[mv.kind]);
    var title = el("title", {}, line);
    title.textContent = mv.id + ": " + mv.verdict + (bad ? " — " + mv.reason :
      ", clearance " + num(mv.min_clearance_m, 3) + " m, corridor " + num(mv.corridor_width_m, 2) + " m");
    line.addEventListener("click", function () { pick(mv.id); });
    lines[mv.id] = mv;
    if (mv.contact) {
      var c = el("circle", { cx: mv.contact.point[0], cy: mv.contact.point[1], r: 0.22,
        fill: "none", stroke: "#000", "stroke-width": 0.07 }, layers.contact);
      el("title", {}, c).textContent = mv.id + ": " + mv.contact.what;
    }
  });

  var rows = {};
  data.failures.forEach(function (id, k) {
    var mv = lines[id] || data.moves.filter(function (x) { return x.id === id; })[0];
    var tr = document.createElement("tr");
    cell(tr, String(k + 1));
    cell(tr, mv.id);
    cell(tr, mv.verdict + (mv.limit ? " (" + mv.limit + ")" : ""));
    cell(tr, mv.contact ? mv.contact.vehicle_name : "–");
    var fb = mv.fallback;
    cell(tr, !fb ? "not asked" : fb.status === "solved" ? "yes, +" + num(fb.extra_m, 2) + " m" :
      fb.status.replace("_", " "));
    cell(tr, mv.reason);
    tr.addEventListener("click", function () { pick(mv.id); });
    $("failures").appendChild(tr);
    rows[mv.id] = tr;
  });
  if (!data.failures.length) {
    var none = document.createElement("tr");
    cell(none, "every move is drivable");
    $("failures").appendChild(none);
  }

  function pick(id) {
    var mv = lines[id];
    if (!mv) return;
    Object.keys(rows).forEach(function (k) { rows[k].className = k === id ? "pick" : ""; });
    while (layers.pick.firstChild) layers.pick.removeChild(layers.pick.firstChild);
    var pts = mv.path.map(function (p) { return p[0] + "," + p[1]; }).join(" ");
    el("polyline", { points: pts, fill: "none", stroke: "#0b1f66", "stroke-width": 0.45,
      "stroke-opacity": 0.55, "stroke-linecap": "round" }, layers.pick);
    var xs = mv.path.map(function (p) { return p[0]; }), ys = mv.path.map(function (p) { return p[1]; });
    var x0 = Math.min.apply(null, xs) - 4, x1 = Math.max.apply(null, xs) + 4;
    var y0 = Math.min.apply(null, ys) - 4, y1 = Math.max.apply(null, ys) + 4;
    view = [x0, -y1, x1 - x0, y1 - y0];
    setView();
    var fb = mv.fallback;
    $("detail").textContent = mv.id + " (" + mv.kind + ", edges " + mv.edges.join(" → ") +
      ", node " + mv.node +
      (mv.entry === null ? ", entered straight" : ", entered from edge " + mv.entry) + ")\n" +
      "verdict: " + mv.verdict + (mv.limit ? " (" + mv.limit + ")" : "") + "\n" +
      (mv.reason ? mv.reason + "\n" : "") +
      "clearance " + num(mv.min_clearance_m, 3) + " m, corridor " + num(mv.corridor_width_m, 3) +
      " m, off-tracking " + num(mv.max_offtracking_m, 3) + " m, length " + num(mv.length_m, 2) + " m" +
      (fb ? "\nplanner: " + fb.status + (fb.length_m !== null ? ", " + num(fb.length_m, 2) + " m (+" +
        num(fb.extra_m, 2) + " m)" : "") + (fb.reason ? " — " + fb.reason : "") : "");
  }

  // Wheel zooms about the pointer, dragging pans.
  svg.addEventListener("wheel", function (ev) {
    ev.preventDefault();
    var r = svg.getBoundingClientRect();
    var f = ev.deltaY > 0 ? 1.2 : 1 / 1.2;
    var px = view[0] + view[2] * (ev.clientX - r.left) / r.width;
    var py = view[1] + view[3] * (ev.clientY - r.top) / r.height;
    view = [px - (px - view[0]) * f, py - (py - view[1]) * f, view[2] * f, view[3] * f];
    setView();
  }, { passive: false });
  var drag = null;
  svg.addEventListener("mousedown", function (ev) { drag = [ev.clientX, ev.clientY, view[0], view[1]]; });
  window.addEventListener("mouseup", function () { drag = null; });
  window.addEventListener("mousemove", function (ev) {
    if (!drag) return;
    var r = svg.getBoundingClientRect();
    view[0] = drag[2] - (ev.clientX - drag[0]) * view[2] / r.width;
    view[1] = drag[3] - (ev.clientY - drag[1]) * view[3] / r.height;
    setView();
  });
  document.body.setAttribute("data-state", "ready");
})();
"""

_PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="{csp}">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}</title><style>{style}</style>
</head><body data-state="loading">
<div id="side"><h1>{title}</h1>
<p id="summary" role="status"></p><p id="inputs" class="muted"></p>
<div id="legend" class="legend"></div>
<h2>Failures, worst first <small class="muted">(click one to find it)</small></h2>
<table><thead><tr><th>#</th><th>move</th><th>verdict</th><th>first contact</th><th>planner</th>
<th>why</th></tr></thead><tbody id="failures"></tbody></table>
<h2>Selected move</h2><div id="detail" class="muted">none</div></div>
<div id="view"><svg id="map" xmlns="http://www.w3.org/2000/svg" role="img" aria-label="map"></svg></div>
<script type="application/json" id="audit-data">{data}</script>
<script>{script}</script>
</body></html>
"""


def _inline(text: str) -> str:
    # Nothing inside a <script> may close it early.
    return text.replace("</", "<\\/")


def _hash(text: str) -> str:
    return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode()).digest()).decode() + "'"


def audit_report(grid_map: GridMap, doc: Mapping[str, Any], nodes: Mapping[int, tuple[float, float]]) -> str:
    """The report page's HTML for an audit document (``Audit.to_dict()``).

    Args:
        grid_map: The audited map (drawn under the moves).
        doc: The audit document.
        nodes: The graph's node positions by id (m).
    """
    from trailerplan.render.mapimage import map_png

    moves = []
    for mv in doc["moves"]:
        moves.append(
            {
                key: mv[key]
                for key in (
                    "id",
                    "kind",
                    "edges",
                    "node",
                    "entry",
                    "verdict",
                    "limit",
                    "reason",
                    "contact",
                    "min_clearance_m",
                    "corridor_width_m",
                    "max_offtracking_m",
                    "length_m",
                    "fallback",
                    "path",
                )
            }
            | {"colour": clearance_colour(mv["verdict"], mv["min_clearance_m"])}
        )
    legend = [[c, label] for _, c, label in CLEARANCE_BINS] + [
        [VERDICT_COLOURS["blocked"], "blocked"],
        [VERDICT_COLOURS["limit"], "beyond the limits"],
    ]
    data = {
        "map": doc["map"],
        "graph": {k: doc["graph"][k] for k in ("source", "nodes", "edges")},
        "train": doc["train"],
        "summary": doc["summary"],
        "failures": doc["summary"]["failures"],
        "moves": moves,
        "nodes": [[k, x, y] for k, (x, y) in nodes.items()],
        "legend": legend,
        "image": {
            "href": "data:image/png;base64," + base64.b64encode(map_png(grid_map)).decode(),
            "extent": [float(v) for v in grid_map.extent],
        },
    }
    csp = (
        f"default-src 'none'; img-src data:; style-src {_hash(_STYLE)}; script-src {_hash(_SCRIPT)}; "
        "base-uri 'none'; form-action 'none'"
    )
    title = f"trailerplan audit: {doc['map']['name']}"
    return _PAGE.format(
        csp=csp,
        title=html.escape(title),
        style=_STYLE,
        data=_inline(json.dumps(data, allow_nan=False)),
        script=_SCRIPT,
    )
