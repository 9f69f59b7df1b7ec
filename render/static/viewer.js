/* The trailerplan viewer: pick a map and a train, set start and goal, plan, look.
 *
 * It talks only to the service that served it. `body[data-state]` is
 * loading | working | ready | error, for people (the status line) and for tests.
 */
(function () {
  "use strict";
  var TP = window.TP;
  function $(id) { return document.getElementById(id); }
  // A plan file opened in the page: a tour of hundreds of stops is a few MB.
  var MAX_FILE_BYTES = 50e6;
  var KEY_STORE = "trailerplan-api-key";
  var PAGE = 10;
  var state = {
    maps: [], trains: [], mapId: null, mapLayer: null, mapLabels: null, planEntries: [], trainLayer: null,
    player: null, pick: null, dragFrom: null, offset: 0, formMarkers: { start: null, goal: null }, job: null
  };
  var leaf = TP.createMap($("map"));
  TP.mapKey($("map-key"));

  function setState(s, text) {
    document.body.dataset.state = s;
    $("state-line").textContent = text || s;
  }

  function showError(text) {
    $("error-box").textContent = text;
    $("error-box").hidden = !text;
  }

  function headers(type) {
    var h = { Accept: "application/json" };
    if (type) h["Content-Type"] = type;
    var key = sessionStorage.getItem(KEY_STORE);
    if (key) h["X-API-Key"] = key;
    return h;
  }

  function details(body) {
    if (!body || !body.detail) return [];
    return Array.isArray(body.detail) ? body.detail : [body.detail];
  }

  async function request(path, opts) {
    opts = opts || {};
    var type = opts.yaml !== undefined ? "application/yaml" : opts.body !== undefined ? "application/json" : null;
    var res = await fetch(path, {
      method: opts.method || "GET", headers: headers(type),
      body: opts.yaml !== undefined ? opts.yaml : opts.body !== undefined ? JSON.stringify(opts.body) : undefined
    });
    if (res.status === 401) $("key-section").hidden = false;
    if (!res.ok) {
      var body = null;
      try { body = await res.json(); } catch (e) { body = null; }
      var list = details(body);
      var err = new Error(list.length ? list.map(function (d) {
        return (d.field ? d.field + ": " : "") + d.message;
      }).join("\n") : "HTTP " + res.status);
      err.status = res.status;
      err.details = list;
      throw err;
    }
    return res;
  }

  async function getJSON(path) { return (await request(path)).json(); }

  // ---- maps ------------------------------------------------------------------
  function clearMap() {
    if (state.mapLayer) leaf.removeLayer(state.mapLayer);
    if (state.mapLabels) leaf.removeLayer(state.mapLabels);
    state.mapLayer = state.mapLabels = null;
  }

  async function showMap(id, fit) {
    var info = state.maps.find(function (m) { return m.id === id; });
    if (!info) throw new Error("no map " + id);
    state.mapId = id;
    $("map-select").value = id;
    // Fetched, not linked, so the API key travels with it.
    var blob = await (await request("/maps/" + encodeURIComponent(id) + "/image.png")).blob();
    var url = URL.createObjectURL(blob);
    clearMap();
    var img = TP.mapImage(leaf, url, info.extent || info.bounds);
    state.mapLayer = img.layer;
    state.mapLabels = TP.mapLabels(leaf, info.labels);
    await img.loaded;
    // No zoom animation: "ready" follows at once, and must mean the map is where it is drawn.
    if (fit) leaf.fitBounds(img.bounds, { animate: false });
    await showZones(id);
  }

  /* The map's one-way and speed zones over its picture. */
  async function showZones(id) {
    if (state.zonesLayer) leaf.removeLayer(state.zonesLayer);
    state.zonesLayer = null;
    var zones = await getJSON("/maps/" + encodeURIComponent(id) + "/zones");
    if (state.mapId !== id || !zones.features.length) return;  // another map was chosen meanwhile
    state.zonesLayer = TP.zonesLayer(zones).addTo(leaf);
    document.body.dataset.zones = String(zones.features.length);
  }

  function showLayout(geojson) {
    clearMap();
    state.mapId = null;
    state.mapLayer = TP.layoutLayer(geojson).addTo(leaf);
  }

  // ---- the form ----------------------------------------------------------------
  function num(id) {
    var v = $(id).value;
    return v === "" ? null : Number(v);
  }

  /* Yaw in radians, as in the API, the CLI and every plan document. */
  function poseFromForm(which) {
    return { x: num(which + "-x"), y: num(which + "-y"), yaw: num(which + "-yaw") };
  }

  function poseSet(which) {
    var p = poseFromForm(which);
    return p.x !== null && p.y !== null && isFinite(p.x) && isFinite(p.y);
  }

  /* What to do next, once the user has touched a pose. */
  function poseStatus() {
    if (document.body.dataset.state === "working") return;
    var s = poseSet("start"), g = poseSet("goal");
    setState("ready", s && g ? "start and goal set: press Plan" : s ? "start set: now pick a goal"
      : g ? "goal set: now pick a start" : "pick a start and a goal");
  }

  /* Put a pose in the form; `quiet` leaves the map alone (a shown plan draws its own arrows). */
  function setPose(which, pose, quiet) {
    $(which + "-x").value = pose.x.toFixed(2);
    $(which + "-y").value = pose.y.toFixed(2);
    $(which + "-yaw").value = pose.yaw.toFixed(3);
    if (!quiet) { drawFormMarker(which); poseStatus(); }
  }

  function drawFormMarker(which) {
    if (state.formMarkers[which]) leaf.removeLayer(state.formMarkers[which]);
    state.formMarkers[which] = null;
    var p = poseFromForm(which);
    if (p.x === null || p.y === null || !isFinite(p.x) || !isFinite(p.y)) return;
    var colour = which === "start" ? TP.START_COLOUR : TP.GOAL_COLOUR;
    state.formMarkers[which] = TP.arrow({ x: p.x, y: p.y, yaw: p.yaw || 0 }, colour, 1.5).addTo(leaf);
  }

  /* A pasted spec in JSON goes with the request; YAML is stored first (POST /trains reads
   * YAML, this page has no YAML reader) and the request names it by id. */
  async function trainFromForm() {
    var v = $("train-select").value;
    if (v === "paste") {
      var text = $("train-spec").value;
      try {
        return JSON.parse(text);
      } catch (e) {
        try {
          var stored = await (await request("/trains", { method: "POST", yaml: text })).json();
          return { id: stored.id };
        } catch (err) {
          // Named by the pasted spec's own keys: put them under "train", beside the box.
          (err.details || []).forEach(function (d) { d.field = d.field ? "train." + d.field : "train"; });
          throw err;
        }
      }
    }
    if (v.indexOf("example:") === 0) {
      return state.trains.find(function (t) { return t.id === v; }).spec;
    }
    return { id: v };
  }

  function mapFromForm() {
    var info = state.maps.find(function (m) { return m.id === $("map-select").value; });
    return info.read_only ? { name: info.id } : { id: info.id };
  }

  async function requestFromForm() {
    var goal = poseFromForm("goal");
    goal.straight_train = $("straight").checked;
    return {
      map: mapFromForm(), train: await trainFromForm(), start: poseFromForm("start"), goal: goal,
      options: { time_limit: num("time-limit"), seed: num("seed"), clearance_m: num("clearance") }
    };
  }

  function clearFieldErrors() {
    document.querySelectorAll("[data-error-for]").forEach(function (el) { el.textContent = ""; });
    document.querySelectorAll(".invalid").forEach(function (el) { el.classList.remove("invalid"); });
  }

  /* Each error beside the field it names (the longest matching prefix); the rest in the box. */
  function showFieldErrors(list) {
    var slots = Array.prototype.slice.call(document.querySelectorAll("[data-error-for]"));
    var loose = [];
    list.forEach(function (d) {
      var field = d.field || "";
      var best = null;
      slots.forEach(function (el) {
        var f = el.dataset.errorFor;
        if ((field === f || field.indexOf(f + ".") === 0 || field.indexOf(f + "[") === 0) &&
            (!best || f.length > best.dataset.errorFor.length)) best = el;
      });
      if (best) {
        best.textContent = (best.textContent ? best.textContent + "\n" : "") + d.message;
      } else {
        loose.push((d.field ? d.field + ": " : "") + d.message);
      }
      var input = document.querySelector('[data-field="' + CSS.escape(field) + '"]');
      if (input) input.classList.add("invalid");
    });
    if (loose.length) showError(loose.join("\n"));
  }

  /* A refused request: the plan drawn before is not its answer, so it goes; the messages
   * are put beside their fields and the first one is scrolled into sight. */
  function refused(list) {
    clearPlan();
    $("result").hidden = true;
    drawFormMarker("start");
    drawFormMarker("goal");
    showFieldErrors(list);
    var first = Array.prototype.find.call(
      document.querySelectorAll("#error-box:not([hidden]), [data-error-for]"),
      function (el) { return el.textContent !== ""; });
    if (first) first.scrollIntoView({ block: "center" });
  }

  function fillForm(doc) {
    var inp = doc.inputs || {};
    if (inp.start) setPose("start", inp.start, true);
    if (inp.goal) {
      setPose("goal", inp.goal, true);
      $("straight").checked = !!inp.goal.straight_train;
    }
    var o = inp.options || {};
    if (o.time_limit !== undefined) $("time-limit").value = o.time_limit;
    if (o.seed !== undefined) $("seed").value = o.seed;
    if (o.clearance_m !== undefined) $("clearance").value = o.clearance_m;
    if (inp.train) {
      var text = JSON.stringify(inp.train);
      var same = state.trains.find(function (t) { return t.id.indexOf("example:") === 0 && JSON.stringify(t.spec) === text; });
      $("train-select").value = same ? same.id : "paste";
      $("train-spec").hidden = !!same;
      if (!same) $("train-spec").value = JSON.stringify(inp.train, null, 1);
    }
  }

  // ---- a plan ----------------------------------------------------------------------
  function clearPlan() {
    state.planEntries.forEach(function (e) { leaf.removeLayer(e.layer); });
    state.planEntries = [];
    if (state.player) state.player.pause();
    state.player = null;
  }

  async function showPlan(doc) {
    var ref = (doc.inputs.map && doc.inputs.map.ref) || { bundled: doc.inputs.map && doc.inputs.map.name };
    if (ref.geojson) showLayout(ref.geojson);
    else {
      var id = ref.bundled || ref.stored;
      if (id !== state.mapId || !state.mapLayer) await showMap(id, false);
    }
    clearPlan();
    ["start", "goal"].forEach(function (w) {
      if (state.formMarkers[w]) leaf.removeLayer(state.formMarkers[w]);
      state.formMarkers[w] = null;
    });
    var entries = TP.planLayers(doc);
    if (doc.poses.length) {
      var useTime = Array.isArray(doc.t) && doc.t.length === doc.poses.length;
      var train = new TP.Train(doc, useTime ? doc.t : doc.s);
      entries.push({ key: "train", label: "train (animated)", colour: "#111111", layer: train.group, on: true });
      state.player = new TP.Player({ play: $("play"), slider: $("slider"), label: $("slider-label") }, train, useTime);
    } else {
      $("play").disabled = $("slider").disabled = true;
      $("slider-label").textContent = "no path to drive";
    }
    // Why the plan is long, or why there is none: the sentence, and a ring at the place it names.
    var why = doc.explanation;
    $("explanation").textContent = why ? why.message : "";
    $("explanation").hidden = !why;
    if (why) {
      var ring = L.circleMarker(L.latLng(why.y, why.x), { radius: 9, color: "#b00020", fill: false, weight: 2 });
      ring.bindTooltip(TP.text(why.kind));
      entries.push({ key: "explanation", label: "explained place (" + why.kind + ")", colour: "#b00020", layer: ring, on: true });
    }
    state.planEntries = entries;
    TP.legend($("legend"), leaf, entries);
    TP.fillTable($("metrics"), TP.metricRows(doc));
    $("plan-link").textContent = doc.id ? doc.id.slice(0, 8) : "";
    $("plan-link").href = doc.id ? "?plan=" + encodeURIComponent(doc.id) : "#";
    $("result").hidden = false;
    var group = L.featureGroup(entries.filter(function (e) { return e.key !== "train"; }).map(function (e) { return e.layer; }));
    var b = group.getBounds();
    if (b.isValid()) leaf.fitBounds(b.pad(0.15), { animate: false });
  }

  async function openPlan(id, push) {
    setState("loading", "loading plan " + id.slice(0, 8) + "…");
    showError("");
    try {
      var doc = await getJSON("/plans/" + encodeURIComponent(id));
      await showPlan(doc);
      fillForm(doc);
      if (push) history.pushState({ plan: id }, "", "?plan=" + encodeURIComponent(id));
      setState("ready", doc.status === "solved" ? "plan " + id.slice(0, 8) + ": solved" : "plan " + id.slice(0, 8) + ": no path");
    } catch (e) {
      showError(e.message);
      setState("error", e.status === 404 ? "no such plan" : "could not open the plan");
    }
  }

  /* Follow a job's server-sent events (read through fetch, so the API key can travel with them). */
  async function followJob(id, onProgress) {
    var res = await request("/jobs/" + encodeURIComponent(id) + "/events");
    var reader = res.body.getReader(), decoder = new TextDecoder(), buffer = "", last = null;
    for (;;) {
      var chunk = await reader.read();
      if (chunk.done) break;
      buffer += decoder.decode(chunk.value, { stream: true });
      var parts = buffer.split("\n\n");
      buffer = parts.pop();
      parts.forEach(function (block) {
        var kind = null, data = null;
        block.split("\n").forEach(function (line) {
          if (line.indexOf("event: ") === 0) kind = line.slice(7);
          if (line.indexOf("data: ") === 0) data = JSON.parse(line.slice(6));
        });
        if (data) { last = data; if (kind === "progress") onProgress(data); }
      });
    }
    return last;
  }

  function describeProgress(job) {
    var p = job.progress || {}, text = "planning… " + job.elapsed_s.toFixed(1) + " s";
    if (p.stage) text += " · " + p.stage;
    if (p.motions_tried) text += " · " + p.motions_tried + " motions";
    if (p.best_length_m) text += " · best " + p.best_length_m.toFixed(1) + " m";
    return text;
  }

  async function submitPlan(ev) {
    ev.preventDefault();
    if (state.job) {  // the button cancels a running plan
      request("/jobs/" + encodeURIComponent(state.job), { method: "DELETE" }).catch(function () {});
      return;
    }
    clearFieldErrors();
    showError("");
    var body;
    setState("working", "planning…");  // at once: a pasted YAML train is stored first
    try {
      body = await requestFromForm();
    } catch (e) {
      refused(e.details && e.details.length ? e.details : [{ field: null, message: e.message }]);
      setState("error", "the request is not valid");
      return;
    }
    try {
      var job = await (await request("/jobs", { method: "POST", body: body })).json();
      state.job = job.id;
      $("plan-button").textContent = "Cancel";
      var end = await followJob(job.id, function (j) { setState("working", describeProgress(j)); });
      if (!end || end.status === "cancelled") {
        setState("ready", "cancelled");
        return;
      }
      if (end.status === "error") {
        refused([end.error || { field: null, message: "planning failed" }]);
        setState("error", "the request was refused (see the fields)");
        return;
      }
      var doc = await getJSON(end.plan_url);
      await showPlan(doc);
      history.pushState({ plan: doc.id }, "", "?plan=" + encodeURIComponent(doc.id));
      setState("ready", doc.status === "solved"
        ? "solved in " + doc.metrics.total_time_s.toFixed(2) + " s"
        : "no path: " + (doc.explanation ? doc.explanation.message : doc.reason || ""));
      loadPage(0);
    } catch (e) {
      refused(e.details && e.details.length ? e.details : [{ field: null, message: e.message }]);
      setState("error", e.status === 422 ? "the request was refused (see the fields)" : "planning failed");
    } finally {
      state.job = null;
      $("plan-button").textContent = "Plan";
    }
  }

  // ---- picking start and goal on the map -----------------------------------------
  function setPick(which) {
    state.pick = which;
    document.querySelectorAll("button.pick").forEach(function (b) { b.classList.toggle("active", b.dataset.pick === which); });
    leaf.getContainer().classList.toggle("picking", !!which);
    if (which) leaf.dragging.disable(); else leaf.dragging.enable();
  }

  leaf.on("mousedown", function (e) {
    if (!state.pick) return;
    var old = poseFromForm(state.pick);
    state.dragFrom = e.latlng;
    setPose(state.pick, { x: e.latlng.lng, y: e.latlng.lat, yaw: old.yaw || 0 });
  });
  leaf.on("mousemove", function (e) {
    if (!state.pick || !state.dragFrom) return;
    var dx = e.latlng.lng - state.dragFrom.lng, dy = e.latlng.lat - state.dragFrom.lat;
    if (Math.hypot(dx, dy) < 0.05) return;
    setPose(state.pick, { x: state.dragFrom.lng, y: state.dragFrom.lat, yaw: Math.atan2(dy, dx) });
  });
  leaf.on("mouseup", function () {
    if (!state.pick || !state.dragFrom) return;
    state.dragFrom = null;
    setPick(null);
  });

  // ---- stored plans ------------------------------------------------------------------
  async function loadPage(offset) {
    try {
      var page = await getJSON("/plans?limit=" + PAGE + "&offset=" + offset);
      state.offset = offset;
      var ol = $("plan-list");
      ol.replaceChildren();
      ol.start = offset + 1;
      page.plans.forEach(function (p) {
        var li = document.createElement("li");
        var a = document.createElement("a");
        a.href = "?plan=" + encodeURIComponent(p.id);
        a.dataset.plan = p.id;
        var when = new Date(p.created * 1000).toLocaleString();
        a.textContent = (p.map || "?") + " · " + (p.train || "train") + " · " +
          (p.status === "solved" ? (p.length_m || 0).toFixed(1) + " m" : "no path") + " · " + when;
        a.onclick = function (ev) { ev.preventDefault(); openPlan(p.id, true); };
        li.appendChild(a);
        ol.appendChild(li);
      });
      $("page-label").textContent = page.total ? (offset + 1) + "–" + (offset + page.plans.length) + " of " + page.total : "none yet";
      $("newer").disabled = offset === 0;
      $("older").disabled = page.next_offset === null;
    } catch (e) {
      $("page-label").textContent = "could not list plans: " + e.message;
    }
  }

  // ---- start-up ----------------------------------------------------------------------
  function fillSelects() {
    var ms = $("map-select");
    ms.replaceChildren();
    state.maps.forEach(function (m) {
      var o = document.createElement("option");
      o.value = m.id;
      o.textContent = m.read_only ? m.name : m.name + " (stored)";
      ms.appendChild(o);
    });
    var ts = $("train-select");
    ts.replaceChildren();
    function group(label, items) {
      if (!items.length) return;
      var g = document.createElement("optgroup");
      g.label = label;
      items.forEach(function (t) {
        var o = document.createElement("option");
        o.value = t.id;
        o.textContent = t.name + " (" + (t.spec.trailers || []).length + " trailers)";
        g.appendChild(o);
      });
      ts.appendChild(g);
    }
    group("Examples", state.trains.filter(function (t) { return t.id.indexOf("example:") === 0; }));
    group("Stored", state.trains.filter(function (t) { return t.id.indexOf("example:") !== 0; }));
    var paste = document.createElement("option");
    paste.value = "paste";
    paste.textContent = "Paste a spec…";
    ts.appendChild(paste);
  }

  async function start() {
    setState("loading", "loading maps…");
    try {
      var res = await Promise.all([getJSON("/maps"), getJSON("/trains/examples"), getJSON("/trains")]);
      state.maps = res[0].maps;
      state.trains = res[1].trains.concat(res[2].trains);
      fillSelects();
      loadPage(0);
      var id = new URLSearchParams(location.search).get("plan");
      if (id) {
        await openPlan(id, false);
      } else {
        await showMap(state.maps[0].id, true);
        setState("ready", "pick a start and a goal");
      }
    } catch (e) {
      showError(e.message);
      setState("error", "could not start");
    }
  }

  $("map-select").onchange = function () {
    clearPlan();
    $("result").hidden = true;
    setState("loading", "loading the map…");
    showMap($("map-select").value, true).then(function () {
      setState("ready", "pick a start and a goal");
    }, function (e) {
      showError(e.message);
      setState("error", "could not load the map");
    });
  };
  $("train-select").onchange = function () {
    var paste = $("train-select").value === "paste";
    $("train-spec").hidden = !paste;
  };
  document.querySelectorAll("button.pick").forEach(function (b) {
    b.onclick = function () { setPick(state.pick === b.dataset.pick ? null : b.dataset.pick); };
  });
  ["start", "goal"].forEach(function (w) {
    ["x", "y", "yaw"].forEach(function (k) {
      $(w + "-" + k).oninput = function () { drawFormMarker(w); poseStatus(); };
    });
  });
  $("plan-form").onsubmit = submitPlan;
  $("newer").onclick = function () { loadPage(Math.max(0, state.offset - PAGE)); };
  $("older").onclick = function () { loadPage(state.offset + PAGE); };
  $("key-section").onsubmit = function (ev) {
    ev.preventDefault();
    sessionStorage.setItem(KEY_STORE, $("api-key").value);
    $("key-section").hidden = true;
    showError("");
    start();
  };
  window.onpopstate = function () {
    var id = new URLSearchParams(location.search).get("plan");
    if (id) openPlan(id, false);
  };
  /* A plan or tour document from a file (trailerplan plan/tour --out ...): shown, not stored. */
  $("open-file").onchange = function () {
    var file = $("open-file").files[0];
    if (!file) return;
    showError("");
    if (file.size > MAX_FILE_BYTES) {
      showError("the file is " + (file.size / 1e6).toFixed(1) + " MB, over the limit of " + MAX_FILE_BYTES / 1e6 + " MB");
      return;
    }
    setState("loading", "opening " + file.name + "…");
    file.text().then(function (text) {
      var doc = JSON.parse(text);
      if (!doc || !Array.isArray(doc.poses) || !doc.inputs) throw new Error("not a plan document (no poses and inputs)");
      return showPlan(doc).then(function () {
        setState("ready", (doc.tour ? "tour" : "plan") + " from " + file.name + ": " + doc.status);
      });
    }).catch(function (e) {
      showError(file.name + ": " + e.message);
      setState("error", "could not open the file");
    });
  };
  // For tests and the console: map metres to page pixels, the Leaflet map, a document
  // shown as it is, and the drive's player.
  window.viewer = {
    showPlan: showPlan,
    player: function () { return state.player; },
    map: leaf,
    toPixel: function (x, y) {
      var p = leaf.latLngToContainerPoint(TP.ll(x, y)), r = leaf.getContainer().getBoundingClientRect();
      return [r.left + p.x, r.top + p.y];
    }
  };
  start();
})();
