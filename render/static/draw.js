/* trailerplan drawing, shared by the viewer (/) and the batch report (report.html).
 *
 * Everything is drawn on a Leaflet map with CRS.Simple, so one map unit is one
 * metre of the map frame: latLng(y, x). Body rectangles come from the plan's
 * own inputs.train (front, rear, width of each vehicle about its axle), the
 * same numbers the planner's collision model uses.
 */
(function (global) {
  "use strict";
  var L = global.L;

  // Tractor first, then trailers; distinct and dark enough to read on white floor.
  var VEHICLE_COLOURS = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e",
    "#17becf", "#8c564b", "#e377c2", "#7a7a00", "#4b4b4b"];
  // Missions in a fleet: twenty saturated colours, none close to white.
  var MISSION_COLOURS = ["#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4",
    "#0f9fbf", "#f032e6", "#9a6324", "#469990", "#800000", "#808000", "#000075",
    "#2f4f4f", "#b8860b", "#556b2f", "#c71585", "#1e90ff", "#ff4500", "#6a5acd", "#008b8b"];
  // A tour's legs, one colour each (the first is the single plan's path colour's neighbour).
  var LEG_COLOURS = ["#1f4fd1", "#d1401f", "#1f9d55", "#8e3bd1", "#d18a1f", "#0f8f9f",
    "#c2185b", "#6d4c1f", "#3f6f00", "#37474f", "#b8860b", "#00695c"];
  var STOP_COLOUR = "#111111";
  var PATH_COLOUR = "#0b1f66";
  var START_COLOUR = "#1a9850";
  var GOAL_COLOUR = "#7b2d8e";
  var CORRIDOR_COLOUR = "#e08a00";
  var MAP_CLASSES = [
    ["free", "#ffffff"], ["obstacle", "#464646"], ["unknown", "#bec8d6"],
    ["keepout", "#f6b2b2"], ["outside", "#8c8c8c"]];

  function ll(x, y) { return L.latLng(y, x); }

  function vehicleColour(v) { return VEHICLE_COLOURS[v % VEHICLE_COLOURS.length]; }

  function missionColour(k) { return MISSION_COLOURS[k % MISSION_COLOURS.length]; }

  function legColour(k) { return LEG_COLOURS[k % LEG_COLOURS.length]; }

  /* A stop's label: "3 line-2 · trailer 2", its number first; names as text, never HTML. */
  function stopLabel(stop, k) {
    return (k + 1) + " " + stop.station + " · " + stop.vehicle + (stop["return"] ? " (return)" : "");
  }

  /* A tour's legs as polylines, each in its own colour: [{key, label, colour, layer, on}]. */
  function legLayers(doc) {
    var stops = doc.tour.stops, from = (doc.inputs.tour && doc.inputs.tour.start_station) || "start";
    return doc.tour.legs.map(function (leg, k) {
      var pts = [];
      for (var i = leg.first; i <= leg.last && i < doc.poses.length; i++) pts.push(ll(doc.poses[i][0][0], doc.poses[i][0][1]));
      var to = stops[leg.to_stop] ? stops[leg.to_stop].station : "";
      var label = "leg " + (k + 1) + ": " + (k ? stops[k - 1].station : from) + " → " + to;
      var c = legColour(k);
      return {
        key: "leg-" + k, label: label, colour: c, on: true,
        layer: L.polyline(pts, { color: c, weight: 4, opacity: 1, interactive: false, smoothFactor: 0, className: "tp-leg" })
      };
    });
  }

  /* A tour's stops, numbered on the map at their stations, each labelled with its station and vehicle. */
  function stopsLayer(doc) {
    var group = L.featureGroup();
    doc.tour.stops.forEach(function (stop, k) {
      var el = document.createElement("span");
      el.className = "tp-stop";
      el.dataset.stop = String(k);
      var num = document.createElement("b");
      num.textContent = String(k + 1);
      var name = document.createElement("span");
      name.className = "tp-stop-name";
      name.textContent = stopLabel(stop, k).slice(String(k + 1).length + 1);
      el.appendChild(num);
      el.appendChild(name);
      group.addLayer(L.marker(ll(stop.x, stop.y), {
        icon: L.divIcon({ html: el, className: "tp-stop-icon", iconSize: null }), keyboard: false, interactive: false
      }));
    });
    return group;
  }

  /* Under a tour's slider: its legs as coloured spans and each dwell as a band, on the plan's clock. */
  function timeline(after, doc, end) {
    var old = after.parentNode.querySelector(".tp-timeline");
    if (old) old.remove();
    if (!doc.tour || !(end > 0)) return null;
    var bar = document.createElement("div");
    bar.className = "tp-timeline";
    bar.setAttribute("aria-label", "timeline: legs and dwells");
    function span(cls, from, to, colour, title) {
      var d = document.createElement("div");
      d.className = cls;
      d.style.left = (100 * from / end) + "%";
      d.style.width = Math.max(0.3, 100 * (to - from) / end) + "%";
      if (colour) d.style.background = colour;
      d.title = title;
      bar.appendChild(d);
      return d;
    }
    var clock = 0;
    doc.tour.stops.forEach(function (stop, k) {
      span("tp-tl-leg", clock, stop.arrive_s, legColour(k), "leg " + (k + 1) + ": " + clock.toFixed(1) + "–" + stop.arrive_s.toFixed(1) + " s");
      if (stop.depart_s > stop.arrive_s) {
        var band = span("tp-dwell", stop.arrive_s, Math.min(end, stop.depart_s), null,
          stopLabel(stop, k) + ": dwell " + stop.arrive_s.toFixed(1) + "–" + stop.depart_s.toFixed(1) + " s");
        band.dataset.stop = String(k);
      }
      clock = stop.depart_s;
    });
    after.parentNode.insertBefore(bar, after.nextSibling);
    return bar;
  }

  function vehicleNames(n) {
    var names = ["tractor"];
    for (var i = 1; i < n; i++) names.push("trailer " + i);
    return names;
  }

  /* A Leaflet map in metres, with a scale bar and the cursor's coordinates. */
  function createMap(el) {
    var map = L.map(el, {
      crs: L.CRS.Simple, minZoom: -6, maxZoom: 7, zoomSnap: 0.25, zoomDelta: 0.5,
      attributionControl: false, boxZoom: false
    });
    // Leaflet adds no layer before the map has a view.
    map.setView([0, 0], 0);
    L.control.scale({ imperial: false, metric: true, maxWidth: 180, position: "bottomleft" }).addTo(map);
    var Coords = L.Control.extend({
      onAdd: function () {
        var d = L.DomUtil.create("div", "tp-coords");
        d.textContent = "x –, y –";
        this._div = d;
        return d;
      }
    });
    var coords = new Coords({ position: "bottomright" });
    coords.addTo(map);
    map.on("mousemove", function (e) {
      coords._div.textContent = "x " + e.latlng.lng.toFixed(2) + " m, y " + e.latlng.lat.toFixed(2) + " m";
    });
    grid(map);
    return map;
  }

  /* A step of 1, 2 or 5 times a power of ten giving about `lines` lines across `span` metres. */
  function niceStep(span, lines) {
    var raw = span / lines, p = Math.pow(10, Math.floor(Math.log10(raw)));
    var m = raw / p;
    return (m < 1.5 ? 1 : m < 3.5 ? 2 : m < 7.5 ? 5 : 10) * p;
  }

  /* A coordinate grid in metres, redrawn for the view: thin faint lines over the map
   * picture and the plans, with their x and y at the view's bottom and left edges. */
  function grid(map) {
    map.createPane("tp-grid");
    var pane = map.getPane("tp-grid");
    pane.style.zIndex = 410;  // over the overlay pane (the map picture, the plans: 400), under markers
    pane.style.pointerEvents = "none";
    var lines = L.layerGroup().addTo(map), labels = L.layerGroup().addTo(map);
    var renderer = L.svg({ pane: "tp-grid" });
    var style = { pane: "tp-grid", renderer: renderer, color: "#5a6a8a", weight: 0.6, opacity: 0.35, interactive: false };
    function label(text, at, cls) {
      var el = document.createElement("span");
      el.textContent = text;
      el.className = "tp-grid-label " + cls;
      return L.marker(at, { icon: L.divIcon({ html: el, className: "tp-grid-icon", iconSize: null }),
        interactive: false, keyboard: false, pane: "tp-grid" });
    }
    function draw() {
      lines.clearLayers();
      labels.clearLayers();
      var b = map.getBounds(), x0 = b.getWest(), x1 = b.getEast(), y0 = b.getSouth(), y1 = b.getNorth();
      if (!(x1 > x0) || !(y1 > y0)) return;
      var step = niceStep(Math.max(x1 - x0, y1 - y0), 8);
      var digits = step >= 1 ? 0 : Math.ceil(-Math.log10(step));
      for (var x = Math.ceil(x0 / step) * step; x <= x1; x += step) {
        L.polyline([ll(x, y0), ll(x, y1)], style).addTo(lines);
        label("x " + x.toFixed(digits), ll(x, y0), "tp-grid-x").addTo(labels);
      }
      for (var y = Math.ceil(y0 / step) * step; y <= y1; y += step) {
        L.polyline([ll(x0, y), ll(x1, y)], style).addTo(lines);
        label("y " + y.toFixed(digits), ll(x0, y), "tp-grid-y").addTo(labels);
      }
      map.tpGrid = { step: step };
    }
    map.on("moveend zoomend resize", draw);
    draw();
  }

  /* The names of a layout's racks and zones, each on its shape (from the map's summary). */
  function mapLabels(map, labels) {
    var group = L.layerGroup();
    (labels || []).forEach(function (l) {
      var el = document.createElement("span");
      el.textContent = l.name;
      el.className = "tp-map-label tp-map-label-" + l.role;
      L.marker(ll(l.x, l.y), { icon: L.divIcon({ html: el, className: "tp-grid-icon", iconSize: null }),
        interactive: false, keyboard: false }).addTo(group);
    });
    return group.addTo(map);
  }

  /* The map picture over its extent [xmin, ymin, xmax, ymax]; resolves once it has loaded. */
  function mapImage(map, url, extent) {
    var bounds = L.latLngBounds(ll(extent[0], extent[1]), ll(extent[2], extent[3]));
    var layer = L.imageOverlay(url, bounds, { className: "tp-mapimage", interactive: false });
    var loaded = new Promise(function (resolve, reject) {
      layer.once("load", function () { resolve(layer); });
      layer.once("error", function () { reject(new Error("the map picture could not be loaded")); });
    });
    layer.addTo(map);
    return { layer: layer, bounds: bounds, loaded: loaded };
  }

  /* An inline GeoJSON layout drawn as vectors, coloured by role. */
  function layoutLayer(geojson) {
    var colours = { obstacle: MAP_CLASSES[1][1], keepout: MAP_CLASSES[3][1] };
    return L.geoJSON(geojson, {
      interactive: false,
      style: function (f) {
        var role = (f.properties && f.properties.role) || "obstacle";
        if (role === "boundary") return { color: "#555", weight: 2, fill: false };
        return { color: colours[role] || colours.obstacle, weight: 1, fillOpacity: 1 };
      }
    });
  }

  var ONE_WAY_COLOUR = "#1f6fd1", SPEED_COLOUR = "#d97b00";

  /* A map's traffic rules (GET /maps/{id}/zones): one-way zones with arrows along their
   * direction of travel, speed zones with their limit; names reach the page as text. */
  function zonesLayer(geojson) {
    var group = L.layerGroup();
    (geojson.features || []).forEach(function (f) {
      var p = f.properties || {}, oneWay = p.role === "one_way";
      var colour = oneWay ? ONE_WAY_COLOUR : SPEED_COLOUR;
      var shape = L.geoJSON(f, {
        interactive: true,
        style: function () { return { color: colour, weight: 2, dashArray: "6 4", fillOpacity: 0.12 }; }
      });
      var label = oneWay ? "one way: " + p.name
        : p.name + ": " + (p.max_speed_mps != null ? p.max_speed_mps + " m/s" : p.max_speed_percent + " %");
      shape.bindTooltip(text(label, "tp-zone-label"), { sticky: true });
      group.addLayer(shape);
      var b = shape.getBounds(), c = b.getCenter();
      if (oneWay) {
        var span = Math.min(b.getNorth() - b.getSouth(), b.getEast() - b.getWest());
        var len = Math.max(0.8, Math.min(3, span * 0.6));
        // Arrows at the zone's centre and a third of the way to its ends, along its direction.
        [-1, 0, 1].forEach(function (k) {
          var d = k * (b.getEast() - b.getWest()) / 3 * Math.abs(Math.cos(p.yaw))
            + k * (b.getNorth() - b.getSouth()) / 3 * Math.abs(Math.sin(p.yaw));
          var x = c.lng + d * Math.cos(p.yaw), y = c.lat + d * Math.sin(p.yaw);
          if (b.contains(L.latLng(y, x))) group.addLayer(arrow({ x: x - len / 2 * Math.cos(p.yaw), y: y - len / 2 * Math.sin(p.yaw), yaw: p.yaw }, colour, len));
        });
      } else {
        group.addLayer(L.marker(c, {
          interactive: false,
          icon: L.divIcon({ className: "tp-speed-sign", html: "", iconSize: [44, 20] })
        }).on("add", function (e) {
          e.target.getElement().replaceChildren(text(p.max_speed_mps != null ? p.max_speed_mps + " m/s" : p.max_speed_percent + " %"));
        }));
      }
    });
    return group;
  }

  /* An arrow for a pose {x, y, yaw}: shaft and head, `len` metres long. */
  function arrow(pose, colour, len) {
    var c = Math.cos(pose.yaw), s = Math.sin(pose.yaw);
    var tip = [pose.x + c * len, pose.y + s * len];
    var h = len * 0.35;
    function back(a) { return ll(tip[0] - h * Math.cos(pose.yaw + a), tip[1] - h * Math.sin(pose.yaw + a)); }
    return L.featureGroup([
      L.circleMarker(ll(pose.x, pose.y), { radius: 5, color: colour, fillColor: colour, fillOpacity: 1, weight: 1 }),
      L.polyline([ll(pose.x, pose.y), ll(tip[0], tip[1])], { color: colour, weight: 4 }),
      L.polyline([back(0.45), ll(tip[0], tip[1]), back(-0.45)], { color: colour, weight: 4 })
    ]);
  }

  /* Each vehicle's {front, rear, width} (m) about its axle, tractor first. */
  function bodies(train) {
    var list = [train.tractor].concat(train.trailers || []);
    return list.map(function (b) { return { front: b.front, rear: b.rear, width: b.width }; });
  }

  /* The four corners of a body at pose [x, y, yaw], counter-clockwise from rear-right. */
  function corners(body, pose) {
    var c = Math.cos(pose[2]), s = Math.sin(pose[2]), hw = body.width / 2;
    return [[-body.rear, -hw], [body.front, -hw], [body.front, hw], [-body.rear, hw]].map(function (p) {
      return ll(pose[0] + c * p[0] - s * p[1], pose[1] + s * p[0] + c * p[1]);
    });
  }

  /* The corridor band: the tractor's path widened by the train's reach on each side. */
  function corridorBand(doc) {
    var left = [], right = [];
    var cor = doc.corridor;
    for (var k = 0; k < doc.poses.length; k++) {
      var p = doc.poses[k][0], nx = -Math.sin(p[2]), ny = Math.cos(p[2]);
      left.push(ll(p[0] + nx * cor.left_m[k], p[1] + ny * cor.left_m[k]));
      right.push(ll(p[0] - nx * cor.right_m[k], p[1] - ny * cor.right_m[k]));
    }
    return L.polygon(left.concat(right.reverse()), {
      color: CORRIDOR_COLOUR, weight: 1.5, dashArray: "6 4", fillColor: CORRIDOR_COLOUR, fillOpacity: 0.12,
      interactive: false
    });
  }

  /* Interpolated pose of every vehicle at `key` along `keys` (s or t); yaw the short way round. */
  function posesAt(doc, keys, key) {
    var n = keys.length;
    if (key <= keys[0]) return doc.poses[0];
    if (key >= keys[n - 1]) return doc.poses[n - 1];
    var lo = 0, hi = n - 1;
    while (hi - lo > 1) {
      var mid = (lo + hi) >> 1;
      if (keys[mid] <= key) lo = mid; else hi = mid;
    }
    var f = (key - keys[lo]) / Math.max(1e-12, keys[hi] - keys[lo]);
    return doc.poses[lo].map(function (a, v) {
      var b = doc.poses[hi][v];
      var dyaw = Math.atan2(Math.sin(b[2] - a[2]), Math.cos(b[2] - a[2]));
      return [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * dyaw];
    });
  }

  /* The train's bodies as polygons that follow the plan along `keys`. */
  function Train(doc, keys) {
    this.doc = doc;
    this.keys = keys;
    this.bodies = bodies(doc.inputs.train);
    this.group = L.featureGroup();
    this.polys = this.bodies.map(function (b, v) {
      var poly = L.polygon(corners(b, doc.poses[0][v]), {
        color: "#111", weight: 1, fillColor: vehicleColour(v), fillOpacity: 0.85, interactive: false,
        className: "tp-train-body tp-vehicle-" + v
      });
      this.group.addLayer(poly);
      return poly;
    }, this);
  }
  Train.prototype.moveTo = function (key) {
    var poses = posesAt(this.doc, this.keys, key);
    for (var v = 0; v < this.polys.length; v++) this.polys[v].setLatLngs(corners(this.bodies[v], poses[v]));
  };

  /* Play/pause and a slider over a plan's s (or t, once plans carry times). */
  function Player(controls, train, useTime) {
    this.train = train;
    this.keys = train.keys;
    this.end = this.keys[this.keys.length - 1] || 0;
    var tour = useTime && train.doc.tour;
    if (tour && tour.stops.length) {
      // The train stands through its last stop's dwell too: the clock runs on to its departure.
      this.end = Math.max(this.end, tour.stops[tour.stops.length - 1].depart_s);
    }
    this.useTime = useTime;
    this.key = 0;
    this.playing = false;
    this.controls = controls;
    var self = this;
    controls.slider.min = 0;
    controls.slider.max = this.end;
    controls.slider.step = Math.max(this.end / 1000, 0.001);
    controls.slider.value = 0;
    controls.slider.oninput = function () { self.pause(); self.seek(parseFloat(controls.slider.value)); };
    controls.play.onclick = function () { if (self.playing) self.pause(); else self.play(); };
    controls.play.disabled = controls.slider.disabled = !(this.end > 0);
    this.timeline = timeline(controls.slider.parentNode, useTime ? train.doc : {}, this.end);
    this.seek(0);
  }
  Player.prototype.seek = function (key) {
    this.key = Math.max(0, Math.min(this.end, key));
    // Inside a dwell the plan's two samples are the same pose: the train stands still.
    this.train.moveTo(this.key);
    if (this.timeline) this.timeline.style.setProperty("--at", (100 * this.key / this.end) + "%");
    this.controls.slider.value = this.key;
    this.controls.label.textContent = this.useTime
      ? "t " + this.key.toFixed(1) + " s of " + this.end.toFixed(1)
      : "s " + this.key.toFixed(1) + " m of " + this.end.toFixed(1);
  };
  Player.prototype.play = function () {
    var self = this;
    // At (or a slider step from) the end, play starts over.
    if (this.key >= this.end - 1.5 * parseFloat(this.controls.slider.step)) this.seek(0);
    this.playing = true;
    this.controls.play.textContent = "Pause";
    // Real time when the plan has times; otherwise a nominal 1 m/s.
    var last = performance.now();
    function step(now) {
      if (!self.playing) return;
      self.seek(self.key + (now - last) / 1000);
      last = now;
      if (self.key >= self.end) { self.pause(); return; }
      self._frame = requestAnimationFrame(step);
    }
    this._frame = requestAnimationFrame(step);
  };
  Player.prototype.pause = function () {
    this.playing = false;
    if (this._frame) cancelAnimationFrame(this._frame);
    this.controls.play.textContent = "Play";
  };

  /* Everything of one plan document, as named layers for a legend:
   * [{key, label, colour, layer, on}]. */
  function planLayers(doc) {
    var out = [];
    var n = doc.poses.length ? doc.poses[0].length : 0;
    var names = vehicleNames(n || 1 + ((doc.inputs.train && doc.inputs.train.trailers) || []).length);
    if (doc.poses.length) {
      out.push({ key: "corridor", label: "corridor band", colour: CORRIDOR_COLOUR, layer: corridorBand(doc), on: true });
    }
    var feats = (doc.footprints && doc.footprints.features) || [];
    feats.forEach(function (f) {
      if (f.properties.union) {
        out.push({
          key: "union", label: "whole train (union)", colour: "#000000", on: true,
          layer: L.geoJSON(f, { interactive: false, style: { color: "#000", weight: 1.5, dashArray: "2 3", fill: false } })
        });
      } else {
        var v = f.properties.vehicle, c = vehicleColour(v);
        out.push({
          key: "footprint-" + v, label: names[v] + " footprint", colour: c, on: true,
          layer: L.geoJSON(f, { interactive: false, style: { color: c, weight: 1, fillColor: c, fillOpacity: 0.3 } })
        });
      }
    });
    if (doc.poses.length && doc.tour && doc.tour.legs) {
      out = out.concat(legLayers(doc));
      out.push({ key: "stops", label: "stops (numbered: station · vehicle aligned)", colour: STOP_COLOUR, on: true, layer: stopsLayer(doc) });
    } else if (doc.poses.length) {
      var path = doc.poses.map(function (p) { return ll(p[0][0], p[0][1]); });
      out.push({
        key: "path", label: "tractor path", colour: PATH_COLOUR, on: true,
        // No simplification: the line goes through every sample, to the pixel.
        layer: L.polyline(path, { color: PATH_COLOUR, weight: 3, opacity: 1, interactive: false, smoothFactor: 0 })
      });
    }
    var len = 1.5;
    if (doc.inputs.train) {
      var t = doc.inputs.train.tractor;
      len = Math.max(1.0, (t.front + t.rear) * 1.5);
    }
    if (doc.inputs.start) out.push({ key: "start", label: "start", colour: START_COLOUR, on: true, layer: arrow(doc.inputs.start, START_COLOUR, len) });
    if (doc.inputs.goal) out.push({ key: "goal", label: "goal", colour: GOAL_COLOUR, on: true, layer: arrow(doc.inputs.goal, GOAL_COLOUR, len) });
    return out;
  }

  /* A name or any other text as a DOM node, for Leaflet tooltips and popups: given a
   * string, Leaflet inserts it as HTML, and names come from users (mission ids, map and
   * train names). */
  function text(value, className) {
    var el = document.createElement("span");
    el.textContent = String(value);
    if (className) el.className = className;
    return el;
  }

  /* A colour square for legends and keys. */
  function swatch(colour) {
    var sw = document.createElement("span");
    sw.className = "tp-swatch";
    sw.style.background = colour;
    return sw;
  }

  /* A legend with a checkbox per layer; toggling adds or removes it from the map. */
  function legend(el, map, entries) {
    el.replaceChildren();
    entries.forEach(function (e) {
      var row = document.createElement("label");
      row.className = "tp-legend-row";
      var box = document.createElement("input");
      box.type = "checkbox";
      box.checked = e.on;
      box.dataset.layer = e.key;
      box.onchange = function () { if (box.checked) e.layer.addTo(map); else map.removeLayer(e.layer); };
      row.appendChild(box);
      row.appendChild(swatch(e.colour));
      row.appendChild(document.createTextNode(" " + e.label));
      el.appendChild(row);
      if (e.on) e.layer.addTo(map);
    });
  }

  /* The map's cell classes as swatches. */
  function mapKey(el) {
    el.replaceChildren();
    MAP_CLASSES.forEach(function (c) {
      var row = document.createElement("span");
      row.className = "tp-key";
      row.appendChild(swatch(c[1]));
      row.appendChild(document.createTextNode(" " + c[0]));
      el.appendChild(row);
    });
  }

  function fmt(v, digits, unit) {
    if (v === null || v === undefined) return "–";
    return Number(v).toFixed(digits) + (unit ? " " + unit : "");
  }

  /* The metrics of a plan as [label, value] rows. */
  function metricRows(doc) {
    var m = doc.metrics || {};
    var rows = [["status", doc.status + (doc.reason ? ": " + doc.reason : "")]];
    rows.push(["length", fmt(m.length_m, 2, "m")]);
    if (m.lower_bound_m !== undefined && m.lower_bound_m !== null) {
      rows.push(["lower bound", fmt(m.lower_bound_m, 2, "m") +
        (m.length_m ? " (length " + (m.length_m / m.lower_bound_m).toFixed(2) + "×)" : "")]);
    }
    if (m.duration_s !== undefined && m.duration_s !== null) rows.push(["duration", fmt(m.duration_s, 1, "s")]);
    rows.push(["planning time", fmt(m.planning_time_s, 2, "s")]);
    rows.push(["optimising time", fmt(m.optimize_time_s, 2, "s")]);
    rows.push(["total time", fmt(m.total_time_s, 2, "s")]);
    rows.push(["min clearance", fmt(m.min_clearance_m, 3, "m")]);
    if (m.max_hitch_angle_rad !== undefined && m.max_hitch_angle_rad !== null) {
      rows.push(["max hitch angle", fmt(m.max_hitch_angle_rad, 3, "rad") + " (" + (m.max_hitch_angle_rad * 180 / Math.PI).toFixed(1) + "°)"]);
    }
    (m.max_offtracking_m || []).forEach(function (o, i) { rows.push(["off-tracking trailer " + (i + 1), fmt(o, 3, "m")]); });
    if (m.corridor_width_m !== undefined) rows.push(["corridor width", fmt(m.corridor_width_m, 2, "m")]);
    if (m.closest_approach_m !== undefined && m.closest_approach_m !== null) rows.push(["closest approach", fmt(m.closest_approach_m, 2, "m")]);
    if (m.stop_cause) rows.push(["stopped by", m.stop_cause]);
    if (doc.tour && doc.tour.stops) {
      rows.push(["legs", String(doc.tour.legs.length)]);
      rows.push(["driving, dwelling", fmt(m.drive_s, 1, "s") + ", " + fmt(m.dwell_s, 1, "s")]);
      doc.tour.stops.forEach(function (st, k) {
        rows.push([stopLabel(st, k), fmt(st.arrive_s, 1) + "–" + fmt(st.depart_s, 1, "s") + " (±" + fmt(st.align_error_m, 3, "m") + ")"]);
      });
    }
    return rows;
  }

  function fillTable(el, rows) {
    el.replaceChildren();
    rows.forEach(function (r) {
      var tr = document.createElement("tr");
      var th = document.createElement("th");
      th.textContent = r[0];
      var td = document.createElement("td");
      td.textContent = r[1];
      tr.appendChild(th);
      tr.appendChild(td);
      el.appendChild(tr);
    });
  }

  global.TP = {
    ll: ll, createMap: createMap, mapImage: mapImage, layoutLayer: layoutLayer, arrow: arrow, zonesLayer: zonesLayer,
    mapLabels: mapLabels,
    planLayers: planLayers, legend: legend, mapKey: mapKey, swatch: swatch, text: text, metricRows: metricRows, fillTable: fillTable,
    Train: Train, Player: Player, vehicleColour: vehicleColour, missionColour: missionColour, legColour: legColour,
    PATH_COLOUR: PATH_COLOUR, START_COLOUR: START_COLOUR, GOAL_COLOUR: GOAL_COLOUR
  };
})(window);
