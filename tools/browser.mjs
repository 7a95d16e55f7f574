// Shared by the viewer's browser test and its bench: Debian's chromium, headless, on loopback only,
// driven by puppeteer-core from tools/node_modules; child processes that announce their port.
import { spawn } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));

// No background traffic, no updates, no sync; every host name but 127.0.0.1 unresolvable.
export const CHROMIUM_FLAGS = [
  '--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--window-size=1024,700',
  '--disable-background-networking', '--disable-component-update', '--disable-sync',
  '--disable-default-apps', '--disable-domain-reliability', '--no-first-run', '--no-pings',
  '--disable-client-side-phishing-detection', '--metrics-recording-only', '--disable-breakpad',
  '--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1',
];

export async function launchChromium(executablePath) {
  const { default: puppeteer } = await import(path.join(here, 'node_modules/puppeteer-core/lib/esm/puppeteer/puppeteer-core.js'));
  return puppeteer.launch({ executablePath, headless: true, args: CHROMIUM_FLAGS });
}

// "--name value" pairs of the command line.
export function parseArgs(argv) {
  return Object.fromEntries(argv.reduce((pairs, a, i, all) => (a.startsWith('--') ? [...pairs, [a.slice(2), all[i + 1]]] : pairs), []));
}

export const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

// Polls `predicate` every `everyMs` until it holds (its value) or `timeoutMs` passes (throws).
export async function until(what, predicate, timeoutMs, everyMs = 50) {
  const end = Date.now() + timeoutMs;
  while (Date.now() < end) {
    const value = await predicate();
    if (value) return value;
    await sleep(everyMs);
  }
  throw new Error(`timed out after ${timeoutMs} ms waiting for ${what}`);
}

// Starts `binary argv` (it writes its port to `portFile`); returns "127.0.0.1:PORT". The child is
// pushed to `children` (the caller kills them).
export async function startListening(binary, argv, portFile, children) {
  const child = spawn(binary, argv, { stdio: ['ignore', 'inherit', 'inherit'] });
  children.push(child);
  await until(`${path.basename(binary)} to listen`, () => fs.existsSync(portFile) && fs.readFileSync(portFile, 'utf8').trim(), 20000);
  return `127.0.0.1:${fs.readFileSync(portFile, 'utf8').trim()}`;
}
