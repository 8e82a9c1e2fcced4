// Flatland's live view: draws the newest frame from the view's socket at
// the display's rate (requestAnimationFrame), sends goals as commands.
// Frames are the view's scene (flatland-view's scene::Frame), JSON.
"use strict";

const state = {
  frame: null,        // the newest frame
  selected: null,     // "rig:<name>" or "hopper:<name>"
  socket: null,
  messages: 0,        // frames received
  frames: 0,          // frames drawn
  fps: 0,
  lastFpsAt: performance.now(),
  lastFpsFrames: 0,
  reply: null,
};
// For tests and the curious: the page's own figures.
window.flatlandView = state;

const $ = (id) => document.getElementById(id);
const DISK_RADIUS = 3;   // cm, the paper's
const BATTER_LENGTH = 70; // cm, the max reach

function connect() {
  const url = (location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws";
  const ws = new WebSocket(url);
  state.socket = ws;
  ws.onopen = () => { $("conn").textContent = "live"; };
  ws.onclose = () => {
    $("conn").textContent = "disconnected: retrying";
    state.socket = null;
    setTimeout(connect, 1000);
  };
  ws.onerror = () => { /* onclose follows */ };
  ws.onmessage = (ev) => {
    let m;
    try { m = JSON.parse(ev.data); } catch (e) { return; }
    if (m.type === "error" || m.type === "ok") {
      state.reply = m;
      const r = $("reply");
      r.textContent = m.message;
      r.className = m.type === "error" ? "error" : "";
      return;
    }
    state.messages += 1;
    state.frame = m;
  };
}

function send(obj) {
  if (state.socket && state.socket.readyState === WebSocket.OPEN) {
    state.socket.send(JSON.stringify(obj));
    return true;
  }
  return false;
}

function numbers(text) {
  return text.split(",").map((s) => Number(s.trim()));
}

function selectedRig() {
  if (!state.frame || !state.selected || !state.selected.startsWith("rig:")) return null;
  const name = state.selected.slice(4);
  return state.frame.rigs.find((r) => r.name === name) || null;
}

function selectedHopper() {
  if (!state.frame || !state.selected || !state.selected.startsWith("hopper:")) return null;
  const name = state.selected.slice(7);
  return state.frame.hoppers.find((h) => h.name === name) || null;
}

function goal(mode) {
  const rig = selectedRig();
  if (!rig) return;
  let g = [];
  if (mode === "juggle") g = numbers($("goal-juggle").value);
  if (mode === "reach") g = numbers($("goal-reach").value);
  if (g.some((v) => !Number.isFinite(v))) {
    $("reply").textContent = "the goal must be numbers";
    $("reply").className = "error";
    return;
  }
  send({ type: "goal", rig: rig.name, mode, goal: g });
}

$("juggle").onclick = () => goal("juggle");
$("reach").onclick = () => goal("reach");
$("stop").onclick = () => goal("stop");
$("planner-toggle").onclick = () => {
  const on = state.frame && state.frame.planner_switch;
  send({ type: "planner", run: !on });
};

// --- the node selector ---
function nodesBar(f) {
  const bar = $("nodes");
  const keys = [];
  for (const r of f.rigs) keys.push(["rig:" + r.name, "rig " + r.name, r.present]);
  for (const h of f.hoppers) keys.push(["hopper:" + h.name, "hopper " + h.name, h.present]);
  if (!state.selected || !keys.some((k) => k[0] === state.selected)) {
    state.selected = keys.length ? keys[0][0] : null;
  }
  const sig = keys.map((k) => k.join("|")).join(",") + "#" + state.selected;
  if (bar.dataset.sig === sig) return;
  bar.dataset.sig = sig;
  bar.replaceChildren();
  for (const [key, label, present] of keys) {
    const b = document.createElement("button");
    b.dataset.key = key;
    if (key === state.selected) b.className = "selected";
    const dot = document.createElement("span");
    dot.className = present ? "dot on" : "dot";
    b.append(dot, label);
    b.onclick = () => { state.selected = key; };
    bar.append(b);
  }
}

// --- the table ---
function fit(canvas) {
  const dpr = window.devicePixelRatio || 1;
  const w = canvas.clientWidth, h = canvas.clientHeight;
  if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
    canvas.width = Math.round(w * dpr);
    canvas.height = Math.round(h * dpr);
  }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  return [ctx, w, h];
}

// A map from cm (table frame, y up) to the canvas.
function frameOf(bounds, w, h) {
  const [x0, x1, y0, y1] = bounds;
  const pad = 28;
  const s = Math.min((w - 2 * pad) / (x1 - x0), (h - 2 * pad) / (y1 - y0));
  const ox = (w - s * (x1 - x0)) / 2, oy = (h - s * (y1 - y0)) / 2;
  return {
    s,
    x: (x) => ox + (x - x0) * s,
    y: (y) => h - oy - (y - y0) * s,
  };
}

function grid(ctx, m, bounds) {
  const [x0, x1, y0, y1] = bounds;
  ctx.lineWidth = 1;
  ctx.font = "11px system-ui";
  ctx.fillStyle = "#5b6672";
  for (let x = Math.ceil(x0 / 10) * 10; x <= x1; x += 10) {
    ctx.strokeStyle = x % 50 === 0 ? "#26303b" : "#161d25";
    ctx.beginPath(); ctx.moveTo(m.x(x), m.y(y0)); ctx.lineTo(m.x(x), m.y(y1)); ctx.stroke();
    if (x % 50 === 0) ctx.fillText(x + "", m.x(x) + 2, m.y(y0) + 12);
  }
  for (let y = Math.ceil(y0 / 10) * 10; y <= y1; y += 10) {
    ctx.strokeStyle = y % 50 === 0 ? "#26303b" : "#161d25";
    ctx.beginPath(); ctx.moveTo(m.x(x0), m.y(y)); ctx.lineTo(m.x(x1), m.y(y)); ctx.stroke();
    if (y % 50 === 0) ctx.fillText(y + "", m.x(x0) - 24, m.y(y) + 4);
  }
  ctx.strokeStyle = "#3c4856";
  ctx.lineWidth = 2;
  ctx.strokeRect(m.x(x0), m.y(y1), (x1 - x0) * m.s, (y1 - y0) * m.s);
  ctx.fillText("cm", m.x(x1) - 16, m.y(y0) + 12);
}

function disk(ctx, m, [x, y, phi], style, dashed) {
  ctx.save();
  ctx.strokeStyle = style;
  ctx.lineWidth = 2;
  if (dashed) ctx.setLineDash([4, 3]);
  ctx.beginPath();
  ctx.arc(m.x(x), m.y(y), DISK_RADIUS * m.s, 0, 2 * Math.PI);
  ctx.stroke();
  // Orientation: a radius at phi.
  ctx.beginPath();
  ctx.moveTo(m.x(x), m.y(y));
  ctx.lineTo(m.x(x + DISK_RADIUS * Math.cos(phi)), m.y(y + DISK_RADIUS * Math.sin(phi)));
  ctx.stroke();
  ctx.restore();
}

// The batter: from its pivot at its angle, in its own frame (facing).
function batter(ctx, m, pose, theta, style, width) {
  const [px, py, facing] = pose;
  ctx.save();
  ctx.strokeStyle = style;
  ctx.lineWidth = width;
  ctx.lineCap = "round";
  ctx.beginPath();
  ctx.moveTo(m.x(px), m.y(py));
  ctx.lineTo(m.x(px + facing * BATTER_LENGTH * Math.cos(theta)), m.y(py + BATTER_LENGTH * Math.sin(theta)));
  ctx.stroke();
  ctx.fillStyle = style;
  ctx.beginPath();
  ctx.arc(m.x(px), m.y(py), 4, 0, 2 * Math.PI);
  ctx.fill();
  ctx.restore();
}

function cross(ctx, m, x, y, style, label) {
  const r = 7;
  ctx.save();
  ctx.strokeStyle = style;
  ctx.lineWidth = 2;
  ctx.beginPath();
  ctx.moveTo(m.x(x) - r, m.y(y)); ctx.lineTo(m.x(x) + r, m.y(y));
  ctx.moveTo(m.x(x), m.y(y) - r); ctx.lineTo(m.x(x), m.y(y) + r);
  ctx.stroke();
  if (label) { ctx.fillStyle = style; ctx.font = "11px system-ui"; ctx.fillText(label, m.x(x) + 9, m.y(y) - 8); }
  ctx.restore();
}

let tableMap = null;

function drawRig(ctx, w, h, rig) {
  const est = rig.estimate;
  const bounds = est ? est.table : [-30, 120, -40, 120];
  const m = frameOf(bounds, w, h);
  tableMap = m;
  grid(ctx, m, bounds);
  if (est && est.goal) cross(ctx, m, est.goal[0], est.goal[1], "#ffb347", est.goal_mode.toLowerCase());
  const plan = rig.plan;
  if (plan) {
    ctx.save();
    ctx.strokeStyle = "rgba(79,176,255,0.75)";
    ctx.setLineDash([6, 4]);
    ctx.lineWidth = 1.5;
    for (const seg of plan.path) {
      ctx.beginPath();
      seg.forEach(([x, y], i) => (i ? ctx.lineTo(m.x(x), m.y(y)) : ctx.moveTo(m.x(x), m.y(y))));
      ctx.stroke();
    }
    ctx.restore();
    for (const b of plan.bats) cross(ctx, m, b.x, b.y, "rgba(79,176,255,0.9)", null);
  }
  for (const a of rig.apexes.slice(-8)) {
    ctx.fillStyle = "rgba(255,179,71,0.35)";
    ctx.beginPath(); ctx.arc(m.x(a.x), m.y(a.y), 2.5, 0, 2 * Math.PI); ctx.fill();
  }
  const st = rig.status;
  if (st) {
    batter(ctx, m, rig.pose, st.theta_desired, "rgba(216,222,230,0.25)", 2);
    batter(ctx, m, rig.pose, st.theta, st.batter === "HOLD" ? "#ff5d5d" : "#d8dee6", 5);
  } else {
    batter(ctx, m, rig.pose, 0, "#444", 3);
  }
  if (rig.truth && rig.truth.disk) disk(ctx, m, rig.truth.disk, "rgba(92,207,122,0.9)", true);
  if (est) disk(ctx, m, est.disk, "#4fb0ff", false);
  // Legend.
  ctx.font = "12px system-ui";
  const legend = [["#4fb0ff", "estimate"], ["rgba(92,207,122,0.9)", "truth (simulation)"],
                  ["rgba(79,176,255,0.75)", "plan"], ["#ffb347", "goal"]];
  legend.forEach(([c, t], i) => { ctx.fillStyle = c; ctx.fillText("■ " + t, 12, 18 + 16 * i); });
}

function drawHopper(ctx, w, h, hop) {
  const est = hop.estimate, st = hop.status;
  const stones = st ? st.terrain : [];
  const cx = est ? est.body[0] : 0;
  const bounds = [cx - 60, cx + 60, -10, 60];
  const m = frameOf(bounds, w, h);
  tableMap = null;
  grid(ctx, m, bounds);
  ctx.fillStyle = "#3a4654";
  if (!stones.length) {
    ctx.fillRect(m.x(bounds[0]), m.y(0), (bounds[1] - bounds[0]) * m.s, 6);
  }
  stones.forEach(([l, r, top], i) => {
    const a = Math.max(l === null ? bounds[0] : l, bounds[0]);
    const b = Math.min(r === null ? bounds[1] : r, bounds[1]);
    if (b <= a) return;
    ctx.fillStyle = st && i === st.next_stone ? "#4a6a3a" : "#3a4654";
    ctx.fillRect(m.x(a), m.y(top), (b - a) * m.s, m.y(bounds[2]) - m.y(top));
  });
  if (est) {
    const [x, y, phi] = est.body;
    const L = (st && st.leg_length) || 10;
    const d = (st && st.hip_offset) || 0;
    const hip = [x - d * Math.sin(phi), y + d * Math.cos(phi)];
    const foot = [hip[0] + L * Math.sin(est.leg_angle), hip[1] - L * Math.cos(est.leg_angle)];
    ctx.save();
    ctx.strokeStyle = "#d8dee6"; ctx.lineWidth = 3;
    ctx.beginPath(); ctx.moveTo(m.x(hip[0]), m.y(hip[1])); ctx.lineTo(m.x(foot[0]), m.y(foot[1])); ctx.stroke();
    ctx.translate(m.x(x), m.y(y)); ctx.rotate(-phi);
    ctx.strokeStyle = st && st.fallen ? "#ff5d5d" : "#4fb0ff"; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.ellipse(0, 0, 7 * m.s, 3 * m.s, 0, 0, 2 * Math.PI); ctx.stroke();
    ctx.restore();
  }
}

function fact(dl, name, value) {
  const dt = document.createElement("dt"); dt.textContent = name;
  const dd = document.createElement("dd"); dd.textContent = value;
  dl.append(dt, dd);
}

const fmt = (v, d = 1) => (v === null || v === undefined ? "—" : Number(v).toFixed(d));

function panel(f) {
  const rig = selectedRig(), hop = selectedHopper();
  const dl = $("facts");
  dl.replaceChildren();
  let faults = [];
  if (rig) {
    $("node-title").textContent = "rig " + rig.name + (rig.present ? "" : " (gone)");
    const st = rig.status, est = rig.estimate, plan = rig.plan;
    fact(dl, "batter", st ? st.batter : "—");
    fact(dl, "goal", st ? st.mode + " #" + st.goal_sequence : "—");
    fact(dl, "bats", st ? st.bats : "—");
    fact(dl, "plan", plan ? plan.mode + (plan.reach_bats_left ? " (" + plan.reach_bats_left + " bats left)" : "") + (plan.exact ? ", exact" : "") : "none");
    fact(dl, "plan age", plan ? fmt(plan.age_ms, 0) + " ms (" + fmt(plan.behind_ms, 0) + " ms of rig time)" : "—");
    fact(dl, "planner", est ? (est.planner_id || "none yet") + (est.planner_silent ? " (silent)" : "") : "—");
    fact(dl, "planners up", f.planners.length ? f.planners.join(", ") : "none");
    fact(dl, "disk", est ? "(" + fmt(est.disk[0]) + ", " + fmt(est.disk[1]) + ") cm, " + fmt(est.measurement_age_ms, 0) + " ms since a frame" : "—");
    fact(dl, "tracking", st ? fmt(st.tracking_error_mrad) + " mrad, torque " + fmt(st.torque, 2) + " N m" : "—");
    fact(dl, "plans", st ? st.plans_applied + " applied, " + st.plans_refused + " refused" : "—");
    if (rig.goal_sent) {
      const g = rig.goal_sent;
      fact(dl, "goal sent", g.mode + " #" + g.sequence + ": " + (g.taken === null ? "waiting" : g.taken ? "taken" : "NOT taken within 2 s"));
    }
    if (st) faults = st.faults;
    if (!rig.present) faults = faults.concat(["rig not heard: its bridge is down or unreachable"]);
  } else if (hop) {
    $("node-title").textContent = "hopper " + hop.name + (hop.present ? "" : " (gone)");
    const st = hop.status, est = hop.estimate;
    fact(dl, "touchdowns", est ? est.touchdowns : "—");
    fact(dl, "stone", st ? st.stone + " → " + st.next_stone : "—");
    fact(dl, "this flight", st ? st.source : "—");
    fact(dl, "plans / fallbacks", st ? st.plans + " / " + st.fallbacks : "—");
    fact(dl, "body", est ? "(" + fmt(est.body[0]) + ", " + fmt(est.body[1]) + ") cm" : "—");
    fact(dl, "state", st ? (st.fallen ? "FALLEN" : st.finished ? "finished" : "hopping") : "—");
    if (st) faults = st.faults;
  } else {
    $("node-title").textContent = "No rig or hopper heard yet";
  }
  const alert = $("alert");
  const text = faults.join("\n");
  if (alert.textContent !== text) alert.textContent = text;
  alert.className = faults.length ? "on" : "";
  $("control").classList.toggle("hidden", !(f.control && rig));
  const sw = f.planner_switch;
  $("planner-section").classList.toggle("hidden", sw === null || sw === undefined);
  $("planner-toggle").textContent = sw ? "Stop planner" : "Start planner";
  const d = f.dropped;
  const mal = Object.entries(d.malformed).map(([k, v]) => v + " " + k).join(", ");
  $("dropped").textContent =
    "fps " + state.fps.toFixed(0) + ", " + f.clients + " page(s), " + f.taken + " messages taken\n" +
    "dropped: " + (mal || "no malformed messages") +
    (d.names_refused ? ", " + d.names_refused + " for refused names" : "") +
    (d.socket_garbage + d.socket_oversize ? ", " + (d.socket_garbage + d.socket_oversize) + " bad page messages" : "") +
    (d.commands_refused ? ", " + d.commands_refused + " commands refused" : "") +
    (d.connections_refused ? ", " + d.connections_refused + " pages refused" : "") +
    (d.frames_skipped ? ", " + d.frames_skipped + " frames skipped" : "") +
    (d.last_malformed ? "\nlast: " + d.last_malformed : "");
}

function apexPlot(rig) {
  const [ctx, w, h] = fit($("apex"));
  ctx.clearRect(0, 0, w, h);
  const errs = rig ? rig.apexes.filter((a) => a.error !== null) : [];
  if (!errs.length) {
    ctx.fillStyle = "#5b6672"; ctx.font = "12px system-ui";
    ctx.fillText("no apex yet", 8, h / 2);
    return;
  }
  const max = Math.max(1, ...errs.map((a) => a.error));
  const bw = (w - 30) / Math.max(errs.length, 10);
  ctx.fillStyle = "#5b6672"; ctx.font = "10px system-ui";
  ctx.fillText(max.toFixed(1), 0, 10); ctx.fillText("0", 0, h - 2);
  errs.forEach((a, i) => {
    const bh = (a.error / max) * (h - 14);
    ctx.fillStyle = a.error < 1 ? "#5ccf7a" : a.error < 5 ? "#ffb347" : "#ff5d5d";
    ctx.fillRect(28 + i * bw, h - bh, Math.max(1, bw - 2), bh);
  });
}

function draw() {
  const f = state.frame;
  const [ctx, w, h] = fit($("table"));
  ctx.clearRect(0, 0, w, h);
  if (f) {
    nodesBar(f);
    const rig = selectedRig(), hop = selectedHopper();
    if (rig) drawRig(ctx, w, h, rig);
    else if (hop) drawHopper(ctx, w, h, hop);
    panel(f);
    $("apex").parentElement.classList.toggle("hidden", !rig);
    apexPlot(rig);
  }
  state.frames += 1;
  const now = performance.now();
  if (now - state.lastFpsAt >= 1000) {
    state.fps = ((state.frames - state.lastFpsFrames) * 1000) / (now - state.lastFpsAt);
    state.lastFpsAt = now;
    state.lastFpsFrames = state.frames;
    send({ type: "fps", fps: state.fps });
  }
  requestAnimationFrame(draw);
}

// A click on the table sets the juggle apex there.
$("table").addEventListener("click", (ev) => {
  if (!tableMap) return;
  const r = ev.target.getBoundingClientRect();
  const px = ev.clientX - r.left, py = ev.clientY - r.top;
  // Invert the map numerically: x and y are linear.
  const x0 = tableMap.x(0), x1 = tableMap.x(1), y0 = tableMap.y(0), y1 = tableMap.y(1);
  const x = (px - x0) / (x1 - x0), y = (py - y0) / (y1 - y0);
  $("goal-juggle").value = x.toFixed(1) + ", " + y.toFixed(1);
});

connect();
requestAnimationFrame(draw);
