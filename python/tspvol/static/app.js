// The tspvol viewer page: asks the server for frames of the current view and shows them.
//
// Every frame request carries the whole view, so the server never depends on what this page
// asked before; the page's session id only selects the renderer (and cache) kept for it.
// The view lives in the page's URL (history.replaceState), so a link reopens the same view.
"use strict";

(() => {
  const $ = (id) => document.getElementById(id);
  // The parameters of a view, as the server and the URL name them.
  const VIEW_KEYS = ["t", "ts", "tt", "az", "el", "zoom", "fov", "cmap", "op", "range", "scale", "w", "h", "step", "shading", "bg"];
  // Parameters kept in the URL for the page alone.
  const PAGE_KEYS = ["fps", "exact", "err"];
  const PREVIEW_FACTOR = 2;        // while dragging, frames come at 1/2 resolution
  const AHEAD_PLAYING = 4;         // steps rendered ahead while playing
  const AHEAD_PAUSED = 1;
  const REFINE_DELAY_MS = 180;     // full resolution once the wheel has been still this long
  const URL_EVERY_MS = 250;        // browsers throttle history updates

  const sid = makeSessionId();
  let info = null;
  const view = {};
  const ui = { playing: false, fps: 10, exact: false, showError: false, histLog: true, alphaMax: null };
  const colormaps = new Map();     // name -> ["#rrggbb", ...]

  // Frame requests: one in flight; later wishes collapse into the latest one.
  let inflight = false;
  let wanted = null;               // null, "full" or "preview"
  let nextDue = 0;
  const shown = [];                // display times while playing, for the achieved fps
  let framesShown = 0;
  let errorInflight = false;
  let refineTimer = 0;

  const canvas = $("frame");
  const ctx = canvas.getContext("2d");

  // ------------------------------------------------------------------------ start-up
  fetch("api/info").then(checkJson).then((data) => {
    info = data;
    document.title = `tspvol: ${info.title}`;
    $("title").textContent = info.title;
    const [T, nz, ny, nx] = info.shape;
    $("shape").textContent = `${T} steps of ${nx} x ${ny} x ${nz}, brick ${info.brick}, metric ${info.metric}`;
    readUrl();
    fillColormaps();
    bindControls();
    syncControls();
    loadColormap(view.cmap).then(drawColorbar);
    drawOpacity();
    want("full");
    setTimeout(tick, 0);
  }).catch((e) => showError(`cannot load the data set's description: ${e.message || e}`));

  function makeSessionId() {
    const r = (window.crypto && crypto.randomUUID) ? crypto.randomUUID() : `${Math.random()}${Date.now()}`;
    return r.replace(/[^A-Za-z0-9_-]/g, "").slice(0, 64);
  }

  async function checkJson(r) {
    const body = await r.json().catch(() => ({ error: r.statusText }));
    if (!r.ok) throw new Error(body.error || r.statusText);
    return body;
  }

  function readUrl() {
    const q = new URLSearchParams(location.search);
    for (const k of VIEW_KEYS) {
      const v = q.get(k);
      view[k] = v !== null ? v : (info.defaults[k] !== undefined ? info.defaults[k] : "");
    }
    if (!view.op) view.op = info.defaults.op;
    view.t = clampInt(view.t, 0, info.steps - 1, 0);
    if (q.get("fps")) ui.fps = clampInt(q.get("fps"), 1, 60, 10);
    ui.exact = q.get("exact") === "1";
    ui.showError = q.get("err") === "1";
  }

  function clampInt(text, lo, hi, fallback) {
    const n = parseInt(text, 10);
    return Number.isFinite(n) ? Math.min(hi, Math.max(lo, n)) : fallback;
  }

  // ------------------------------------------------------------------------ URL
  let urlTimer = 0;
  function urlQuery() {
    const q = new URLSearchParams();
    for (const k of VIEW_KEYS) if (view[k] !== "" && view[k] !== null && view[k] !== undefined) q.set(k, view[k]);
    q.set("fps", ui.fps);
    if (ui.exact) q.set("exact", "1");
    if (ui.showError) q.set("err", "1");
    // ':' and ',' stay readable in a link
    return q.toString().replace(/%3A/gi, ":").replace(/%2C/gi, ",");
  }
  function updateUrl() {
    if (urlTimer) return;
    urlTimer = setTimeout(() => {
      urlTimer = 0;
      const url = `${location.pathname}?${urlQuery()}`;
      history.replaceState(null, "", url);
      $("link").href = url;
    }, URL_EVERY_MS);
  }

  // ------------------------------------------------------------------------ requests
  function apiQuery(kind) {
    const q = new URLSearchParams();
    for (const k of VIEW_KEYS) if (view[k] !== "" && view[k] !== null && view[k] !== undefined) q.set(k, view[k]);
    if (ui.exact) { q.set("ts", "0"); q.set("tt", "0"); }
    if (kind === "preview") {
      q.set("w", Math.max(8, Math.round(view.w / PREVIEW_FACTOR)));
      q.set("h", Math.max(8, Math.round(view.h / PREVIEW_FACTOR)));
      q.set("preview", "1");
      q.set("ahead", "0");
    } else {
      q.set("ahead", ui.playing ? AHEAD_PLAYING : AHEAD_PAUSED);
    }
    q.set("sid", sid);
    return q;
  }

  function want(kind) {
    wanted = kind;
    updateUrl();
    pump();
  }

  function pump() {
    if (inflight || !wanted) return;
    const kind = wanted;
    wanted = null;
    inflight = true;
    const q = apiQuery(kind);
    fetch(`api/frame?${q}`).then(async (r) => {
      if (!r.ok) {
        const body = await r.json().catch(() => ({ error: r.statusText }));
        throw new Error(body.error || r.statusText);
      }
      const meta = JSON.parse(r.headers.get("X-Tspvol-Frame"));
      const bitmap = await createImageBitmap(await r.blob());
      show(bitmap, meta, q, kind);
    }).catch((e) => {
      showError(e.message || String(e));
      if (ui.playing) setPlaying(false);
    }).finally(() => {
      inflight = false;
      pump();
    });
  }

  function show(bitmap, meta, q, kind) {
    if (canvas.width !== view.w || canvas.height !== view.h) resizeCanvas();
    ctx.imageSmoothingEnabled = true;
    ctx.drawImage(bitmap, 0, 0, canvas.width, canvas.height);
    bitmap.close && bitmap.close();
    hideError();
    framesShown += 1;
    const now = performance.now();
    if (ui.playing && kind === "full") {
      shown.push(now);
      while (shown.length > 2 && now - shown[0] > 2000) shown.shift();
    }
    overlay(meta);
    canvas.dataset.t = meta.t;
    canvas.dataset.cmap = q.get("cmap") || "";
    canvas.dataset.preview = meta.preview ? "1" : "0";
    canvas.dataset.ahead = meta.ahead ? "1" : "0";
    document.body.dataset.frames = String(framesShown);
    window.tspvolViewer = { frames: framesShown, meta, query: q.toString(), sid };
    if (kind === "full" && ui.showError) requestError(q, meta);
  }

  // ------------------------------------------------------------------------ overlay
  function fmt(x, digits = 1) { return Number(x).toFixed(digits); }
  function physicalTime(t) {
    return info.times ? `  time ${Number(Number(info.times[t]).toPrecision(4))}` : "";
  }

  function overlay(m) {
    const tol = m.exact ? "exact" : `ts ${m.spatial_tol} tt ${m.temporal_tol}`;
    $("ov-step").textContent = `step ${m.t} / ${info.steps - 1}${physicalTime(m.t)}  (${tol})`;
    $("ov-cost").textContent = `${fmt(m.ms)} ms  ${m.width} x ${m.height}${m.preview ? " preview" : ""}`;
    $("ov-items").textContent = `items MEAN ${m.items_mean}  DATA ${m.items_data}  skipped ${m.items_skipped}`;
    $("ov-reuse").textContent = `images reused ${m.images_reused}  rendered ${m.images_rendered}  bricks loaded ${m.bricks_loaded}`;
    $("ov-serve").textContent = m.ahead ? `rendered ahead, served in ${fmt(m.wait_ms)} ms` : "";
    // Previews come from a renderer of their own: only full frames change what is reusable.
    if (!m.preview && m.dropped) {
      const n = m.dropped.images;
      notice(`${m.dropped.changed.join(", ")} changed: ` +
        (n > 0 ? `${n} reusable image${n === 1 ? "" : "s"} dropped` : "nothing cached to reuse"));
    }
    if (!ui.showError) $("ov-error").textContent = "";
    $("ov-fps").textContent = ui.playing && shown.length > 2
      ? `playing ${fmt((shown.length - 1) * 1000 / (shown[shown.length - 1] - shown[0]))} fps (asked ${ui.fps})` : "";
  }

  let noticeTimer = 0;
  function notice(text) {
    const el = $("notice");
    el.textContent = text;
    el.hidden = false;
    clearTimeout(noticeTimer);
    noticeTimer = setTimeout(() => { el.hidden = true; }, 2500);
  }

  function showError(text) {
    const el = $("error");
    el.textContent = text;
    el.hidden = false;
  }
  function hideError() { $("error").hidden = true; }

  // The error against the exact frame: computed by the server in the background; one request
  // at a time, for the frame on screen when the previous answer came.
  function requestError(q, meta) {
    if (errorInflight) return;
    if (meta.exact) { $("ov-error").textContent = "exact frame"; return; }
    errorInflight = true;
    const eq = new URLSearchParams(q);
    eq.delete("ahead");
    eq.delete("preview");
    fetch(`api/error?${eq}`).then(checkJson).then((e) => {
      if (!ui.showError) return;
      const psnr = e.psnr_db === null ? "identical" : `PSNR ${fmt(e.psnr_db)} dB`;
      $("ov-error").textContent = `vs exact (step ${e.t}): ${psnr}  RMSE ${Number(e.rmse).toFixed(4)}  max ${Number(e.max_abs).toFixed(3)}`;
    }).catch((err) => { $("ov-error").textContent = `error: ${err.message}`; })
      .finally(() => { errorInflight = false; });
  }

  // ------------------------------------------------------------------------ playback
  function tick() {
    const now = performance.now();
    if (ui.playing && !inflight && !wanted && now >= nextDue) {
      const interval = 1000 / ui.fps;
      nextDue = now - nextDue > interval ? now + interval : nextDue + interval;
      view.t = (Number(view.t) + 1) % info.steps;
      syncTime();
      want("full");
    }
    setTimeout(tick, 4);
  }

  function setPlaying(on) {
    ui.playing = on;
    $("play").textContent = on ? "Pause" : "Play";
    shown.length = 0;
    nextDue = performance.now();
    if (!on) $("ov-fps").textContent = "";
  }

  // ------------------------------------------------------------------------ controls
  function fillColormaps() {
    const sel = $("cmap");
    const names = [...info.colormaps];
    if (!names.includes(view.cmap)) names.push(view.cmap);
    const group = document.createElement("optgroup");
    group.label = "all";
    for (const n of names) sel.append(new Option(n, n));
    for (const n of info.all_colormaps) if (!names.includes(n)) group.append(new Option(n, n));
    sel.append(group);
  }

  function syncTime() {
    $("time").value = view.t;
    $("step-label").textContent = `step ${view.t} / ${info.steps - 1}${physicalTime(view.t)}`;
  }

  function syncControls() {
    $("time").max = info.steps - 1;
    syncTime();
    $("fps").value = ui.fps;
    for (const k of ["ts", "tt"]) { $(k).value = view[k]; $(`${k}-num`).value = view[k]; }
    $("exact").checked = ui.exact;
    $("show-error").checked = ui.showError;
    $("cmap").value = view.cmap;
    $("scale").value = view.scale;
    const [lo, hi] = view.range ? view.range.split(",") : ["", ""];
    $("range-lo").value = lo;
    $("range-hi").value = hi;
    syncCamera();
    $("w").value = view.w;
    $("h").value = view.h;
    $("w").max = info.limits.max_side;
    $("h").max = info.limits.max_side;
    $("size-preset").value = view.w === view.h && ["256", "384", "512", "768", "1024"].includes(String(view.w)) ? String(view.w) : "";
    $("step").value = view.step;
    $("step").min = info.limits.min_step;
    $("shading").checked = view.shading === "1";
    $("hist-log").checked = ui.histLog;
    resizeCanvas();
  }

  function syncCamera() {
    $("az").value = Number(view.az).toFixed(1);
    $("el").value = Number(view.el).toFixed(1);
    $("zoom").value = Number(view.zoom).toFixed(3);
    $("fov").value = view.fov;
  }

  function resizeCanvas() {
    view.w = clampInt(view.w, 8, info.limits.max_side, 384);
    view.h = clampInt(view.h, 8, info.limits.max_side, 384);
    if (canvas.width !== view.w) canvas.width = view.w;
    if (canvas.height !== view.h) canvas.height = view.h;
    $("colorbar").width = view.w;
    $("colorbar-box").style.width = `${view.w}px`;
    document.querySelector("main").style.width = `${Math.max(view.w, 360)}px`;
    drawColorbar();
  }

  function bindControls() {
    $("play").addEventListener("click", () => { setPlaying(!ui.playing); if (!ui.playing) want("full"); });
    document.addEventListener("keydown", (e) => {
      if (e.key === " " && e.target === document.body) { e.preventDefault(); $("play").click(); }
    });
    $("time").addEventListener("input", () => { view.t = Number($("time").value); syncTime(); want("full"); });
    $("fps").addEventListener("change", () => { ui.fps = clampInt($("fps").value, 1, 60, 10); $("fps").value = ui.fps; updateUrl(); });
    for (const k of ["ts", "tt"]) {
      $(k).addEventListener("input", () => { view[k] = $(k).value; $(`${k}-num`).value = view[k]; want("full"); });
      $(`${k}-num`).addEventListener("change", () => { view[k] = $(`${k}-num`).value; $(k).value = view[k]; want("full"); });
    }
    $("exact").addEventListener("change", () => { ui.exact = $("exact").checked; want("full"); });
    $("show-error").addEventListener("change", () => {
      ui.showError = $("show-error").checked;
      $("ov-error").textContent = "";
      want("full");
    });
    $("cmap").addEventListener("change", () => {
      view.cmap = $("cmap").value;
      loadColormap(view.cmap).then(() => { drawColorbar(); drawOpacity(); });
      want("full");
    });
    $("scale").addEventListener("change", () => { view.scale = $("scale").value; drawColorbar(); want("full"); });
    for (const id of ["range-lo", "range-hi"]) {
      $(id).addEventListener("change", () => {
        const lo = $("range-lo").value, hi = $("range-hi").value;
        view.range = lo !== "" && hi !== "" ? `${lo},${hi}` : "";
        drawColorbar(); drawOpacity(); want("full");
      });
    }
    $("hist-log").addEventListener("change", () => { ui.histLog = $("hist-log").checked; drawOpacity(); });
    $("alpha-max").addEventListener("change", () => {
      const v = Number($("alpha-max").value);
      if (v > 0) { ui.alphaMax = v; drawOpacity(); }
    });
    $("op-reset").addEventListener("click", () => { view.op = info.defaults.op; ui.alphaMax = null; drawOpacity(); want("full"); });
    for (const k of ["az", "el", "zoom", "fov"]) {
      $(k).addEventListener("change", () => { view[k] = $(k).value; want("full"); });
    }
    $("cam-reset").addEventListener("click", () => {
      for (const k of ["az", "el", "zoom", "fov"]) view[k] = info.defaults[k] !== undefined ? info.defaults[k] : "";
      syncCamera(); want("full");
    });
    $("size-preset").addEventListener("change", () => {
      const s = $("size-preset").value;
      if (s) { view.w = Number(s); view.h = Number(s); $("w").value = s; $("h").value = s; resizeCanvas(); want("full"); }
    });
    for (const k of ["w", "h"]) {
      $(k).addEventListener("change", () => { view[k] = $(k).value; $("size-preset").value = ""; resizeCanvas(); $(k).value = view[k]; want("full"); });
    }
    $("step").addEventListener("change", () => { view.step = $("step").value; want("full"); });
    $("shading").addEventListener("change", () => { view.shading = $("shading").checked ? "1" : "0"; want("full"); });
    bindOrbit();
    bindOpacityEditor();
  }

  // Orbit by dragging (reduced resolution while the pointer moves), zoom by the wheel.
  function bindOrbit() {
    let drag = null;
    canvas.addEventListener("pointerdown", (e) => {
      drag = { x: e.clientX, y: e.clientY, az: Number(view.az), el: Number(view.el) };
      canvas.setPointerCapture(e.pointerId);
      canvas.classList.add("dragging");
    });
    canvas.addEventListener("pointermove", (e) => {
      if (!drag) return;
      view.az = (drag.az - (e.clientX - drag.x) * 0.4).toFixed(2);
      view.el = Math.max(-89.5, Math.min(89.5, drag.el + (e.clientY - drag.y) * 0.4)).toFixed(2);
      syncCamera();
      want("preview");
      refineSoon();
    });
    const end = () => {
      if (!drag) return;
      drag = null;
      canvas.classList.remove("dragging");
      clearTimeout(refineTimer);
      want("full");
    };
    canvas.addEventListener("pointerup", end);
    canvas.addEventListener("pointercancel", end);
    canvas.addEventListener("wheel", (e) => {
      e.preventDefault();
      const z = Number(view.zoom) * Math.exp(-e.deltaY * 0.0015);
      view.zoom = Math.max(0.05, Math.min(100, z)).toPrecision(4);
      syncCamera();
      want("preview");
      refineSoon();
    }, { passive: false });
  }

  // Full resolution once the camera (or the opacity curve) has been still for a moment, even
  // while the button is held.
  function refineSoon() {
    clearTimeout(refineTimer);
    refineTimer = setTimeout(() => want("full"), REFINE_DELAY_MS);
  }

  // ------------------------------------------------------------------------ colour bar
  function loadColormap(name) {
    if (colormaps.has(name)) return Promise.resolve(colormaps.get(name));
    return fetch(`api/colormap?name=${encodeURIComponent(name)}&n=128`).then(checkJson).then((c) => {
      colormaps.set(name, c.colors);
      return c.colors;
    }).catch((e) => { showError(e.message); return null; });
  }

  function colourRange() {
    if (view.range) {
      const [lo, hi] = view.range.split(",").map(Number);
      if (Number.isFinite(lo) && Number.isFinite(hi) && hi > lo) return [lo, hi];
    }
    return info.value_range;
  }

  function drawColorbar() {
    const colors = colormaps.get(view.cmap);
    const bar = $("colorbar");
    const c = bar.getContext("2d");
    if (!colors) return;
    const g = c.createLinearGradient(0, 0, bar.width, 0);
    colors.forEach((col, i) => g.addColorStop(i / (colors.length - 1), col));
    c.fillStyle = g;
    c.fillRect(0, 0, bar.width, bar.height);
    const [lo, hi] = colourRange();
    const ticks = $("colorbar-ticks");
    ticks.textContent = "";
    const log = view.scale === "log" && lo > 0;
    for (let i = 0; i <= 4; i++) {
      const u = i / 4;
      const v = log ? lo * Math.pow(hi / lo, u) : lo + (hi - lo) * u;
      const s = document.createElement("span");
      s.style.left = `${u * 100}%`;
      s.textContent = Number(v).toPrecision(3);
      ticks.append(s);
    }
  }

  // ------------------------------------------------------------------------ opacity editor
  const editor = $("opacity");
  const ectx = editor.getContext("2d");
  const STRIP = 10;   // colour strip at the bottom of the editor, in pixels

  function points() {
    return view.op.split(",").map((p) => p.split(":").map(Number)).filter((p) => p.length === 2 && p.every(Number.isFinite));
  }
  function setPoints(pts) {
    view.op = pts.map(([v, a]) => `${Number(v.toPrecision(6))}:${Number(a.toPrecision(5))}`).join(",");
  }
  function domain() {
    let [lo, hi] = info.value_range;
    const [clo, chi] = colourRange();
    lo = Math.min(lo, clo); hi = Math.max(hi, chi);
    for (const [v] of points()) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
    if (!(hi > lo)) hi = lo + 1;
    return [lo, hi];
  }
  function alphaTop() {
    if (ui.alphaMax) return ui.alphaMax;
    const top = Math.max(1e-6, ...points().map((p) => p[1]));
    ui.alphaMax = Number((top * 1.5).toPrecision(2));
    return ui.alphaMax;
  }
  const plotH = () => editor.height - STRIP;
  const toX = (v, [lo, hi]) => ((v - lo) / (hi - lo)) * editor.width;
  const toY = (a) => plotH() - (a / alphaTop()) * (plotH() - 4);
  const fromX = (x, [lo, hi]) => lo + (x / editor.width) * (hi - lo);
  const fromY = (y) => Math.max(0, Math.min(alphaTop(), ((plotH() - y) / (plotH() - 4)) * alphaTop()));

  function drawOpacity() {
    const W = editor.width, H = editor.height, dom = domain();
    ectx.clearRect(0, 0, W, H);
    // the histogram
    const { edges, counts } = info.histogram;
    const f = ui.histLog ? (c) => Math.log1p(c) : (c) => c;
    const peak = Math.max(1e-9, ...counts.map(f));
    ectx.fillStyle = "#3a4150";
    counts.forEach((c, i) => {
      const x0 = toX(edges[i], dom), x1 = toX(edges[i + 1], dom);
      const h = (f(c) / peak) * (plotH() - 4);
      ectx.fillRect(x0, plotH() - h, Math.max(1, x1 - x0 - 0.5), h);
    });
    // the colour strip over the colour range
    const colors = colormaps.get(view.cmap);
    if (colors) {
      const [clo, chi] = colourRange();
      const g = ectx.createLinearGradient(toX(clo, dom), 0, toX(chi, dom), 0);
      colors.forEach((col, i) => g.addColorStop(i / (colors.length - 1), col));
      ectx.fillStyle = g;
      ectx.fillRect(0, plotH(), W, STRIP);
    }
    // the opacity curve, clamped beyond the end points
    const pts = points();
    ectx.strokeStyle = "#f5f5f5";
    ectx.lineWidth = 1.5;
    ectx.beginPath();
    ectx.moveTo(0, toY(pts[0][1]));
    for (const [v, a] of pts) ectx.lineTo(toX(v, dom), toY(a));
    ectx.lineTo(W, toY(pts[pts.length - 1][1]));
    ectx.stroke();
    ectx.fillStyle = "#6cb4ff";
    for (const [v, a] of pts) {
      ectx.beginPath();
      ectx.arc(toX(v, dom), toY(a), 4, 0, 2 * Math.PI);
      ectx.fill();
    }
    ectx.fillStyle = "#9097a3";
    ectx.font = "10px sans-serif";
    ectx.fillText(`alpha ${alphaTop()}`, 4, 11);
    $("alpha-max").value = alphaTop();
  }

  function bindOpacityEditor() {
    let dragIndex = -1, dragDomain = null;
    const pos = (e) => {
      const r = editor.getBoundingClientRect();
      return [(e.clientX - r.left) * (editor.width / r.width), (e.clientY - r.top) * (editor.height / r.height)];
    };
    const nearest = (x, y, dom) => {
      let best = -1, bestD = 8;
      points().forEach(([v, a], i) => {
        const d = Math.hypot(toX(v, dom) - x, toY(a) - y);
        if (d < bestD) { best = i; bestD = d; }
      });
      return best;
    };
    editor.addEventListener("pointerdown", (e) => {
      if (e.button !== 0) return;
      const [x, y] = pos(e);
      dragDomain = domain();
      dragIndex = nearest(x, y, dragDomain);
      if (dragIndex >= 0) editor.setPointerCapture(e.pointerId);
    });
    editor.addEventListener("pointermove", (e) => {
      if (dragIndex < 0) return;
      const [x, y] = pos(e);
      const pts = points();
      const lo = dragIndex > 0 ? pts[dragIndex - 1][0] : -Infinity;
      const hi = dragIndex < pts.length - 1 ? pts[dragIndex + 1][0] : Infinity;
      pts[dragIndex] = [Math.min(hi, Math.max(lo, fromX(x, dragDomain))), fromY(y)];
      setPoints(pts);
      drawOpacity();
      want("preview");
      refineSoon();
    });
    const end = () => { if (dragIndex >= 0) { dragIndex = -1; clearTimeout(refineTimer); want("full"); } };
    editor.addEventListener("pointerup", end);
    editor.addEventListener("pointercancel", end);
    editor.addEventListener("dblclick", (e) => {
      const [x, y] = pos(e);
      const dom = domain();
      const pts = points();
      const v = fromX(x, dom);
      let i = pts.findIndex((p) => p[0] > v);
      if (i < 0) i = pts.length;
      pts.splice(i, 0, [v, fromY(y)]);
      setPoints(pts);
      drawOpacity();
      want("full");
    });
    editor.addEventListener("contextmenu", (e) => {
      e.preventDefault();
      const [x, y] = pos(e);
      const i = nearest(x, y, domain());
      const pts = points();
      if (i >= 0 && pts.length > 1) {
        pts.splice(i, 1);
        setPoints(pts);
        drawOpacity();
        want("full");
      }
    });
  }
})();
