/* shapelib web interface: generate, recover, search, library, specimen pages.
   Plain JavaScript + plotly.js (served from the installed plotly package); no network access
   beyond this server. */
"use strict";

const $ = (sel) => document.querySelector(sel);
const state = { key: localStorage.getItem("shapelib-key") || "", recFile: null, recJob: null,
  recResult: null, libAfter: null, fit: null, specimen: null };

// ------------------------------------------------------------------ helpers
function toast(msg, ok) {
  const t = $("#toast");
  t.textContent = msg;
  t.className = ok ? "ok" : "";
  t.hidden = false;
  clearTimeout(toast.timer);
  toast.timer = setTimeout(() => { t.hidden = true; }, ok ? 2500 : 6000);
}

async function api(path, opts = {}) {
  const headers = Object.assign({}, opts.headers || {});
  if (state.key) headers["X-API-Key"] = state.key;
  const r = await fetch(path, Object.assign({}, opts, { headers }));
  const ct = r.headers.get("content-type") || "";
  const body = ct.includes("json") ? await r.json() : await r.blob();
  if (!r.ok) {
    const msg = body && body.error ? body.error.message : `HTTP ${r.status}`;
    const err = new Error(msg);
    err.status = r.status;
    throw err;
  }
  return body;
}

function guard(fn) {
  return async (...args) => {
    try { return await fn(...args); } catch (e) { toast(e.message || String(e)); console.error(e); }
  };
}

async function setImage(img, url) {
  if (!state.key) { img.src = url; return; }
  const blob = await api(url);
  img.src = URL.createObjectURL(blob);
}

async function download(url, filename) {
  const blob = await api(url);
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = filename;
  document.body.appendChild(a);
  a.click();
  a.remove();
}

function fmt(x, nd = 4) {
  if (x === null || x === undefined) return "–";
  if (typeof x === "number") return Number.isInteger(x) ? String(x) : x.toPrecision(nd);
  return String(x);
}

function esc(s) {
  return String(s ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;",
    '"': "&quot;", "'": "&#39;" }[c]));
}

function pointsFile(points, name) {
  const text = points.map((p) => p.join(" ")).join("\n") + "\n";
  return new File([text], name, { type: "text/plain" });
}

const sleep = (ms) => new Promise((res) => setTimeout(res, ms));

async function pollJob(id, onProgress) {
  for (;;) {
    const job = await api(`/jobs/${id}`);
    if (onProgress) onProgress(job);
    if (job.status === "done") return job;
    if (job.status === "failed") throw new Error(job.error ? job.error.message : "job failed");
    await sleep(250);
  }
}

// ------------------------------------------------------------------ drawing
const PLOT_CFG = { responsive: true, displaylogo: false };

// Part colours of a multi-part model (Tableau 10); a single model keeps the first.
const PART_COLORS = ["#e8893a", "#4e79a7", "#59a14f", "#e15759", "#b07aa1", "#76b7b2",
  "#edc948", "#ff9da7", "#9c755f", "#bab0ac"];

function modelTraces(geom, name = "model") {
  if (geom.parts) {  // a multi-part model: one trace per part, in distinct colours
    return geom.parts.flatMap((g, n) => modelTraces(
      { ...g, dim: geom.dim, color: PART_COLORS[n % PART_COLORS.length] }, `part ${n + 1}`));
  }
  const color = geom.color || PART_COLORS[0];
  if (geom.dim === 3) {
    const v = geom.vertices, f = geom.faces;
    return [{ type: "mesh3d", name, x: v.map((p) => p[0]), y: v.map((p) => p[1]),
      z: v.map((p) => p[2]), i: f.map((t) => t[0]), j: f.map((t) => t[1]), k: f.map((t) => t[2]),
      color, opacity: 0.55, flatshading: false, hoverinfo: "skip", showlegend: true,
      lighting: { ambient: 0.55, diffuse: 0.7, specular: 0.2 } }];
  }
  const l = geom.polyline.concat([geom.polyline[0]]);
  return [{ type: "scatter", mode: "lines", name, x: l.map((p) => p[0]), y: l.map((p) => p[1]),
    line: { color, width: 2.5 } }];
}

function pointTraces(points, dim) {
  if (!points || !points.length) return [];
  if (dim === 3) {
    return [{ type: "scatter3d", mode: "markers", name: "data", x: points.map((p) => p[0]),
      y: points.map((p) => p[1]), z: points.map((p) => p[2]),
      marker: { size: 1.6, color: "#1f5f99" }, hoverinfo: "skip" }];
  }
  return [{ type: "scatter", mode: "markers", name: "data", x: points.map((p) => p[0]),
    y: points.map((p) => p[1]), marker: { size: 3, color: "#1f5f99" } }];
}

function layoutFor(dim, title) {
  const base = { margin: { l: 10, r: 10, t: title ? 30 : 10, b: 10 }, title: title || "",
    showlegend: true, legend: { x: 0, y: 1 }, uirevision: "keep" };
  if (dim === 3) {
    base.scene = { aspectmode: "data", uirevision: "keep",
      xaxis: { title: "x" }, yaxis: { title: "y" }, zaxis: { title: "z" } };
  } else {
    base.xaxis = { scaleanchor: "y", zeroline: false };
    base.yaxis = { zeroline: false };
    base.margin = { l: 40, r: 10, t: title ? 30 : 10, b: 30 };
  }
  return base;
}

function drawModel(div, geom, points, title) {
  const traces = pointTraces(points, geom.dim).concat(modelTraces(geom));
  Plotly.react(div, traces, layoutFor(geom.dim, title), PLOT_CFG);
}

function drawSplines(div, splines) {
  const colors = ["#1f5f99", "#e8893a"];
  const traces = [];
  splines.forEach((s, n) => {
    traces.push({ type: "scatter", mode: "lines", name: s.name, x: s.t, y: s.values,
      line: { color: colors[n % 2] } });
    traces.push({ type: "scatter", mode: "markers", name: `${s.controls.length} control pts`,
      x: s.knots, y: s.controls, marker: { color: colors[n % 2], size: 8 }, showlegend: false });
  });
  Plotly.react(div, traces, { margin: { l: 40, r: 10, t: 24, b: 30 }, title: "exponent functions",
    xaxis: { title: "angle (rad)" }, yaxis: { title: "exponent" }, legend: { orientation: "h" } },
  PLOT_CFG);
}

function drawLevels(div, levels, current) {
  if (!levels || !levels.length) {
    Plotly.react(div, [], { margin: { l: 40, r: 10, t: 24, b: 30 },
      title: current ? `fitting… (${current})` : "EOF per level" }, PLOT_CFG);
    return;
  }
  Plotly.react(div, [{ type: "scatter", mode: "lines+markers+text", name: "EOF",
    x: levels.map((l) => l.cumulative_nfev ?? l.nfev), y: levels.map((l) => l.eof),
    text: levels.map((l) => `p=${l.control_points}`), textposition: "top right" }],
  { margin: { l: 50, r: 10, t: 24, b: 36 }, title: "EOF against iterations",
    xaxis: { title: "cumulative evaluations" }, yaxis: { title: "EOF", type: "log" } }, PLOT_CFG);
}

function paramsTable(params, extra) {
  const rows = [];
  for (const [k, v] of Object.entries(extra || {})) rows.push([k, fmt(v)]);
  for (const [k, v] of Object.entries(params || {})) {
    if (k === "rotation") continue;
    rows.push([k, Array.isArray(v) ? v.map((x) => fmt(x, 3)).join(", ") : fmt(v)]);
  }
  return `<table class="kv">${rows.map(([k, v]) => `<tr><td>${esc(k)}</td><td>${esc(v)}</td></tr>`)
    .join("")}</table>`;
}

// ------------------------------------------------------------------ 1. generate
const gen = { busy: false, again: false, last: null };

function slider(id, label, min, max, step, value) {
  return `<div class="slider"><label for="${id}">${label}</label>` +
    `<input type="range" id="${id}" min="${min}" max="${max}" step="${step}" value="${value}">` +
    `<output id="${id}-out">${value}</output></div>`;
}

function buildGenControls() {
  const dim = +$("#gen-dim").value, ext = $("#gen-model").value === "extended";
  const sizes = dim === 3 ? [["a1", 1.0], ["a2", 0.7], ["a3", 0.5]] : [["a1", 1.0], ["a2", 0.6]];
  $("#gen-sizes").innerHTML = sizes.map(([n, v]) => slider(`gen-${n}`, n, 0.1, 3, 0.05, v)).join("");
  const eps = dim === 3 ? [["e1", 0.6], ["e2", 1.2]] : [["e", 0.5]];
  $("#gen-eps").innerHTML = eps.map(([n, v]) => slider(`gen-${n}`, n, 0.1, 1.9, 0.05, v)).join("");
  $("#gen-eps-box").hidden = ext;
  $("#gen-ctrl-box").hidden = !ext;
  $("#gen-peta-label").hidden = dim !== 3;
  if (ext) {
    const pe = Math.max(1, Math.min(8, +$("#gen-peta").value || 1));
    const po = Math.max(1, Math.min(8, +$("#gen-pom").value || 1));
    let html = "";
    if (dim === 3) {
      for (let i = 0; i < pe; i++) html += slider(`gen-ce${i}`, `f${i + 1}`, 0.1, 1.9, 0.05, [0.4, 1.0, 1.6][i % 3]);
    }
    for (let i = 0; i < po; i++) html += slider(`gen-co${i}`, dim === 3 ? `g${i + 1}` : `f${i + 1}`, 0.1, 1.9, 0.05, [0.5, 1.2, 0.8, 1.5][i % 4]);
    $("#gen-ctrls").innerHTML = html;
  }
  document.querySelectorAll("#view-generate input[type=range]").forEach((el) => {
    el.addEventListener("input", () => { $(`#${el.id}-out`).textContent = el.value; requestShape(); });
  });
  requestShape();
}

function genQuery(extra) {
  const dim = +$("#gen-dim").value, ext = $("#gen-model").value === "extended";
  const val = (id) => $(`#gen-${id}`).value;
  const q = new URLSearchParams();
  q.set("size", (dim === 3 ? ["a1", "a2", "a3"] : ["a1", "a2"]).map(val).join(","));
  if (ext) {
    const ce = [...document.querySelectorAll("#gen-ctrls input[id^=gen-ce]")].map((e) => e.value);
    const co = [...document.querySelectorAll("#gen-ctrls input[id^=gen-co]")].map((e) => e.value);
    if (dim === 3) { q.set("controls_eta", ce.join(",")); q.set("controls_omega", co.join(",")); }
    else q.set("controls", co.join(","));
  } else {
    q.set("eps", (dim === 3 ? ["e1", "e2"] : ["e"]).map(val).join(","));
  }
  for (const [k, v] of Object.entries(extra || {})) q.set(k, v);
  return q;
}

async function requestShape() {
  // Coalesce: at most one request in flight; the newest slider state wins.
  if (gen.busy) { gen.again = true; return; }
  gen.busy = true;
  try {
    do {
      gen.again = false;
      const q = genQuery({ resolution: 28 });
      const t0 = performance.now();
      const out = await api(`/generate?${q}`);
      drawModel($("#gen-plot"), out.geometry, null);
      drawSplines($("#gen-splines"), out.splines);
      gen.last = out;
      $("#gen-info").textContent = `${out.dim}D, ${out.geometry.dim === 3 ?
        out.geometry.vertices.length + " vertices" : out.geometry.polyline.length + " outline points"},` +
        ` computed in ${Math.round(performance.now() - t0)} ms`;
      $("#gen-plot").dataset.ready = "1";
    } while (gen.again);
  } catch (e) { toast(e.message); } finally { gen.busy = false; }
}

async function samplePoints() {
  const q = genQuery({ resolution: 8, points: $("#gen-n").value, noise: $("#gen-noise").value,
    seed: Math.floor(Math.random() * 100000) });
  const out = await api(`/generate?${q}`);
  return out.points;
}

// ------------------------------------------------------------------ 2. recover
const IMAGE_EXT = [".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp"];

function setRecFile(file, note) {
  state.recFile = file;
  const isImage = IMAGE_EXT.some((e) => file.name.toLowerCase().endsWith(e));
  $("#rec-image-box").hidden = !isImage;
  $("#rec-fit").disabled = isImage;
  $("#rec-source").textContent = `${file.name} (${Math.round(file.size / 1024)} kB)` +
    (note ? ` – ${note}` : "") + (isImage ? " – extract the outline first" : "");
  $("#rec-name").value = file.name.replace(/\.[^.]+$/, "");
}

async function extractOutline() {
  const fd = new FormData();
  fd.append("file", state.recFile);
  fd.append("foreground", $("#rec-fg").value);
  fd.append("scale", $("#rec-scale").value || "1");
  const out = await api("/outline", { method: "POST", body: fd });
  const base = state.recFile.name.replace(/\.[^.]+$/, "");
  drawModel($("#rec-plot"), { dim: 2, polyline: out.points }, null, `outline: ${out.n_points} points`);
  setRecFile(pointsFile(out.points, `${base}-outline.xyz`), "outline from the image");
}

function recStatus(job) {
  const p = job.progress || {};
  const levels = p.levels || [];
  const parts = [`<b>${esc(job.status)}</b>`, esc(p.stage || "")];
  if (p.control_points) parts.push(`control points: <b id="rec-cp-now">${p.control_points}</b>`);
  if (levels.length) parts.push(`EOF ${fmt(levels[levels.length - 1].eof)}`);
  if (p.elapsed_s !== undefined) parts.push(`${p.elapsed_s.toFixed(1)} s`);
  const frac = job.status === "done" ? 1 : job.status === "running" ? 0.5 : 0.1;
  $("#rec-status").innerHTML = parts.join(" · ") +
    `<div class="bar"><div style="width:${Math.round(frac * 100)}%"></div></div>`;
  drawLevels($("#rec-progress"), levels, p.control_points ? `p=${p.control_points}` : "");
}

async function runFit() {
  if (!state.recFile) { toast("choose a file first"); return; }
  const fd = new FormData();
  fd.append("file", state.recFile);
  const ext = $("#rec-model").value === "extended";
  if (ext) { fd.append("model", "extended"); fd.append("control_points", `1,${$("#rec-cp").value}`); }
  $("#rec-save-box").hidden = true;
  $("#rec-saved").innerHTML = "";
  $("#rec-result").innerHTML = "";
  $("#rec-fit").disabled = true;
  try {
    const { job_id } = await api("/fit", { method: "POST", body: fd });
    state.recJob = job_id;
    const job = await pollJob(job_id, recStatus);
    const res = job.result;
    state.recResult = res;
    drawModel($("#rec-plot"), res.geometry, res.points, `${res.model}: ${res.eof_name} = ${fmt(res.eof)}`);
    drawSplines($("#rec-splines"), res.splines);
    drawLevels($("#rec-progress"), res.levels);
    $("#rec-result").innerHTML = `<h3>Fitted ${esc(res.model)}</h3>` + paramsTable(res.params, {
      EOF: res.eof, "error of fit": res.eof_name, points: res.n_points, converged: String(res.success),
      evaluations: res.nfev, "runtime (s)": res.runtime_s, "control points": res.metrics.control_points,
      "signature space": res.signature_space });
    $("#rec-save-box").hidden = false;
  } finally { $("#rec-fit").disabled = false; }
}

async function saveFit() {
  const fd = new FormData();
  fd.append("name", $("#rec-name").value);
  if ($("#rec-label").value) fd.append("label", $("#rec-label").value);
  const { job_id } = await api(`/jobs/${state.recJob}/save`, { method: "POST", body: fd });
  $("#rec-saved").textContent = "saving…";
  const job = await pollJob(job_id);
  const r = job.result;
  $("#rec-saved").innerHTML = `${r.status === "stored" ? "Saved" : "Already in the library"}: ` +
    `<a id="rec-saved-link" href="#specimen/${r.specimen_id}/${r.fit_id}">specimen ${r.specimen_id}` +
    ` (${esc(r.name)}), fit ${r.fit_id}</a>`;
  toast("saved to the library", true);
}

// ------------------------------------------------------------------ 3. search
async function runSearch(byFile) {
  const k = $("#search-k").value || "10", label = $("#search-label").value;
  const allFits = $("#search-all-fits").checked;  // reruns too, not one row per specimen
  let out;
  if (byFile) {
    const fd = new FormData();
    fd.append("file", byFile);
    fd.append("k", k);
    if (label) fd.append("label", label);
    if (allFits) fd.append("all_fits", "true");
    out = await api("/search", { method: "POST", body: fd });
    $("#search-info").textContent = `query ${out.query.source}: ${out.query.n_points} points, ` +
      `EOF ${fmt(out.query.eof)}; space ${out.space}`;
  } else {
    const fit = $("#search-fit").value;
    if (!fit) { toast("choose a file or give a fit id"); return; }
    const q = new URLSearchParams({ fit_id: fit, k });
    if (label) q.set("label", label);
    if (allFits) q.set("all_fits", "true");
    out = await api(`/search?${q}`);
    $("#search-info").textContent = `query fit ${fit}; space ${out.space}`;
  }
  const tbody = $("#search-results tbody");
  tbody.innerHTML = out.results.map((r) => `<tr class="result-row">` +
    `<td><img class="thumb" data-src="${r.thumb_url}" alt="fit ${r.fit_id}"></td><td>${r.rank}</td>` +
    `<td><a href="#specimen/${r.specimen_id}/${r.fit_id}">${esc(r.name)}</a></td><td>${esc(r.label || "")}</td>` +
    `<td class="dist">${fmt(r.distance)}</td><td>${r.fit_id}</td><td>${esc(r.model)}</td></tr>`).join("") ||
    `<tr><td colspan="7" class="muted">no results</td></tr>`;
  tbody.querySelectorAll("img[data-src]").forEach((img) => setImage(img, img.dataset.src));
}

// ------------------------------------------------------------------ library
async function loadLibrary(reset) {
  if (reset) { state.libAfter = null; $("#lib-table tbody").innerHTML = ""; }
  const q = new URLSearchParams({ limit: "25" });
  if (state.libAfter) q.set("after", state.libAfter);
  if ($("#lib-label").value) q.set("label", $("#lib-label").value);
  const page = await api(`/specimens?${q}`);
  $("#lib-table tbody").insertAdjacentHTML("beforeend", page.specimens.map((s) =>
    `<tr><td>${s.id}</td><td><a href="#specimen/${s.id}">${esc(s.name)}</a></td>` +
    `<td>${esc(s.label || "")}</td><td>${s.n_fits}</td><td>${esc((s.created_at || "").slice(0, 19))}</td></tr>`)
    .join(""));
  state.libAfter = page.next_after;
  $("#lib-more").hidden = page.next_after === null;
}

// ------------------------------------------------------------------ 4. specimen
async function showSpecimen(id, fitId) {
  const sp = await api(`/specimens/${id}`);
  state.specimen = sp;
  $("#sp-title").textContent = `Specimen ${sp.id}: ${sp.name}`;
  $("#sp-info").innerHTML = paramsTable({}, { label: sp.label || "–", created: sp.created_at,
    scans: sp.scans.length, meta: JSON.stringify(sp.meta) });
  const fits = sp.fits;
  const chosen = fitId ? +fitId : (fits.length ? fits[0].fit_id : null);
  $("#sp-fits tbody").innerHTML = fits.map((f) => `<tr class="${f.fit_id === chosen ? "sel" : ""}">` +
    `<td><a href="#specimen/${sp.id}/${f.fit_id}">${f.fit_id}</a></td><td>${esc(f.model)}</td>` +
    `<td>${fmt(f.eof)}</td><td>${esc(f.status)}</td><td>${f.rerun_of ?? ""}</td></tr>`).join("");
  if (chosen) await showFit(chosen);
}

async function showFit(fitId) {
  const fit = await api(`/fits/${fitId}`);
  state.fit = fit;
  $("#sp-fit-title").textContent = `Fit ${fit.fit_id} (${fit.model})`;
  $("#sp-rerun-out").textContent = "";
  $("#sp-params").innerHTML = paramsTable(fit.params, { EOF: fit.eof, status: fit.status,
    evaluations: fit.nfev, "runtime (s)": fit.runtime_s, seed: fit.seed,
    "signature space": fit.signature_space });
  $("#sp-prov").textContent = JSON.stringify({ fit_kwargs: fit.fit_kwargs, versions: fit.versions,
    host: fit.host, started_at: fit.started_at, finished_at: fit.finished_at, uid: fit.uid,
    rerun_of: fit.rerun_of, reruns: fit.reruns, scan: fit.scan, specimen: fit.specimen }, null, 1);
  const g = await api(`/fits/${fitId}/geometry?points=2000`);
  drawModel($("#sp-plot"), g.geometry, g.points, `${fit.name}: fit ${fit.fit_id}`);
  drawSplines($("#sp-splines"), g.splines);
  setImage($("#sp-png"), `/fits/${fitId}/plot.png`).catch((e) => toast(e.message));
}

async function rerunFit() {
  const out = await api(`/fits/${state.fit.fit_id}/rerun`, { method: "POST" });
  $("#sp-rerun-out").innerHTML = `rerun → fit ${out.new_fit_id}: <b id="sp-match">` +
    `${out.match ? "match" : "MISMATCH"}</b> (max parameter diff ${fmt(out.max_param_diff)}, ` +
    `max signature diff ${fmt(out.max_signature_diff)})`;
}

async function deleteSpecimen() {
  const sp = state.specimen;
  if (!confirm(`Delete specimen ${sp.name} with all its fits?`)) return;
  await api(`/specimens/${sp.id}`, { method: "DELETE" });
  toast("deleted", true);
  location.hash = "#library";
}

// ------------------------------------------------------------------ routing
function route() {
  const [view, a, b] = (location.hash.slice(1) || "generate").split("/");
  document.querySelectorAll(".view").forEach((s) => { s.hidden = s.id !== `view-${view}`; });
  document.querySelectorAll("nav a[data-view]").forEach((n) => n.classList.toggle("active", n.dataset.view === view));
  if (view === "generate" && !gen.last) buildGenControls();
  if (view === "library") guard(loadLibrary)(true);
  if (view === "specimen" && a) guard(showSpecimen)(a, b);
  window.dispatchEvent(new Event("resize"));
}

function init() {
  if (typeof Plotly === "undefined") toast("plotly.js did not load from /vendor/plotly.min.js");
  $("#api-key").value = state.key;
  $("#api-key").addEventListener("change", (e) => {
    state.key = e.target.value.trim();
    localStorage.setItem("shapelib-key", state.key);
  });
  $("#gen-dim").addEventListener("change", buildGenControls);
  $("#gen-model").addEventListener("change", buildGenControls);
  $("#gen-peta").addEventListener("change", buildGenControls);
  $("#gen-pom").addEventListener("change", buildGenControls);
  $("#gen-use").addEventListener("click", guard(async () => {
    const pts = await samplePoints();
    setRecFile(pointsFile(pts, `generated-${Date.now() % 100000}.xyz`), "generated");
    location.hash = "#recover";
    drawModel($("#rec-plot"), gen.last.geometry, pts, "generated points");
    if ($("#gen-model").value === "extended") $("#rec-model").value = "extended";
    await runFit();
  }));
  $("#gen-download").addEventListener("click", guard(async () => {
    const pts = await samplePoints();
    const a = document.createElement("a");
    a.href = URL.createObjectURL(pointsFile(pts, "generated.xyz"));
    a.download = "generated.xyz";
    a.click();
  }));
  $("#rec-file").addEventListener("change", (e) => { if (e.target.files[0]) setRecFile(e.target.files[0]); });
  $("#rec-outline").addEventListener("click", guard(extractOutline));
  $("#rec-fit").addEventListener("click", guard(runFit));
  $("#rec-save").addEventListener("click", guard(saveFit));
  $("#rec-similar").addEventListener("click", guard(async () => {
    location.hash = "#search";
    await runSearch(state.recFile);
  }));
  $("#search-go").addEventListener("click", guard(async () => {
    const f = $("#search-file").files[0];
    await runSearch($("#search-fit").value ? null : f);
  }));
  $("#lib-go").addEventListener("click", guard(() => loadLibrary(true)));
  $("#lib-more").addEventListener("click", guard(() => loadLibrary(false)));
  $("#sp-rerun").addEventListener("click", guard(rerunFit));
  $("#sp-delete").addEventListener("click", guard(deleteSpecimen));
  $("#sp-similar").addEventListener("click", guard(async () => {
    $("#search-fit").value = state.fit.fit_id;
    location.hash = "#search";
    await runSearch(null);
  }));
  document.querySelectorAll("a.dl").forEach((a) => a.addEventListener("click", guard(async (e) => {
    e.preventDefault();
    await download(`/fits/${state.fit.fit_id}/mesh?format=${a.dataset.fmt}`, `fit-${state.fit.fit_id}.${a.dataset.fmt}`);
  })));
  window.addEventListener("hashchange", route);
  route();
}

document.addEventListener("DOMContentLoaded", init);
