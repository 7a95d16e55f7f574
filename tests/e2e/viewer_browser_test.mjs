// The web viewer in a real browser (issue 20): Debian's chromium, headless, driven by
// puppeteer-core, against `hybridmap web` over a real hybridmapd on loopback. Asserts that the
// page loads without console errors, that its canvas is not blank (pixel statistics), that it
// draws as many objects as the map holds, each as its library model's mesh, that a click on one
// shows the versions it was seen in (as ListObjects at every kept version says), that the
// occupancy grid overlay is drawn when toggled on (the API's grid; pixels darker and lighter) and
// gone when off, that a scan uploaded while it is open appears within 2 s of being registered,
// and that the version slider draws what the chosen version holds. Screenshots go to
// --artefacts. Exits 77 (ctest: skipped) when chromium is absent.
//
//   node viewer_browser_test.mjs --cli build/cli/hybridmap --server-bin build/server/hybridmapd
//        --artefacts build/web_test [--chromium /usr/bin/chromium]
import { execFileSync } from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));
const { launchChromium, parseArgs, sleep, startListening, until } = await import(path.join(here, '../../tools/browser.mjs'));
const args = parseArgs(process.argv.slice(2));
const chromium = args.chromium ?? '/usr/bin/chromium';
if (!fs.existsSync(chromium)) {
  console.log(`SKIP: ${chromium} is absent (scripts/setup installs Debian's chromium)`);
  process.exit(77);
}
const LIVE_LIMIT_MS = 2000;

const tmp = fs.mkdtempSync(path.join(os.tmpdir(), 'viewer_test_'));
const artefacts = args.artefacts ?? tmp;
fs.mkdirSync(artefacts, { recursive: true });
const children = [];
let failures = 0;

function check(ok, what) {
  console.log(`${ok ? 'ok  ' : 'FAIL'} ${what}`);
  if (!ok) failures++;
}
function cli(...argv) {
  return execFileSync(args.cli, argv, { encoding: 'utf8', stdio: ['ignore', 'pipe', 'inherit'] });
}
const start = (binary, argv, portFile) => startListening(binary, argv, portFile, children);
// SIGTERM, then its exit (hybridmapd drains: everything acknowledged is durable).
const stop = (child) => new Promise((resolve) => {
  if (child.exitCode !== null) { resolve(); return; }
  child.once('exit', resolve);
  child.kill('SIGTERM');
});

// A simulated run of 8 stops (fewer, farther apart, are partly refused), and the same run cut
// after its 7th stop (one session: uploading the whole run later resumes at the 8th scan).
function simulate() {
  const full = path.join(tmp, 'run_full');
  cli('simulate', '--stops', '8', '--seed', '1', '--out', full);
  const cut = path.join(tmp, 'run_cut');
  fs.cpSync(full, cut, { recursive: true });
  const scans = fs.readdirSync(cut).filter((f) => f.startsWith('scan_')).sort();
  fs.rmSync(path.join(cut, scans[scans.length - 1]));
  for (const file of ['poses.txt', 'groundtruth.txt']) {
    const lines = fs.readFileSync(path.join(cut, file), 'utf8').split('\n');
    const header = lines.filter((l) => l.startsWith('#'));
    const rows = lines.filter((l) => l && !l.startsWith('#'));
    fs.writeFileSync(path.join(cut, file), [...header, ...rows.slice(0, rows.length - 1), ''].join('\n'));
  }
  return { full, cut };
}

// Returns the map version the upload's last scan was registered in ("… (map version N)").
function upload(server, dir) {
  const out = cli('upload', '--server', server, '--map', 'lab', '--robot', 'r1', '--session', 's1', '--sensor', 'lms200',
      '--wait-registered', dir);
  return Number(/\(map version (\d+)\)/.exec(out)?.[1]);
}
const info = (server) => JSON.parse(cli('map', 'info', '--server', server, 'lab', '--json'));

async function viewerState(page) {
  return page.evaluate(() => window.hybridmapViewer.state());
}

// The cells and hashes the API lists at `version`: what the viewer should draw (LOD 1, or 0).
async function apiTiles(page, version) {
  return page.evaluate(async (v) => {
    const q = (lod) => fetch(`/api/maps/lab/tiles?layer=points&lod=${lod}&version=${v}`).then((r) => r.json());
    const [lod0, lod1] = await Promise.all([q(0), q(1)]);
    return [...lod0.tiles, ...lod1.tiles].map((t) => `${t.key.lod}/${t.key.ix}/${t.key.iy}/${t.key.iz}/${t.content_hash}`);
  }, version);
}

// Where the test's time goes: each phase's end, in ms since the start.
const t0 = Date.now();
const mark = (what) => console.log(`  [${Date.now() - t0} ms] ${what}`);

// Pixel statistics of the WebGL canvas, installed in the page once. statistics(): the share of
// pixels unlike the background and how many distinct colours (16 levels per channel) they have.
// keep(name), compare(name): the pixels kept under a name against what is drawn now, the share of
// pixels that changed (sum of channel differences > 24) and the shares that became darker and
// lighter.
function installPixelTools() {
  const read = () => {
    const source = window.hybridmapViewer.renderer.domElement;
    const canvas = document.createElement('canvas');
    canvas.width = source.width;
    canvas.height = source.height;
    const context = canvas.getContext('2d');
    context.drawImage(source, 0, 0);
    return context.getImageData(0, 0, canvas.width, canvas.height).data;
  };
  const kept = {};
  window.pixelTools = {
    statistics: () => {
      const data = read();
      let painted = 0;
      const colours = new Set();
      for (let i = 0; i < data.length; i += 4) {
        if (Math.abs(data[i] - 244) + Math.abs(data[i + 1] - 244) + Math.abs(data[i + 2] - 242) > 24) painted++;
        colours.add((data[i] >> 4) << 8 | (data[i + 1] >> 4) << 4 | (data[i + 2] >> 4));
      }
      return { painted: painted / (data.length / 4), colours: colours.size };
    },
    keep: (name) => { kept[name] = read(); },
    compare: (name) => {
      const now = read(), then = kept[name];
      let changed = 0, darker = 0, lighter = 0;
      for (let i = 0; i < now.length; i += 4) {
        const r = now[i] - then[i], g = now[i + 1] - then[i + 1], b = now[i + 2] - then[i + 2];
        if (Math.abs(r) + Math.abs(g) + Math.abs(b) <= 24) continue;
        changed++;
        if (r + g + b < 0) darker++; else lighter++;
      }
      const n = now.length / 4;
      return { changed: changed / n, darker: darker / n, lighter: lighter / n };
    },
  };
}
const percent = (x) => `${(x * 100).toFixed(1)} %`;

// The frame the page asked for, if any, drawn (the viewer draws on demand: a change asks for one
// frame, drawn in the next animation frame; the canvas keeps it).
async function settle(page) {
  await page.evaluate(() => new Promise((resolve) => requestAnimationFrame(() => requestAnimationFrame(resolve))));
}

// The 7 stops are registered with the hybrid pass off, then hybridmapd is started again on the
// same database for one full pass over them: passes over the versions in between would each cost
// about as much (and slow registration), and which versions they ran over would depend on
// timing, their objects with them. One scan per version makes the map the same every run.
// Chromium and the gateway start meanwhile.
async function setUp(runs) {
  const daemon = (extra) => {
    fs.rmSync(path.join(tmp, 'port'), { force: true });
    return start(args['server-bin'], ['--listen', '127.0.0.1:0', '--db', path.join(tmp, 'map.sqlite'),
      '--port-file', path.join(tmp, 'port'), '--log-level', 'warn', '--max-batch-scans', '1', ...extra], path.join(tmp, 'port'));
  };
  let server = await daemon(['--hybrid-pass', 'off']);
  cli('map', 'create', '--server', server, 'lab');
  upload(server, runs.cut);
  mark('7 scans registered');
  await stop(children.pop());
  server = await daemon(['--hybrid-settle-ms', '0']);
  const browser = launchChromium(chromium);
  browser.catch(() => {});  // awaited below
  const web = await start(args.cli, ['web', '--server', server, '--listen', '127.0.0.1:0', '--port-file', path.join(tmp, 'web_port')],
    path.join(tmp, 'web_port'));
  // Asked through the gateway, every 200 ms: a CLI process every 50 ms took the CPU from the pass.
  await until('the hybrid pass', async () => (await (await fetch(`http://${web}/api/maps/lab`)).json()).hybrid_current, 90000, 200);
  mark('hybrid pass done');
  return { server, web, browser: await browser };
}

// Objects as their library model's mesh, with their model's triangles; a click on one shows its
// model, pose, confidence and the versions it was seen in, which equal what ListObjects holds at
// each kept version (first: the first version holding it; changed: each version where it is new
// or differs from the version before).
async function checkObjects(page, first, objects) {
  const library = await page.evaluate(() => fetch('/api/maps/lab/models').then((r) => r.json()));
  const triangles = new Map(library.models.map((m) => [m.model_id, m.triangles]));
  const asModels = first.objectMeshes.filter((m) => m.model && m.triangles === triangles.get(m.model_id));
  const others = first.objectMeshes.filter((m) => !asModels.includes(m)).map((m) => `${m.id} ${m.model_id} ${m.model} ${m.triangles} of ${triangles.get(m.model_id)}`);
  check(asModels.length === objects.length && first.objectsAsModels === objects.length,
        `objects drawn as their model's mesh: ${asModels.length} of ${objects.length} (${[...new Set(asModels.map((m) => m.model_id))].join(' ')}) ${others.join(', ')}`);
  await page.evaluate(() => window.pixelTools.keep('objects'));  // the view is settled
  await page.click('input[data-layer=objects]');
  await settle(page);
  const hidden = await page.evaluate(() => window.pixelTools.compare('objects'));
  await page.click('input[data-layer=objects]');
  await settle(page);
  const shown = await page.evaluate(() => window.pixelTools.compare('objects'));
  check(hidden.changed > 0.002 && hidden.changed < 0.2 && shown.changed === 0,
        `objects cover ${percent(hidden.changed)} of the view (hidden: that much changes; shown again: ${percent(shown.changed)})`);

  // A click at the centre of the highest triangle of an object drawn.
  const aim = await page.evaluate(() => {
    const { camera, groups } = window.hybridmapViewer;
    for (const mesh of groups.objects.children) {
      if (!mesh.userData.model) continue;
      const position = mesh.geometry.attributes.position, index = mesh.geometry.index;
      const v = [0, 1, 2].map(() => mesh.position.clone());
      let best = null;
      for (let t = 0; t < index.count; t += 3) {
        for (let k = 0; k < 3; k++) v[k].fromBufferAttribute(position, index.getX(t + k)).applyMatrix4(mesh.matrixWorld);
        const centre = v[0].clone().add(v[1]).add(v[2]).multiplyScalar(1 / 3);
        if (!best || centre.z > best.z) best = centre;
      }
      const p = best.project(camera);
      const x = (p.x + 1) / 2 * window.innerWidth, y = (1 - p.y) / 2 * window.innerHeight;
      if (x > 300 && x < window.innerWidth - 5 && y > 5 && y < window.innerHeight - 5) return { id: mesh.userData.object.id, x, y };
    }
    return null;
  });
  check(aim !== null, `an object to click in view: ${JSON.stringify(aim)}`);
  if (!aim) return;
  await page.mouse.click(aim.x, aim.y);
  await until('the versions seen', () => page.evaluate(() => window.hybridmapViewer.state().selected !== null), 10000);
  const { selected, version } = await viewerState(page);
  const text = await page.$eval('#info', (e) => e.textContent);
  const kept = await page.evaluate(async (upTo) => {
    const info = await fetch('/api/maps/lab').then((r) => r.json());
    const versions = info.versions.map((v) => v.version).filter((v) => v <= upTo).sort((a, b) => a - b);
    const at = await Promise.all(versions.map((v) => fetch(`/api/maps/lab/objects?version=${v}`).then((r) => r.json())));
    return versions.map((v, i) => [v, at[i].objects]);
  }, version);
  let before, firstSeen = null;
  const changed = [];
  for (const [v, list] of kept) {
    const now = list.find((o) => o.id === selected.id);
    if (now && (!before || JSON.stringify(now) !== JSON.stringify(before))) changed.push(v);
    if (now && firstSeen === null) firstSeen = v;
    before = now;
  }
  const o = objects.find((x) => x.id === selected.id);
  // A picture of it from close by, with what the click shows (the camera is then put back).
  const camera = await page.evaluate((id) => {
    const { camera, controls, groups } = window.hybridmapViewer;
    const mesh = groups.objects.children.find((m) => m.userData.object.id === id);
    const saved = { position: camera.position.toArray(), target: controls.target.toArray() };
    const [w, d, h] = mesh.userData.object.size, far = 2.2 * Math.max(w, d, h);
    controls.target.set(mesh.position.x, mesh.position.y, mesh.position.z + h / 2);
    camera.position.set(mesh.position.x + 0.5 * far, mesh.position.y - far, mesh.position.z + h / 2 + 0.8 * far);
    controls.update();
    return saved;
  }, selected.id);
  await settle(page);
  await page.screenshot({ path: path.join(artefacts, 'viewer_object.png') });
  await page.evaluate((saved) => {
    const { camera, controls } = window.hybridmapViewer;
    controls.target.fromArray(saved.target);
    camera.position.fromArray(saved.position);
    controls.update();
  }, camera);  // (the next check draws a frame before it keeps the pixels)
  check(selected.id === aim.id && selected.first_version === firstSeen && JSON.stringify(selected.changed_in) === JSON.stringify(changed) &&
        changed.length > 0 && text.includes(`model ${selected.model_id}`) && text.includes('confidence') &&
        text.includes(`first seen in version ${firstSeen}`) && text.includes(`changed in ${changed.join(', ')}`) && o !== undefined,
        `click on ${aim.id}: ${JSON.stringify(text)}; ListObjects at ${kept.length} kept versions: first ${firstSeen}, changed in ${changed.join(', ')}`);
}

// The occupancy grid as a ground overlay: toggled on, one plane textured with the API's grid
// (same size and counts) darkens the occupied cells and lightens the free ones; toggled off, the
// view is as before.
async function checkGrid(page) {
  await settle(page);
  await page.evaluate(() => window.pixelTools.keep('grid'));
  const before = await viewerState(page);
  // The grid the page should draw, asked at the same time.
  const asked = page.evaluate(async ([v, z]) => fetch(`/api/maps/lab/grid?resolution=0.1&version=${v}&min_z=${z + 0.1}&max_z=${z + 2.0}`)
    .then((r) => r.json()), [before.version, before.floorZ]);
  await page.click('input[data-layer=grid]');
  await until('the grid', () => page.evaluate((n) => window.hybridmapViewer.state().gridLoads > n, before.gridLoads), 20000);
  await settle(page);
  const on = await viewerState(page);
  const pixels = await page.evaluate(() => window.pixelTools.compare('grid'));
  await page.screenshot({ path: path.join(artefacts, 'viewer_grid.png') });
  const grid = await asked;
  const same = on.grid && ['width', 'height', 'occupied', 'free'].every((k) => on.grid[k] === grid[k]);
  check(on.gridMeshes === 1 && same && grid.occupied > 0 && grid.free > 0 && pixels.changed > 0.03 && pixels.darker > 0.005 && pixels.lighter > 0.03,
        `grid on: ${on.gridMeshes} overlay of ${grid.width} x ${grid.height} cells (${grid.occupied} occupied, ${grid.free} free, as the API); ` +
        `${percent(pixels.changed)} of the view changed, ${percent(pixels.darker)} darker, ${percent(pixels.lighter)} lighter`);
  await page.click('input[data-layer=grid]');
  await settle(page);
  const off = await viewerState(page);
  const back = await page.evaluate(() => window.pixelTools.compare('grid'));
  const where = (st) => `v${st.version} loads ${st.loads} frames ${st.frames} camera ${st.cameraAt}`;
  check(off.gridMeshes === 0 && back.changed === 0, `grid off: no overlay, ${percent(back.changed)} of the view differs from before (${where(before)} / ${where(off)})`);
}

async function main() {
  const runs = simulate();
  mark('simulated');
  const { server, web, browser } = await setUp(runs);
  console.log(`set-up ${Date.now() - t0} ms`);
  try {
    const page = await browser.newPage();
    await page.setViewport({ width: 1024, height: 700 });
    const problems = [];
    page.on('console', (m) => { if (m.type() === 'error') problems.push(`console: ${m.text()}`); });
    page.on('pageerror', (e) => problems.push(`page error: ${e.message}`));
    page.on('requestfailed', (r) => problems.push(`request failed: ${r.url()} ${r.failure()?.errorText}`));
    page.on('request', (r) => { if (!r.url().startsWith(`http://${web}/`)) problems.push(`not loopback: ${r.url()}`); });
    await page.goto(`http://${web}/`);
    const latest = info(server);
    await until('the first view', () => page.evaluate((v) => window.hybridmapViewer?.state().version === v, latest.version), 30000);
    mark('first view drawn');
    await settle(page);
    await page.evaluate(installPixelTools);
    const first = await viewerState(page);
    await page.screenshot({ path: path.join(artefacts, 'viewer.png') });
    const pixels = await page.evaluate(() => window.pixelTools.statistics());
    check(pixels.painted > 0.05 && pixels.colours > 20, `canvas not blank: ${(pixels.painted * 100).toFixed(1)} % painted, ${pixels.colours} colours`);
    const objects = JSON.parse(cli('objects', '--server', server, 'lab', '--json'));
    check(objects.length > 0 && first.objectsDrawn === objects.length, `objects drawn ${first.objectsDrawn} = objects of the map ${objects.length}`);
    console.log(`first view: version ${first.version}, ${first.pointsDrawn} points in ${first.tilesDrawn} tiles, ${first.bytesLoaded} bytes of tiles`);
    await checkObjects(page, first, objects);
    mark('objects checked');
    await checkGrid(page);
    mark('grid checked');

    // Live: the 8th scan, uploaded now, is drawn within 2 s of being registered.
    // (The time is the page's own, of the draw: no polling in it.)
    const version = upload(server, runs.full);
    const registered = Date.now();
    const seen = await until('the new scan', () => page.evaluate((v) => window.hybridmapViewer.state().version >= v, version), 10000)
      .then(async () => (await page.evaluate(() => window.hybridmapViewer.state().shownAt)) - registered, () => Infinity);
    const live = await viewerState(page);
    if (seen > LIVE_LIMIT_MS) console.log(`viewer: version ${live.version}, loads ${live.loads}, events ${live.events}, stream errors ${live.streamErrors} opens ${live.streamOpens}, errors ${live.errors}, ${problems}`);
    check(seen <= LIVE_LIMIT_MS && live.pointsDrawn !== first.pointsDrawn,
          `uploaded scan drawn ${seen} ms after registration (version ${live.version}, ${live.pointsDrawn} points; the page's load ${live.loadMs} ms)`);
    mark('live update checked');

    // Level of detail by distance: moving the orbit target 12 m along x draws other tiles at LOD 0.
    const lod0 = (s) => s.tiles.filter((t) => t.startsWith('0/')).map((t) => t.split('/').slice(1, 4).join('/')).sort();
    await page.evaluate(() => {
      const { controls } = window.hybridmapViewer;
      controls.target.x += 12;
      controls.dispatchEvent({ type: 'end' });
    });
    await until('the tiles near the new target', () => page.evaluate((n) => window.hybridmapViewer.state().loads > n, live.loads), 10000);
    const moved = await viewerState(page);
    check(lod0(moved).length > 0 && JSON.stringify(lod0(moved)) !== JSON.stringify(lod0(live)),
          `LOD 0 follows the target: cells ${lod0(live).join(' ')} -> ${lod0(moved).join(' ')}`);

    // Time travel: the slider at the oldest kept version draws that version's tiles and objects.
    const oldest = live.versions[0];
    await page.evaluate(() => {
      const slider = document.getElementById('version');
      slider.value = 0;
      slider.dispatchEvent(new Event('input'));
    });
    await until('the oldest version', () => page.evaluate((v) => window.hybridmapViewer.state().version === v, oldest), 10000);
    await settle(page);
    const old = await viewerState(page);
    await page.screenshot({ path: path.join(artefacts, 'viewer_oldest.png') });
    const listed = new Set(await apiTiles(page, oldest));
    const oldObjects = JSON.parse(cli('objects', '--server', server, 'lab', '--version', String(oldest), '--json'));
    check(old.tiles.length > 0 && old.tiles.every((t) => listed.has(t)) && old.pointsDrawn !== live.pointsDrawn &&
          old.objectsDrawn === oldObjects.length && !old.live && old.changedTiles > 0,
          `slider to version ${oldest}: ${old.tiles.length} tiles of that version, ${old.pointsDrawn} points, ` +
          `${old.objectsDrawn} objects, ${old.changedTiles} tiles it changed highlighted`);
    mark('LOD and slider checked');

    const state = await viewerState(page);
    check(problems.length === 0 && state.errors.length === 0, `no console error, page error or failed request ${JSON.stringify([...problems, ...state.errors])}`);

    // The HTTP API's errors: the gRPC code's HTTP status and name, the message naming the input.
    const errors = await page.evaluate(async () => {
      const get = async (p) => { const r = await fetch(p); return [r.status, (await r.json()).code]; };
      return [await get('/api/maps/nomap'), await get('/api/maps/lab/tiles?lod=x'),
              await get('/api/maps/lab/tiles?layer=nolayer'), await get('/api/maps/lab/tiles?version=99999'),
              await get('/api/maps/lab/models/nomodel/mesh'), await get('/api/maps/lab/objects/history?version=99999')];
    });
    check(JSON.stringify(errors) === JSON.stringify([[404, 'NOT_FOUND'], [400, 'INVALID_ARGUMENT'],
                                                     [400, 'INVALID_ARGUMENT'], [410, 'OUT_OF_RANGE'],
                                                     [404, 'NOT_FOUND'], [410, 'OUT_OF_RANGE']]),
          `API errors ${JSON.stringify(errors)}`);
  } finally {
    await browser.close();
  }
  console.log(`total ${Date.now() - t0} ms`);
}

try {
  await main();
} catch (e) {
  console.log(`FAIL ${e.stack}`);
  failures++;
} finally {
  for (const child of children) child.kill('SIGTERM');
  fs.rmSync(tmp, { recursive: true, force: true });
}
process.exit(failures === 0 ? 0 : 1);
