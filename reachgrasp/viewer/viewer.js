// reachgrasp viewer: a planned scene (GLB from reachgrasp.export.scene_glb) with its grasp list (PlanResult JSON),
// an optional reachability cross-section and an optional base-placement floor overlay. Query parameters: see
// reachgrasp/viewer/__init__.py. The GLB's root node turns the base frame (z up) into three.js's y up, so everything
// added under it (planes, arrows) is placed in base-frame metres.
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const params = new URLSearchParams(window.location.search);
const state = { ready: false, selected: -1, grasps: [], error: null, select: null, camera: null, controls: null, frames: 0, render: null };
window.__viewer = state;

const statusEl = document.getElementById('status');
function status(text, isError = false) {
  statusEl.textContent = text;
  statusEl.classList.toggle('error', isError);
}
function fail(msg) {
  state.error = msg;
  status(msg, true);
  document.getElementById('meta').textContent = msg;
  console.error(msg);
}

const view = document.getElementById('view');
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio || 1);
renderer.setSize(view.clientWidth, view.clientHeight);
view.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xe9ecf1);
scene.add(new THREE.HemisphereLight(0xffffff, 0x8899aa, 2.2));
const sun = new THREE.DirectionalLight(0xffffff, 2.0);
sun.position.set(2, 4, 3);
scene.add(sun);
const grid = new THREE.GridHelper(6, 30, 0x9aa3b0, 0xc9ced6);
grid.position.y = 0.001;
scene.add(grid);
const camera = new THREE.PerspectiveCamera(40, view.clientWidth / Math.max(view.clientHeight, 1), 0.02, 100);
camera.position.set(-1.0, 1.8, 2.2);
const controls = new OrbitControls(camera, renderer.domElement);
controls.enableDamping = false;
state.camera = camera;
state.controls = controls;

function resize() {
  camera.aspect = view.clientWidth / Math.max(view.clientHeight, 1);
  camera.updateProjectionMatrix();
  renderer.setSize(view.clientWidth, view.clientHeight);
}
window.addEventListener('resize', resize);
// render on demand (orbiting, selecting, toggling): no busy loop on software WebGL
let pending = false;
function render() {
  if (pending) return;
  pending = true;
  requestAnimationFrame(() => { pending = false; renderer.render(scene, camera); state.frames += 1; });
}
controls.addEventListener('change', render);
window.addEventListener('resize', render);

function nodeName(obj) { return (obj.userData && obj.userData.name) || obj.name || ''; }
function byName(root, name) {
  let found = null;
  root.traverse((o) => { if (!found && nodeName(o) === name) found = o; });
  return found;
}
function pad(rank, n) { return String(rank).padStart(Math.max(2, String(Math.max(n - 1, 0)).length), '0'); }
function fmt(x, digits) { return (x === null || x === undefined) ? '–' : Number(x).toFixed(digits); }
function extentParam(name) {
  const v = params.get(name);
  if (!v) return null;
  const a = v.split(',').map(Number);
  if (a.length !== 4 || a.some((x) => !Number.isFinite(x)) || !(a[0] < a[1] && a[2] < a[3])) {
    throw new Error(`${name}: expected xmin,xmax,ymin,ymax with min < max, got ${v}`);
  }
  return a;
}
async function getJSON(url, what) {
  const r = await fetch(url);
  if (!r.ok) throw new Error(`${what}: ${url}: HTTP ${r.status}`);
  return r.json();
}
function loadTexture(url, what) {
  return new Promise((resolve, reject) => {
    new THREE.TextureLoader().load(url, (t) => { t.colorSpace = THREE.SRGBColorSpace; resolve(t); }, undefined,
      () => reject(new Error(`${what}: cannot load ${url}`)));
  });
}
// A textured horizontal rectangle (base frame) over extent [xmin, xmax, ymin, ymax] at height z.
function floorPlane(texture, extent, z, opacity) {
  const [x0, x1, y0, y1] = extent;
  const mat = new THREE.MeshBasicMaterial({ map: texture, transparent: true, opacity, side: THREE.DoubleSide, depthWrite: false });
  const mesh = new THREE.Mesh(new THREE.PlaneGeometry(x1 - x0, y1 - y0), mat);
  mesh.position.set((x0 + x1) / 2, (y0 + y1) / 2, z);
  mesh.renderOrder = 2;
  return mesh;
}

async function main() {
  const glbUrl = params.get('glb');
  if (!glbUrl) { fail('no scene: open this page with ?glb=SCENE.glb&result=RESULT.json'); return; }
  const resultUrl = params.get('result');
  const [gltf, raw] = await Promise.all([
    new GLTFLoader().loadAsync(glbUrl).catch((e) => { throw new Error(`glb: ${glbUrl}: ${e.message || e}`); }),
    resultUrl ? getJSON(resultUrl, 'result') : Promise.resolve(null),
  ]);
  // a PlanResult, or a job document holding one under "result"
  const result = raw && !raw.grasps && raw.result && raw.result.grasps ? raw.result : raw;
  if (result && !Array.isArray(result.grasps)) throw new Error(`result: ${resultUrl}: no 'grasps' list (expected a PlanResult)`);
  scene.add(gltf.scene);
  const root = gltf.scene.children[0];  // the base frame
  const meta = gltf.parser && gltf.parser.json && gltf.parser.json.scenes && gltf.parser.json.scenes[0].extras;
  const glbGrasps = (meta && meta.reachgrasp && meta.reachgrasp.grasps) || [];
  const n = result ? result.grasps.length : glbGrasps.length;
  const rows = result ? result.grasps : glbGrasps.map((g) => ({ rank: g.rank, epsilon: null, R: null, reachable: g.reachable }));

  // per grasp: its hand group (own material copies, so highlighting one leaves the others), its arm group
  const home = byName(root, 'robot');
  const homeLinks = new Map();
  if (home) home.children.forEach((c) => homeLinks.set(nodeName(c).replace(/^robot\/?/, ''), c));
  state.grasps = rows.map((g) => {
    const hand = byName(root, `grasp_${pad(g.rank, n)}`);
    const arm = byName(root, `arm_${pad(g.rank, n)}`);
    const mats = [];
    if (hand) hand.traverse((o) => { if (o.isMesh) { o.material = o.material.clone(); mats.push(o.material); } });
    const armLinks = arm ? arm.children.map((c) => nodeName(c).replace(/^arm_\d+\/?/, '')) : [];
    if (arm) arm.visible = false;
    return { ...g, hand, arm, mats, armLinks, hasArm: !!arm };
  });

  // the object's position (base frame) frames the camera
  const objPos = result ? result.object_pose.position : [0.7, 0, 0.8];
  // look at the middle of robot and object from 60 degrees to the right of the robot-object line, a little above
  const mid = [objPos[0] / 2, objPos[1] / 2, 0.6 * objPos[2]];
  const len = Math.hypot(objPos[0], objPos[1]) || 1;
  const [dx, dy] = [objPos[0] / len, objPos[1] / len];
  const [cx, cy] = [0.5 * dx + 0.866 * dy, -0.866 * dx + 0.5 * dy];
  controls.target.copy(root.localToWorld(new THREE.Vector3(...mid)));
  camera.position.copy(root.localToWorld(new THREE.Vector3(mid[0] + 2.7 * cx, mid[1] + 2.7 * cy, mid[2] + 1.3)));
  controls.update();

  // overlays
  const sliceCb = document.getElementById('show-slice');
  const floorCb = document.getElementById('show-floor');
  let slicePlane = null;
  let floorPlaneMesh = null;
  let floorArrows = null;
  if (params.get('slice')) {
    const ext = extentParam('slice_extent');
    if (!ext) throw new Error('slice: give slice_extent=xmin,xmax,ymin,ymax (base frame, m)');
    const z = params.get('slice_z') !== null ? Number(params.get('slice_z')) : objPos[2];
    if (!Number.isFinite(z)) throw new Error(`slice_z: not a number: ${params.get('slice_z')}`);
    slicePlane = floorPlane(await loadTexture(params.get('slice'), 'slice'), ext, z, 0.8);
    slicePlane.name = 'reachability_slice';
    root.add(slicePlane);
    sliceCb.checked = params.get('show_slice') === '1';
  } else {
    sliceCb.disabled = true;
    document.getElementById('slice-label').classList.add('off');
  }
  let placement = null;
  if (params.get('placement')) placement = await getJSON(params.get('placement'), 'placement');
  if (params.get('floor')) {
    const ext = extentParam('floor_extent') || (placement && placement.heatmap.extent);
    if (!ext) throw new Error('floor: give floor_extent=xmin,xmax,ymin,ymax or placement=RESULT.json');
    floorPlaneMesh = floorPlane(await loadTexture(params.get('floor'), 'floor'), ext, 0.003, 0.9);
    floorPlaneMesh.name = 'base_placement';
    root.add(floorPlaneMesh);
  }
  if (placement) {
    const arrows = new THREE.Group();
    arrows.name = 'base_placement_bases';
    for (const b of placement.bases) {
      const a = new THREE.ArrowHelper(new THREE.Vector3(Math.cos(b.yaw), Math.sin(b.yaw), 0), new THREE.Vector3(b.x, b.y, 0.01),
        0.35, b.rank === 0 ? 0xffffff : 0x333333, 0.12, 0.08);
      arrows.add(a);
    }
    root.add(arrows);
    floorArrows = arrows;
  }
  if (!floorPlaneMesh && !floorArrows) {
    floorCb.disabled = true;
    document.getElementById('floor-label').classList.add('off');
  }

  const homeCb = document.getElementById('show-home');
  const allCb = document.getElementById('show-all');
  const obsCb = document.getElementById('show-obstacles');
  function applyToggles() {
    if (slicePlane) slicePlane.visible = sliceCb.checked;
    if (floorPlaneMesh) floorPlaneMesh.visible = floorCb.checked;
    if (floorArrows) floorArrows.visible = floorCb.checked;
    root.children.forEach((c) => { if (/^(obstacle|environment)_/.test(nodeName(c))) c.visible = obsCb.checked; });
    select(state.selected);
    render();
  }
  [sliceCb, floorCb, homeCb, allCb, obsCb].forEach((cb) => cb.addEventListener('change', applyToggles));

  // the grasp list
  const tbody = document.querySelector('#grasps tbody');
  state.grasps.forEach((g, k) => {
    const tr = document.createElement('tr');
    const cls = g.reachable === null || g.reachable === undefined ? 'unk' : (g.reachable ? 'ok' : 'no');
    tr.innerHTML = `<td><span class="dot ${cls}"></span>${g.rank}</td><td>${fmt(g.epsilon, 3)}</td><td>${fmt(g.R, 2)}</td><td>${g.hasArm ? 'yes' : 'no'}</td>`;
    tr.dataset.index = String(k);
    tr.addEventListener('click', () => select(k));
    tbody.appendChild(tr);
  });

  function select(k) {
    state.selected = k;
    const sel = state.grasps[k];
    state.grasps.forEach((g, i) => {
      const on = i === k;
      if (g.hand) g.hand.visible = on || allCb.checked;
      g.mats.forEach((m) => {
        m.transparent = !on;
        m.opacity = on ? 1.0 : 0.35;
        m.depthWrite = on;
        if (m.emissive) m.emissive.setHex(on ? 0x806000 : 0x000000);
      });
      if (g.arm) g.arm.visible = on;
    });
    if (home) {
      home.visible = homeCb.checked || !(sel && sel.hasArm);
      const moving = new Set(sel && sel.hasArm ? sel.armLinks : []);
      homeLinks.forEach((obj, link) => { obj.visible = !moving.has(link); });
    }
    tbody.querySelectorAll('tr').forEach((tr) => tr.classList.toggle('selected', Number(tr.dataset.index) === k));
    render();
    if (sel) status(`grasp ${sel.rank}: ${sel.reachable ? 'reachable' : 'not reachable'}, ε ${fmt(sel.epsilon, 3)}, R ${fmt(sel.R, 2)}, arm ${sel.hasArm ? 'shown' : 'none'}`);
  }
  state.select = select;

  const r = result;
  document.getElementById('meta').textContent = r
    ? `${r.robot}, ${r.planner}, ${r.n_returned}/${r.n_requested} grasps, ${r.request.steps} steps; frame ${r.base_frame}, m`
    : `${n} grasps`;
  applyToggles();
  select(state.grasps.length ? 0 : -1);
  state.render = render;
  renderer.render(scene, camera);
  state.ready = true;
}

main().catch((e) => fail(String(e && e.message ? e.message : e)));
