// reach studio: the take list, a 3D view of the skeleton, a timeline with what the automatic
// labeller looked at, and the keys that confirm, correct or reject a take's label.
// Every string from the server is shown with textContent (take notes are user text).
import * as THREE from "three";
import { OrbitControls } from "/static/vendor/three/OrbitControls.js";

const PICK_RGB = [255, 0, 200];
const PLACE_RGB = [0, 220, 255];
const LEFT_RGB = [40, 90, 200];
const RIGHT_RGB = [230, 120, 20];
const MID_RGB = [50, 50, 50];
const OTHER_RGB = [175, 175, 175];
const ABSENT = 255, NOT_TRACKED = 0, INFERRED = 1;

// The token: read once from the address reach studio printed (?token=...), kept in this tab's
// sessionStorage (same origin and port only, so a reload keeps working; never a cookie, which
// every server on localhost would receive) and removed from the address bar, so it is neither
// in the history nor in what the page would send on as a referrer.
const TOKEN_KEY = "reach-studio-token";
const token = (() => {
  const params = new URLSearchParams(location.search);
  const given = params.get("token");
  if (given) {
    try { sessionStorage.setItem(TOKEN_KEY, given); } catch (e) { /* storage off: this load still works */ }
    params.delete("token");
    const rest = params.toString();
    history.replaceState(history.state, "", location.pathname + (rest ? `?${rest}` : "") + location.hash);
    return given;
  }
  try { return sessionStorage.getItem(TOKEN_KEY) || ""; } catch (e) { return ""; }
})();
const $ = (id) => document.getElementById(id);
const rgb = (c) => new THREE.Color(c[0] / 255, c[1] / 255, c[2] / 255);
const css = (c) => `rgb(${c[0]},${c[1]},${c[2]})`;

// Instrumentation the browser tests and `reach bench --only studio` read.
const probe = window.__studio = {
  ready: false, key: null, frame: 0, playing: false, drawnFrames: 0,
  openStartedAt: 0, firstFrameMs: null, playback: null, lastError: null,
};

const state = {
  info: null, takes: [], key: null, take: null, frame: 0, playing: false, speed: 1,
  undo: [], pending: {}, dataset: null, polling: null, liveTimer: null,
};

// --- server -------------------------------------------------------------------------------
async function api(path, options = {}) {
  const headers = Object.assign({ Authorization: `Bearer ${token}` }, options.headers || {});
  const response = await fetch(path, Object.assign({}, options, { headers }));
  return response;
}

async function apiJson(path, options) {
  const response = await api(path, options);
  const body = await response.json();
  if (!response.ok && response.status !== 409) throw new Error(body.error || response.statusText);
  return { status: response.status, body };
}

function decodeFrames(buffer) {
  const view = new DataView(buffer);
  const magic = String.fromCharCode(...new Uint8Array(buffer, 0, 4));
  if (magic !== "RCHF") throw new Error("not a frames message");
  const headerLength = view.getUint32(4, true);
  const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 8, headerLength)));
  const F = header.frames, B = header.bodies, J = header.joints;
  let at = 8 + headerLength;
  const times = new Float32Array(buffer, at, F); at += 4 * F;
  const joints = new Float32Array(buffer, at, F * B * J * 3); at += 4 * F * B * J * 3;
  const states = new Uint8Array(buffer, at, F * B * J);
  return { header, times, joints, states, F, B, J };
}

function appendFrames(take, more) {
  // The live tail: frames from `start` on are appended when the body count matches.
  if (more.F === 0) return take;
  if (more.B !== take.B || more.header.start !== take.F) return more.header.start === 0 ? more : null;
  const cat = (a, b, Type) => { const out = new Type(a.length + b.length); out.set(a); out.set(b, a.length); return out; };
  return {
    header: Object.assign({}, take.header, more.header, { start: 0 }),
    times: cat(take.times, more.times, Float32Array),
    joints: cat(take.joints, more.joints, Float32Array),
    states: cat(take.states, more.states, Uint8Array),
    F: take.F + more.F, B: take.B, J: take.J,
  };
}

// --- the 3D view ----------------------------------------------------------------------------
const view = {};

function initView() {
  const host = $("view3d");
  view.renderer = new THREE.WebGLRenderer({ antialias: false, preserveDrawingBuffer: true });
  view.renderer.setPixelRatio(1);
  host.appendChild(view.renderer.domElement);
  view.scene = new THREE.Scene();
  view.scene.background = new THREE.Color(0xffffff);
  view.camera = new THREE.PerspectiveCamera(45, 1, 0.05, 50);
  view.controls = new OrbitControls(view.camera, view.renderer.domElement);
  view.controls.addEventListener("change", () => render());
  view.scene.add(new THREE.AmbientLight(0xffffff, 0.8));
  const sun = new THREE.DirectionalLight(0xffffff, 0.6);
  sun.position.set(1, 3, -2);
  view.scene.add(sun);
  view.floor = new THREE.GridHelper(6, 24, 0xb0b0b0, 0xdedede);
  view.scene.add(view.floor);
  const goal = (c) => new THREE.Mesh(new THREE.SphereGeometry(0.045, 20, 14), new THREE.MeshBasicMaterial({ color: rgb(c) }));
  view.pick = goal(PICK_RGB); view.place = goal(PLACE_RGB);
  view.scene.add(view.pick, view.place);
  view.trails = new THREE.Group();
  view.scene.add(view.trails);
  view.bodies = new THREE.Group();
  view.scene.add(view.bodies);
  new ResizeObserver(resize).observe(host);
  resize();
}

function resize() {
  const host = $("view3d");
  const w = Math.max(host.clientWidth, 50), h = Math.max(host.clientHeight, 50);
  view.renderer.setSize(w, h, false);
  view.camera.aspect = w / h;
  view.camera.updateProjectionMatrix();
  render();
}

const shared = {};
function sharedParts() {
  // One set of joint meshes' geometries and materials for every take: a take change only
  // makes its bones' small buffers (and frees the last take's).
  if (!shared.sphere) {
    shared.sphere = new THREE.SphereGeometry(0.018, 10, 8);
    shared.ring = new THREE.TorusGeometry(0.02, 0.005, 6, 16);
    shared.actorSolid = new THREE.MeshLambertMaterial({ color: 0x333333 });
    shared.otherSolid = new THREE.MeshLambertMaterial({ color: 0xaaaaaa });
    shared.actorRing = new THREE.MeshBasicMaterial({ color: 0x333333 });
    shared.otherRing = new THREE.MeshBasicMaterial({ color: 0xaaaaaa });
    shared.bones = new THREE.LineBasicMaterial({ vertexColors: true });
  }
  return shared;
}

function freeBodies() {
  for (const part of view.bodyParts || []) {
    part.bones.geometry.dispose();
    part.solid.dispose();
    part.hollow.dispose();
  }
  view.bodies.clear();
}

function buildBodies(take) {
  freeBodies();
  const parts = sharedParts();
  view.bodyParts = [];
  const parents = state.info.parents;
  const kinds = take.header.kinds || [];
  for (let b = 0; b < take.B; b++) {
    const actor = b === 0 || kinds[b] === "sample" || kinds[b] === "real";
    const group = new THREE.Group();
    const positions = new Float32Array((take.J - 1) * 2 * 3);
    const colors = new Float32Array((take.J - 1) * 2 * 3);
    let k = 0;
    for (let j = 0; j < take.J; j++) {
      if (parents[j] < 0) continue;
      const name = state.info.joint_names[j];
      const c = !actor ? OTHER_RGB : kinds[b] === "real" ? [120, 120, 120]
        : name.endsWith("Left") ? LEFT_RGB : name.endsWith("Right") ? RIGHT_RGB : MID_RGB;
      for (let e = 0; e < 2; e++) colors.set([c[0] / 255, c[1] / 255, c[2] / 255], (2 * k + e) * 3);
      k++;
    }
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute("position", new THREE.BufferAttribute(positions, 3));
    geometry.setAttribute("color", new THREE.BufferAttribute(colors, 3));
    const bones = new THREE.LineSegments(geometry, parts.bones);
    bones.frustumCulled = false;
    const solid = new THREE.InstancedMesh(parts.sphere, actor ? parts.actorSolid : parts.otherSolid, take.J);
    const hollow = new THREE.InstancedMesh(parts.ring, actor ? parts.actorRing : parts.otherRing, take.J);
    solid.frustumCulled = hollow.frustumCulled = false;
    group.add(bones, solid, hollow);
    view.bodies.add(group);
    view.bodyParts.push({ bones, solid, hollow, offset: bodyOffset(take, b) });
  }
}

function bodyOffset(take, b) {
  // Generated samples and their nearest real takes stand side by side, a metre apart.
  if (!take.header.kinds) return [0, 0, 0];
  return [(b - (take.B - 1) / 2) * 1.0, 0, 0];
}

const _m = new THREE.Matrix4(), _zero = new THREE.Matrix4().makeScale(0, 0, 0);
const _q = new THREE.Quaternion(), _s = new THREE.Vector3(1, 1, 1), _p = new THREE.Vector3();

function joint(take, f, b, j) {
  const i = ((f * take.B + b) * take.J + j) * 3;
  return [take.joints[i], take.joints[i + 1], take.joints[i + 2]];
}

function jointState(take, f, b, j) { return take.states[(f * take.B + b) * take.J + j]; }

function drawFrame(f) {
  const take = state.take;
  if (!take || !view.bodyParts) return;
  const parents = state.info.parents;
  for (let b = 0; b < take.B; b++) {
    const part = view.bodyParts[b], o = part.offset;
    const pos = part.bones.geometry.attributes.position.array;
    let k = 0;
    for (let j = 0; j < take.J; j++) {
      if (parents[j] < 0) continue;
      const sa = jointState(take, f, b, j), sb = jointState(take, f, b, parents[j]);
      const shown = sa !== ABSENT && sb !== ABSENT && sa !== NOT_TRACKED && sb !== NOT_TRACKED;
      const a = joint(take, f, b, j), p = joint(take, f, b, parents[j]);
      const base = k * 6;
      if (shown) {
        pos[base] = a[0] + o[0]; pos[base + 1] = a[1] + o[1]; pos[base + 2] = a[2] + o[2];
        pos[base + 3] = p[0] + o[0]; pos[base + 4] = p[1] + o[1]; pos[base + 5] = p[2] + o[2];
      } else {
        for (let e = 0; e < 6; e++) pos[base + e] = 0;
      }
      k++;
    }
    part.bones.geometry.attributes.position.needsUpdate = true;
    for (let j = 0; j < take.J; j++) {
      const s = jointState(take, f, b, j);
      const a = joint(take, f, b, j);
      if (s === ABSENT || s === NOT_TRACKED) {
        part.solid.setMatrixAt(j, _zero); part.hollow.setMatrixAt(j, _zero); continue;
      }
      _p.set(a[0] + o[0], a[1] + o[1], a[2] + o[2]);
      if (s === INFERRED) {
        _q.copy(view.camera.quaternion);
        part.hollow.setMatrixAt(j, _m.compose(_p, _q, _s)); part.solid.setMatrixAt(j, _zero);
      } else {
        _q.identity();
        part.solid.setMatrixAt(j, _m.compose(_p, _q, _s)); part.hollow.setMatrixAt(j, _zero);
      }
    }
    part.solid.instanceMatrix.needsUpdate = true;
    part.hollow.instanceMatrix.needsUpdate = true;
  }
  render();
  probe.frame = f;
  probe.drawnFrames++;
  if (probe.openStartedAt && probe.firstFrameMs === null) {
    probe.firstFrameMs = performance.now() - probe.openStartedAt;
  }
}

function render() { if (view.renderer) view.renderer.render(view.scene, view.camera); }

function setGoals(label, offset = [0, 0, 0]) {
  const put = (mesh, g) => {
    mesh.visible = Array.isArray(g) && g.length === 3 && g.every(Number.isFinite);
    if (mesh.visible) mesh.position.set(g[0] + offset[0], g[1] + offset[1], g[2] + offset[2]);
  };
  put(view.pick, label && label.pick);
  put(view.place, label && label.place);
}

function setTrails(take) {
  for (const line of view.trails.children) { line.geometry.dispose(); line.material.dispose(); }
  view.trails.clear();
  const hands = state.info.hands;  // {left: index, right: index}
  for (const [side, c] of [["left", LEFT_RGB], ["right", RIGHT_RGB]]) {
    const points = [];
    for (let f = 0; f < take.F; f++) {
      const s = jointState(take, f, 0, hands[side]);
      if (s === ABSENT || s === NOT_TRACKED) continue;
      const p = joint(take, f, 0, hands[side]);
      const o = view.bodyParts[0].offset;
      points.push(new THREE.Vector3(p[0] + o[0], p[1] + o[1], p[2] + o[2]));
    }
    if (points.length > 1) {
      const line = new THREE.Line(new THREE.BufferGeometry().setFromPoints(points),
        new THREE.LineBasicMaterial({ color: rgb(c), transparent: true, opacity: 0.55 }));
      view.trails.add(line);
    }
  }
}

function floorFor(take) {
  // The take's floor clip plane (nx, ny, nz, w): n.p + w = 0, placed under the actor.
  const centre = actorCentre(take);
  view.floor.quaternion.identity();
  const plane = take.header.floor;
  if (plane) {
    const n = new THREE.Vector3(plane[0], plane[1], plane[2]).normalize();
    view.floor.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), n);
    const t = -(n.dot(centre) + plane[3]);
    view.floor.position.copy(centre.clone().addScaledVector(n, t));
  } else {
    view.floor.position.set(centre.x, lowestFoot(take), centre.z);
  }
}

function actorCentre(take) {
  const c = new THREE.Vector3(); let n = 0;
  for (let f = 0; f < take.F; f += Math.max(1, Math.floor(take.F / 30))) {
    for (let b = 0; b < (take.header.kinds ? take.B : 1); b++) {
      const p = joint(take, f, b, 0);
      if (jointState(take, f, b, 0) !== ABSENT && p.every(Number.isFinite)) {
        const o = bodyOffset(take, b);
        c.add(new THREE.Vector3(p[0] + o[0], p[1] + o[1], p[2] + o[2])); n++;
      }
    }
  }
  return n ? c.multiplyScalar(1 / n) : new THREE.Vector3(0, 0, 2.5);
}

function lowestFoot(take) {
  let low = Infinity;
  for (let f = 0; f < take.F; f++) for (const j of state.info.feet) {
    const y = joint(take, f, 0, j)[1];
    if (Number.isFinite(y) && y < low) low = y;
  }
  return Number.isFinite(low) ? low : -0.8;
}

function setView(which) {
  const take = state.take;
  const target = take ? actorCentre(take) : new THREE.Vector3(0, 0, 2.5);
  const bodyFrame = take && take.header.frame_space === "body";
  const distance = take && take.header.kinds ? 2.2 + take.B * 0.6 : 3.0;
  if (which === "front") {
    // From the sensor for recorded takes; from the body's front for the body frame.
    if (bodyFrame) view.camera.position.set(target.x, target.y + 0.2, target.z + distance);
    else view.camera.position.set(0, 0.1, Math.min(target.z - distance, 0));
  } else if (which === "side") {
    view.camera.position.set(target.x + distance, target.y + 0.2, target.z);
  } else {
    view.camera.position.set(target.x, target.y + distance + 1.0, target.z + 0.001);
  }
  view.controls.target.copy(target);
  view.controls.update();
  if (state.take) drawFrame(state.frame); else render();
}

// --- the timeline ---------------------------------------------------------------------------
function handCurves(take) {
  // What the automatic pass looked at: the hands' speed, and the carrying hand's distance to
  // each goal, frame by frame.
  const hands = state.info.hands, F = take.F;
  const label = take.header.label || {};
  const speed = { left: new Float32Array(F), right: new Float32Array(F) };
  for (const side of ["left", "right"]) {
    for (let f = 1; f < F; f++) {
      const a = joint(take, f - 1, 0, hands[side]), b = joint(take, f, 0, hands[side]);
      const dt = Math.max(take.times[f] - take.times[f - 1], 1e-3);
      const d = Math.hypot(b[0] - a[0], b[1] - a[1], b[2] - a[2]) / dt;
      speed[side][f] = Number.isFinite(d) ? d : NaN;
    }
    speed[side][0] = speed[side][1] || 0;
  }
  const point = (f) => {
    const l = joint(take, f, 0, hands.left), r = joint(take, f, 0, hands.right);
    if (label.hands === "left") return l;
    if (label.hands === "right") return r;
    return [(l[0] + r[0]) / 2, (l[1] + r[1]) / 2, (l[2] + r[2]) / 2];
  };
  const dist = (g) => {
    const out = new Float32Array(F);
    for (let f = 0; f < F; f++) {
      const p = point(f);
      out[f] = g ? Math.hypot(p[0] - g[0], p[1] - g[1], p[2] - g[2]) : NaN;
    }
    return out;
  };
  return { speed, toPick: dist(label.pick), toPlace: dist(label.place) };
}

let plotCache = null;
function drawPlots() {
  const canvas = $("plots");
  const w = canvas.clientWidth || 900, h = canvas.height;
  if (canvas.width !== w) canvas.width = w;
  const g = canvas.getContext("2d");
  const take = state.take;
  if (!take || take.F < 2) { g.clearRect(0, 0, w, h); return; }
  const x = (f) => 30 + (w - 40) * f / (take.F - 1);
  const key = JSON.stringify([w, take.F, take.header.label, state.pending]);
  if (!plotCache || plotCache.key !== key || plotCache.take !== take) {
    const off = document.createElement("canvas");
    off.width = w; off.height = h;
    drawCurves(off.getContext("2d"), take, w, h, x);
    plotCache = { key, take, canvas: off };
  }
  g.clearRect(0, 0, w, h);
  g.drawImage(plotCache.canvas, 0, 0);
  g.strokeStyle = "#000"; g.lineWidth = 1; g.beginPath(); g.moveTo(x(state.frame), 0); g.lineTo(x(state.frame), h); g.stroke();
}

function drawCurves(g, take, w, h, x) {
  const label = Object.assign({}, take.header.label || {}, state.pending);
  const seg = label.segment;
  if (Array.isArray(seg)) {
    g.fillStyle = "rgba(80,120,200,0.10)";
    g.fillRect(x(seg[0]), 0, x(seg[1]) - x(seg[0]), h);
  }
  const curves = state.curves || (state.curves = handCurves(take));
  const half = h / 2 - 6;
  const lane = (values, top, max, colour) => {
    g.strokeStyle = colour; g.lineWidth = 1.4; g.beginPath();
    let started = false;
    for (let f = 0; f < take.F; f++) {
      const v = values[f];
      if (!Number.isFinite(v)) { started = false; continue; }
      const y = top + half - half * Math.min(v / max, 1);
      if (started) g.lineTo(x(f), y); else { g.moveTo(x(f), y); started = true; }
    }
    g.stroke();
  };
  g.fillStyle = "#666"; g.font = "11px sans-serif";
  g.fillText("hand speed (0-2 m/s)", 34, 11);
  g.fillText("distance to goal (0-1 m)", 34, h / 2 + 11);
  lane(curves.speed.left, 2, 2, css(LEFT_RGB));
  lane(curves.speed.right, 2, 2, css(RIGHT_RGB));
  lane(curves.toPick, h / 2 + 4, 1, css(PICK_RGB));
  lane(curves.toPlace, h / 2 + 4, 1, css(PLACE_RGB));
  const mark = (f, colour) => {
    if (!Number.isInteger(f)) return;
    g.strokeStyle = colour; g.lineWidth = 2; g.beginPath(); g.moveTo(x(f), 0); g.lineTo(x(f), h); g.stroke();
  };
  mark(label.pick_frame, css(PICK_RGB));
  mark(label.place_frame, css(PLACE_RGB));
}

function seek(f) {
  if (!state.take) return;
  state.frame = Math.max(0, Math.min(state.take.F - 1, Math.round(f)));
  $("scrub").value = String(state.frame);
  $("frame-no").textContent = `frame ${state.frame} / ${state.take.F - 1}`;
  drawFrame(state.frame);
  drawPlots();
}

// Playback: the frame shown is the one whose time has come, so slow drawing skips frames
// instead of slowing the motion. `probe.playback` counts frames shown late or never.
let playStart = 0, playFrom = 0, lastShown = -1;
function play(on) {
  state.playing = probe.playing = on;
  $("play").textContent = on ? "Pause" : "Play";
  if (!on || !state.take) return;
  if (state.frame >= state.take.F - 1) seek(0);
  playFrom = state.take.times[state.frame];
  playStart = performance.now();
  lastShown = state.frame;
  probe.playback = { shown: 0, late: 0, skipped: 0, ticks: [] };
  requestAnimationFrame(tick);
}

function tick(now) {
  if (!state.playing || !state.take) return;
  const take = state.take;
  const t = playFrom + (now - playStart) / 1000 * state.speed;
  let f = state.frame;
  while (f + 1 < take.F && take.times[f + 1] <= t) f++;
  const stats = probe.playback;
  stats.ticks.push(now);
  if (f !== lastShown) {
    const period = f > 0 ? (take.times[f] - take.times[f - 1]) : 1 / 30;
    stats.skipped += Math.max(0, f - lastShown - 1);
    if (t - take.times[f] > period / state.speed + 1e-6) stats.late++;
    stats.shown++;
    lastShown = f;
    seek(f);
  }
  if (f >= take.F - 1 && !isRecording()) { play(false); return; }
  requestAnimationFrame(tick);
}

function isRecording() { return state.take && state.take.header.status === "recording"; }

// --- the take list ----------------------------------------------------------------------------
function pct(v) { return v === null || v === undefined ? "" : (100 * v).toFixed(1); }

function sortedTakes() {
  const by = $("sort").value, status = $("filter-status").value, text = $("search").value.trim().toLowerCase();
  let rows = state.takes.filter((t) => (!status || t.status === status) &&
    (!text || t.id.toLowerCase().includes(text) || String((t.label || {}).notes || "").toLowerCase().includes(text)));
  const q = (t, k) => (t.quality ? t.quality[k] : null) ?? -1;
  const keys = {
    id: (t) => t.id, status: (t) => t.status, frames: (t) => -t.frames,
    inferred: (t) => -q(t, "inferred_fraction"), jitter: (t) => -q(t, "jitter_mm"),
    gaps: (t) => -q(t, "gaps_over_50ms"), review: (t) => (needsReview(t) ? 0 : 1),
  };
  const key = keys[by] || keys.id;
  rows = rows.slice().sort((a, b) => { const ka = key(a), kb = key(b); return ka < kb ? -1 : ka > kb ? 1 : (a.id < b.id ? -1 : 1); });
  return rows;
}

function needsReview(t) { return t.review && t.label_status !== "confirmed" && t.label_status !== "rejected"; }

let listSignature = "";
function renderList() {
  const body = $("takes").querySelector("tbody");
  const signature = JSON.stringify([state.takes, $("sort").value, $("filter-status").value, $("search").value]);
  if (signature === listSignature) { markCurrent(); return; }
  listSignature = signature;
  body.replaceChildren();
  for (const t of sortedTakes()) {
    const tr = document.createElement("tr");
    tr.dataset.key = t.id;
    if (t.id === state.key) tr.className = "current";
    const cells = [t.id, t.status, t.frames, t.duration_s.toFixed(1), pct(t.quality && t.quality.inferred_fraction),
      t.quality && t.quality.jitter_mm !== null ? t.quality.jitter_mm.toFixed(1) : "", t.quality ? t.quality.gaps_over_50ms : "",
      needsReview(t) ? "yes" : "", t.version];
    cells.forEach((v, i) => {
      const td = document.createElement("td");
      td.textContent = String(v);
      if (i === 1) td.className = `status-${t.status}`;
      tr.appendChild(td);
    });
    tr.addEventListener("click", () => openTake(t.id));
    body.appendChild(tr);
  }
  const counts = {};
  for (const t of state.takes) counts[t.status] = (counts[t.status] || 0) + 1;
  $("counts").textContent = Object.entries(counts).map(([k, v]) => `${k} ${v}`).join(" · ");
  const select = $("filter-status");
  const have = new Set([...select.options].map((o) => o.value));
  for (const s of Object.keys(counts)) if (!have.has(s)) { const o = document.createElement("option"); o.value = o.textContent = s; select.appendChild(o); }
}

function markCurrent() {
  for (const tr of $("takes").querySelectorAll("tbody tr.current")) tr.className = "";
  const tr = $("takes").querySelector(`tbody tr[data-key="${CSS.escape(state.key || "")}"]`);
  if (tr) tr.className = "current";
}

function currentRow() { return state.takes.find((t) => t.id === state.key); }

async function refreshList() {
  const { body } = await apiJson("/api/takes");
  state.takes = body.takes;
  renderList();
  const row = currentRow();
  if (row) showLabel(row);
}

function moveInList(step) {
  const rows = sortedTakes();
  const i = rows.findIndex((t) => t.id === state.key);
  const next = rows[Math.max(0, Math.min(rows.length - 1, (i < 0 ? 0 : i + step)))];
  if (next && next.id !== state.key) openTake(next.id);
}

// --- one take -------------------------------------------------------------------------------
async function openTake(key) {
  play(false);
  clearInterval(state.liveTimer);
  probe.openStartedAt = performance.now();
  probe.firstFrameMs = null;
  state.key = probe.key = key;
  state.pending = {};
  markCurrent();
  const row = currentRow();
  if (row) showLabel(row);
  const response = await api(`/api/takes/${encodeURIComponent(key)}/frames`);
  if (!response.ok) { say((await response.json()).error, true); return; }
  if (state.key !== key) return;  // another take was chosen meanwhile
  showTake(decodeFrames(await response.arrayBuffer()));
  if (isRecording()) state.liveTimer = setInterval(followLive, 400);
}

function showTake(take, frame = 0) {
  state.take = take;
  state.curves = null;
  buildBodies(take);
  const label = take.header.label || {};
  setGoals(label, take.header.kinds ? [0, 0, 0] : [0, 0, 0]);
  setTrails(take);
  floorFor(take);
  $("scrub").max = String(Math.max(take.F - 1, 0));
  setView("front");
  seek(frame);
}

async function followLive() {
  // While a take is being recorded, fetch what was written since and show the newest frame.
  if (!state.take || !isRecording()) { clearInterval(state.liveTimer); return; }
  const key = state.key;
  const response = await api(`/api/takes/${encodeURIComponent(key)}/frames?start=${state.take.F}`);
  if (!response.ok || state.key !== key) return;
  const more = decodeFrames(await response.arrayBuffer());
  const merged = appendFrames(state.take, more);
  const ended = more.header.status !== "recording";
  if (merged === null || merged.B !== state.take.B) {
    const full = await api(`/api/takes/${encodeURIComponent(key)}/frames`);
    if (full.ok && state.key === key) showTake(decodeFrames(await full.arrayBuffer()), 0);
  } else if (merged !== state.take) {
    merged.header.status = more.header.status;
    state.take = merged; state.curves = null;
    $("scrub").max = String(merged.F - 1);
    setTrails(merged);
    seek(merged.F - 1);
  } else {
    state.take.header.status = more.header.status;
  }
  if (ended) { clearInterval(state.liveTimer); refreshList(); }
}

function showLabel(row) {
  $("take-title").textContent = `Take ${row.id}`;
  const label = Object.assign({}, row.label || {}, state.pending);
  const fmt = (v) => Array.isArray(v) ? v.map((x) => Number(x).toFixed(3)).join(", ") : (v ?? "");
  const fields = [
    ["status", row.status], ["label", row.label_status], ["version", row.version], ["frames", row.frames],
    ["pick frame", label.pick_frame], ["place frame", label.place_frame], ["pick (m)", fmt(label.pick)],
    ["place (m)", fmt(label.place)], ["segment", Array.isArray(label.segment) ? label.segment.join(" to ") : ""], ["hands", label.hands],
    ["confidence", label.confidence], ["review", row.review ? "yes" : "no"], ["reason", label.reason],
    ["notes", label.notes], ["by", label.labelled_by], ["at", label.labelled_at],
  ];
  if (row.error) fields.push(["error", row.error]);
  const dl = $("label-fields");
  dl.replaceChildren();
  for (const [k, v] of fields) {
    const dt = document.createElement("dt"); dt.textContent = k;
    const dd = document.createElement("dd"); dd.textContent = v === null || v === undefined ? "" : String(v);
    dl.append(dt, dd);
  }
  const editable = !["recording", "damaged"].includes(row.status) && !String(row.id).startsWith("dataset/");
  for (const id of ["set-pick", "set-place", "confirm", "reject", "note"]) $(id).disabled = !editable;
}

function say(text, error = false) {
  const m = $("message");
  m.textContent = text || "";
  m.className = error ? "error" : "";
  if (error) probe.lastError = text;
}

// --- edits ----------------------------------------------------------------------------------
const UNDOABLE = ["status", "reason", "pick_frame", "place_frame", "notes"];

async function edit(changes, { undoing = false } = {}) {
  const row = currentRow();
  if (!row) return false;
  const before = {};
  for (const k of UNDOABLE) before[k] = (row.label || {})[k] ?? null;
  const payload = Object.assign({ version: row.version }, changes);
  const { status, body } = await apiJson(`/api/takes/${encodeURIComponent(row.id)}/label`, {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(payload),
  }).catch((e) => ({ status: 0, body: { error: e.message } }));
  if (status === 409) {
    say(`Not saved: ${body.error}. The label shown is now the current one.`, true);
    await refreshList();
    return false;
  }
  if (status !== 200) { say(`Not saved: ${body.error}`, true); return false; }
  if (!undoing) state.undo.push({ key: row.id, before });
  state.pending = {};
  const i = state.takes.findIndex((t) => t.id === body.id);
  if (i >= 0) state.takes[i] = body;
  renderList();
  showLabel(body);
  if (state.take) { state.take.header.label = body.label; setGoals(body.label); state.curves = null; drawFrame(state.frame); drawPlots(); }
  say(undoing ? "Undone." : `Saved (version ${body.version}).`);
  return true;
}

function setFrame(which) {
  const row = currentRow();
  if (!row || !state.take) return;
  const label = Object.assign({}, row.label || {}, state.pending);
  label[which] = state.frame;
  if (!Number.isInteger(label.pick_frame) || !Number.isInteger(label.place_frame)) {
    state.pending[which] = state.frame;
    showLabel(row); drawPlots();
    say(`${which === "pick_frame" ? "Pick" : "Place"} frame ${state.frame} noted; now set the ${which === "pick_frame" ? "place (2)" : "pick (1)"} frame.`);
    return;
  }
  edit({ pick_frame: label.pick_frame, place_frame: label.place_frame });
}

function ask(question) {
  return new Promise((resolve) => {
    const form = $("ask"), input = $("ask-text");
    $("ask-label").textContent = question;
    form.hidden = false; input.value = ""; input.focus();
    const done = (value) => { form.hidden = true; form.onsubmit = null; input.onkeydown = null; resolve(value); };
    form.onsubmit = (e) => { e.preventDefault(); done(input.value.trim()); };
    input.onkeydown = (e) => { if (e.key === "Escape") done(null); e.stopPropagation(); };
  });
}

async function reject() {
  const reason = await ask("Why is this take rejected?");
  if (reason) edit({ status: "rejected", reason });
}

async function note() {
  const text = await ask("Note");
  if (text) {
    const row = currentRow();
    const notes = [((row && row.label) || {}).notes, text].filter(Boolean).join("; ");
    edit({ notes });
  }
}

async function undo() {
  const last = state.undo.pop();
  if (!last) { say("Nothing to undo."); return; }
  if (last.key !== state.key) await openTake(last.key);
  const ok = await edit(last.before, { undoing: true });
  if (!ok) state.undo.push(last);
}

// --- dataset and model panels ----------------------------------------------------------------
async function initDataset() {
  const { body } = await apiJson("/api/dataset");
  state.dataset = body;
  $("dataset-panel").hidden = false;
  $("dataset-splits").textContent = Object.entries(body.splits).map(([k, v]) => `${k} ${v}`).join(" · ");
  $("dataset-card").textContent = body.card;
  const tbody = $("dataset-takes").querySelector("tbody");
  for (const t of body.takes) {
    const tr = document.createElement("tr");
    for (const v of [t.index, `${t.session}/${t.take_id}`, t.split, t.mirrored ? "mirrored" : ""]) {
      const td = document.createElement("td"); td.textContent = String(v); tr.appendChild(td);
    }
    tr.addEventListener("click", () => openDatasetTake(t.index));
    tbody.appendChild(tr);
  }
}

async function openDatasetTake(i) {
  play(false);
  state.key = probe.key = `dataset/${i}`;
  renderList();
  const response = await api(`/api/dataset/takes/${i}/frames`);
  if (!response.ok) { say((await response.json()).error, true); return; }
  const take = decodeFrames(await response.arrayBuffer());
  $("take-title").textContent = `Dataset take ${i}`;
  showLabel({ id: `dataset/${i}`, status: take.header.label.status, label_status: "", version: "", frames: take.F, label: take.header.label });
  showTake(take);
}

function parseVec(text) {
  const v = text.split(",").map((s) => Number(s.trim()));
  return v.length === 3 && v.every(Number.isFinite) ? v : null;
}

async function generate() {
  const pick = parseVec($("gen-pick").value), place = parseVec($("gen-place").value);
  const n = Number($("gen-n").value);
  if (!pick || !place) { say("Goals are three numbers each: x, y, z", true); return; }
  say("Generating...");
  const response = await api("/api/generate", {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify({ pick, place, n }),
  });
  if (!response.ok) { say((await response.json()).error, true); return; }
  play(false);
  const take = decodeFrames(await response.arrayBuffer());
  state.key = probe.key = "generated";
  renderList();
  $("take-title").textContent = `Generated: ${take.header.kinds.filter((k) => k === "sample").length} samples, ${take.header.nearest.length} nearest real`;
  showTake(take);
  // Each motion has its own copy of the goals, offset like the body.
  say(`Samples left, nearest real takes right (${take.header.nearest.map((t) => t.take_id).join(", ") || "none"}).`);
  play(true);
}

// --- keys and start-up -------------------------------------------------------------------------
function onKey(e) {
  if (e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement) return;
  const actions = {
    " ": () => play(!state.playing), ArrowRight: () => seek(state.frame + 1), ArrowLeft: () => seek(state.frame - 1),
    j: () => moveInList(1), k: () => moveInList(-1), ArrowDown: () => moveInList(1), ArrowUp: () => moveInList(-1),
    1: () => setFrame("pick_frame"), 2: () => setFrame("place_frame"), c: () => edit({ status: "confirmed" }),
    r: () => reject(), n: () => note(), u: () => undo(), f: () => setView("front"), s: () => setView("side"),
    t: () => setView("top"),
  };
  const action = actions[e.key];
  if (action && !e.ctrlKey && !e.metaKey && !e.altKey) { e.preventDefault(); action(); }
}

async function start() {
  if (!token) throw new Error("no token: open the address reach studio printed (it carries the token)");
  initView();
  const { body: info } = await apiJson("/api/info");
  state.info = info;
  $("sessions").textContent = Object.keys(info.sessions).join(", ");
  $("who").textContent = `editing as ${info.by}`;
  $("play").onclick = () => play(!state.playing);
  $("speed").onchange = (e) => { state.speed = Number(e.target.value); if (state.playing) play(true); };
  $("scrub").oninput = (e) => { play(false); seek(Number(e.target.value)); };
  $("plots").onclick = (e) => {
    if (!state.take) return;
    const r = e.target.getBoundingClientRect();
    seek((e.clientX - r.left - 30) / (r.width - 40) * (state.take.F - 1));
  };
  for (const [id, fn] of [["view-front", () => setView("front")], ["view-side", () => setView("side")], ["view-top", () => setView("top")],
    ["set-pick", () => setFrame("pick_frame")], ["set-place", () => setFrame("place_frame")], ["confirm", () => edit({ status: "confirmed" })],
    ["reject", reject], ["note", note], ["undo", undo], ["generate", generate]]) $(id).onclick = fn;
  for (const id of ["sort", "filter-status", "search"]) $(id).addEventListener("input", renderList);
  document.addEventListener("keydown", onKey);
  if (info.model) $("model-panel").hidden = false;
  if (info.dataset) initDataset().catch((e) => say(e.message, true));
  await refreshList();
  const first = state.takes.find(needsReview) || state.takes[0];
  if (first) await openTake(first.id);
  probe.ready = true;
  // Live: new takes appear, and statuses change, while capture records into the session.
  state.polling = setInterval(() => refreshList().catch(() => {}), 1500);
}

start().catch((e) => { say(`The studio could not start: ${e.message}`, true); probe.lastError = e.message; });
