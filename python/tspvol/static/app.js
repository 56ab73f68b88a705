// The tspvol viewer page: asks the server for frames of the current view and shows them.
//
// Every frame request carries the whole view, so the server never depends on what this page
// asked before; the page's session id only selects the renderer (and cache) kept for it.
// The view lives in the page's URL (history.replaceState), so a link reopens the same view.
// Frames are rendered at the size of the stage (the space the window leaves for the image), up
// to the server's largest side and its sample budget.
"use strict";

(() => {
  const $ = (id) => document.getElementById(id);
  // The parameters of a view, as the server names them; w and h follow the window.
  const VIEW_KEYS = ["t", "psnr", "ms", "ts", "tt", "err", "az", "el", "zoom", "fov", "cmap", "op", "range", "scale", "w", "h", "step", "shading", "mode", "bg"];
  const URL_KEYS = VIEW_KEYS.filter((k) => k !== "w" && k !== "h");
  const PREVIEW_FACTOR = 2;        // while dragging, frames come at 1/2 resolution
  const AHEAD_PLAYING = 4;         // steps rendered ahead while playing
  const AHEAD_PAUSED = 1;
  const REFINE_DELAY_MS = 180;     // full resolution once the wheel has been still this long
  const RESIZE_DELAY_MS = 120;     // a new frame size once the window has been still this long
  const URL_EVERY_MS = 250;        // browsers throttle history updates
  const SLICE_EVERY_MS = 300;      // while playing, the slice follows at most this often
  const FIT_MARGIN = 0.97;         // frames downscaled to fit the sample budget keep this margin
  const AXES = ["x", "y", "z"];

  const sid = makeSessionId();
  let info = null;
  const view = {};
  const ui = { playing: false, fps: 10, exact: false, guides: true, histLog: true, alphaMax: null,
               sliceAxis: "z", sliceIndex: null, sliceShow: true };
  const colormaps = new Map();     // name -> ["#rrggbb", ...]

  // Frame requests: one in flight; later wishes collapse into the latest one.
  let inflight = false;
  let wanted = null;               // null, "full" or "preview"
  let retryTimer = 0;              // set while the server asked us to wait (503)
  let nextDue = 0;
  const shown = [];                // display times while playing, for the achieved fps
  let framesShown = 0;
  let refineTimer = 0;
  // The largest fraction of the stage's size whose frames fit the sample budget.
  let fitScale = 1;
  // The error of the frame on screen against the exact frame, measured one at a time.
  let errorInflight = false;
  let errorWanted = null;          // the query of the latest frame not measured yet
  let lastMeta = null;
  let lastKey = "";                // the frame on screen, as its error request names it

  const canvas = $("frame");
  const ctx = canvas.getContext("2d", { willReadFrequently: true });
  const stage = $("stage");
  const guides = $("guides");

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
    fitStage();
    loadColormap(view.cmap).then(() => { drawColorbar(); drawOpacity(); });
    drawOpacity();
    drawGuides();
    new ResizeObserver(onResize).observe(stage);
    window.addEventListener("pagehide", () => navigator.sendBeacon && navigator.sendBeacon(`api/close?sid=${sid}`));
    want("full");
    wantSlice();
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
    // Opacity points without a range keep the server's rule (the data's range), not ours.
    if (q.get("op") !== null && q.get("range") === null) view.range = "";
    if (!view.op) view.op = info.defaults.op;
    view.t = clampInt(view.t, 0, info.steps - 1, 0);
    // The quality control first: exact until the user asks for less, unless tolerances were given.
    if (view.psnr === "" && Number(view.ts) === 0 && Number(view.tt) === 0 && info.targets) view.psnr = "inf";
    if (q.get("fps")) ui.fps = clampInt(q.get("fps"), 1, 60, 10);
    ui.exact = q.get("exact") === "1";
    ui.guides = q.get("box") !== "0";
    if (AXES.includes(q.get("sa"))) ui.sliceAxis = q.get("sa");
    if (q.get("si") !== null) ui.sliceIndex = Number(q.get("si"));
    ui.sliceShow = q.get("so") !== "0";
  }

  function clampInt(text, lo, hi, fallback) {
    const n = parseInt(text, 10);
    return Number.isFinite(n) ? Math.min(hi, Math.max(lo, n)) : fallback;
  }

  // ------------------------------------------------------------------------ URL
  let urlTimer = 0;
  function urlQuery() {
    const q = new URLSearchParams();
    for (const k of URL_KEYS) if (view[k] !== "" && view[k] !== null && view[k] !== undefined) q.set(k, view[k]);
    q.set("fps", ui.fps);
    if (ui.exact) q.set("exact", "1");
    if (!ui.guides) q.set("box", "0");
    q.set("sa", ui.sliceAxis);
    q.set("si", sliceIndex());
    if (!ui.sliceShow) q.set("so", "0");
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

  // ------------------------------------------------------------------------ frame size
  // The stage's size in CSS pixels (the frame's aspect), and the size frames are asked at.
  let stageW = 0, stageH = 0;
  function fitStage() {
    const r = stage.getBoundingClientRect();
    stageW = Math.max(8, Math.round(r.width));
    stageH = Math.max(8, Math.round(r.height));
    const side = info.limits.max_side;
    const scale = Math.min(1, side / stageW, side / stageH, fitScale);
    view.w = String(Math.max(8, Math.floor(stageW * scale)));
    view.h = String(Math.max(8, Math.floor(stageH * scale)));
    const dpr = window.devicePixelRatio || 1;
    guides.width = Math.round(stageW * dpr);
    guides.height = Math.round(stageH * dpr);
    const bar = $("colorbar");
    bar.width = Math.max(8, Math.round(bar.getBoundingClientRect().width));
    drawColorbar();
  }

  let resizeTimer = 0;
  function onResize() {
    const r = stage.getBoundingClientRect();
    if (Math.round(r.width) === stageW && Math.round(r.height) === stageH) return;
    fitScale = 1;
    fitStage();
    drawGuides();
    clearTimeout(resizeTimer);
    resizeTimer = setTimeout(() => want("full"), RESIZE_DELAY_MS);
  }

  // ------------------------------------------------------------------------ requests
  function apiQuery(kind) {
    const q = new URLSearchParams();
    for (const k of VIEW_KEYS) if (view[k] !== "" && view[k] !== null && view[k] !== undefined) q.set(k, view[k]);
    if (ui.exact) { q.set("ts", "0"); q.set("tt", "0"); if (q.has("psnr")) q.set("psnr", "inf"); }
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
    if (kind === "full" || wanted !== "full") wanted = kind;
    updateUrl();
    pump();
  }

  function pump() {
    if (inflight || !wanted || retryTimer) return;
    const kind = wanted;
    wanted = null;
    inflight = true;
    const q = apiQuery(kind);
    fetch(`api/frame?${q}`).then(async (r) => {
      if (r.status === 503) return busy(r, kind);
      if (r.status === 413) return refit(r, kind, q);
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

  // Every session is in use: wait as long as the server says, then ask again.
  async function busy(r, kind) {
    const body = await r.json().catch(() => ({}));
    const seconds = Math.max(1, Number(r.headers.get("Retry-After")) || 1);
    notice(`server busy: ${body.error || "every session is in use"}; retrying in ${seconds} s`, seconds * 1000 + 500);
    if (!wanted) wanted = kind;
    retryTimer = setTimeout(() => { retryTimer = 0; pump(); }, seconds * 1000);
  }

  // The frame would take more samples than the server allows: ask for a smaller one, drawn
  // over the whole stage.
  async function refit(r, kind, q) {
    const body = await r.json().catch(() => ({}));
    const asked = Number(q.get("w")) / stageW;
    const scale = asked * Math.sqrt(body.max_samples / body.samples) * FIT_MARGIN;
    if (!(scale > 0) || stageW * scale < 8 || stageH * scale < 8) throw new Error(body.error || "frame too expensive");
    fitScale = Math.min(fitScale, scale);
    fitStage();
    if (!wanted) wanted = kind;
  }

  function show(bitmap, meta, q, kind) {
    if (canvas.width !== meta.width) canvas.width = meta.width;
    if (canvas.height !== meta.height) canvas.height = meta.height;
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
    // Frames may be as large as the budget allows: grow back when there is room.
    if (kind === "full" && meta.samples_estimate > 0) {
      const used = meta.width / stageW;
      const room = used * Math.sqrt(meta.max_samples / meta.samples_estimate) * FIT_MARGIN;
      if (room > fitScale * 1.05 && fitScale < 1) { fitScale = Math.min(1, room); fitStage(); }
    }
    lastMeta = meta;
    lastKey = errorKey(q);
    overlay(meta);
    placeTriad();
    canvas.dataset.t = meta.t;
    canvas.dataset.cmap = q.get("cmap") || "";
    canvas.dataset.mode = meta.mode;
    canvas.dataset.preview = meta.preview ? "1" : "0";
    canvas.dataset.ahead = meta.ahead ? "1" : "0";
    document.body.dataset.frames = String(framesShown);
    window.tspvolViewer = { frames: framesShown, meta, query: q.toString(), sid, project, cameraBasis,
                            stage: [stageW, stageH], slice: window.tspvolViewer && window.tspvolViewer.slice };
    if (kind === "full") measureError(q, meta);
  }

  // ------------------------------------------------------------------------ overlay
  function fmt(x, digits = 1) { return Number(x).toFixed(digits); }
  function physicalTime(t) {
    return info.times ? `  time ${Number(Number(info.times[t]).toPrecision(4))}` : "";
  }
  const toleranceOn = (m) => !m.exact;

  function overlay(m) {
    stepLabel(m, lastKey);
    const downscaled = fitScale < 1 && !m.preview;
    $("ov-cost").textContent = `${fmt(m.ms)} ms  ${m.width} x ${m.height}${m.preview ? " preview" : ""}` +
      (downscaled ? " (downscaled to the sample budget)" : "") + (m.mode === "mip" ? "  MIP" : "");
    $("ov-items").textContent = `items MEAN ${m.items_mean}  DATA ${m.items_data}  skipped ${m.items_skipped}`;
    $("ov-reuse").textContent = `images reused ${m.images_reused}  rendered ${m.images_rendered}  bricks loaded ${m.bricks_loaded}`;
    $("ov-serve").textContent = m.ahead ? `rendered ahead, served in ${fmt(m.wait_ms)} ms` : "";
    // Previews come from a renderer of their own: only full frames change what is reusable.
    if (!m.preview && m.dropped) {
      const n = m.dropped.images;
      notice(`${m.dropped.changed.join(", ")} changed: ` +
        (n > 0 ? `${n} reusable image${n === 1 ? "" : "s"} dropped` : "nothing cached to reuse"));
    }
    if (!toleranceOn(m)) { $("ov-error").textContent = ""; $("ov-error").classList.remove("warn"); }
    $("ov-fps").textContent = ui.playing && shown.length > 2
      ? `playing ${fmt((shown.length - 1) * 1000 / (shown[shown.length - 1] - shown[0]))} fps (asked ${ui.fps})` : "";
  }

  // The step and, when a tolerance is on, how far the frame may be from the exact one.
  let measured = null;             // the latest error answer
  // The predicted PSNR of a frame, and the measured one once known.
  function qualityText(m, e) {
    const predicted = m.predicted_psnr === null || m.predicted_psnr === undefined ? null : Number(m.predicted_psnr);
    const shown = predicted === null ? "" : (Number.isFinite(predicted) ? `predicted ${fmt(predicted)} dB` : "");
    const got = e ? (e.psnr_db === null ? "measured: identical to exact" : `measured ${fmt(e.psnr_db)} dB`) : "measuring";
    return [shown, got].filter(Boolean).join(" · ");
  }

  function stepLabel(m, key) {
    const el = $("ov-step");
    el.textContent = `step ${m.t} / ${info.steps - 1}${physicalTime(m.t)}  `;
    const tol = document.createElement("span");
    const e = measured && measured.key === key ? measured : null;
    if (!toleranceOn(m)) {
      tol.textContent = m.psnr !== null && m.psnr !== undefined && !m.targets && Number.isFinite(Number(m.psnr))
        ? "exact (this store has no value summaries for a PSNR target: rebuild it)" : "exact";
    } else if (m.psnr !== null && m.psnr !== undefined) {
      tol.className = "warn";
      const target = m.drag_ms ? `within ${fmt(m.drag_ms, 0)} ms` : `target ${fmt(m.psnr, 0)} dB`;
      tol.textContent = `${target}: ${qualityText(m, m.preview ? null : e)}`;
    } else {
      tol.className = "warn";
      const ts = Number(m.spatial_tol) > 0 ? `ts ${m.spatial_tol} ` : "";
      const tt = Number(m.temporal_tol) > 0 ? `tt ${m.temporal_tol} ` : "";
      const colour = m.error === "colour" ? "(colour) " : "";
      tol.textContent = `${ts}${tt}${colour}${qualityText(m, e)}`;
    }
    el.append(tol);
    $("quality-figures").textContent = toleranceOn(m) && !m.preview ? qualityText(m, e) : "";
  }

  // The triad goes to the right-hand corner where the frame shows less of the volume.
  function placeTriad() {
    const box = $("triad");
    const side = box.offsetWidth + 6;
    const sx = canvas.width / stageW, sy = canvas.height / stageH;
    const w = Math.max(1, Math.round(side * sx)), h = Math.max(1, Math.round(side * sy));
    const lit = (y) => {
      const d = ctx.getImageData(canvas.width - w, y, w, h).data;
      let n = 0;
      for (let i = 0; i < d.length; i += 4) if (Math.max(d[i], d[i + 1], d[i + 2]) > 24) n++;
      return n;
    };
    const bottom = lit(canvas.height - h), top = lit(0);
    box.classList.toggle("top", top < bottom);
  }

  let noticeTimer = 0;
  function notice(text, ms = 2500) {
    const el = $("notice");
    el.textContent = text;
    el.hidden = false;
    clearTimeout(noticeTimer);
    noticeTimer = setTimeout(() => { el.hidden = true; }, ms);
  }

  function showError(text) {
    const el = $("error");
    el.textContent = text;
    el.hidden = false;
  }
  function hideError() { $("error").hidden = true; }

  // The error against the exact frame, whenever a tolerance is on: computed by the server in
  // the background, one request at a time, always for the latest frame shown.
  const errorKey = (q) => { const k = new URLSearchParams(q); k.delete("ahead"); k.delete("preview"); return k.toString(); };
  function measureError(q, meta) {
    if (!toleranceOn(meta)) return;
    errorWanted = q;
    if (errorInflight) return;
    const key = errorKey(errorWanted);
    errorWanted = null;
    errorInflight = true;
    $("ov-error").classList.add("warn");
    fetch(`api/error?${key}`).then(checkJson).then((e) => {
      measured = { ...e, key };
      const psnr = e.psnr_db === null ? "identical" : `PSNR ${fmt(e.psnr_db)} dB`;
      $("ov-error").textContent = `vs exact (step ${e.t}): ${psnr}  RMSE ${Number(e.rmse).toFixed(4)}  max ${Number(e.max_abs).toFixed(3)}`;
      if (lastMeta && toleranceOn(lastMeta)) stepLabel(lastMeta, lastKey);
    }).catch((err) => { $("ov-error").textContent = `error not measured: ${err.message}`; })
      .finally(() => {
        errorInflight = false;
        if (errorWanted) measureError(errorWanted, lastMeta);
      });
  }

  // ------------------------------------------------------------------------ playback
  function tick() {
    const now = performance.now();
    if (ui.playing && !inflight && !wanted && !retryTimer && now >= nextDue) {
      const interval = 1000 / ui.fps;
      nextDue = now - nextDue > interval ? now + interval : nextDue + interval;
      view.t = (Number(view.t) + 1) % info.steps;
      syncTime();
      want("full");
      wantSlice();
    }
    setTimeout(tick, 4);
  }

  function setPlaying(on) {
    ui.playing = on;
    $("play").textContent = on ? "Pause" : "Play";
    shown.length = 0;
    nextDue = performance.now();
    if (!on) { $("ov-fps").textContent = ""; wantSlice(); }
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

  function syncRange() {
    const [lo, hi] = view.range ? view.range.split(",") : ["", ""];
    $("range-lo").value = lo;
    $("range-hi").value = hi;
  }

  function syncControls() {
    $("time").max = info.steps - 1;
    syncTime();
    $("fps").value = ui.fps;
    for (const k of ["ts", "tt"]) { $(k).value = view[k]; $(`${k}-num`).value = view[k]; }
    syncQuality();
    $("exact").checked = ui.exact;
    $("cmap").value = view.cmap;
    $("scale").value = view.scale;
    $("mode").value = view.mode;
    syncRange();
    syncCamera();
    $("step").value = view.step;
    $("step").min = info.limits.min_step;
    $("step").max = info.limits.max_step;
    $("shading").checked = view.shading === "1";
    $("hist-log").checked = ui.histLog;
    $("guides-show").checked = ui.guides;
    $("slice-axis").value = ui.sliceAxis;
    $("slice-show").checked = ui.sliceShow;
    syncSlice();
  }

  // The quality slider: 20 to 60 dB, its right end (61) the exact frame; empty when the
  // tolerances decide.
  function syncQuality() {
    const exact = view.psnr === "inf";
    $("psnr").disabled = !info.targets;
    $("err").disabled = !info.targets;
    $("psnr").value = exact || view.psnr === "" ? 61 : Number(view.psnr);
    $("psnr-num").textContent = !info.targets ? info.targets_missing : view.psnr === "" ? "tolerances"
      : exact ? "exact" : `${view.psnr} dB`;
    $("drag-ms").value = view.ms;
    $("err").value = info.targets ? view.err || "data" : "data";
  }

  function syncCamera() {
    $("az").value = Number(view.az).toFixed(1);
    $("el").value = Number(view.el).toFixed(1);
    $("zoom").value = Number(view.zoom).toFixed(3);
    $("fov").value = view.fov;
    drawGuides();
  }

  // The colour range and opacity chosen from the data's values, for the current scale.
  function auto() {
    const chosen = info.auto[view.scale] || info.auto.linear;
    if (!info.auto[view.scale]) { view.scale = "linear"; $("scale").value = "linear"; }
    view.op = chosen.op;
    view.range = chosen.range;
    ui.alphaMax = null;
    syncRange();
    drawColorbar(); drawOpacity(); want("full"); wantSlice();
  }

  function bindControls() {
    $("play").addEventListener("click", () => { setPlaying(!ui.playing); if (!ui.playing) want("full"); });
    document.addEventListener("keydown", (e) => {
      if (e.key === " " && e.target === document.body) { e.preventDefault(); $("play").click(); }
    });
    $("time").addEventListener("input", () => { view.t = Number($("time").value); syncTime(); want("full"); wantSlice(); });
    $("fps").addEventListener("change", () => { ui.fps = clampInt($("fps").value, 1, 60, 10); $("fps").value = ui.fps; updateUrl(); });
    for (const k of ["ts", "tt"]) {
      // A tolerance turns the quality target off: the two do not mix.
      const set = (v) => { view[k] = v; view.psnr = ""; $(k).value = v; $(`${k}-num`).value = v; syncQuality(); want("full"); };
      $(k).addEventListener("input", () => set($(k).value));
      $(`${k}-num`).addEventListener("change", () => set($(`${k}-num`).value));
    }
    $("psnr").addEventListener("input", () => {
      const v = Number($("psnr").value);
      view.psnr = v >= 61 ? "inf" : String(v);
      view.ts = "0"; view.tt = "0";
      for (const k of ["ts", "tt"]) { $(k).value = 0; $(`${k}-num`).value = 0; }
      syncQuality(); want("full");
    });
    $("drag-ms").addEventListener("change", () => {
      const v = Number($("drag-ms").value);
      view.ms = v >= 1 && v <= 10000 ? String(v) : view.ms;
      syncQuality();
    });
    $("err").addEventListener("change", () => { view.err = $("err").value; want("full"); });
    $("exact").addEventListener("change", () => { ui.exact = $("exact").checked; want("full"); });
    $("cmap").addEventListener("change", () => {
      view.cmap = $("cmap").value;
      loadColormap(view.cmap).then(() => { drawColorbar(); drawOpacity(); });
      want("full"); wantSlice();
    });
    $("scale").addEventListener("change", () => {
      view.scale = $("scale").value;
      const [lo] = colourRange();
      // A log scale needs a range above 0: take the automatic one when the current one is not.
      if (view.scale === "log" && !(lo > 0) && info.auto.log) { view.range = info.auto.log.range; syncRange(); }
      drawColorbar(); drawOpacity(); want("full"); wantSlice();
    });
    $("mode").addEventListener("change", () => { view.mode = $("mode").value; want("full"); });
    for (const id of ["range-lo", "range-hi"]) {
      $(id).addEventListener("change", () => {
        const lo = $("range-lo").value, hi = $("range-hi").value;
        view.range = lo !== "" && hi !== "" ? `${lo},${hi}` : "";
        drawColorbar(); drawOpacity(); want("full"); wantSlice();
      });
    }
    $("hist-log").addEventListener("change", () => { ui.histLog = $("hist-log").checked; drawOpacity(); });
    $("alpha-max").addEventListener("change", () => {
      const v = Number($("alpha-max").value);
      if (v > 0) { ui.alphaMax = v; drawOpacity(); }
    });
    $("auto").addEventListener("click", auto);
    for (const k of ["az", "el", "zoom", "fov"]) {
      $(k).addEventListener("change", () => { view[k] = $(k).value; drawGuides(); want("full"); });
    }
    $("cam-reset").addEventListener("click", () => {
      for (const k of ["az", "el", "zoom", "fov"]) view[k] = info.defaults[k] !== undefined ? info.defaults[k] : "";
      syncCamera(); want("full");
    });
    $("guides-show").addEventListener("change", () => { ui.guides = $("guides-show").checked; drawGuides(); updateUrl(); });
    $("step").addEventListener("change", () => { view.step = $("step").value; want("full"); });
    $("shading").addEventListener("change", () => { view.shading = $("shading").checked ? "1" : "0"; want("full"); });
    $("slice-axis").addEventListener("change", () => { ui.sliceAxis = $("slice-axis").value; ui.sliceIndex = null; syncSlice(); wantSlice(); });
    $("slice-index").addEventListener("input", () => { ui.sliceIndex = Number($("slice-index").value); syncSlice(); wantSlice(); });
    $("slice-index-num").addEventListener("change", () => { ui.sliceIndex = Number($("slice-index-num").value); syncSlice(); wantSlice(); });
    $("slice-show").addEventListener("change", () => { ui.sliceShow = $("slice-show").checked; drawGuides(); updateUrl(); });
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

  // ------------------------------------------------------------------------ camera geometry
  // Camera.orbit's convention: the eye lies in direction (cos el sin az, sin el, cos el cos az)
  // from the box's centre, up +y (+z looking straight down or up), image x = forward x up;
  // orthographic view height = diagonal / zoom; perspective: the eye at r / sin(fov / 2) / zoom,
  // r = half the diagonal, fov vertical.
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const unit = (a) => { const n = Math.hypot(...a); return a.map((v) => v / n); };
  const rad = (d) => (Number(d) * Math.PI) / 180;

  function cameraBasis() {
    const az = rad(view.az), el = rad(view.el), zoom = Number(view.zoom);
    const fov = view.fov !== "" && view.fov !== null && view.fov !== undefined ? Number(view.fov) : null;
    const [lo, hi] = info.bounds;
    const centre = [0, 1, 2].map((a) => (lo[a] + hi[a]) / 2);
    const dir = [Math.cos(el) * Math.sin(az), Math.sin(el), Math.cos(el) * Math.cos(az)];
    const distance = fov === null ? info.diagonal : (0.5 * info.diagonal) / Math.sin(rad(fov) / 2) / zoom;
    const eye = centre.map((c, a) => c + distance * dir[a]);
    const upHint = Math.abs(Math.cos(el)) < 1e-9 ? [0, 0, 1] : [0, 1, 0];
    const forward = dir.map((v) => -v);
    const right = unit(cross(forward, upHint));
    const up = cross(right, forward);
    const half = fov === null ? 0.5 * info.diagonal / zoom : Math.tan(rad(fov) / 2);
    return { eye, forward, right, up, half, perspective: fov !== null, centre, dir };
  }

  // A world point's position on a W x H image, in pixels (pixel x covers [x, x + 1]); null
  // behind a perspective eye.
  function project(p, W, H, basis = cameraBasis()) {
    const rel = p.map((v, a) => v - basis.eye[a]);
    let sx = dot(rel, basis.right), sy = dot(rel, basis.up);
    if (basis.perspective) {
      const z = dot(rel, basis.forward);
      if (z <= 1e-9) return null;
      sx /= z; sy /= z;
    }
    const halfY = basis.half, halfX = basis.half * (W / H);
    return [(sx / halfX + 1) * (W / 2), (1 - sy / halfY) * (H / 2)];
  }

  function corner(i) {
    const [lo, hi] = info.bounds;
    return [0, 1, 2].map((a) => ((i >> a) & 1 ? hi[a] : lo[a]));
  }

  // The grid's box (edges behind the volume dashed), the slice's plane and the axes triad.
  function drawGuides() {
    if (!info) return;
    const g = guides.getContext("2d");
    const dpr = guides.width / Math.max(1, stageW);
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.clearRect(0, 0, stageW, stageH);
    const basis = cameraBasis();
    drawTriad(basis);
    if (!ui.guides) return;
    // A face is in front when the eye is on its outer side.
    const [lo, hi] = info.bounds;
    const front = (axis, side) => {
      const n = side ? 1 : -1;
      if (!basis.perspective) return n * basis.dir[axis] > 1e-9;
      const face = side ? hi[axis] : lo[axis];
      return n * (basis.eye[axis] - face) > 0;
    };
    g.lineWidth = 1;
    for (let i = 0; i < 8; i++) {
      for (let axis = 0; axis < 3; axis++) {
        if ((i >> axis) & 1) continue;
        const j = i | (1 << axis);
        const a = project(corner(i), stageW, stageH, basis), b = project(corner(j), stageW, stageH, basis);
        if (!a || !b) continue;
        const others = [0, 1, 2].filter((k) => k !== axis);
        const visible = others.some((k) => front(k, (i >> k) & 1));
        g.setLineDash(visible ? [] : [4, 4]);
        g.strokeStyle = visible ? "rgba(255, 255, 255, 0.55)" : "rgba(255, 255, 255, 0.25)";
        g.beginPath(); g.moveTo(a[0], a[1]); g.lineTo(b[0], b[1]); g.stroke();
      }
    }
    g.setLineDash([]);
    if (ui.sliceShow) {
      const s = slicePlane();
      const pts = s.map((p) => project(p, stageW, stageH, basis));
      if (pts.every(Boolean)) {
        g.strokeStyle = "rgba(108, 180, 255, 0.85)";
        g.fillStyle = "rgba(108, 180, 255, 0.08)";
        g.beginPath();
        pts.forEach((p, k) => (k ? g.lineTo(p[0], p[1]) : g.moveTo(p[0], p[1])));
        g.closePath(); g.fill(); g.stroke();
      }
    }
  }

  // The triad: each axis's direction on screen, labelled; labels pushed apart until none overlap.
  function drawTriad(basis) {
    const box = $("triad");
    const lines = $("triad-lines");
    const c = lines.getContext("2d");
    const S = lines.width, mid = S / 2, len = S * 0.3;
    c.clearRect(0, 0, S, S);
    box.hidden = !ui.guides;
    const colours = { x: "#ff8a80", y: "#9be59b", z: "#8ab8ff" };
    const labels = [];
    AXES.forEach((name, a) => {
      const e = [0, 0, 0]; e[a] = 1;
      const d = [dot(e, basis.right), -dot(e, basis.up)];
      c.strokeStyle = colours[name];
      c.lineWidth = 2;
      c.beginPath(); c.moveTo(mid, mid); c.lineTo(mid + d[0] * len, mid + d[1] * len); c.stroke();
      const el = box.querySelector(`[data-axis="${name}"]`);
      const w = el.offsetWidth || 9, h = el.offsetHeight || 13;
      const n = Math.hypot(d[0], d[1]);
      const out = n > 1e-6 ? [d[0] / n, d[1] / n] : [0.7, -0.7];
      const cx = mid + d[0] * len + out[0] * 7, cy = mid + d[1] * len + out[1] * 7;
      labels.push({ el, w, h, x: cx - w / 2, y: cy - h / 2 });
    });
    separate(labels, S);
    for (const l of labels) { l.el.style.left = `${l.x}px`; l.el.style.top = `${l.y}px`; }
  }

  // Moves overlapping boxes apart along the axis of least overlap, kept inside an S x S square.
  function separate(boxes, S) {
    const clamp = (b) => { b.x = Math.min(S - b.w, Math.max(0, b.x)); b.y = Math.min(S - b.h, Math.max(0, b.y)); };
    boxes.forEach(clamp);
    for (let round = 0; round < 50; round++) {
      let moved = false;
      for (let i = 0; i < boxes.length; i++) {
        for (let j = i + 1; j < boxes.length; j++) {
          const a = boxes[i], b = boxes[j];
          const ox = Math.min(a.x + a.w, b.x + b.w) - Math.max(a.x, b.x) + 1;
          const oy = Math.min(a.y + a.h, b.y + b.h) - Math.max(a.y, b.y) + 1;
          if (ox <= 0 || oy <= 0) continue;
          moved = true;
          const centre = (q) => [q.x + q.w / 2, q.y + q.h / 2];
          const [ax, ay] = centre(a), [bx, by] = centre(b);
          if (ox < oy) {
            const s = (ax < bx || (ax === bx && i < j)) ? -1 : 1;
            a.x += (s * ox) / 2; b.x -= (s * ox) / 2;
          } else {
            const s = (ay < by || (ay === by && i < j)) ? -1 : 1;
            a.y += (s * oy) / 2; b.y -= (s * oy) / 2;
          }
          clamp(a); clamp(b);
        }
      }
      if (!moved) return;
    }
  }

  // ------------------------------------------------------------------------ slice panel
  let sliceInflight = false, sliceWanted = false, sliceLast = 0, sliceTimer = 0, sliceUrl = "";
  const axisIndex = (name) => AXES.indexOf(name);
  const gridSize = (a) => info.shape[3 - a];   // shape is (T, nz, ny, nx)

  function sliceIndex() {
    const n = gridSize(axisIndex(ui.sliceAxis));
    if (ui.sliceIndex === null || !Number.isFinite(ui.sliceIndex)) return Math.floor(n / 2);
    return Math.min(n - 1, Math.max(0, Math.round(ui.sliceIndex)));
  }

  // The slice's rectangle in world units, as four corners in drawing order.
  function slicePlane() {
    const a = axisIndex(ui.sliceAxis);
    const [lo, hi] = info.bounds;
    const at = info.origin[a] + sliceIndex() * info.spacing[a];
    const [u, v] = [0, 1, 2].filter((k) => k !== a);
    return [[lo[u], lo[v]], [hi[u], lo[v]], [hi[u], hi[v]], [lo[u], hi[v]]].map(([pu, pv]) => {
      const p = [0, 0, 0]; p[a] = at; p[u] = pu; p[v] = pv; return p;
    });
  }

  function syncSlice() {
    const a = axisIndex(ui.sliceAxis);
    const n = gridSize(a);
    for (const id of ["slice-index", "slice-index-num"]) { $(id).max = n - 1; $(id).value = sliceIndex(); }
    // The image keeps the plane's world proportions (spacing may differ per axis).
    const [u, v] = [0, 1, 2].filter((k) => k !== a);
    const img = $("slice");
    img.style.aspectRatio = `${gridSize(u) * info.spacing[u]} / ${gridSize(v) * info.spacing[v]}`;
    img.style.width = gridSize(u) * info.spacing[u] >= gridSize(v) * info.spacing[v] ? "100%" : "auto";
    img.style.height = img.style.width === "auto" ? "260px" : "auto";
    drawGuides();
    updateUrl();
  }

  function wantSlice() {
    sliceWanted = true;
    clearTimeout(sliceTimer);
    const wait = ui.playing ? Math.max(0, sliceLast + SLICE_EVERY_MS - performance.now()) : 0;
    sliceTimer = setTimeout(pumpSlice, wait);
  }

  function pumpSlice() {
    if (sliceInflight || !sliceWanted || !info) return;
    sliceWanted = false;
    sliceInflight = true;
    sliceLast = performance.now();
    const q = new URLSearchParams({ t: view.t, axis: ui.sliceAxis, index: sliceIndex(), cmap: view.cmap, scale: view.scale });
    const [lo, hi] = colourRange();
    q.set("range", `${lo},${hi}`);
    fetch(`api/slice?${q}`).then(async (r) => {
      if (!r.ok) { const b = await r.json().catch(() => ({})); throw new Error(b.error || r.statusText); }
      const meta = JSON.parse(r.headers.get("X-Tspvol-Slice"));
      const url = URL.createObjectURL(await r.blob());
      const img = $("slice");
      await new Promise((done) => { img.onload = done; img.onerror = done; img.src = url; });
      if (sliceUrl) URL.revokeObjectURL(sliceUrl);
      sliceUrl = url;
      img.dataset.t = meta.t; img.dataset.axis = meta.axis; img.dataset.index = meta.index;
      const pos = Number(Number(meta.position).toPrecision(4));
      $("slice-label").textContent = `step ${meta.t}, ${meta.axis} = ${pos} (index ${meta.index}): ${meta.across} across, ${meta.up} up; missing voxels grey`;
      window.tspvolViewer = { ...(window.tspvolViewer || {}), slice: meta };
    }).catch((e) => { $("slice-label").textContent = `slice: ${e.message || e}`; })
      .finally(() => { sliceInflight = false; if (sliceWanted) wantSlice(); });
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
    return info.value_range.map(Number);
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
    let [lo, hi] = info.value_range.map(Number);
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
    if (!pts.length) return;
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
