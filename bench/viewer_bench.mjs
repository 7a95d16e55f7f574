// The web viewer on a stored map (e.g. `make demo`'s out/demo/map.sqlite, 10 stops): time to the
// first view and the bytes it loaded (all responses, and the points tiles alone), then the frame
// rate of orbiting it for --seconds in headless chromium (SwiftShader: software WebGL, so a lower
// bound for a machine with a GPU). Prints one JSON object.
//
//   node bench/viewer_bench.mjs --cli build/cli/hybridmap --server-bin build/server/hybridmapd
//        --db out/demo/map.sqlite [--seconds 5] [--chromium /usr/bin/chromium]
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));
const { launchChromium, parseArgs, startListening, until } = await import(path.join(here, '../tools/browser.mjs'));
const args = parseArgs(process.argv.slice(2));
const seconds = Number(args.seconds ?? 5);
if (!args.db || !fs.existsSync(args.db)) {
  console.error(`viewer_bench: --db ${args.db} is missing (make demo writes out/demo/map.sqlite)`);
  process.exit(2);
}
const tmp = fs.mkdtempSync(path.join(os.tmpdir(), 'viewer_bench_'));
const children = [];

// Orbits the camera once round the target over `ms` and counts the frames drawn meanwhile.
function orbit(ms) {
  const { camera, controls } = window.hybridmapViewer;
  const start = performance.now();
  const frames0 = window.hybridmapViewer.state().frames;
  const offset = camera.position.clone().sub(controls.target);
  return new Promise((resolve) => {
    function step() {
      const t = (performance.now() - start) / ms;
      const angle = 2 * Math.PI * Math.min(t, 1);
      camera.position.set(controls.target.x + offset.x * Math.cos(angle) - offset.y * Math.sin(angle),
                          controls.target.y + offset.x * Math.sin(angle) + offset.y * Math.cos(angle),
                          controls.target.z + offset.z);
      if (t < 1) { requestAnimationFrame(step); return; }
      const frames = window.hybridmapViewer.state().frames - frames0;
      resolve({ frames, fps: frames / ((performance.now() - start) / 1000) });
    }
    requestAnimationFrame(step);
  });
}

try {
  fs.copyFileSync(args.db, path.join(tmp, 'map.sqlite'));  // the daemon may write (pass state)
  const server = await startListening(args['server-bin'], ['--listen', '127.0.0.1:0', '--db', path.join(tmp, 'map.sqlite'),
    '--port-file', path.join(tmp, 'port'), '--log-level', 'error', '--hybrid-pass', 'off'], path.join(tmp, 'port'), children);
  const web = await startListening(args.cli, ['web', '--server', server, '--listen', '127.0.0.1:0', '--port-file',
    path.join(tmp, 'web_port')], path.join(tmp, 'web_port'), children);
  const browser = await launchChromium(args.chromium ?? '/usr/bin/chromium');
  try {
    const page = await browser.newPage();
    await page.setViewport({ width: 1024, height: 700 });
    const t0 = Date.now();
    await page.goto(`http://${web}/`);
    await until('the first view', () => page.evaluate(() => window.hybridmapViewer?.state().ready), 120000);
    const firstViewMs = Date.now() - t0;
    const view = await page.evaluate(() => {
      const s = window.hybridmapViewer.state();
      const resources = performance.getEntriesByType('resource');
      const sum = (filter) => resources.filter(filter).reduce((n, e) => n + e.encodedBodySize, 0);
      return {
        version: s.version, points: s.pointsDrawn, tiles: s.tilesDrawn, objects: s.objectsDrawn,
        lod0_cells: s.tiles.filter((t) => t.startsWith('0/')).map((t) => t.split('/').slice(1, 4).join('/')),
        target: window.hybridmapViewer.controls.target.toArray().map((x) => Number(x.toFixed(2))),
        model_bytes: sum((e) => e.name.includes('/models/')),
        tile_bytes: s.bytesLoaded, api_bytes: sum((e) => e.name.includes('/api/')),
        all_bytes: sum(() => true) + new TextEncoder().encode(document.documentElement.outerHTML).length,
      };
    });
    const orbitResult = await page.evaluate(orbit, seconds * 1000);
    console.log(JSON.stringify({ first_view_ms: firstViewMs, ...view, orbit_seconds: seconds, ...orbitResult }, null, 2));
  } finally {
    await browser.close();
  }
} finally {
  for (const child of children) child.kill('SIGTERM');
  fs.rmSync(tmp, { recursive: true, force: true });
}
