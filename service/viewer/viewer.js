// somtrack viewer: draws the /ws stream (schema v1) with three.js.
//
// Theory of operation: one WebSocket to ./ws (reconnecting with backoff). The hello message gives
// the skeleton (joints, segments); each frame message replaces the scene's per-subject objects in
// place (spheres per joint, one LineSegments per subject, one Points for unlabeled markers), so
// no geometry is allocated per frame once a subject exists. /healthz and /metrics are polled once
// a second for the side panel. Render is on requestAnimationFrame, decoupled from the frame rate.
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

// --- Axes: the ONE place where DTrack room coordinates become three.js coordinates. ------------
// DTrack room: millimetres, right-handed, Z up. three.js: right-handed, Y up; we draw in metres.
// A rotation of -90 deg about X maps (x, y, z)_room -> (x, z, -y)_three; both are right-handed,
// so nothing is mirrored. The DTrack floor (z = 0) is three's XZ plane (the GridHelper's).
const MM = 0.001;
export function roomToThree(p, out = new THREE.Vector3()) {
  return out.set(p[0] * MM, p[2] * MM, -p[1] * MM);
}

const COLORS = {
  measured: new THREE.Color(0x2ecc71),
  predicted: new THREE.Color(0xf5a623),
  missing: new THREE.Color(0xe74c3c),
  unlabeled: new THREE.Color(0x9aa0a6),
  bone: new THREE.Color(0xd8dee9),
};
// ?ws=URL streams from elsewhere; ?token=T is passed on to /ws and /metrics (service `token`).
const params = new URLSearchParams(location.search);
const token = params.get("token");
function withToken(url) {
  const u = new URL(url, location.href);
  if (token) u.searchParams.set("token", token);
  return u.href;
}
const wsUrl = withToken(params.get("ws") ||
  new URL("ws", location.href).href.replace(/^http/, "ws"));
const httpBase = params.get("http") || new URL(".", location.href).href;

// --- Scene ------------------------------------------------------------------------------------
const container = document.getElementById("view");
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio);
renderer.setClearColor(0x101318);
container.appendChild(renderer.domElement);
const scene = new THREE.Scene();
const camera = new THREE.PerspectiveCamera(45, 1, 0.01, 200);
camera.position.set(3.2, 2.4, 3.6);
const controls = new OrbitControls(camera, renderer.domElement);
controls.target.set(0, 1, 0);
controls.enableDamping = true;
let userMoved = false;
controls.addEventListener("start", () => { userMoved = true; });

// Floor grid in room coordinates: 10 m x 10 m, 0.5 m cells, plus the room axes (X red, Y green,
// Z blue, 0.5 m long) drawn through roomToThree so they show DTrack's own directions.
const grid = new THREE.GridHelper(10, 20, 0x3b4252, 0x262b35);
scene.add(grid);
for (const [axis, color] of [[[500, 0, 0], 0xbf616a], [[0, 500, 0], 0xa3be8c], [[0, 0, 500], 0x5e81ac]]) {
  const g = new THREE.BufferGeometry().setFromPoints([roomToThree([0, 0, 0]), roomToThree(axis)]);
  scene.add(new THREE.Line(g, new THREE.LineBasicMaterial({ color })));
}

const sphereGeometry = new THREE.SphereGeometry(0.03, 16, 12);
const headGeometry = new THREE.SphereGeometry(0.07, 20, 14);
const jointMaterials = {};
for (const s of ["measured", "predicted", "missing"]) {
  // Unlit materials: a joint's pixels have exactly its status colour (the browser test counts them).
  jointMaterials[s] = new THREE.MeshBasicMaterial({ color: COLORS[s] });
}
const boneMaterial = new THREE.LineBasicMaterial({ color: COLORS.bone });
const unlabeledGeometry = new THREE.BufferGeometry();
const unlabeledPoints = new THREE.Points(unlabeledGeometry,
  new THREE.PointsMaterial({ color: COLORS.unlabeled, size: 5, sizeAttenuation: false }));
scene.add(unlabeledPoints);

// --- State ------------------------------------------------------------------------------------
const state = {
  connected: false, connects: 0, hello: null, frames: 0, lastFrame: null,
  fps: 0, latencyMs: null, subjects: {}, unlabeled: 0, health: null, dropped: null,
};
window.somtrackViewer = state; // read by tests and handy in the console
// Where a joint is drawn, in client (CSS) pixels, or null: lets tests hover a joint.
state.project = (subject, joint) => {
  const mesh = subjectObjects.get(subject)?.spheres.get(joint);
  if (!mesh || !mesh.visible) return null;
  const v = mesh.position.clone().project(camera);
  const rect = renderer.domElement.getBoundingClientRect();
  return { x: rect.left + (v.x + 1) / 2 * rect.width, y: rect.top + (1 - v.y) / 2 * rect.height };
};
let skeleton = { joints: [], segments: [] };
const subjectObjects = new Map(); // id -> {group, spheres: Map(joint -> mesh), bones}
let unlabeledIds = [];

function subjectObject(id) {
  let obj = subjectObjects.get(id);
  if (obj) return obj;
  const group = new THREE.Group();
  const spheres = new Map();
  skeleton.joints.forEach((name, i) => {
    const mesh = new THREE.Mesh(i === 0 ? headGeometry : sphereGeometry, jointMaterials.measured);
    mesh.userData = { subject: id, joint: name, marker: null, status: "missing" };
    mesh.visible = false;
    spheres.set(name, mesh);
    group.add(mesh);
  });
  const bonePositions = new Float32Array(skeleton.segments.length * 6);
  const boneGeometry = new THREE.BufferGeometry();
  boneGeometry.setAttribute("position", new THREE.BufferAttribute(bonePositions, 3));
  const bones = new THREE.LineSegments(boneGeometry, boneMaterial);
  bones.frustumCulled = false;
  group.add(bones);
  scene.add(group);
  obj = { group, spheres, bones };
  subjectObjects.set(id, obj);
  return obj;
}

function updateSubject(s) {
  const obj = subjectObject(s.id);
  obj.group.visible = true;
  for (const [name, mesh] of obj.spheres) {
    const j = s.joints[name];
    if (!j || !j.position) { mesh.visible = false; continue; }
    roomToThree(j.position, mesh.position);
    mesh.material = jointMaterials[j.status] || jointMaterials.missing;
    mesh.userData.marker = j.marker;
    mesh.userData.body = j.body;
    mesh.userData.status = j.status;
    mesh.visible = true;
  }
  const attr = obj.bones.geometry.getAttribute("position");
  const v = new THREE.Vector3();
  let n = 0;
  for (const [a, b] of skeleton.segments) {
    const pa = s.joints[a]?.position, pb = s.joints[b]?.position;
    if (!pa || !pb) continue; // a missing joint breaks its bones
    roomToThree(pa, v); attr.setXYZ(n++, v.x, v.y, v.z);
    roomToThree(pb, v); attr.setXYZ(n++, v.x, v.y, v.z);
  }
  obj.bones.geometry.setDrawRange(0, n);
  attr.needsUpdate = true;
}

function updateUnlabeled(list) {
  const pts = list.filter((u) => u.position);
  const arr = new Float32Array(pts.length * 3);
  const v = new THREE.Vector3();
  pts.forEach((u, i) => { roomToThree(u.position, v); arr.set([v.x, v.y, v.z], i * 3); });
  unlabeledGeometry.setAttribute("position", new THREE.BufferAttribute(arr, 3));
  unlabeledGeometry.computeBoundingSphere();
  unlabeledIds = pts.map((u) => u.marker);
}

// Point the camera at the first subject seen, until the user moves the view.
function frameCamera(subjects) {
  if (userMoved) return;
  const head = subjects.find((s) => s.joints[skeleton.joints[0]]?.position);
  if (!head) return;
  const p = roomToThree(head.joints[skeleton.joints[0]].position);
  const target = new THREE.Vector3(p.x, p.y * 0.55, p.z);
  camera.position.add(target.clone().sub(controls.target));
  controls.target.copy(target);
}

// --- Messages ---------------------------------------------------------------------------------
const frameTimes = []; // [arrival ms, latency_ms] of the last second

function median(values) {
  const v = values.filter((x) => x != null).sort((a, b) => a - b);
  return v.length ? v[Math.floor(v.length / 2)] : null;
}
function onFrame(msg) {
  state.frames += 1;
  state.lastFrame = msg.frame;
  const now = performance.now();
  frameTimes.push([now, msg.latency_ms]);
  while (frameTimes.length && now - frameTimes[0][0] > 1000) frameTimes.shift();
  state.fps = frameTimes.length;
  state.latencyMs = median(frameTimes.map((t) => t[1]));
  const seen = new Set();
  for (const s of msg.subjects) {
    seen.add(s.id);
    updateSubject(s);
    const counts = { measured: 0, predicted: 0, missing: 0 };
    for (const j of Object.values(s.joints)) counts[j.status] = (counts[j.status] || 0) + 1;
    state.subjects[s.id] = { state: s.state, confidence: s.confidence, counts };
  }
  for (const [id, obj] of subjectObjects) {
    if (!seen.has(id)) { obj.group.visible = false; delete state.subjects[id]; }
  }
  updateUnlabeled(msg.unlabeled || []);
  state.unlabeled = (msg.unlabeled || []).length;
  if (state.frames <= 1 || state.frames % 50 === 0) frameCamera(msg.subjects);
}

function onHello(msg) {
  state.hello = msg;
  skeleton = { joints: msg.skeleton.joints, segments: msg.skeleton.segments };
  for (const obj of subjectObjects.values()) scene.remove(obj.group);
  subjectObjects.clear(); // the skeleton may differ after a restart
  document.getElementById("server").textContent = msg.server;
}

let backoff = 500;
function connect() {
  const ws = new WebSocket(wsUrl);
  setConn("connecting", "connecting…");
  ws.onopen = () => {
    state.connected = true; state.connects += 1; backoff = 500;
    setConn("open", "connected");
  };
  ws.onmessage = (ev) => {
    let msg;
    try { msg = JSON.parse(ev.data); } catch { return; }
    if (msg.type === "frame") onFrame(msg);
    else if (msg.type === "hello") onHello(msg);
    else if (msg.type === "error") console.warn("somtrack:", msg.message);
  };
  ws.onclose = () => {
    state.connected = false;
    setConn("closed", `disconnected, retrying in ${(backoff / 1000).toFixed(1)} s`);
    setTimeout(connect, backoff);
    backoff = Math.min(backoff * 2, 2000); // the service restarts: come back by ourselves
  };
}

function setConn(kind, text) {
  const el = document.getElementById("conn");
  el.dataset.state = kind;
  el.textContent = text;
}

// --- Side panel -------------------------------------------------------------------------------
async function pollHealth() {
  try {
    const r = await fetch(new URL("healthz", httpBase), { cache: "no-store" });
    state.health = await r.json();
  } catch { state.health = null; }
  try {
    const r = await fetch(withToken(new URL("metrics", httpBase)), { cache: "no-store" });
    state.dropped = sumMetric(await r.text(), "somtrack_frames_dropped_total");
  } catch { /* metrics may be off or absent (relay) */ }
}

// Sum of every sample of one Prometheus metric (all label sets), or null when absent.
function sumMetric(text, name) {
  let total = null;
  for (const line of text.split("\n")) {
    if (!line.startsWith(name)) continue;
    const rest = line.slice(name.length);
    if (rest[0] !== " " && rest[0] !== "{") continue;
    total = (total || 0) + Number(line.trim().split(/\s+/).at(-1));
  }
  return total;
}

// /healthz of the service: {status, source: {alive, frame_rate_hz, last_frame, ...}, tracker};
// of a relay: {status, source: "nats URL subject", ...}. Anything else is shown as it comes.
function describeSource(h) {
  if (!h) return "–";
  const src = h.source;
  let text;
  if (src && typeof src === "object") {
    const parts = [src.alive === false ? "no data" : src.alive ? "receiving" : null];
    if (src.address) parts.push(src.address);
    if (src.frame_rate_hz != null) parts.push(`${Number(src.frame_rate_hz).toFixed(0)} Hz`);
    if (src.last_datagram_age_s != null && src.alive === false) {
      parts.push(`last ${Number(src.last_datagram_age_s).toFixed(0)} s ago`);
    }
    text = parts.filter(Boolean).join(" · ");
  } else {
    text = String(src ?? "–");
  }
  if (h.tracker && h.tracker.kind) text += ` · ${h.tracker.kind} tracker`;
  if (h.status && h.status !== "ok") text += ` (${h.status})`;
  return text;
}

function renderPanel() {
  const set = (id, text) => { document.getElementById(id).textContent = text; };
  set("frame", state.lastFrame ?? "–");
  set("fps", state.frames ? `${state.fps} Hz` : "–");
  set("latency", state.latencyMs == null ? "–" : `${state.latencyMs.toFixed(2)} ms (median, 1 s)`);
  set("dropped", state.dropped == null ? "–" : String(state.dropped));
  set("unlabeled", String(state.unlabeled));
  set("source", describeSource(state.health));
  const body = document.querySelector("#subjects tbody");
  body.replaceChildren(...Object.entries(state.subjects).map(([id, s]) => {
    const tr = document.createElement("tr");
    tr.dataset.subject = id;
    const c = s.counts;
    for (const [text, cls] of [[id, ""], [s.state, `state-${s.state}`],
      [s.confidence.toFixed(2), ""], [`${c.measured}/${c.predicted}/${c.missing}`, ""]]) {
      const td = document.createElement("td");
      td.textContent = text;
      if (cls) td.className = cls;
      tr.appendChild(td);
    }
    return tr;
  }));
}

// --- Hover ------------------------------------------------------------------------------------
const raycaster = new THREE.Raycaster();
raycaster.params.Points.threshold = 0.03;
const pointer = new THREE.Vector2();
const tooltip = document.getElementById("tooltip");
renderer.domElement.addEventListener("pointermove", (ev) => {
  const rect = renderer.domElement.getBoundingClientRect();
  pointer.set(((ev.clientX - rect.left) / rect.width) * 2 - 1,
    -((ev.clientY - rect.top) / rect.height) * 2 + 1);
  raycaster.setFromCamera(pointer, camera);
  const targets = [];
  for (const obj of subjectObjects.values()) {
    if (obj.group.visible) for (const m of obj.spheres.values()) if (m.visible) targets.push(m);
  }
  const hit = raycaster.intersectObjects(targets, false)[0];
  let text = null;
  if (hit) {
    const d = hit.object.userData;
    const src = d.marker != null ? `marker ${d.marker}` : d.body != null ? `body ${d.body}` : "no marker";
    text = `${d.joint} (${d.subject})\n${src} · ${d.status}`;
  } else {
    const p = raycaster.intersectObject(unlabeledPoints, false)[0];
    if (p && p.index != null) text = `unlabeled marker ${unlabeledIds[p.index]}`;
  }
  tooltip.hidden = text == null;
  if (text) {
    tooltip.textContent = text;
    tooltip.style.left = `${ev.clientX + 12}px`;
    tooltip.style.top = `${ev.clientY + 12}px`;
  }
});

// --- Loop -------------------------------------------------------------------------------------
function resize() {
  const w = container.clientWidth, h = container.clientHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
}
window.addEventListener("resize", resize);
resize();
function animate() {
  controls.update();
  renderer.render(scene, camera);
  requestAnimationFrame(animate);
}
requestAnimationFrame(animate);
setInterval(renderPanel, 250);
setInterval(pollHealth, 1000);
pollHealth();
connect();
