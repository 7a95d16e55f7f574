// The hybridmap viewer: the map of one hybridmapd through the gateway's HTTP API (docs/web.md).
// Points tiles (Draco, decoded by Google's draco3d) with level of detail by distance, structure
// planes by kind, recognised objects with labels, meshes, trajectories, the occupancy grid; live
// updates from the gateway's server-sent events; a version slider (the map as of any kept
// version, the tiles and objects that version changed highlighted).
// window.hybridmapViewer exposes what is drawn, for the browser tests and the bench.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { CSS2DRenderer, CSS2DObject } from 'three/addons/renderers/CSS2DRenderer.js';
import { PLYLoader } from 'three/addons/loaders/PLYLoader.js';

// Tiles whose centre is within this of the orbit target (in x, y) are drawn at LOD 0, the others
// at LOD 1 (docs/web.md, "Level of detail").
const NEAR_M = 6.0;
// The tiles are chosen again when the orbit target has moved this far since they were.
const REFINE_MOVE_M = 2.0;
const RAMP_TOP_M = 2.0;
const RAMP = [[40, 80, 200], [40, 170, 200], [90, 190, 90], [235, 190, 40], [200, 60, 40]];
const KIND_COLOUR = { floor: 0xece4d0, wall: 0x233c96, ceiling: 0x78aae6 };
const CHANGED = 0xff00cc;

const $ = (id) => document.getElementById(id);
const state = {
  mapId: null, info: null, loadMs: 0, renderMs: 0, shownAt: 0, versions: [], version: 0, live: true, ready: false, loads: 0,
  floorZ: 0, ceilingZ: Infinity, lodTarget: new THREE.Vector3(), bytesLoaded: 0, pointsDrawn: 0, objectsDrawn: 0, structureDrawn: 0, meshesDrawn: 0,
  trajectoryPoses: 0, changedTiles: 0, changedObjects: 0, frames: 0, errors: [], events: 0,
  streamErrors: 0, streamOpens: 0, objectsAsModels: 0, modelsLoaded: 0, gridLoads: 0, grid: null,
  selected: null,
};
// Points above the lowest ceiling (less this) are hidden while "hide ceilings" is on: seen from
// above they would cover the map.
const CEILING_CLEARANCE_M = 0.08;
const ceilingClip = new THREE.Plane(new THREE.Vector3(0, 0, -1), Infinity);
const cache = new Map();   // "lod/ix/iy/iz/hash" -> THREE.Points (kept across versions)
const drawn = new Map();   // "ix/iy/iz" -> cache key drawn now
const models = new Map();  // model id -> Promise of its BufferGeometry (null: drawn as its box)
const histories = new Map();  // version -> Promise of /objects/history at it
let draco = null;

async function api(path) {
  const response = await fetch(path);
  const body = response.headers.get('content-type')?.includes('json') ? await response.json() : null;
  if (!response.ok) throw new Error(`${path}: ${body?.error ?? response.statusText}`);
  return body;
}

// --- scene --------------------------------------------------------------------------------
// (no multisampling: points and thin lines gain little from it, software WebGL loses a lot)
const renderer = new THREE.WebGLRenderer({ antialias: false, preserveDrawingBuffer: true });
renderer.localClippingEnabled = true;
renderer.setPixelRatio(window.devicePixelRatio);
renderer.setSize(window.innerWidth, window.innerHeight);
$('view').appendChild(renderer.domElement);
const labels = new CSS2DRenderer();
labels.setSize(window.innerWidth, window.innerHeight);
labels.domElement.style.position = 'absolute';
labels.domElement.style.top = '0';
labels.domElement.style.pointerEvents = 'none';
$('view').appendChild(labels.domElement);

const scene = new THREE.Scene();
scene.background = new THREE.Color(0xf4f4f2);
scene.add(new THREE.AmbientLight(0xffffff, 0.7));
const sun = new THREE.DirectionalLight(0xffffff, 0.8);
sun.position.set(3, -4, 10);
scene.add(sun);
const camera = new THREE.PerspectiveCamera(50, window.innerWidth / window.innerHeight, 0.05, 500);
camera.up.set(0, 0, 1);
const controls = new OrbitControls(camera, renderer.domElement);
const groups = {};
for (const name of ['points', 'structure', 'objects', 'meshes', 'trajectory', 'grid', 'diff']) {
  groups[name] = new THREE.Group();
  scene.add(groups[name]);
}

function clear(group) {
  for (const child of [...group.children]) {
    group.remove(child);
    child.traverse((o) => {
      if (o.isCSS2DObject) o.element.remove();
      if (o.geometry && !o.userData.cached) o.geometry.dispose();
    });
  }
}

window.addEventListener('resize', () => {
  camera.aspect = window.innerWidth / window.innerHeight;
  camera.updateProjectionMatrix();
  renderer.setSize(window.innerWidth, window.innerHeight);
  labels.setSize(window.innerWidth, window.innerHeight);
  requestRender();
});

// Frames are drawn on demand: when the camera moved (controls.update() dispatches 'change') or
// something drawn changed (requestRender). A still view costs no CPU, which software WebGL would
// otherwise spend at the display's rate.
let renderWanted = true;
function requestRender() { renderWanted = true; }

function animate() {
  requestAnimationFrame(animate);
  controls.update();
  if (!renderWanted) return;
  renderWanted = false;
  const started = performance.now();
  renderer.render(scene, camera);
  labels.render(scene, camera);
  state.renderMs = Math.round(performance.now() - started);  // submitting, not the GPU's work
  state.frames++;
}

// --- points -------------------------------------------------------------------------------
function rampColour(heightM, out, i) {
  const t = Math.min(Math.max(heightM / RAMP_TOP_M, 0), 1) * (RAMP.length - 1);
  const k = Math.min(Math.floor(t), RAMP.length - 2);
  const f = t - k;
  for (let c = 0; c < 3; c++) out[i + c] = (RAMP[k][c] + f * (RAMP[k + 1][c] - RAMP[k][c])) / 255;
}

function decodePoints(bytes) {
  const decoder = new draco.Decoder();
  const buffer = new draco.DecoderBuffer();
  buffer.Init(new Int8Array(bytes), bytes.byteLength);
  const cloud = new draco.PointCloud();
  try {
    const status = decoder.DecodeBufferToPointCloud(buffer, cloud);
    if (!status.ok()) throw new Error(`draco: ${status.error_msg()}`);
    const n = cloud.num_points();
    const attribute = decoder.GetAttribute(cloud, decoder.GetAttributeId(cloud, draco.POSITION));
    const bytes = n * 3 * 4;
    const at = draco._malloc(bytes);
    try {
      decoder.GetAttributeDataArrayForAllPoints(cloud, attribute, draco.DT_FLOAT32, bytes, at);
      return new Float32Array(draco.HEAPF32.buffer, at, n * 3).slice();
    } finally {
      draco._free(at);
    }
  } finally {
    draco.destroy(cloud);
    draco.destroy(buffer);
    draco.destroy(decoder);
  }
}

async function loadTile(tile, version) {
  const k = tile.key;
  const id = `${k.lod}/${k.ix}/${k.iy}/${k.iz}/${tile.content_hash}`;
  if (cache.has(id)) return id;
  const parts = [];
  for (let part = 0; part < tile.parts; part++) {
    const response = await fetch(`/api/maps/${state.mapId}/tile?layer=points&lod=${k.lod}&ix=${k.ix}` +
                                 `&iy=${k.iy}&iz=${k.iz}&version=${version}&part=${part}`);
    if (!response.ok) throw new Error(`tile ${id}: HTTP ${response.status}`);
    const bytes = await response.arrayBuffer();
    state.bytesLoaded += bytes.byteLength;
    parts.push(decodePoints(bytes));
  }
  const total = parts.reduce((n, p) => n + p.length, 0);
  const positions = new Float32Array(total);
  let offset = 0;
  for (const p of parts) { positions.set(p, offset); offset += p.length; }
  const colours = new Float32Array(total);
  for (let i = 0; i < total; i += 3) rampColour(positions[i + 2] - state.floorZ, colours, i);
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute('position', new THREE.BufferAttribute(positions, 3));
  geometry.setAttribute('color', new THREE.BufferAttribute(colours, 3));
  const points = new THREE.Points(geometry, new THREE.PointsMaterial({
    size: 2, sizeAttenuation: false, vertexColors: true, clippingPlanes: [ceilingClip] }));
  points.userData = { cached: true, count: total / 3 };
  cache.set(id, points);
  return id;
}

// The tiles to draw: per tile cell LOD 0 near the orbit target, else LOD 1 (else LOD 0).
function chooseTiles(lod0, lod1, edge) {
  const cells = new Map();
  const target = controls.target;
  for (const [lod, list] of [[1, lod1], [0, lod0]]) {
    for (const t of list.tiles) {
      const cell = `${t.key.ix}/${t.key.iy}/${t.key.iz}`;
      const cx = (t.key.ix + 0.5) * edge, cy = (t.key.iy + 0.5) * edge;
      const near = Math.hypot(cx - target.x, cy - target.y) <= NEAR_M + edge / 2;
      if (lod === 1 || near || !cells.has(cell)) cells.set(cell, t);
    }
  }
  return cells;
}

// The points tiles listed at `version`, LOD 0 and 1.
function tileLists(version) {
  const q = `/api/maps/${state.mapId}/tiles?layer=points&version=${version}`;
  return Promise.all([api(`${q}&lod=0`), api(`${q}&lod=1`)]);
}

async function drawPoints(version, lists) {
  const [lod0, lod1] = lists ?? await tileLists(version);
  const cells = chooseTiles(lod0, lod1, lod0.tile_edge_m);
  state.lodTarget = controls.target.clone();
  const ids = new Map();
  await Promise.all([...cells].map(async ([cell, tile]) => ids.set(cell, await loadTile(tile, version))));
  clear(groups.points);
  drawn.clear();
  state.pointsDrawn = 0;
  for (const [cell, id] of ids) {
    const points = cache.get(id);
    groups.points.add(points);
    drawn.set(cell, id);
    state.pointsDrawn += points.userData.count;
  }
  return lod0;
}

// --- hybrid layers ------------------------------------------------------------------------
function planeMesh(plane) {
  const [a, b, c] = plane.coefficients;
  const n = new THREE.Vector3(a, b, c).normalize();
  const u = new THREE.Vector3().crossVectors(n, Math.abs(n.z) < 0.9 ? new THREE.Vector3(0, 0, 1) : new THREE.Vector3(1, 0, 0)).normalize();
  const v = new THREE.Vector3().crossVectors(n, u);
  const outline = plane.outline.map((p) => new THREE.Vector3(...p));
  const flat = outline.map((p) => new THREE.Vector2(p.dot(u), p.dot(v)));
  const faces = THREE.ShapeUtils.triangulateShape(flat, []);
  const geometry = new THREE.BufferGeometry().setFromPoints(outline);
  geometry.setIndex(faces.flat());
  const ceiling = plane.kind === 'ceiling';
  return new THREE.Mesh(geometry, new THREE.MeshBasicMaterial({
    color: KIND_COLOUR[plane.kind], side: THREE.DoubleSide, transparent: true,
    opacity: ceiling ? 0.12 : plane.kind === 'floor' ? 0.6 : 0.45, depthWrite: !ceiling,
  }));
}

// The model's mesh (PLY from the map's library, model frame: origin at the bottom centre), once per
// model id; null when the model cannot be read (the object is then drawn as its box).
function modelGeometry(modelId) {
  if (!models.has(modelId)) {
    models.set(modelId, (async () => {
      const response = await fetch(`/api/maps/${state.mapId}/models/${encodeURIComponent(modelId)}/mesh`);
      if (!response.ok) return null;
      const geometry = new PLYLoader().parse(await response.arrayBuffer());
      geometry.computeVertexNormals();
      state.modelsLoaded++;
      return geometry;
    })().catch(() => null));
  }
  return models.get(modelId);
}

const OBJECT_COLOUR = 0xd72828;

// A recognised object: its library model's mesh at its pose (else its box), labelled with class
// and confidence.
function objectMesh(o, geometry, changed) {
  const colour = changed ? CHANGED : OBJECT_COLOUR;
  let body;
  if (geometry) {
    body = new THREE.Mesh(geometry, new THREE.MeshLambertMaterial({ color: colour, flatShading: true }));
    body.position.set(o.pose.x, o.pose.y, o.pose.z);
    body.quaternion.set(o.pose.qx, o.pose.qy, o.pose.qz, o.pose.qw);
    body.userData = { cached: true };  // the geometry is shared by the model's objects
  } else {
    body = new THREE.Mesh(new THREE.BoxGeometry(o.size[0], o.size[1], o.size[2]),
      new THREE.MeshLambertMaterial({ color: colour, transparent: true, opacity: 0.55 }));
    body.position.set((o.bbox_min[0] + o.bbox_max[0]) / 2, (o.bbox_min[1] + o.bbox_max[1]) / 2,
                      (o.bbox_min[2] + o.bbox_max[2]) / 2);
    body.rotation.z = o.pose.yaw;
  }
  const label = document.createElement('div');
  label.className = changed ? 'label changed' : 'label';
  label.textContent = `${o.class} ${Math.round(o.confidence * 100)}%`;
  const tag = new CSS2DObject(label);
  // Above the object's top: the label's offset is in the body's frame (z up in both).
  tag.position.set(0, 0, geometry ? o.size[2] + 0.15 : o.size[2] / 2 + 0.15);
  body.add(tag);
  body.userData.object = o;
  body.userData.model = Boolean(geometry);
  return body;
}

function meshObject(m) {
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute('position', new THREE.BufferAttribute(new Float32Array(m.vertices), 3));
  geometry.setIndex(m.triangles);
  geometry.computeVertexNormals();
  return new THREE.Mesh(geometry, new THREE.MeshLambertMaterial({ color: 0x3ca050, side: THREE.DoubleSide }));
}

function drawHybrid(hybrid, changedObjects, geometries) {
  for (const name of ['structure', 'objects', 'meshes']) clear(groups[name]);
  const floors = hybrid.structure.filter((p) => p.kind === 'floor').sort((a, b) => b.inliers - a.inliers);
  if (floors.length > 0) {
    const [a, b, c, d] = floors[0].coefficients;
    const t = controls.target;
    state.floorZ = -(a * t.x + b * t.y + d) / c;
  }
  const ceilings = hybrid.structure.filter((p) => p.kind === 'ceiling')
    .map((p) => -(p.coefficients[0] * controls.target.x + p.coefficients[1] * controls.target.y + p.coefficients[3]) / p.coefficients[2]);
  state.ceilingZ = ceilings.length > 0 ? Math.min(...ceilings) : Infinity;
  clipCeilings();
  for (const plane of hybrid.structure) {
    const mesh = planeMesh(plane);
    if (plane.kind === 'ceiling') mesh.userData.ceiling = true;
    groups.structure.add(mesh);
  }
  state.objectsAsModels = 0;
  hybrid.objects.forEach((o, i) => {
    groups.objects.add(objectMesh(o, geometries[i], changedObjects.has(o.id)));
    if (geometries[i]) state.objectsAsModels++;
  });
  for (const m of hybrid.meshes) groups.meshes.add(meshObject(m));
  state.structureDrawn = hybrid.structure.length;
  state.objectsDrawn = hybrid.objects.length;
  state.meshesDrawn = hybrid.meshes.length;
}

function clipCeilings() {
  const hide = $('hide-ceilings').checked;
  ceilingClip.constant = hide ? state.ceilingZ - CEILING_CLEARANCE_M : Infinity;
  for (const mesh of groups.structure.children) if (mesh.userData.ceiling) mesh.visible = !hide;
  requestRender();
}

function drawTrajectory(trajectory) {
  clear(groups.trajectory);
  const robots = new Map();
  for (const p of trajectory.poses) {
    if (p.state !== 'registered') continue;
    if (!robots.has(p.robot_id)) robots.set(p.robot_id, []);
    robots.get(p.robot_id).push(new THREE.Vector3(p.pose.x, p.pose.y, p.pose.z + 0.05));
  }
  state.trajectoryPoses = 0;
  for (const points of robots.values()) {
    const geometry = new THREE.BufferGeometry().setFromPoints(points);
    groups.trajectory.add(new THREE.Line(geometry, new THREE.LineBasicMaterial({ color: 0xff8800 })));
    groups.trajectory.add(new THREE.Points(geometry, new THREE.PointsMaterial({ color: 0xff8800, size: 8, sizeAttenuation: false })));
    state.trajectoryPoses += points.length;
  }
}

async function drawGrid(version) {
  clear(groups.grid);
  state.grid = null;
  if (!$('layers').querySelector('[data-layer=grid]').checked) return;
  const z = state.floorZ;
  const grid = await api(`/api/maps/${state.mapId}/grid?resolution=0.1&version=${version}` +
                         `&min_z=${z + 0.1}&max_z=${z + 2.0}`);
  const data = new Uint8Array(grid.width * grid.height * 4);
  grid.cells.forEach((cell, i) => {
    const value = cell === 100 ? 0 : 255;
    data.set([value, value, value, cell < 0 ? 0 : cell === 100 ? 220 : 110], i * 4);
  });
  const texture = new THREE.DataTexture(data, grid.width, grid.height);
  texture.needsUpdate = true;
  const plane = new THREE.Mesh(new THREE.PlaneGeometry(grid.width * grid.resolution_m, grid.height * grid.resolution_m),
    new THREE.MeshBasicMaterial({ map: texture, transparent: true, depthWrite: false }));
  plane.position.set(grid.origin[0] + grid.width * grid.resolution_m / 2,
                     grid.origin[1] + grid.height * grid.resolution_m / 2, z + 0.02);
  groups.grid.add(plane);
  requestRender();
  state.grid = { version: grid.version, width: grid.width, height: grid.height, occupied: grid.occupied, free: grid.free };
  state.gridLoads++;
}

// What version `version` changed against the kept version before it (the oldest kept: against
// the empty map): its points tiles (LOD 0)
// outlined, its objects tinted.
async function versionChanges(version) {
  const index = state.versions.indexOf(version);
  if (index < 0) return { tiles: [], objects: new Set() };
  const from = index > 0 ? state.versions[index - 1] : 0;  // 0: the empty map
  const diff = await api(`/api/maps/${state.mapId}/diff?from=${from}&to=${version}`);
  const tiles = diff.tiles.filter((c) => c.key.layer === 'points' && c.key.lod === 0 && c.kind !== 'removed');
  return { tiles, objects: new Set(diff.objects.filter((c) => c.kind !== 'removed').map((c) => c.object_id)) };
}

function drawChanges(changes, edge) {
  clear(groups.diff);
  for (const c of changes.tiles) {
    const box = new THREE.Box3(new THREE.Vector3(c.key.ix * edge, c.key.iy * edge, c.key.iz * edge),
                               new THREE.Vector3((c.key.ix + 1) * edge, (c.key.iy + 1) * edge, (c.key.iz + 1) * edge));
    groups.diff.add(new THREE.Box3Helper(box, CHANGED));
  }
  state.changedTiles = changes.tiles.length;
  state.changedObjects = changes.objects.size;
}

// --- versions, loading, live updates ------------------------------------------------------
let loading = null, queued = null;

async function loadVersion(version) {
  if (loading) { queued = version; return loading; }
  loading = (async () => {
    try {
      const started = performance.now();
      // 0: the newest version the page knows of (refreshVersions), so that every request below
      // names the same version and they can run at once.
      const wanted = version || state.info?.version || 0;
      const [hybrid, changes, trajectory, lists] = await Promise.all([
        api(`/api/maps/${state.mapId}/hybrid?version=${wanted}`), versionChanges(wanted),
        api(`/api/maps/${state.mapId}/trajectory?version=${wanted}`), tileLists(wanted)]);
      const resolved = hybrid.version;
      const geometries = await Promise.all(hybrid.objects.map((o) => modelGeometry(o.model_id)));
      drawHybrid(hybrid, changes.objects, geometries);  // the floor first: points are coloured above it
      // Before LOD is chosen round its target; on the LOD 1 tiles (LOD 0 when there are none).
      if (state.loads === 0) await frameCamera(lists[1].tiles.length > 0 ? lists[1] : lists[0], resolved);
      await drawPoints(resolved, lists);
      drawChanges(changes, lists[0].tile_edge_m);
      drawTrajectory(trajectory);
      await drawGrid(resolved);
      state.loadMs = Math.round(performance.now() - started);
      state.version = resolved;
      state.shownAt = Date.now();  // when this version was drawn (wall clock, for the tests)
      state.loads++;
      state.ready = true;
      showStatus();
      requestRender();
    } catch (e) {
      state.errors.push(String(e));
      $('status').textContent = `error: ${e.message}`;
    }
  })();
  await loading;
  loading = null;
  if (queued !== null) { const next = queued; queued = null; await loadVersion(next); }
}

// The orbit target moved: only the points tiles depend on it, so only they are chosen again, at
// the version drawn (a load in progress draws them anyway; then the drawn version is reloaded).
async function refinePoints() {
  if (loading) { queued = state.live ? 0 : state.version; return loading; }
  loading = (async () => {
    try {
      await drawPoints(state.version);
      state.loads++;  // draws done (the browser test waits on it)
      showStatus();
      requestRender();
    } catch (e) {
      state.errors.push(String(e));
      $('status').textContent = `error: ${e.message}`;
    }
  })();
  await loading;
  loading = null;
  if (queued !== null) { const next = queued; queued = null; await loadVersion(next); }
}

function showStatus() {
  $('version-label').textContent = `${state.version}${state.live ? ' (live)' : ''}`;
  $('status').textContent = `${state.pointsDrawn.toLocaleString()} points in ${drawn.size} tiles, ` +
    `${state.structureDrawn} planes, ${state.objectsDrawn} objects, ${state.meshesDrawn} meshes\n` +
    `${(state.bytesLoaded / 1048576).toFixed(2)} MiB of tiles loaded` +
    (state.changedTiles + state.changedObjects > 0 ? `\nchanged in this version: ${state.changedTiles} tiles, ${state.changedObjects} objects` : '');
}

async function refreshVersions() {
  state.info = await api(`/api/maps/${state.mapId}`);
  state.versions = state.info.versions.map((v) => v.version).sort((a, b) => a - b);
  const slider = $('version');
  slider.max = Math.max(0, state.versions.length - 1);
  if (state.live) slider.value = slider.max;
}

function followLive() {
  const events = new EventSource(`/api/maps/${state.mapId}/events?from_version=${state.info.version}`);
  events.addEventListener('version', async () => {
    state.events++;
    try {
      await refreshVersions();
      if (state.live) await loadVersion(0);
    } catch (e) {
      state.errors.push(String(e));
    }
  });
  events.addEventListener('error', () => { state.streamErrors++; });
  events.addEventListener('open', () => { state.streamOpens++; });
}

// Frames the points of the tiles `list` (loaded and kept for drawing), seen from the south-west
// and above, the target on the floor.
async function frameCamera(list, version) {
  const box = new THREE.Box3();
  for (const id of await Promise.all(list.tiles.map((t) => loadTile(t, version)))) {
    const geometry = cache.get(id).geometry;
    geometry.computeBoundingBox();
    box.union(geometry.boundingBox);
  }
  if (box.isEmpty()) return;
  const centre = new THREE.Vector3((box.min.x + box.max.x) / 2, (box.min.y + box.max.y) / 2, state.floorZ);
  const span = Math.max(box.max.x - box.min.x, box.max.y - box.min.y, 4);
  controls.target.copy(centre);
  camera.position.set(centre.x - span * 0.1, centre.y - span * 0.6, centre.z + span * 0.7);
  controls.update();
}

function wireControls() {
  $('version').addEventListener('input', () => {
    const index = Number($('version').value);
    state.live = $('live').checked && index === state.versions.length - 1;
    loadVersion(state.versions[index]);
  });
  $('live').addEventListener('change', () => {
    state.live = $('live').checked;
    if (state.live) { $('version').value = $('version').max; loadVersion(0); }
  });
  $('hide-ceilings').addEventListener('change', clipCeilings);
  // Level of detail follows the orbit target: when it has moved, the tiles are chosen again (the
  // ones already decoded are reused).
  controls.addEventListener('change', requestRender);
  controls.addEventListener('end', () => {
    if (controls.target.distanceTo(state.lodTarget) > REFINE_MOVE_M) refinePoints();
  });
  for (const box of $('layers').querySelectorAll('input[data-layer]')) {
    box.addEventListener('change', () => {
      groups[box.dataset.layer].visible = box.checked;
      requestRender();
      if (box.dataset.layer === 'grid') drawGrid(state.version);
    });
  }
  const ray = new THREE.Raycaster();
  renderer.domElement.addEventListener('pointerdown', (event) => {
    const at = new THREE.Vector2((event.clientX / window.innerWidth) * 2 - 1, -(event.clientY / window.innerHeight) * 2 + 1);
    ray.setFromCamera(at, camera);
    const hit = ray.intersectObjects(groups.objects.children, false)[0];
    if (hit) showObject(hit.object.userData.object, hit.object.userData.model);
  });
}

// The versions an object was seen in (the gateway's /objects/history at the version drawn).
function objectHistory(version) {
  if (!histories.has(version)) {
    const request = api(`/api/maps/${state.mapId}/objects/history?version=${version}`);
    request.catch(() => histories.delete(version));
    histories.set(version, request);
  }
  return histories.get(version);
}

async function showObject(o, asModel) {
  const version = state.version;
  const text = `${o.id}: ${o.class} (model ${o.model_id}${asModel ? '' : ', drawn as its box'})\n` +
    `at ${o.pose.x.toFixed(2)}, ${o.pose.y.toFixed(2)}, ${o.pose.z.toFixed(2)} m, yaw ${(o.pose.yaw * 180 / Math.PI).toFixed(1)}°\n` +
    `confidence ${o.confidence.toFixed(2)}, fit ${(o.fitness_rmse_m * 100).toFixed(1)} cm, version shown ${version}`;
  $('info').textContent = `${text}\nversions seen: …`;
  try {
    const history = await objectHistory(version);
    const seen = history.objects.find((h) => h.id === o.id);
    if (state.version !== version) return;
    const since = seen && seen.first_version === history.since_version ? ' (the oldest kept: or before)' : '';
    $('info').textContent = `${text}\nfirst seen in version ${seen?.first_version ?? '?'}${since}\n` +
      `changed in ${seen?.changed_in.join(', ') ?? '?'}`;
    state.selected = { id: o.id, model_id: o.model_id, version, first_version: seen?.first_version,
                       changed_in: seen?.changed_in ?? [] };
  } catch (e) {
    state.errors.push(String(e));
    $('info').textContent = `${text}\nversions seen: ${e.message}`;
  }
}

async function main() {
  draco = await DracoDecoderModule({ locateFile: (file) => `/vendor/draco3d/${file}` });
  const maps = await api('/api/maps');
  const select = $('map');
  for (const m of maps) select.add(new Option(m.map_id, m.map_id));
  const wanted = new URLSearchParams(location.search).get('map');
  state.mapId = wanted ?? maps[0]?.map_id;
  if (!state.mapId) { $('status').textContent = 'no map on this server yet'; return; }
  select.value = state.mapId;
  select.addEventListener('change', () => { location.search = `?map=${select.value}`; });
  await refreshVersions();
  wireControls();
  animate();
  await loadVersion(0);
  followLive();
}

window.hybridmapViewer = {
  // What is drawn now; tiles: "lod/ix/iy/iz/content_hash" of each points tile drawn.
  // objectMeshes: per object drawn, its id, model, whether drawn as the model's mesh, triangles.
  state: () => ({
    ...state, cameraAt: camera.position.toArray().map((x) => x.toFixed(3)).join(','), tilesDrawn: drawn.size, tiles: [...drawn.values()], gridMeshes: groups.grid.children.length,
    objectMeshes: groups.objects.children.map((m) => ({
      id: m.userData.object.id, model_id: m.userData.object.model_id, model: m.userData.model,
      triangles: m.geometry.index ? m.geometry.index.count / 3 : m.geometry.attributes.position.count / 3 })),
  }),
  camera, controls, renderer, requestRender, groups,
};
main().catch((e) => { state.errors.push(String(e)); $('status').textContent = `error: ${e.message}`; });
