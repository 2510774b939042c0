// The console page: polls /api/state, shows the latest frame with its
// overlays, and posts the buttons' actions. No framework, no build step.
"use strict";

const params = new URLSearchParams(location.search);
const token = params.get("token");
const SVGNS = "http://www.w3.org/2000/svg";
let lease = sessionStorage.getItem("microinject-lease");
let last = null;
let shownSeq = -1;
let shownUrl = null;
let loading = false;
let failures = 0;

function headers(json) {
  const h = {};
  if (token) h["Authorization"] = "Bearer " + token;
  if (lease) h["X-Lease"] = lease;
  if (json) h["Content-Type"] = "application/json";
  return h;
}

async function post(path, body) {
  const r = await fetch(path, { method: "POST", headers: headers(true), body: JSON.stringify(body || {}) });
  let data = {};
  try { data = await r.json(); } catch (e) { data = {}; }
  return { ok: r.ok, status: r.status, data };
}

function $(id) { return document.getElementById(id); }
function fmt(v, d) { return (v === null || v === undefined) ? "–" : Number(v).toFixed(d); }
function pair(p, d) { return p ? "(" + fmt(p[0], d) + ", " + fmt(p[1], d) + ")" : "–"; }
function svg(tag, attrs) {
  const e = document.createElementNS(SVGNS, tag);
  for (const k in attrs) e.setAttribute(k, attrs[k]);
  return e;
}

async function claim() {
  const r = await post("/api/claim", { name: "operator" });
  if (r.ok) {
    lease = r.data.lease;
    sessionStorage.setItem("microinject-lease", lease);
  } else {
    flash(r.data.error || ("refused (" + r.status + ")"));
  }
  poll();
}

async function release() {
  await post("/api/release", {});
  lease = null;
  sessionStorage.removeItem("microinject-lease");
  poll();
}

function flash(text) {
  $("status").textContent = text;
  $("status-line").classList.add("warn");
}

async function act(slug) {
  const r = await post("/api/action/" + slug, {});
  if (!r.ok) flash(r.data.error || ("refused (" + r.status + ")"));
  poll();
}

// Each overlay is drawn only on the frame it was computed from: after a
// stage move, the last field's ellipses and tip never sit on the new field.
function drawOverlay(s) {
  const o = $("overlay");
  while (o.firstChild) o.removeChild(o.firstChild);
  if (!s.frame || shownSeq < 0) return;
  o.setAttribute("viewBox", "0 0 " + s.frame.width + " " + s.frame.height);
  const w = Math.max(2, s.frame.width / 400);
  const embryos = s.embryos_frame_seq === shownSeq ? s.embryos : [];
  for (const e of embryos) {
    const [cx, cy] = e.center;
    const g = svg("g", { transform: "rotate(" + e.angle_deg + " " + cx + " " + cy + ")" });
    g.appendChild(svg("ellipse", {
      cx, cy, rx: e.axes[0] / 2, ry: e.axes[1] / 2, fill: "none",
      stroke: e.dead ? "#00c8e6" : "#00dc00", "stroke-width": w, class: "embryo",
    }));
    o.appendChild(g);
    o.appendChild(svg("circle", { cx, cy, r: 3 * w, fill: "#e60000", class: "centre" }));
  }
  if (s.tip && s.tip.frame_seq === shownSeq) {
    const [x, y, rw, rh] = s.tip.rect;
    o.appendChild(svg("rect", { x, y, width: rw, height: rh, fill: "none", stroke: "#e60000", "stroke-width": w }));
    o.appendChild(svg("circle", { cx: s.tip.tip[0], cy: s.tip.tip[1], r: 3 * w, fill: "#00dc00", class: "tip" }));
  }
  if (s.target && s.target_frame_seq === shownSeq) {
    const [x, y] = s.target;
    const k = 10 * w;
    const st = { stroke: "#ffdc00", "stroke-width": w };
    o.appendChild(svg("line", Object.assign({ x1: x - k, y1: y, x2: x + k, y2: y }, st)));
    o.appendChild(svg("line", Object.assign({ x1: x, y1: y - k, x2: x, y2: y + k }, st)));
    o.appendChild(svg("circle", Object.assign({ cx: x, cy: y, r: k * 0.6, fill: "none", class: "target" }, st)));
  }
}

function drawFocus(f, searching) {
  const g = $("focus-curve");
  while (g.firstChild) g.removeChild(g.firstChild);
  const W = 320, H = 170, L = 44, R = 8, T = 8, B = 26;
  g.appendChild(svg("rect", { x: L, y: T, width: W - L - R, height: H - T - B, class: "plot-bg" }));
  const pts = f.curve;
  if (pts.length === 0) {
    $("focus-text").textContent = "no autofocus yet";
    return;
  }
  let z0 = Math.min(...pts.map(p => p[0])), z1 = Math.max(...pts.map(p => p[0]));
  let s0 = Math.min(...pts.map(p => p[1])), s1 = Math.max(...pts.map(p => p[1]));
  if (z1 - z0 < 1e-9) { z0 -= 1; z1 += 1; }
  if (s1 - s0 < 1e-12) { s0 -= 1; s1 += 1; }
  const X = z => L + (z - z0) / (z1 - z0) * (W - L - R);
  const Y = v => T + (1 - (v - s0) / (s1 - s0)) * (H - T - B);
  const sorted = pts.slice().sort((a, b) => a[0] - b[0]);
  g.appendChild(svg("polyline", {
    points: sorted.map(p => X(p[0]).toFixed(1) + "," + Y(p[1]).toFixed(1)).join(" "), class: "curve",
  }));
  pts.forEach((p, i) => {
    g.appendChild(svg("circle", {
      cx: X(p[0]), cy: Y(p[1]), r: i === pts.length - 1 && !f.done ? 4 : 2.6, class: "sample",
    }));
  });
  if (f.best_z_um !== null) {
    const x = X(f.best_z_um);
    g.appendChild(svg("line", { x1: x, y1: T, x2: x, y2: H - B, class: "best" }));
  }
  const lab = (x, y, t, a) => {
    const e = svg("text", { x, y, "text-anchor": a || "middle", class: "axis" });
    e.textContent = t;
    g.appendChild(e);
  };
  lab(L, H - 8, z0.toFixed(0), "start");
  lab(W - R, H - 8, z1.toFixed(0) + " µm", "end");
  lab(L - 4, T + 10, "score", "end");
  const best = f.best_z_um !== null ? "best z " + f.best_z_um.toFixed(1) + " µm"
    : f.done ? "no focus found" : searching ? "searching…" : "";
  $("focus-text").textContent = pts.length + " frames" + (best ? " · " + best : "");
}

function fillResults(rows) {
  const tb = $("results").tBodies[0];
  $("no-results").hidden = rows.length > 0;
  if (tb.rows.length === rows.length) return;
  while (tb.firstChild) tb.removeChild(tb.firstChild);
  for (const r of rows) {
    const tr = document.createElement("tr");
    tr.className = r.injected ? "ok" : "fail";
    const cells = [
      r.embryo, r.autofocus_ok ? "yes" : "no", fmt(r.major_px, 1), fmt(r.minor_px, 1),
      r.block === null ? "–" : "(" + r.block + ", " + fmt(r.param1, 0) + ")",
      fmt(r.detect_s, 3), r.target, pair(r.target_px, 1), pair(r.tip_px, 1) + (r.tip_seen ? "" : " (not seen)"),
      r.injected ? "yes" : "no",
      fmt(r.elapsed_s, 1), r.outcome,
    ];
    for (const c of cells) {
      const td = document.createElement("td");
      td.textContent = c;
      tr.appendChild(td);
    }
    tb.appendChild(tr);
  }
}

function fillList(id, items) {
  const el = $(id);
  if (el.children.length === items.length && el.dataset.last === String(items[items.length - 1])) return;
  while (el.firstChild) el.removeChild(el.firstChild);
  for (const t of items) {
    const li = document.createElement("li");
    li.textContent = t;
    el.appendChild(li);
  }
  el.dataset.last = String(items[items.length - 1]);
  el.scrollTop = el.scrollHeight;
}

// The frame is fetched (not set as an <img> source) to read which frame
// the server sent: the overlays are matched against that number.
async function showFrame(s) {
  const img = $("live-img");
  $("no-image").hidden = !!s.frame;
  if (!s.frame || loading || s.frame.seq === shownSeq) return;
  loading = true;
  try {
    const r = await fetch("/api/frame.jpg?seq=" + s.frame.seq, { headers: headers(false) });
    const seq = Number(r.headers.get("X-Frame-Seq"));
    if (!r.ok || !Number.isInteger(seq)) return;
    const url = URL.createObjectURL(await r.blob());
    await new Promise((ok, bad) => { img.onload = ok; img.onerror = bad; img.src = url; });
    if (shownUrl) URL.revokeObjectURL(shownUrl);
    shownUrl = url;
    img.dataset.seq = String(seq);
    shownSeq = seq;
    if (last) drawOverlay(last);
  } catch (e) {
    // The next poll tries again.
  } finally {
    loading = false;
  }
}

function render(s) {
  last = s;
  $("status").textContent = s.status;
  const line = $("status-line");
  line.classList.toggle("warn", s.stopped || /fail|error|refused/i.test(s.status));
  line.classList.toggle("busy", !!s.busy);
  line.classList.toggle("live", s.live);
  const you = s.operator.you;
  if (!you && lease) { lease = null; sessionStorage.removeItem("microinject-lease"); }
  $("operator-text").textContent = you ? "you have control"
    : s.operator.held ? "viewing (read-only): " + s.operator.name + " has control" : "viewing (read-only)";
  $("prompt").hidden = !s.prompt;
  $("prompt-text").textContent = s.prompt || "";
  $("claim").hidden = you;
  $("claim").disabled = s.operator.held;
  $("release").hidden = !you;
  for (const b of document.querySelectorAll("#buttons button")) {
    const slug = b.dataset.action;
    b.disabled = !s.enabled[slug] || (slug !== "stop" && !you);
    b.classList.toggle("running", s.busy === slug);
  }
  const m = s.manipulator_um;
  $("pos-x").textContent = m ? fmt(m[0], 1) + " µm" : "–";
  $("pos-y").textContent = m ? fmt(m[1], 1) + " µm" : "–";
  $("pos-z").textContent = m ? fmt(m[2], 1) + " µm" : "–";
  $("pos-focus").textContent = s.z_um === null ? "–" : fmt(s.z_um, 1) + " µm";
  $("frame-seq").textContent = s.frame ? "#" + s.frame.seq + " · " + (s.frame.t_ns / 1e9).toFixed(1) + " s" : "–";
  $("view-badge").textContent = s.live ? "LIVE" : (s.frame ? "FROZEN" : "");
  $("view-badge").className = s.live ? "live" : "frozen";
  const e = s.embryos.find(x => !x.dead) || s.embryos[0];
  $("emb-center").textContent = e ? pair(e.center, 1) + " px" : "–";
  $("emb-axes").textContent = e ? fmt(e.axes[0], 1) + " × " + fmt(e.axes[1], 1) + " px" : "–";
  $("emb-bp").textContent = e ? "(" + e.block + ", " + fmt(e.param1, 0) + ")" : "–";
  $("emb-count").textContent = s.detect_ms === null ? "–"
    : s.embryos.length + " embryo(s)" + (s.embryos.some(x => x.dead) ? ", " + s.embryos.filter(x => x.dead).length + " dead" : "");
  $("emb-time").textContent = s.detect_ms === null ? "–" : fmt(s.detect_ms / 1000, 3) + " s";
  $("tip-pos").textContent = s.tip ? pair(s.tip.tip, 1) + " px" : "–";
  $("tip-score").textContent = s.tip ? fmt(s.tip.score, 3) : "–";
  $("target-pos").textContent = s.target ? pair(s.target, 1) + " px" : "–";
  const p = s.progress;
  $("progress").hidden = !p;
  if (p) {
    const step = p.step_index === null ? p.step : "step " + (p.step_index + 1) + "/" + p.steps + ": " + p.step;
    $("progress-text").textContent = "Embryo " + p.embryo + " of " + (p.of || "?") + " · " + step
      + " · " + s.results.length + " done";
    $("progress-embryos").style.width = (p.of ? 100 * s.results.length / p.of : 0) + "%";
    $("progress-steps").style.width = (p.step_index === null ? 0 : 100 * (p.step_index + 1) / p.steps) + "%";
  }
  drawFocus(s.focus, s.busy === "autofocus" || (s.progress !== null && s.progress.step === "autofocus"));
  drawOverlay(s);
  fillResults(s.results);
  const files = s.saved.map(f => f.image + "  (+ " + f.meta.split("/").pop() + ")");
  files.unshift("log: " + s.log);
  if (s.report) files.push("report: " + s.report);
  fillList("files", files);
  fillList("messages", s.messages);
  showFrame(s);
  if (s.exited) {
    $("closed").hidden = false;
    $("closed-text").textContent = s.status;
  }
}

let timer = null;
async function poll() {
  clearTimeout(timer);
  try {
    const r = await fetch("/api/state", { headers: headers(false) });
    if (!r.ok) throw new Error("state " + r.status);
    render(await r.json());
    failures = 0;
  } catch (e) {
    failures += 1;
    if (last && last.exited) return; // the server is gone on purpose
    if (failures > 3) flash("lost contact with the console server");
  }
  timer = setTimeout(poll, last && (last.live || last.busy) ? 80 : 250);
}

document.addEventListener("DOMContentLoaded", () => {
  for (const b of document.querySelectorAll("#buttons button")) {
    b.addEventListener("click", () => act(b.dataset.action));
  }
  $("claim").addEventListener("click", claim);
  $("release").addEventListener("click", release);
  document.addEventListener("keydown", ev => {
    // Escape is the keyboard emergency stop.
    if (ev.key === "Escape") act("stop");
  });
  poll();
});
