// The teleoperation page: keys -> POST /api/sessions/{id}/action -> the new frame on a canvas.
// It uses only the JSON API documented in the README. Key presses are queued and sent one
// at a time, so none is lost and none overtakes another. window.teleop.latencies holds, per
// press, the milliseconds from keydown to the new frame drawn (measured in the page).
"use strict";

const KEYS = {
  w: "MOVE_FORWARD", arrowup: "MOVE_FORWARD", a: "TURN_LEFT", arrowleft: "TURN_LEFT",
  d: "TURN_RIGHT", arrowright: "TURN_RIGHT", q: "LOOK_UP", e: "LOOK_DOWN", " ": "STOP",
};
const MAX_QUEUED_REPEATS = 1; // a held key walks at the server's pace, it does not pile up

const token = new URLSearchParams(location.search).get("token");
const $ = (id) => document.getElementById(id);
const view = $("view");
const ctx = view.getContext("2d");
const state = { session: null, done: true, busy: false, queue: [], path: [], map: null };
window.teleop = { latencies: [], state };

async function api(method, path, body) {
  const headers = { "Content-Type": "application/json" };
  if (token) headers["X-Teleop-Token"] = token;
  const res = await fetch(path, { method, headers, body: body ? JSON.stringify(body) : undefined });
  const data = await res.json().catch(() => ({ error: `HTTP ${res.status}` }));
  if (!res.ok) {
    throw Object.assign(new Error(data.error || `HTTP ${res.status}`), { status: res.status });
  }
  return data;
}

// The session is gone (the server restarted: 404; idle too long: 410; its journal or dataset
// could not be written: 503) or its episode ended elsewhere (409): stop sending, say what
// happened, and let Enter start a new session.
const SESSION_LOST = new Set([404, 409, 410, 503]);
function sessionLost(err) {
  state.queue = [];
  state.done = true;
  if (err.status !== 409) state.session = null;
  message(`${err.message.replace(/[.;:]\s*$/, "")}. Press Enter for a new episode.`);
}

function message(text) { $("message").textContent = text || ""; }

async function draw(frameUrl) {
  const img = new Image();
  img.src = frameUrl;
  await img.decode();
  if (view.width !== img.naturalWidth) { view.width = img.naturalWidth; view.height = img.naturalHeight; }
  ctx.drawImage(img, 0, 0);
  // The draw lands in the next painted frame: wait for it before taking the time.
  await new Promise((resolve) => requestAnimationFrame(resolve));
}

function showEpisode(ep) {
  state.session = ep.session;
  state.done = false;
  state.queue = [];
  const h1 = $("instruction");
  h1.textContent = "Find a ";
  const cat = document.createElement("span");
  cat.className = "category";
  state.category = cat.textContent = ep.category.replace(/_/g, " ");
  h1.appendChild(cat);
  $("step").textContent = ep.step;
  $("max-steps").textContent = ep.max_steps;
  $("episode").textContent = `episode ${ep.episode_id}`;
  $("result").hidden = true;
  message("");
  if (ep.practice) setupMap(ep.map, ep.position, ep.yaw);
  return draw(ep.frame);
}

function showEnd(r) {
  state.done = true;
  state.queue = [];
  const text = $("result-text");
  text.className = r.success ? "success" : "failure";
  text.textContent = r.success
    ? `Found it in ${r.step} steps!`
    : (r.action === "STOP" ? `Not close enough to a ${state.category}`
                           : `Out of steps (${r.step})`);
  $("result").hidden = false;
  $("next").focus();
}

async function send(action, t0) {
  const r = await api("POST", `/api/sessions/${state.session}/action`, { action });
  $("step").textContent = r.step;
  if (r.position) addToPath(r.position, r.yaw, r.storey);
  if (r.frame) await draw(r.frame);
  window.teleop.latencies.push({ action, ms: performance.now() - t0, server_ms: r.server_ms });
  if (r.done) showEnd(r);
}

async function pump() {
  if (state.busy) return;
  state.busy = true;
  try {
    while (state.queue.length && !state.done) {
      const { action, t0 } = state.queue.shift();
      try { await send(action, t0); } catch (err) {
        if (SESSION_LOST.has(err.status)) { sessionLost(err); continue; }
        message(err.message);
        state.queue = [];
      }
    }
  } finally { state.busy = false; }
}

function press(action, t0, repeat) {
  if (state.done || !state.session) return;
  if (repeat && state.queue.length >= MAX_QUEUED_REPEATS) return;
  state.queue.push({ action, t0 });
  pump();
}

document.addEventListener("keydown", (ev) => {
  const t0 = performance.now();
  if (ev.ctrlKey || ev.metaKey || ev.altKey) return;
  const key = ev.key.toLowerCase();
  if (state.done && key === "enter") { ev.preventDefault(); nextEpisode(); return; }
  const action = KEYS[key];
  if (!action) return;
  ev.preventDefault();
  press(action, t0, ev.repeat);
});
$("found").addEventListener("click", () => press("STOP", performance.now(), false));
$("next").addEventListener("click", () => nextEpisode());

async function nextEpisode() {
  if (!state.done) return;
  state.done = false; // no second request while this one runs
  try {
    let ep = null;
    if (state.session) {
      try { ep = await api("POST", `/api/sessions/${state.session}/next`); } catch (err) {
        if (err.status !== 404 && err.status !== 410) throw err;
        state.session = null; // the server restarted or the session expired: a new one
      }
    }
    await showEpisode(ep || await api("POST", "/api/sessions"));
  } catch (err) {
    state.done = true;
    message(err.message);
  }
}

// -- practice map ---------------------------------------------------------------------------
function setupMap(map, position, yaw) {
  $("practice").hidden = false;
  state.map = { ...map, images: [] };
  state.path = [{ p: position, yaw, storey: map.storey }];
  let pending = map.storeys.length;
  map.storeys.forEach((s, i) => {
    const img = new Image();
    img.onload = () => { if (--pending === 0) drawMap(); };
    img.src = s.image;
    state.map.images[i] = img;
  });
}

function addToPath(position, yaw, storey) {
  state.path.push({ p: position, yaw, storey });
  if (state.map) { state.map.storey = storey; drawMap(); }
}

function drawMap() {
  const m = state.map, c = $("map"), g = c.getContext("2d");
  const s = m.storeys[m.storey], img = m.images[m.storey];
  if (!img || !img.complete) return;
  const [x0, x1, z0, z1] = s.extent;
  const scale = Math.min(c.width / (x1 - x0), c.height / (z1 - z0));
  const ox = (c.width - scale * (x1 - x0)) / 2, oz = (c.height - scale * (z1 - z0)) / 2;
  const px = (x) => ox + (x - x0) * scale, pz = (z) => oz + (z - z0) * scale;
  g.fillStyle = "#000";
  g.fillRect(0, 0, c.width, c.height);
  g.imageSmoothingEnabled = false;
  g.drawImage(img, ox, oz, scale * (x1 - x0), scale * (z1 - z0));
  g.strokeStyle = "#4ea1ff";
  g.lineWidth = 2;
  g.beginPath();
  state.path.filter((q) => q.storey === m.storey).forEach((q, i) =>
    i ? g.lineTo(px(q.p[0]), pz(q.p[2])) : g.moveTo(px(q.p[0]), pz(q.p[2])));
  g.stroke();
  const last = state.path[state.path.length - 1], [ax, az] = [px(last.p[0]), pz(last.p[2])];
  g.fillStyle = g.strokeStyle = "#ffb347";
  g.beginPath();
  g.arc(ax, az, 4, 0, 2 * Math.PI);
  g.fill();
  g.beginPath(); // the heading: forward is (-sin yaw, -cos yaw) in (x, z)
  g.moveTo(ax, az);
  g.lineTo(ax - 12 * Math.sin(last.yaw), az - 12 * Math.cos(last.yaw));
  g.stroke();
}

state.done = true;
nextEpisode();
