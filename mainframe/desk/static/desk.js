// udssc control desk: draws the map and the fleet from the daemon's WebSocket frames.
"use strict";
const COLORS = { run: "#26a640", armed: "#f2a619", hold: "#4d80e6", idle: "#8c8c8c",
                 stop: "#d93333", fault: "#d93333", never: "#4d4d4d", down: "#4d4d4d",
                 tracked: "#9b4dca", untracked: "#4d4d4d" };  // human-driven: tracked only
// A human-driven car has no link ("none"): its mode says whether motion capture sees it.
const linkOk = (link) => link === "up" || link === "none";
const canvas = document.getElementById("map");
const ctx = canvas.getContext("2d");
const token = new URLSearchParams(location.search).get("token");
let map = null, sock = null, last = null;
// What the tests and the benchmark read: frames received and drawn, and the rate.
window.deskStats = { frames: 0, fps: 0, lastT: null, cars: {} };
let fpsCount = 0, fpsStart = performance.now();

function fit() {
  // The map takes what the window leaves beside the table, square, redrawn on resize.
  const side = Math.max(320, Math.min(window.innerWidth * 0.5, window.innerHeight - 80));
  canvas.width = canvas.height = Math.floor(side);
  if (map) { drawMap(); if (last) last.cars.forEach(drawCar); }
}
window.addEventListener("resize", fit);
// The view: the routes' bounding box plus a margin, square pixels.
function bounds() {
  if (map.bounds) return map.bounds;
  let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
  for (const r of map.routes) for (const [x, y] of r.points) {
    x0 = Math.min(x0, x); y0 = Math.min(y0, y); x1 = Math.max(x1, x); y1 = Math.max(y1, y);
  }
  const m = 0.3;
  map.bounds = [x0 - m, y0 - m, x1 + m, y1 + m];
  return map.bounds;
}
function scale() {
  const [x0, y0, x1, y1] = bounds();
  return Math.min(canvas.width / (x1 - x0), canvas.height / (y1 - y0));
}
function toCanvas(x, y) {
  const [x0, y0] = bounds(), s = scale();
  return [(x - x0) * s, canvas.height - (y - y0) * s];
}
function line(points, color, width) {
  if (points.length < 2) return;
  ctx.strokeStyle = color; ctx.lineWidth = width; ctx.beginPath();
  points.forEach(([x, y], i) => { const [u, v] = toCanvas(x, y); i ? ctx.lineTo(u, v) : ctx.moveTo(u, v); });
  ctx.stroke();
}
function drawMap() {
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  const s = scale();
  for (const z of map.zones) {
    line(z.control, "rgba(242,166,25,0.35)", 0.09 * s);
    line(z.conflict, "rgba(217,51,51,0.35)", 0.11 * s);
  }
  for (const r of map.routes) line(r.points, "#999", 0.012 * s);
}
function drawCar(c) {
  const s = scale(), [len, wid, wb] = map.footprint;
  if (c.horizon.length) line(c.horizon, "rgba(77,128,230,0.8)", 0.006 * s);
  if (c.desired) {
    const [u, v] = toCanvas(c.desired[0], c.desired[1]);
    ctx.fillStyle = "#4d80e6"; ctx.beginPath(); ctx.arc(u, v, 0.015 * s, 0, 2 * Math.PI); ctx.fill();
  }
  if (c.x === null) return;
  const state = linkOk(c.link) ? c.mode : c.link;
  const cx = c.x, cy = c.y;  // the tracked reference point is the middle of the footprint
  const [u, v] = toCanvas(cx, cy);
  ctx.save(); ctx.translate(u, v); ctx.rotate(-c.theta);
  ctx.fillStyle = COLORS[state] || "#888"; ctx.strokeStyle = "#222"; ctx.lineWidth = 1;
  ctx.fillRect(-0.5 * len * s, -0.5 * wid * s, len * s, wid * s);
  ctx.strokeRect(-0.5 * len * s, -0.5 * wid * s, len * s, wid * s);
  ctx.restore();
  ctx.fillStyle = "#000"; ctx.font = "11px sans-serif"; ctx.fillText(String(c.id), u + 6, v - 6);
  if (!linkOk(c.link) || c.mode === "fault" || c.mode === "untracked" || c.error !== "none") {
    ctx.strokeStyle = "#d93333"; ctx.lineWidth = 2; ctx.beginPath();
    ctx.arc(u, v, 0.16 * s, 0, 2 * Math.PI); ctx.stroke();
  }
}
function fmt(v) {
  if (v === null || v === undefined) return "-";
  if (typeof v === "number") return Number.isInteger(v) ? String(v) : v.toFixed(3);
  return String(v);
}
function drawTable(rows) {
  const table = document.getElementById("fleet");
  if (!rows.length) return;
  const keys = Object.keys(rows[0]);
  const head = table.tHead;
  if (head.dataset.keys !== keys.join()) {
    head.innerHTML = "<tr>" + keys.map(k => `<th>${k}</th>`).join("") + "</tr>";
    head.dataset.keys = keys.join();
  }
  const body = table.tBodies[0];
  body.innerHTML = rows.map(r => `<tr data-id="${r.vehicle_id}">` + keys.map(k => {
    const bad = (k === "link" && !linkOk(r[k])) || (k === "mode" && r[k] === "untracked") || (k === "last_error" && !["none", "-", ""].includes(r[k]));
    return `<td data-key="${k}"${bad ? ' class="bad"' : ""}>${fmt(r[k])}</td>`;
  }).join("") + "</tr>").join("");
}
function onFrame(f) {
  last = f;
  drawMap();
  f.cars.forEach(drawCar);
  drawTable(f.table);
  document.getElementById("state").textContent = f.state;
  document.getElementById("clock").textContent = f.t === null ? "" : `t = ${f.t.toFixed(1)} s`;
  document.getElementById("events").innerHTML =
    f.events.slice().reverse().map(e => `<li>${e.wall} ${e.level} ${e.name}: ${e.text}</li>`).join("");
  if (f.replay_t !== undefined) {
    document.getElementById("rp-time").textContent = `${f.replay_t.toFixed(1)} / ${map.replay.duration.toFixed(1)} s`;
    const seek = document.getElementById("rp-seek");
    if (document.activeElement !== seek) seek.value = String(f.replay_t);
  }
  const st = window.deskStats;
  st.frames += 1; st.lastT = f.t; fpsCount += 1;
  for (const c of f.cars) st.cars[c.id] = [c.x, c.y];
  const now = performance.now();
  if (now - fpsStart >= 1000) {
    st.fps = fpsCount * 1000 / (now - fpsStart); fpsCount = 0; fpsStart = now;
    document.getElementById("fps").textContent = `${st.fps.toFixed(1)} fps`;
  }
}
function connect() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  sock = new WebSocket(`${proto}://${location.host}/ws`);
  sock.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type === "map") {
      map = m; document.getElementById("scenario").textContent = m.scenario; setupReplay(); drawMap();
    }
    else if (m.type === "frame" && map) onFrame(m);
    else if (m.type === "reply") showReply(m);
  };
  sock.onclose = () => { document.getElementById("state").textContent = "disconnected"; setTimeout(connect, 1000); };
}
function showReply(m) {
  document.getElementById("reply").textContent = (m.ok ? "ok: " : "refused: ") + (m.message || m.state || "");
}
async function command(cmd) {
  const req = JSON.stringify(token ? { cmd, token } : { cmd });
  if (sock && sock.readyState === WebSocket.OPEN) { sock.send(req); return; }
  // No live socket (daemon restarting, network blip): the same command over plain HTTP.
  try {
    const r = await fetch("/api/command", { method: "POST", body: req });
    showReply(await r.json());
  } catch (e) { showReply({ ok: false, message: String(e) }); }
}
for (const b of document.querySelectorAll("button[data-cmd]")) b.onclick = () => command(b.dataset.cmd);
// Replay (udssc replay): play, pause, speed and seek instead of the lifecycle controls.
function send(req) {
  if (token) req.token = token;
  if (sock && sock.readyState === WebSocket.OPEN) sock.send(JSON.stringify(req));
}
function setupReplay() {
  if (!map.replay) return;
  document.getElementById("controls").hidden = true;
  document.getElementById("replay").hidden = false;
  const seek = document.getElementById("rp-seek");
  seek.max = String(map.replay.duration);
  seek.onchange = () => send({ cmd: "seek", t: Number(seek.value) });
  document.getElementById("rp-speed").onchange = (e) => send({ cmd: "speed", speed: Number(e.target.value) });
  for (const b of document.querySelectorAll("button[data-replay]")) b.onclick = () => send({ cmd: b.dataset.replay });
}
fit();
connect();
