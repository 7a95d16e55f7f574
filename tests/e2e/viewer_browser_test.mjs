// The web viewer in a real browser (issue 20): Debian's chromium, headless, driven by
// puppeteer-core, against `hybridmap web` over a real hybridmapd on loopback. Asserts that the
// page loads without console errors, that its canvas is not blank (pixel statistics), that it
// draws as many objects as the map holds, that a scan uploaded while it is open appears within
// 2 s of being registered, and that the version slider draws what the chosen version holds.
// Screenshots go to --artefacts. Exits 77 (ctest: skipped) when chromium is absent.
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

function upload(server, dir) {
  cli('upload', '--server', server, '--map', 'lab', '--robot', 'r1', '--session', 's1', '--sensor', 'lms200',
      '--wait-registered', dir);
}
const info = (server) => JSON.parse(cli('map', 'info', '--server', server, 'lab', '--json'));

// Pixel statistics of the WebGL canvas: the share of pixels unlike the background, and how many
// distinct colours (16 levels per channel) they have.
function canvasStatistics() {
  const source = window.hybridmapViewer.renderer.domElement;
  const canvas = document.createElement('canvas');
  canvas.width = source.width;
  canvas.height = source.height;
  const context = canvas.getContext('2d');
  context.drawImage(source, 0, 0);
  const { data } = context.getImageData(0, 0, canvas.width, canvas.height);
  let painted = 0;
  const colours = new Set();
  for (let i = 0; i < data.length; i += 4) {
    if (Math.abs(data[i] - 244) + Math.abs(data[i + 1] - 244) + Math.abs(data[i + 2] - 242) > 24) painted++;
    colours.add((data[i] >> 4) << 8 | (data[i + 1] >> 4) << 4 | (data[i + 2] >> 4));
  }
  return { painted: painted / (data.length / 4), colours: colours.size };
}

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

async function main() {
  const t0 = Date.now();
  const runs = simulate();
  const server = await start(args['server-bin'], ['--listen', '127.0.0.1:0', '--db', path.join(tmp, 'map.sqlite'),
    '--port-file', path.join(tmp, 'port'), '--log-level', 'warn', '--hybrid-settle-ms', '200'], path.join(tmp, 'port'));
  cli('map', 'create', '--server', server, 'lab');
  upload(server, runs.cut);
  await until('the hybrid pass', () => info(server).hybrid_current, 60000);
  const web = await start(args.cli, ['web', '--server', server, '--listen', '127.0.0.1:0', '--port-file', path.join(tmp, 'web_port')],
    path.join(tmp, 'web_port'));
  console.log(`set-up ${Date.now() - t0} ms`);

  const browser = await launchChromium(chromium);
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
    await sleep(300);  // a few frames
    const first = await viewerState(page);
    await page.screenshot({ path: path.join(artefacts, 'viewer.png') });
    check(problems.length === 0 && first.errors.length === 0, `page loads without errors ${JSON.stringify([...problems, ...first.errors])}`);
    const pixels = await page.evaluate(canvasStatistics);
    check(pixels.painted > 0.05 && pixels.colours > 20, `canvas not blank: ${(pixels.painted * 100).toFixed(1)} % painted, ${pixels.colours} colours`);
    const objects = JSON.parse(cli('objects', '--server', server, 'lab', '--json'));
    check(objects.length > 0 && first.objectsDrawn === objects.length, `objects drawn ${first.objectsDrawn} = objects of the map ${objects.length}`);
    console.log(`first view: version ${first.version}, ${first.pointsDrawn} points in ${first.tilesDrawn} tiles, ${first.bytesLoaded} bytes of tiles`);

    // Live: the 4th scan, uploaded now, is drawn within 2 s of being registered.
    upload(server, runs.full);
    const registered = Date.now();
    const version = info(server).version;
    const seen = await until('the new scan', () => page.evaluate((v) => window.hybridmapViewer.state().version >= v, version), 10000)
      .then(() => Date.now() - registered, () => Infinity);
    const live = await viewerState(page);
    if (seen > LIVE_LIMIT_MS) console.log(`viewer: version ${live.version}, loads ${live.loads}, events ${live.events}, stream errors ${live.streamErrors} opens ${live.streamOpens}, errors ${live.errors}, ${problems}`);
    check(seen <= LIVE_LIMIT_MS && live.pointsDrawn !== first.pointsDrawn,
          `uploaded scan drawn ${seen} ms after registration (version ${live.version}, ${live.pointsDrawn} points)`);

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
    const old = await viewerState(page);
    await page.screenshot({ path: path.join(artefacts, 'viewer_oldest.png') });
    const listed = new Set(await apiTiles(page, oldest));
    const oldObjects = JSON.parse(cli('objects', '--server', server, 'lab', '--version', String(oldest), '--json'));
    check(old.tiles.length > 0 && old.tiles.every((t) => listed.has(t)) && old.pointsDrawn !== live.pointsDrawn &&
          old.objectsDrawn === oldObjects.length && !old.live && old.changedTiles > 0,
          `slider to version ${oldest}: ${old.tiles.length} tiles of that version, ${old.pointsDrawn} points, ` +
          `${old.objectsDrawn} objects, ${old.changedTiles} tiles it changed highlighted`);

    // The HTTP API's errors: the gRPC code's HTTP status and name, the message naming the input.
    const errors = await page.evaluate(async () => {
      const get = async (p) => { const r = await fetch(p); return [r.status, (await r.json()).code]; };
      return [await get('/api/maps/nomap'), await get('/api/maps/lab/tiles?lod=x'),
              await get('/api/maps/lab/tiles?layer=nolayer'), await get('/api/maps/lab/tiles?version=99999')];
    });
    check(JSON.stringify(errors) === JSON.stringify([[404, 'NOT_FOUND'], [400, 'INVALID_ARGUMENT'],
                                                     [400, 'INVALID_ARGUMENT'], [410, 'OUT_OF_RANGE']]),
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
