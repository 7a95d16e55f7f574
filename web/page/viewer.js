// The hybridmap viewer: the map of one hybridmapd through the gateway's HTTP API (docs/web.md).
// Points tiles (Draco, decoded by Google's draco3d) with level of detail by distance, structure
// planes by kind, recognised objects with labels, meshes, trajectories, the occupancy grid; live
// updates from the gateway's server-sent events; a version slider (the map as of any kept
// version, the tiles and objects that version changed highlighted).
// window.hybridmapViewer exposes what is drawn, for the browser tests and the bench.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { CSS2DRenderer, CSS2DObject } from 'three/addons/renderers/CSS2DRenderer.js';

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
  mapId: null, info: null, versions: [], version: 0, live: true, ready: false, loads: 0,
  floorZ: 0, ceilingZ: Infinity, lodTarget: new THREE.Vector3(), bytesLoaded: 0, pointsDrawn: 0, objectsDrawn: 0, structureDrawn: 0, meshesDrawn: 0,
  trajectoryPoses: 0, changedTiles: 0, changedObjects: 0, frames: 0, errors: [], events: 0,
  streamErrors: 0, streamOpens: 0,
};
// Points above the lowest ceiling (less this) are hidden while "hide ceilings" is on: seen from
// above they would cover the map.
const CEILING_CLEARANCE_M = 0.08;
const ceilingClip = new THREE.Plane(new THREE.Vector3(0, 0, -1), Infinity);
const cache = new Map();   // "lod/ix/iy/iz/hash" -> THREE.Points (kept across versions)
const drawn = new Map();   // "ix/iy/iz" -> cache key drawn now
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
});

function animate() {
  requestAnimationFrame(animate);
  controls.update();
  renderer.render(scene, camera);
  labels.render(scene, camera);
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

async function drawPoints(version) {
  const q = `/api/maps/${state.mapId}/tiles?layer=points&version=${version}`;
  const [lod0, lod1] = await Promise.all([api(`${q}&lod=0`), api(`${q}&lod=1`)]);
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

function objectMesh(o, changed) {
  const size = o.size;
  const box = new THREE.Mesh(new THREE.BoxGeometry(size[0], size[1], size[2]),
    new THREE.MeshLambertMaterial({ color: changed ? CHANGED : 0xd72828, transparent: true, opacity: 0.55 }));
  box.position.set((o.bbox_min[0] + o.bbox_max[0]) / 2, (o.bbox_min[1] + o.bbox_max[1]) / 2,
                   (o.bbox_min[2] + o.bbox_max[2]) / 2);
  box.rotation.z = o.pose.yaw;
  box.add(new THREE.LineSegments(new THREE.EdgesGeometry(box.geometry), new THREE.LineBasicMaterial({ color: 0x600000 })));
  const label = document.createElement('div');
  label.className = changed ? 'label changed' : 'label';
  label.textContent = `${o.class} ${Math.round(o.confidence * 100)}%`;
  const tag = new CSS2DObject(label);
  tag.position.set(0, 0, size[2] / 2 + 0.15);
  box.add(tag);
  box.userData = { object: o };
  return box;
}

function meshObject(m) {
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute('position', new THREE.BufferAttribute(new Float32Array(m.vertices), 3));
  geometry.setIndex(m.triangles);
  geometry.computeVertexNormals();
  return new THREE.Mesh(geometry, new THREE.MeshLambertMaterial({ color: 0x3ca050, side: THREE.DoubleSide }));
}

function drawHybrid(hybrid, changedObjects) {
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
  for (const o of hybrid.objects) groups.objects.add(objectMesh(o, changedObjects.has(o.id)));
  for (const m of hybrid.meshes) groups.meshes.add(meshObject(m));
  state.structureDrawn = hybrid.structure.length;
  state.objectsDrawn = hybrid.objects.length;
  state.meshesDrawn = hybrid.meshes.length;
}

function clipCeilings() {
  const hide = $('hide-ceilings').checked;
  ceilingClip.constant = hide ? state.ceilingZ - CEILING_CLEARANCE_M : Infinity;
  for (const mesh of groups.structure.children) if (mesh.userData.ceiling) mesh.visible = !hide;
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
      const hybrid = await api(`/api/maps/${state.mapId}/hybrid?version=${version}`);
      const resolved = hybrid.version;
      const changes = await versionChanges(resolved);
      drawHybrid(hybrid, changes.objects);
      const lod0 = await drawPoints(resolved);
      if (state.loads === 0) frameCamera();
      drawChanges(changes, lod0.tile_edge_m);
      drawTrajectory(await api(`/api/maps/${state.mapId}/trajectory?version=${resolved}`));
      await drawGrid(resolved);
      state.version = resolved;
      state.loads++;
      state.ready = true;
      showStatus();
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

// Frames what is drawn, seen from the south-west and above, the target on the floor.
function frameCamera() {
  const box = new THREE.Box3().setFromObject(groups.points);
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
  controls.addEventListener('end', () => {
    if (controls.target.distanceTo(state.lodTarget) > REFINE_MOVE_M) refinePoints();
  });
  for (const box of $('layers').querySelectorAll('input[data-layer]')) {
    box.addEventListener('change', () => {
      groups[box.dataset.layer].visible = box.checked;
      if (box.dataset.layer === 'grid') drawGrid(state.version);
    });
  }
  const ray = new THREE.Raycaster();
  renderer.domElement.addEventListener('pointerdown', (event) => {
    const at = new THREE.Vector2((event.clientX / window.innerWidth) * 2 - 1, -(event.clientY / window.innerHeight) * 2 + 1);
    ray.setFromCamera(at, camera);
    const hit = ray.intersectObjects(groups.objects.children, false)[0];
    if (!hit) return;
    const o = hit.object.userData.object;
    $('info').textContent = `${o.id}: ${o.class} (model ${o.model_id})\nat ${o.pose.x.toFixed(2)}, ` +
      `${o.pose.y.toFixed(2)}, ${o.pose.z.toFixed(2)} m, yaw ${(o.pose.yaw * 180 / Math.PI).toFixed(1)}°\n` +
      `confidence ${o.confidence.toFixed(2)}, fit ${(o.fitness_rmse_m * 100).toFixed(1)} cm, version ${state.version}`;
  });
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
  state: () => ({ ...state, tilesDrawn: drawn.size, tiles: [...drawn.values()] }),
  camera, controls, renderer,
};
main().catch((e) => { state.errors.push(String(e)); $('status').textContent = `error: ${e.message}`; });
