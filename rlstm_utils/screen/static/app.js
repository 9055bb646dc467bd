// The operator's screen: one Server-Sent Event a second from `follow --web` (rlstm_utils/screen/server.py).
// Drawn on a canvas in Web Mercator (an operator's tiles line up), with the service's sub-airspace grid and a
// scale in metres. Every string from the feed (idents, callsigns) goes into the page as text, never as HTML.
"use strict";

const R = 6378137;                         // Web Mercator sphere radius, metres
const $ = (id) => document.getElementById(id);
const state = { tracks: [], open: [], pred: {}, status: null, closed: [], acked: new Map(), seenNew: new Set(),
                page: null, selected: null, selAlert: null, tiles: null, view: null };
window.__screen = { snapshots: 0, draws: 0, lastDrawMs: 0, lastSnapshotWall: 0 };   // read by tests, benchmarks

// -- geometry
function merc(lat, lon) {
  const p = Math.max(-85, Math.min(85, lat)) * Math.PI / 180;
  return [R * lon * Math.PI / 180, R * Math.log(Math.tan(Math.PI / 4 + p / 2))];
}
function unmerc(x, y) {
  return [(2 * Math.atan(Math.exp(y / R)) - Math.PI / 2) * 180 / Math.PI, x / R * 180 / Math.PI];
}
function metresPerDegree(lat) {            // the service's series (surveillance/tracks.py)
  const p = lat * Math.PI / 180;
  return [111132.92 - 559.82 * Math.cos(2 * p) + 1.175 * Math.cos(4 * p) - 0.0023 * Math.cos(6 * p),
          111412.84 * Math.cos(p) - 93.5 * Math.cos(3 * p) + 0.118 * Math.cos(5 * p)];
}
function planeToLatLon(x, y, origin) {     // the service's local plane (tracks.Grid.latlon)
  const lat = origin[0] + y / metresPerDegree(origin[0])[0];
  return [lat, origin[1] + x / metresPerDegree(lat)[1]];
}
function distM(a, b) {                     // metres between two (lat, lon), locally flat
  const k = metresPerDegree((a[0] + b[0]) / 2);
  return Math.hypot((a[0] - b[0]) * k[0], (a[1] - b[1]) * k[1]);
}

// -- the view: centre (Mercator metres) and resolution (Mercator metres per pixel)
const canvas = $("map"), ctx = canvas.getContext("2d");
function toPx(lat, lon) {
  const [x, y] = merc(lat, lon), v = state.view;
  return [canvas.width / 2 + (x - v.cx) / v.res, canvas.height / 2 - (y - v.cy) / v.res];
}
function fromPx(px, py) {
  const v = state.view;
  return unmerc(v.cx + (px - canvas.width / 2) * v.res, v.cy - (py - canvas.height / 2) * v.res);
}
function centreOn(lat, lon) {
  const [x, y] = merc(lat, lon);
  state.view.cx = x; state.view.cy = y;
}

// -- drawing
const tileCache = new Map();
function drawTiles() {
  if (!state.tiles) return;
  const v = state.view, z = Math.max(0, Math.min(19, Math.round(Math.log2(2 * Math.PI * R / 256 / v.res))));
  const n = 2 ** z, size = 2 * Math.PI * R / n, px = size / v.res;
  const x0 = v.cx - canvas.width / 2 * v.res + Math.PI * R, y0 = Math.PI * R - (v.cy + canvas.height / 2 * v.res);
  for (let i = Math.floor(x0 / size); i <= Math.floor((x0 + canvas.width * v.res) / size); i++) {
    for (let j = Math.max(0, Math.floor(y0 / size)); j <= Math.min(n - 1, Math.floor((y0 + canvas.height * v.res) / size)); j++) {
      const url = state.tiles.replace("{z}", z).replace("{x}", ((i % n) + n) % n).replace("{y}", j);
      let img = tileCache.get(url);
      if (!img) {
        img = new Image(); img.onload = () => draw(); img.src = url; tileCache.set(url, img);
        if (tileCache.size > 400) tileCache.delete(tileCache.keys().next().value);
      }
      if (img.complete && img.naturalWidth) ctx.drawImage(img, (i * size - x0) / v.res, (j * size - y0) / v.res, px, px);
    }
  }
}

function drawGrid(st) {
  if (!st || !st.origin) return;
  const g = st.grid_m, o = st.origin, k = metresPerDegree(o[0]);
  const [latA, lonA] = fromPx(0, canvas.height), [latB, lonB] = fromPx(canvas.width, 0);
  const y0 = (latA - o[0]) * k[0], y1 = (latB - o[0]) * k[0];
  const xs = [(lonA - o[1]) * metresPerDegree(latA)[1], (lonB - o[1]) * metresPerDegree(latA)[1],
              (lonA - o[1]) * metresPerDegree(latB)[1], (lonB - o[1]) * metresPerDegree(latB)[1]];
  const x0 = Math.min(...xs), x1 = Math.max(...xs);
  if ((x1 - x0) / g > 400 || (y1 - y0) / g > 400) return;       // zoomed far out: no grid
  ctx.strokeStyle = "#26364d"; ctx.lineWidth = 1; ctx.fillStyle = "#3c5170"; ctx.font = "10px sans-serif";
  for (let j = Math.floor(y0 / g - 0.5); j <= Math.ceil(y1 / g + 0.5); j++) {
    const y = (j + 0.5) * g;
    ctx.beginPath();
    for (let s = 0; s <= 20; s++) {
      const p = toPx(...planeToLatLon(x0 + (x1 - x0) * s / 20, y, o));
      s ? ctx.lineTo(...p) : ctx.moveTo(...p);
    }
    ctx.stroke();
  }
  for (let i = Math.floor(x0 / g - 0.5); i <= Math.ceil(x1 / g + 0.5); i++) {
    const x = (i + 0.5) * g;
    ctx.beginPath();
    for (let s = 0; s <= 20; s++) {
      const p = toPx(...planeToLatLon(x, y0 + (y1 - y0) * s / 20, o));
      s ? ctx.lineTo(...p) : ctx.moveTo(...p);
    }
    ctx.stroke();
  }
}

function drawScale() {
  const v = state.view, [lat] = fromPx(canvas.width / 2, canvas.height / 2);
  const mpp = v.res * Math.cos(lat * Math.PI / 180), want = 120 * mpp;
  const step = 10 ** Math.floor(Math.log10(want)), m = [1, 2, 5, 10].map((f) => f * step).filter((x) => x <= want).pop();
  $("scale-bar").style.width = `${m / mpp}px`;
  $("scale-text").textContent = m >= 1000 ? `${m / 1000} km` : `${m} m`;
}

function inAltitude(t) {
  const lo = parseFloat($("alt-lo").value), hi = parseFloat($("alt-hi").value);
  return t.alt_m === null || ((isNaN(lo) || t.alt_m >= lo) && (isNaN(hi) || t.alt_m <= hi));
}

function drawPath(rows, colour) {          // rows: [tau, lat, lon, alt, radius]; circles: 95 % of the position
  const v = state.view;
  ctx.strokeStyle = colour; ctx.lineWidth = 2; ctx.beginPath();
  rows.forEach((r, k) => { const p = toPx(r[1], r[2]); k ? ctx.lineTo(...p) : ctx.moveTo(...p); });
  ctx.stroke();
  ctx.lineWidth = 1; ctx.globalAlpha = 0.5;
  for (const r of rows.slice(1)) {
    const p = toPx(r[1], r[2]), px = r[4] / (v.res * Math.cos(r[1] * Math.PI / 180));
    ctx.beginPath(); ctx.arc(p[0], p[1], Math.max(px, 2), 0, 2 * Math.PI); ctx.stroke();
  }
  ctx.globalAlpha = 1;
}

function pathAt(rows, age, t) {            // position t seconds from now on a predicted path (held at its ends)
  const tau = t + age;
  if (tau <= rows[0][0]) return [rows[0][1], rows[0][2]];
  for (let k = 1; k < rows.length; k++) {
    if (tau <= rows[k][0]) {
      const f = (tau - rows[k - 1][0]) / (rows[k][0] - rows[k - 1][0]);
      return [rows[k - 1][1] + f * (rows[k][1] - rows[k - 1][1]), rows[k - 1][2] + f * (rows[k][2] - rows[k - 1][2])];
    }
  }
  const r = rows[rows.length - 1];
  return [r[1], r[2]];
}

function closestApproach(a, b) {           // of two predicted paths, in 1 s steps: [t, pa, pb, metres]
  const ta = state.byHex.get(a), tb = state.byHex.get(b), ra = state.pred[a], rb = state.pred[b];
  if (!ta || !tb || !ra || !rb) return null;
  const end = Math.min(ra[ra.length - 1][0] - ta.age_s, rb[rb.length - 1][0] - tb.age_s);
  let best = null;
  for (let t = 0; t <= Math.max(end, 0); t += 1) {
    const pa = pathAt(ra, ta.age_s, t), pb = pathAt(rb, tb.age_s, t), d = distM(pa, pb);
    if (!best || d < best[3]) best = [t, pa, pb, d];
  }
  return best;
}

function draw() {
  const t0 = performance.now();
  const w = canvas.clientWidth, h = canvas.clientHeight;
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  ctx.fillStyle = "#10151c"; ctx.fillRect(0, 0, w, h);
  if (!state.view) return;
  drawTiles();
  drawGrid(state.status);
  drawScale();
  const inAlert = new Set(state.open.flatMap((a) => [a.a, a.b]));
  ctx.font = "11px sans-serif";
  for (const t of state.tracks) {
    if (!inAltitude(t) && !inAlert.has(t.hex)) continue;
    const colour = t.stale ? "#66707c" : inAlert.has(t.hex) ? "#ff6b6b" : "#7cc4ff";
    ctx.strokeStyle = colour; ctx.globalAlpha = 0.6; ctx.lineWidth = 1; ctx.beginPath();
    t.trail.forEach((q, k) => { const p = toPx(q[0], q[1]); k ? ctx.lineTo(...p) : ctx.moveTo(...p); });
    ctx.stroke(); ctx.globalAlpha = 1;
    const [x, y] = toPx(t.lat, t.lon);
    ctx.fillStyle = colour; ctx.beginPath(); ctx.arc(x, y, t.hex === state.selected ? 5 : 3, 0, 2 * Math.PI); ctx.fill();
    if (t.heading !== null) {
      const a = t.heading * Math.PI / 180;
      ctx.beginPath(); ctx.moveTo(x, y); ctx.lineTo(x + 10 * Math.sin(a), y - 10 * Math.cos(a)); ctx.stroke();
    }
    ctx.fillText(`${t.call || t.hex} ${t.alt_m === null ? "" : Math.round(t.alt_m) + " m"}${t.stale ? " stale" : ""}${t.frozen ? " frozen" : ""}`, x + 6, y - 6);
  }
  for (const a of state.open) {
    const colour = a.id === state.selAlert ? "#ffd84d" : "#ff6b6b";
    for (const hx of [a.a, a.b]) if (state.pred[hx]) drawPath(state.pred[hx], colour);
    const ca = closestApproach(a.a, a.b);
    if (ca) {
      const p = toPx(...ca[1]), q = toPx(...ca[2]);
      ctx.setLineDash([4, 3]); ctx.strokeStyle = colour; ctx.beginPath(); ctx.moveTo(...p); ctx.lineTo(...q); ctx.stroke();
      ctx.setLineDash([]); ctx.fillStyle = colour;
      ctx.fillText(`${Math.round(ca[3])} m in ${ca[0]} s`, (p[0] + q[0]) / 2 + 6, (p[1] + q[1]) / 2 + 12);
    }
  }
  if (state.selected && state.pred[state.selected] && !inAlert.has(state.selected)) drawPath(state.pred[state.selected], "#c9a8ff");
  window.__screen.draws += 1;
  window.__screen.lastDrawMs = performance.now() - t0;
}

// -- the side panel (text only: textContent, never innerHTML)
function cell(tr, text) { const td = document.createElement("td"); td.textContent = text; tr.appendChild(td); return td; }
function label(hex) { const t = state.byHex.get(hex); return t && t.call ? `${t.call} (${hex})` : hex; }

function renderOpen() {
  const body = $("open").tBodies[0];
  body.replaceChildren();
  const rows = [...state.open].sort((x, y) => (y.t > x.t ? 1 : y.t < x.t ? -1 : 0));     // newest first
  for (const a of rows) {
    const tr = document.createElement("tr"), p = a.probability;
    tr.className = `alert ${p === null || p >= 0.1 ? "high" : "mid"}${a.id === state.selAlert ? " sel" : ""}${state.acked.has(a.id) ? " acked" : ""}`;
    tr.dataset.id = a.id;
    cell(tr, `${label(a.a)} – ${label(a.b)}`);
    cell(tr, p === null ? "–" : p.toFixed(3));
    cell(tr, `${Math.round(a.time_to_conflict_s)} s`);
    cell(tr, `${Math.round(a.predicted_horizontal_m)} / ${Math.round(a.predicted_vertical_m)}`);
    const td = cell(tr, "");
    if (state.acked.has(a.id)) td.textContent = `ack ${state.acked.get(a.id)}`;
    else {
      const b = document.createElement("button"); b.textContent = "ack"; b.className = "ack";
      b.addEventListener("click", (ev) => { ev.stopPropagation(); acknowledge(a.id); });
      td.appendChild(b);
    }
    tr.addEventListener("click", () => selectAlert(a));
    body.appendChild(tr);
  }
}

function renderClosed() {
  const body = $("closed").tBodies[0];
  body.replaceChildren();
  for (const r of state.closed) {
    const tr = document.createElement("tr");
    tr.dataset.id = r.id;
    cell(tr, `${r.a} – ${r.b}`); cell(tr, r.t.slice(11, 19)); cell(tr, r.reason || "");
    body.appendChild(tr);
  }
}

function renderTrack() {
  const box = $("track"), t = state.byHex.get(state.selected);
  if (!t) { box.textContent = state.selected ? `${state.selected}: no longer tracked` : "click a track on the map"; return; }
  const dl = document.createElement("dl");
  for (const [k, v] of [["ident", t.hex], ["callsign", t.call || "–"], ["altitude", t.alt_m === null ? "–" : `${t.alt_m} m`],
                        ["speed", t.speed_ms === null ? "–" : `${t.speed_ms} m/s`], ["heading", t.heading === null ? "–" : `${t.heading}°`],
                        ["last report", `${t.age_s} s ago${t.stale ? " (stale)" : ""}${t.frozen ? ", position frozen" : ""}`]]) {
    const dt = document.createElement("dt"), dd = document.createElement("dd");
    dt.textContent = k; dd.textContent = v; dl.append(dt, dd);
  }
  box.replaceChildren(dl);
}

function renderStatus(st) {
  $("s-rate").textContent = st.reports_per_s ?? "–";
  $("s-lat").textContent = st.latency_p50_ms === null ? "–" : `${st.latency_p50_ms} / ${st.latency_p99_ms} ms`;
  $("s-tracks").textContent = st.tracks;
  $("s-open").textContent = st.alerts_open;
  const silent = $("s-silent");
  silent.textContent = st.feed_silent ? "FEED SILENT" : "";
  silent.className = st.feed_silent ? "bad" : "";
  const drops = Object.entries(st.skipped).sort((a, b) => b[1] - a[1]).slice(0, 4);
  $("s-drops").textContent = drops.length ? drops.map(([k, v]) => `${k} ${v}`).join(", ") : "none";
}

// -- actions
function selectTrack(hex) {
  state.selected = hex;
  if (state.page !== null) fetch(`select?page=${state.page}&hex=${encodeURIComponent(hex)}`).catch(() => {});
  renderTrack(); draw();
}
function fit(points, margin = 1.6) {      // centre and zoom the view on (lat, lon) points
  if (!points.length) return;
  const xy = points.map((p) => merc(p[0], p[1]));
  const xs = xy.map((p) => p[0]), ys = xy.map((p) => p[1]);
  const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  state.view.cx = (x0 + x1) / 2; state.view.cy = (y0 + y1) / 2;
  state.view.res = Math.max(0.5, margin * Math.max((x1 - x0) / canvas.width, (y1 - y0) / canvas.height));
}
function selectAlert(a) {
  state.selAlert = a.id;
  const pts = [a.a, a.b].flatMap((h) => (state.pred[h] || []).map((r) => [r[1], r[2]]));
  for (const h of [a.a, a.b]) { const t = state.byHex.get(h); if (t) pts.push([t.lat, t.lon]); }
  fit(pts, 2.5);
  renderOpen(); draw();
}
function acknowledge(id) {
  fetch("ack", { method: "POST", headers: { "Content-Type": "application/json" },
                 body: JSON.stringify({ id, by: $("who").value || "operator" }) }).catch(() => {});
}
let audio = null;
function beep() {
  if (!$("sound").checked) return;
  audio = audio || new AudioContext();
  const o = audio.createOscillator(), g = audio.createGain();
  o.frequency.value = 880; g.gain.value = 0.1; o.connect(g).connect(audio.destination);
  o.start(); o.stop(audio.currentTime + 0.15);
}

function takeRecords(records) {
  let fresh = false;
  for (const r of records) {
    if (r.state === "ack") state.acked.set(r.id, r.by);
    else if (r.state === "closed" && !state.closed.some((c) => c.id === r.id)) {
      state.closed.unshift(r); state.closed.length = Math.min(state.closed.length, 50);
    }
    else if (r.state === "new" && !state.seenNew.has(r.id)) { state.seenNew.add(r.id); fresh = true; }
  }
  return fresh;
}

function onSnapshot(snap) {
  window.__screen.snapshots += 1;
  window.__screen.lastSnapshotWall = Date.now();
  const c = snap.tracks;                    // columns, one list per field (screen/snapshot.py)
  state.tracks = c.hex.map((hex, k) => ({ hex, call: c.call[k], lat: c.lat[k], lon: c.lon[k], alt_m: c.alt_m[k],
    speed_ms: c.speed_ms[k], heading: c.heading[k], age_s: c.age_s[k], stale: c.stale[k], frozen: c.frozen[k],
    trail: c.trail_lat[k].map((la, j) => [la, c.trail_lon[k][j]]) }));
  state.open = snap.open; state.pred = snap.pred; state.status = snap.status;
  state.byHex = new Map(state.tracks.map((t) => [t.hex, t]));
  if (snap.tiles !== undefined) state.tiles = snap.tiles;
  if (!state.view && snap.status.origin) {               // first: every track in view
    const [x, y] = merc(...snap.status.origin);
    state.view = { cx: x, cy: y, res: 10 };
    if (state.tracks.length) fit(state.tracks.map((t) => [t.lat, t.lon]), 1.3);
  }
  if (takeRecords(snap.records)) beep();
  renderStatus(snap.status); renderOpen(); renderClosed(); renderTrack();
  draw();
}

function connect() {
  const es = new EventSource("events");
  es.addEventListener("hello", (ev) => {
    const h = JSON.parse(ev.data);
    state.page = h.page; state.tiles = h.tiles;
    takeRecords(h.recent);
    $("link").textContent = "live"; $("link").className = "good";
    if (state.selected) selectTrack(state.selected);
  });
  es.onmessage = (ev) => onSnapshot(JSON.parse(ev.data));
  es.onerror = () => { $("link").textContent = "connection lost: retrying"; $("link").className = "bad"; };
}

// -- pan and zoom
let drag = null;
canvas.addEventListener("mousedown", (ev) => { drag = [ev.offsetX, ev.offsetY, ev.offsetX, ev.offsetY]; });
window.addEventListener("mouseup", (ev) => {
  if (drag && Math.hypot(ev.offsetX - drag[2], ev.offsetY - drag[3]) < 4 && ev.target === canvas) pick(ev.offsetX, ev.offsetY);
  drag = null;
});
canvas.addEventListener("mousemove", (ev) => {
  if (!drag || !state.view) return;
  state.view.cx -= (ev.offsetX - drag[0]) * state.view.res; state.view.cy += (ev.offsetY - drag[1]) * state.view.res;
  drag[0] = ev.offsetX; drag[1] = ev.offsetY; draw();
});
canvas.addEventListener("wheel", (ev) => {
  if (!state.view) return;
  ev.preventDefault();
  state.view.res *= ev.deltaY > 0 ? 1.25 : 0.8; draw();
}, { passive: false });
function pick(px, py) {
  let best = null, bd = 12;
  for (const t of state.tracks) {
    const [x, y] = toPx(t.lat, t.lon), d = Math.hypot(x - px, y - py);
    if (d < bd) { bd = d; best = t.hex; }
  }
  if (best) selectTrack(best);
}
window.__screen.select = selectTrack;
window.__screen.state = state;
for (const id of ["alt-lo", "alt-hi"]) $(id).addEventListener("input", draw);
window.addEventListener("resize", draw);
connect();
