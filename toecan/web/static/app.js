// toecan live view. Every piece of data is put in with textContent or setAttribute on a fixed list of
// presentation attributes: nothing from the bus or a vehicle file becomes HTML.
"use strict";
(function () {
  const WHEELS = ["FL", "FR", "RL", "RR"];
  const STALE_MS = 1000;  // no reading for this long: the numbers are hidden, not shown as live
  const params = new URLSearchParams(location.search);
  const hash = new URLSearchParams(location.hash.replace(/^#/, ""));
  const token = hash.get("token") || "";
  const bench = params.has("bench") ? { lat: [], sync: [], pub: [], n: 0 } : null;
  window.toecanBench = bench;
  const $ = (id) => document.getElementById(id);
  const SVG_ATTRS = new Set(["fill", "transform", "data-status", "stroke", "stroke-dasharray", "visibility",
                             "x2", "y2", "points", "font-weight"]);
  let lastReadingAt = -1e9, ended = false, prompt = null, state = {}, gaugeEls = {};
  let latest = null, finalView = null;

  function el(tag, cls, text) {
    const e = document.createElement(tag);
    if (cls) e.className = cls;
    if (text !== undefined && text !== null) e.textContent = text;
    return e;
  }
  // Only what changed is written: a page at 10 readings/s repaints what moved, not everything.
  function setAttr(node, name, value) {
    if (node && SVG_ATTRS.has(name) && node.getAttribute(name) !== String(value)) node.setAttribute(name, String(value));
  }
  function txt(node, text) {
    const t = text === undefined || text === null ? "" : String(text);
    if (node.textContent !== t) node.textContent = t;
  }
  function sty(node, prop, value) {
    if (node.style[prop] !== value) node.style[prop] = value;
  }
  function cls(node, name) {
    if (node.className !== name) node.className = name;
  }
  function hide(node, hidden) {
    if (node.hidden !== hidden) node.hidden = hidden;
  }

  // ---- control ------------------------------------------------------------------------------------
  function controlMode() {
    const m = $("mode");
    if (token) { m.textContent = "control"; m.className = "badge badge-control"; }
    else { m.textContent = "view only"; m.className = "badge"; }
  }
  async function post(path, body) {
    const err = $("answer-error");
    err.hidden = true;
    try {
      const r = await fetch(path, {method: "POST", headers: {"Content-Type": "application/json", "X-Toecan-Token": token},
                                   body: JSON.stringify(body || {}), credentials: "omit", cache: "no-store"});
      if (!r.ok) {
        let msg = r.status + "";
        try { msg = (await r.json()).error || msg; } catch (e) { /* not JSON */ }
        err.textContent = "refused: " + msg; err.hidden = false;
      }
    } catch (e) { err.textContent = "not sent: " + e; err.hidden = false; }
  }
  function answer(what) {
    if (!prompt) return;
    $("done").disabled = true; $("cancel").disabled = true;
    post("/api/answer", {id: prompt.id, answer: what});
  }
  $("done").addEventListener("click", () => answer("done"));
  $("cancel").addEventListener("click", () => answer("cancel"));
  $("abort").addEventListener("click", () => post("/api/cancel", {}));

  function showPrompt(p) {
    prompt = p || null;
    const box = $("prompt");
    if (!prompt || ended) { box.hidden = true; $("viewonly").hidden = true; return; }
    box.hidden = false;
    box.dataset.id = String(prompt.id);
    box.dataset.kind = prompt.kind;
    box.className = "prompt " + (prompt.kind === "retry" ? "retry" : "");
    $("prompt-text").textContent = prompt.text || "";
    $("prompt-detail").textContent = prompt.detail || "";
    $("done").textContent = prompt.done_label || "Done";
    $("cancel").textContent = prompt.cancel_label || "Cancel";
    $("done").disabled = false; $("cancel").disabled = false;
    $("done").hidden = !token; $("cancel").hidden = !token;
    $("viewonly").hidden = !!token;
  }

  // ---- the procedure ------------------------------------------------------------------------------
  function showProcedure(s) {
    if (s.step_line !== undefined) $("step").textContent = s.step_line || "waiting for the procedure";
    const ins = $("instruction");
    ins.hidden = !s.instruction; ins.textContent = s.instruction || "";
    const pb = $("progress-box");
    if (s.progress) {
      pb.hidden = false;
      $("progress-text").textContent = s.progress.message;
      const bar = $("progress");
      if (s.progress.fraction === null || s.progress.fraction === undefined) bar.removeAttribute("value");
      else bar.value = s.progress.fraction;
    } else pb.hidden = true;
    if (s.errors) {
      const ul = $("errors");
      ul.replaceChildren(...s.errors.slice(-8).map((t) => el("li", null, t)));
    }
    $("abort").hidden = !token || ended || !s.step;
  }
  function addLog(line) {
    const ol = $("log");
    ol.appendChild(el("li", null, line));
    while (ol.children.length > 200) ol.removeChild(ol.firstChild);
  }
  function showReport(v) {
    const box = $("result");
    if (!v) { box.hidden = true; return; }
    box.hidden = false;
    box.className = "result v-" + String(v.status).replace(/ /g, "-");
    $("verdict").textContent = v.text;
    $("counts").textContent = `${v.in} in, ${v.out} out, ${v.invalid} invalid`;
  }
  function showFailure(text) {
    if (!text) return;
    $("step").textContent = "toecan: " + text;
  }

  // ---- gauges -------------------------------------------------------------------------------------
  function scale(g) {
    let lo = g.min, hi = g.max;
    if (lo === null && hi === null) {
      const c = g.nominal !== null ? g.nominal : 0, half = g.unit === "mm" ? 5 : 0.5;
      return [c - half, c + half];
    }
    if (lo === null) lo = hi - 2 * Math.max(Math.abs(hi), g.unit === "mm" ? 1 : 0.1);
    if (hi === null) hi = lo + 2 * Math.max(Math.abs(lo), g.unit === "mm" ? 1 : 0.1);
    const span = Math.max(hi - lo, 1e-6);
    return [lo - span, hi + span];
  }
  function pct(x, lo, hi) { return Math.min(100, Math.max(0, 100 * (x - lo) / (hi - lo))); }
  function makeGauge(parent, g) {
    const root = el("div", "gauge");
    root.dataset.slot = g.slot || g.id;
    const head = el("div", "g-head");
    const label = el("span", "g-label", g.short || g.label);
    const value = el("span", "g-value", "—");
    const sigma = el("span", "g-sigma", "");
    head.append(label, value, sigma);
    const bar = el("div", "g-bar");
    const band = el("div", "g-band"), nominal = el("div", "g-nominal"), slide = el("div", "g-slide");
    const marker = el("div", "g-marker");
    slide.appendChild(marker);  // the marker moves by a transform (no layout, the compositor's work)
    bar.append(band, nominal, slide);
    const spec = el("div", "g-spec", "");
    root.append(head, bar, spec);
    parent.appendChild(root);
    const parts = {root, label, value, sigma, band, nominal, slide, spec};
    gaugeEls[g.slot || g.id] = parts;
    return parts;
  }
  function specText(g) {
    if (g.min_text && g.max_text) return `spec ${g.nominal_text ? g.nominal_text + " " : ""}(${g.min_text} … ${g.max_text})`;
    if (g.min_text) return `spec ≥ ${g.min_text}`;
    if (g.max_text) return `spec ≤ ${g.max_text}`;
    if (g.nominal_text) return `nominal ${g.nominal_text} (no tolerance)`;
    return "not specified";
  }
  function updateGauge(parent, g, live) {
    const p = gaugeEls[g.slot || g.id] || makeGauge(parent, g);
    const shown = live && g.valid;
    if (p.root.dataset.id !== g.id) p.root.dataset.id = g.id;
    txt(p.label, g.short || g.label);
    cls(p.root, "gauge st-" + String(g.status).replace(/ /g, "-") + (shown ? "" : " novalue"));
    const status = shown ? g.status : "invalid";
    if (p.root.dataset.status !== status) p.root.dataset.status = status;
    txt(p.value, shown ? g.text : "—");
    txt(p.sigma, shown && g.sigma_text ? "1σ " + g.sigma_text : "");
    txt(p.spec, specText(g));
    const [lo, hi] = scale(g);
    if (g.min !== null && g.max !== null) {
      hide(p.band, false);
      sty(p.band, "left", pct(g.min, lo, hi) + "%");
      sty(p.band, "width", (pct(g.max, lo, hi) - pct(g.min, lo, hi)) + "%");
    } else hide(p.band, true);
    if (g.nominal !== null) { hide(p.nominal, false); sty(p.nominal, "left", pct(g.nominal, lo, hi) + "%"); }
    else hide(p.nominal, true);
    if (shown) sty(p.slide, "transform", "translateX(" + pct(g.value, lo, hi).toFixed(1) + "%)");
  }

  function wheelBox(w) {
    const box = $("wheel-" + w);
    if (!box.firstChild) {
      const head = el("div", "wheel-head");
      head.append(el("span", "wheel-name", w), el("span", "health bad", "no data"));
      box.appendChild(head);
      box.appendChild(el("div", "gauges"));
    }
    return box;
  }
  function vehicleBox() {
    const box = $("vehicle");
    if (!box.firstChild) box.appendChild(el("div", "vehicle-grid"));
    return box.firstChild;
  }

  // ---- the top view (the report's SVG, moved) ------------------------------------------------------
  const rot = {};
  function rotCentre(node) {
    if (!node) return null;
    if (!rot[node.id]) {
      const m = /rotate\(\s*[-\d.]+\s+([-\d.]+)\s+([-\d.]+)\s*\)/.exec(node.getAttribute("transform") || "");
      rot[node.id] = m ? [m[1], m[2]] : ["0", "0"];
    }
    return rot[node.id];
  }
  let thrustGeom = null;
  function setText(id, text, status) {
    const t = $(id);
    if (!t) return;
    txt(t, text);
    const fill = status === "in" ? "#2e9d48" : status === "out" ? "#d62728" : "#777";
    setAttr(t, "fill", fill);
    setAttr(t, "font-weight", status === "out" ? "bold" : "normal");
    setAttr(t, "data-status", status);
  }
  function updateTopView(tv) {
    for (const w of WHEELS) {
      const s = tv ? tv.wheels[w] : null;
      const rect = $("after-wheel-" + w), cam = $("after-camber-" + w);
      const c1 = rotCentre(rect), c2 = rotCentre(cam);
      const dead = !s || s.invalid;
      setAttr(rect, "transform", `rotate(${s ? s.angle : 0} ${c1[0]} ${c1[1]})`);
      setAttr(rect, "fill", s ? s.toe_fill : "#9e9e9e");
      setAttr(rect, "data-status", s ? s.toe_status : "invalid");
      setAttr(rect, "stroke-dasharray", dead ? "4 3" : "none");
      setAttr(cam, "transform", `rotate(${s ? s.lean : 0} ${c2[0]} ${c2[1]})`);
      setAttr(cam, "fill", s ? s.camber_fill : "#9e9e9e");
      setAttr(cam, "stroke-dasharray", dead ? "4 3" : "none");
      setText("after-toe-" + w, s ? s.toe_text : "no live data", s ? s.toe_status : "invalid");
      setText("after-camber-text-" + w, s ? s.camber_text : "", s ? s.camber_status : "invalid");
    }
    for (const a of ["front", "rear"]) {
      const s = tv ? tv.axles[a] : null;
      setText("after-total-toe-" + a, s ? s.total_toe_text : "total toe —", s ? s.total_toe_status : "invalid");
      setText("after-cross-camber-" + a, s ? s.cross_camber_text : "cross camber —",
              s ? s.cross_camber_status : "invalid");
    }
    const line = $("after-thrust-line");
    if (line) {
      const arrow = line.nextElementSibling;
      if (!thrustGeom) {
        const x0 = +line.getAttribute("x1"), y0 = +line.getAttribute("y1");
        const len = Math.hypot(+line.getAttribute("x2") - x0, +line.getAttribute("y2") - y0);
        thrustGeom = {x0, y0, len};
      }
      const th = tv ? tv.thrust : null;
      const vis = th && th.valid ? "visible" : "hidden";
      setAttr(line, "visibility", vis);
      if (arrow) setAttr(arrow, "visibility", vis);
      if (th && th.valid) {
        const g = thrustGeom, ang = th.angle * Math.PI / 180;
        const ux = Math.sin(ang), uy = -Math.cos(ang), px = -uy, py = ux;
        const x1 = g.x0 + g.len * ux, y1 = g.y0 + g.len * uy;
        setAttr(line, "x2", x1.toFixed(1)); setAttr(line, "y2", y1.toFixed(1));
        setAttr(line, "stroke", th.stroke);
        if (arrow) {
          const pts = [[x1 + 10 * ux, y1 + 10 * uy], [x1 + 6 * px, y1 + 6 * py], [x1 - 6 * px, y1 - 6 * py]];
          setAttr(arrow, "points", pts.map((p) => p[0].toFixed(1) + "," + p[1].toFixed(1)).join(" "));
          setAttr(arrow, "fill", th.stroke);
        }
      }
    }
    setText("after-thrust-angle", tv ? tv.thrust.text : "thrust angle —", tv ? tv.thrust.status : "invalid");
    setText("after-steering-wheel-angle", tv ? tv.thrust.swa_text : "steering-wheel angle —",
            tv ? tv.thrust.swa_status : "invalid");
  }

  // ---- readings -----------------------------------------------------------------------------------
  function showReading(r, live) {
    if (!live && finalView) { r = finalView; live = true; }  // the report's result, labelled "result"
    for (const w of WHEELS) {
      const box = wheelBox(w);
      const health = box.querySelector(".health");
      const wd = r ? r.wheels[w] : null;
      const ok = !!(live && wd && wd.valid);
      txt(health, !live ? (ended ? "ended" : "no live data") : (wd ? wd.health : "no data"));
      cls(health, "health " + (ok ? "ok" : "bad"));
      if (health.id !== "health-" + w) health.id = "health-" + w;
      if (health.dataset.valid !== (ok ? "1" : "0")) health.dataset.valid = ok ? "1" : "0";
      if (wd) for (const g of wd.gauges) updateGauge(box.querySelector(".gauges"), g, live);
    }
    if (r) {
      const grid = vehicleBox();
      for (const a of ["front", "rear"]) for (const g of r.axles[a]) {
        updateGauge(grid, Object.assign({}, g, {short: g.label}), live);
      }
      for (const g of r.single) updateGauge(grid, Object.assign({}, g, {short: g.label}), live);
    }
    updateTopView(live && r ? r.top_view : null);
  }
  function onReading(r) {
    latest = r;
    document.body.dataset.epoch = String(r.epoch);
    lastReadingAt = performance.now();
    $("stale").hidden = true;
    showReading(r, !ended);
    if (bench) {
      const pub = r.published_ms, sync = r.t_s * 1000;
      requestAnimationFrame(() => {
        const now = Date.now();
        bench.lat.push(now - pub);
        bench.pub.push(pub);
        bench.sync.push(r.t_s ? now - sync : null);
        bench.n += 1;
      });
    }
  }
  setInterval(() => {  // a reading older than STALE_MS is not live: hide the numbers
    if (performance.now() - lastReadingAt > STALE_MS && (latest || ended)) {
      if ($("stale").hidden) {
        $("stale").hidden = false;
        $("stale").textContent = finalView ? "Not live: the numbers are the procedure's result (the report)."
          : ended ? "The master has stopped: no live data." : "No live data: the numbers are not shown.";
        showReading(latest, false);
      }
    }
  }, 200);

  // ---- the stream ---------------------------------------------------------------------------------
  function onState(s) {
    state = s;
    if (s.title) { $("title").textContent = s.title; document.title = s.title; }
    $("units").textContent = "Units: " + (s.units_note || "") + ". Toe-in +, camber top-out +; front toe against the thrust line, rear against the centreline. 1σ: one standard deviation.";
    ended = !!s.ended;
    showProcedure(s);
    showPrompt(s.prompt);
    finalView = s.final || null;
    showReport(s.report);
    showFailure(s.failure);
    $("log").replaceChildren(...(s.log || []).map((t) => el("li", null, t)));
    if (s.reading) onReading(s.reading);
    else showReading(null, false);
  }
  function onMessage(m) {
    switch (m.type) {
      case "state": onState(m); break;
      case "reading": onReading(m); break;
      case "event":
        if (m.state) showProcedure(Object.assign({}, m.state));
        if (!(m.kind === "progress" && m.fraction !== null)) addLog(m.line);
        break;
      case "prompt": showPrompt(m.prompt); break;
      case "report":
        finalView = m.final || null; showReport(m.report);
        if (ended || !$("stale").hidden) showReading(latest, false);
        break;
      case "failure": showFailure(m.failure); break;
      case "ended": ended = true; showPrompt(null); $("abort").hidden = true; showReading(latest, false); break;
    }
  }
  function connect() {
    const link = $("link");
    const es = new EventSource("/events");
    es.onopen = () => { link.textContent = "connected"; link.className = "badge badge-live"; };
    es.onerror = () => { link.textContent = ended ? "stopped" : "reconnecting…"; link.className = "badge badge-down"; };
    es.onmessage = (e) => {
      let m;
      try { m = JSON.parse(e.data); } catch (err) { return; }
      onMessage(m);
    };
  }
  controlMode();
  updateTopView(null);
  connect();
})();
