/* The batch report: every mission's corridor, the conflicts, and one mission at a time to inspect.
 *
 * Mission ids are the user's own text: they reach the page through textContent and
 * TP.text nodes only, never as HTML (Leaflet inserts a string tooltip as HTML).
 */
(function () {
  "use strict";
  var TP = window.TP;
  function $(id) { return document.getElementById(id); }
  function td(text, cls) {
    var el = document.createElement("td");
    el.textContent = text;
    if (cls) el.className = cls;
    return el;
  }
  function num(v, d) { return v === null || v === undefined ? "–" : Number(v).toFixed(d); }

  var data = JSON.parse($("report-data").textContent);
  var leaf = TP.createMap($("map"));
  var img = TP.mapImage(leaf, data.map.image, data.map.extent);
  // A Map, not an object: a mission may be called "__proto__" or "constructor".
  var corridors = new Map();
  var selected = { entries: [], player: null, id: null };

  $("summary-line").textContent = data.missions.length + " missions on " + data.map.name + ": " +
    data.counts.solved + " solved, " + data.counts.no_path + " no path, " + data.counts.error + " failed; " +
    data.conflicts.length + " conflict" + (data.conflicts.length === 1 ? "" : "s") + " in time (margin " +
    data.time_margin_s + " s).";

  data.missions.forEach(function (m, k) {
    if (!m.plan) return;
    var union = (m.plan.footprints.features || []).filter(function (f) { return f.properties.union; })[0];
    if (!union) return;
    var c = TP.missionColour(k);
    var layer = L.geoJSON(union, { style: { color: c, weight: 1.5, fillColor: c, fillOpacity: 0.25 } });
    var mid = m.plan.poses[Math.floor(m.plan.poses.length / 2)][0];
    layer.bindTooltip(TP.text(m.id), { permanent: true, direction: "center", className: "tp-label" });
    layer.on("click", function () { select(m.id); });
    layer.addTo(leaf);
    layer.openTooltip(TP.ll(mid[0], mid[1]));
    corridors.set(m.id, { layer: layer, colour: c, poses: m.plan.poses });
  });

  /* Put each mission's label where it overlaps no label placed before it: the first free
   * spot along its own path (its middle first), nudged up or down a line if need be; where
   * none is free, the spot it overlaps least. Redone at every zoom. */
  var SPOTS = [0.5, 0.35, 0.65, 0.2, 0.8, 0.1, 0.9, 0.27, 0.42, 0.58, 0.73, 0.05, 0.95];
  var NUDGES = [0, -20, 20, -40, 40];
  function overlap(a, b) {
    return Math.max(0, Math.min(a.right, b.right) - Math.max(a.left, b.left)) *
      Math.max(0, Math.min(a.bottom, b.bottom) - Math.max(a.top, b.top));
  }
  function placeLabels() {
    var placed = [];
    corridors.forEach(function (c) {
      var tip = c.layer.getTooltip(), n = c.poses.length, best = null;
      function tryAt(f, dy) {
        var p = c.poses[Math.round(f * (n - 1))][0];
        tip.options.offset = L.point(0, dy);
        c.layer.openTooltip(TP.ll(p[0], p[1]));
        var box = tip.getElement().getBoundingClientRect();
        var cost = placed.reduce(function (sum, q) { return sum + overlap(box, q); }, 0);
        if (!best || cost < best.cost) best = { cost: cost, f: f, dy: dy, box: box };
        return cost === 0;
      }
      search:
      for (var k = 0; k < NUDGES.length; k++) {
        for (var i = 0; i < SPOTS.length; i++) {
          if (tryAt(SPOTS[i], NUDGES[k])) break search;
        }
      }
      if (best.cost > 0) tryAt(best.f, best.dy);  // crowded everywhere: the least overlap
      placed.push(best.box);
    });
  }
  leaf.on("zoomend", placeLabels);

  var sharedLayer = L.featureGroup().addTo(leaf);
  data.shared_floor.forEach(function (c) {
    var text = c.missions[0] + " and " + c.missions[1] + " share " + c.overlap_m2.toFixed(2) + " m²";
    L.geoJSON(c.geometry, { style: { color: "#b36b00", weight: 1, fillColor: "#ffb347", fillOpacity: 0.5 } })
      .bindTooltip(TP.text(text)).addTo(sharedLayer);
    var li = document.createElement("li");
    li.textContent = text;
    $("shared").appendChild(li);
  });
  if (!data.shared_floor.length) {
    var free = document.createElement("li");
    free.textContent = "none: no two trains sweep the same floor";
    $("shared").appendChild(free);
  }

  var conflictLayer = L.featureGroup().addTo(leaf);
  data.conflicts.forEach(function (c) {
    var text = c.missions[0] + " × " + c.missions[1] + ": " + c.overlap_m2.toFixed(2) + " m² at (" +
      c.place[0].toFixed(1) + ", " + c.place[1].toFixed(1) + "), " + c.window_s[0].toFixed(1) + "–" +
      c.window_s[1].toFixed(1) + " s";
    L.circleMarker(TP.ll(c.place[0], c.place[1]), {
      radius: 9, color: "#b00020", weight: 3, fillColor: "#ff0033", fillOpacity: 0.5
    }).bindTooltip(TP.text(text)).addTo(conflictLayer);
    var li = document.createElement("li");
    li.textContent = text;
    li.dataset.missions = c.missions.join(" ");
    $("conflicts").appendChild(li);
  });
  if (!data.conflicts.length) {
    var none = document.createElement("li");
    none.textContent = "none with a margin of " + data.time_margin_s + " s";
    $("conflicts").appendChild(none);
  }

  // The whole fleet on one clock: every train at its own time since departure.
  var fleet = [];
  data.missions.forEach(function (m) {
    if (!m.plan || !m.plan.poses.length || !Array.isArray(m.plan.t)) return;
    var train = new TP.Train(m.plan, m.plan.t);
    fleet.push({ train: train, depart: m.depart_at || 0, end: m.plan.t[m.plan.t.length - 1] });
  });
  var fleetEnd = fleet.reduce(function (a, f) { return Math.max(a, f.depart + f.end); }, 0);
  var fleetLayer = L.featureGroup();
  fleet.forEach(function (f) { fleetLayer.addLayer(f.train.group); });
  var clock = { t: 0, playing: false };
  function setClock(t) {
    clock.t = Math.max(0, Math.min(fleetEnd, t));
    fleet.forEach(function (f) {
      var local = clock.t - f.depart;
      // Before departure a train waits at its start, after arrival it stands at its goal.
      f.train.moveTo(Math.max(0, Math.min(f.end, local)));
    });
    $("fleet-slider").value = clock.t;
    $("fleet-label").textContent = "t " + clock.t.toFixed(1) + " s of " + fleetEnd.toFixed(1);
  }
  $("fleet-slider").max = fleetEnd;
  $("fleet-slider").oninput = function () {
    clock.playing = false;
    fleetLayer.addTo(leaf);
    setClock(parseFloat($("fleet-slider").value));
  };
  $("fleet-play").disabled = !fleet.length;
  $("fleet-play").onclick = function () {
    if (clock.playing) { clock.playing = false; $("fleet-play").textContent = "Play fleet"; return; }
    fleetLayer.addTo(leaf);
    if (clock.t >= fleetEnd - 0.05) setClock(0);
    clock.playing = true;
    $("fleet-play").textContent = "Pause fleet";
    var last = performance.now();
    function tick(now) {
      if (!clock.playing) return;
      setClock(clock.t + (now - last) / 1000);
      last = now;
      if (clock.t >= fleetEnd) { clock.playing = false; $("fleet-play").textContent = "Play fleet"; return; }
      requestAnimationFrame(tick);
    }
    requestAnimationFrame(tick);
  };
  setClock(0);

  data.missions.forEach(function (m) {
    var tr = document.createElement("tr");
    tr.className = "mission";
    tr.dataset.mission = m.id;
    var name = td(m.id);
    if (corridors.has(m.id)) {
      name.prepend(TP.swatch(corridors.get(m.id).colour), " ");
    }
    tr.appendChild(name);
    tr.appendChild(td(m.status, "status-" + m.status));
    tr.appendChild(td(num(m.depart_at, 1) + (m.delay_s ? " (+" + num(m.delay_s, 1) + ")" : ""), "num"));
    tr.appendChild(td(num(m.duration_s, 1), "num"));
    tr.appendChild(td(num(m.length_m, 1), "num"));
    tr.appendChild(td(num(m.planning_time_s, 2), "num"));
    tr.appendChild(td(m.plan ? num(m.plan.metrics.total_time_s, 2) : "–", "num"));
    tr.appendChild(td(m.error || ""));
    tr.onclick = function () { select(m.id); };
    $("missions").appendChild(tr);
  });

  function select(id) {
    selected.entries.forEach(function (e) { leaf.removeLayer(e.layer); });
    if (selected.player) selected.player.pause();
    selected = { entries: [], player: null, id: id };
    document.querySelectorAll("tr.mission").forEach(function (tr) { tr.classList.toggle("selected", tr.dataset.mission === id); });
    corridors.forEach(function (c, k) {
      c.layer.setStyle({ fillOpacity: k === id ? 0.05 : 0.12, opacity: k === id ? 1 : 0.4 });
    });
    var m = data.missions.find(function (x) { return x.id === id; });
    $("mission-name").textContent = id;
    $("result").hidden = false;
    if (!m.plan) {
      TP.fillTable($("metrics"), [["status", m.status], ["error", m.error || ""]]);
      $("legend").replaceChildren();
      return;
    }
    var entries = TP.planLayers(m.plan);
    if (m.plan.poses.length) {
      var useTime = Array.isArray(m.plan.t) && m.plan.t.length === m.plan.poses.length;
      var train = new TP.Train(m.plan, useTime ? m.plan.t : m.plan.s);
      entries.push({ key: "train", label: "train (animated)", colour: "#111111", layer: train.group, on: true });
      selected.player = new TP.Player({ play: $("play"), slider: $("slider"), label: $("slider-label") }, train, useTime);
    }
    selected.entries = entries;
    TP.legend($("legend"), leaf, entries);
    TP.fillTable($("metrics"), TP.metricRows(m.plan));
    var b = L.featureGroup(entries.map(function (e) { return e.layer; })).getBounds();
    if (b.isValid()) leaf.fitBounds(b.pad(0.2), { animate: false });
  }

  img.loaded.then(function () {
    leaf.fitBounds(img.bounds, { animate: false });
    placeLabels();
    document.body.dataset.state = "ready";
    $("state-line").textContent = "ready";
  }, function (e) {
    document.body.dataset.state = "error";
    $("state-line").textContent = e.message;
  });
  // For tests: map metres to page pixels, and the selected mission's player.
  window.report = {
    map: leaf,
    select: select,
    player: function () { return selected.player; },
    toPixel: function (x, y) {
      var p = leaf.latLngToContainerPoint(TP.ll(x, y)), r = leaf.getContainer().getBoundingClientRect();
      return [r.left + p.x, r.top + p.y];
    }
  };
})();
