// The page's frame rate over a window: node measure.mjs URL SECONDS.
// Prints one JSON line: fps (requestAnimationFrame draws per second, the
// page's own count), frames received per second, and console errors.
import { createRequire } from "module";
import { resolve } from "path";

const [url, seconds] = process.argv.slice(2);
const require = createRequire(resolve(process.env.PLAYWRIGHT_DIR || process.cwd()) + "/");
const { chromium } = require("playwright-core");
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  headless: true,
  args: ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"],
});
const errors = [];
const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
page.on("pageerror", (e) => errors.push(e.message));
await page.goto(url, { waitUntil: "load" });
await page.waitForFunction(() => window.flatlandView.frame && window.flatlandView.frame.rigs.length > 0,
  null, { timeout: 20000 });
await page.waitForTimeout(1000);
const read = () => page.evaluate(() => ({ frames: window.flatlandView.frames, messages: window.flatlandView.messages,
  t: performance.now(), rigs: window.flatlandView.frame.rigs.length }));
const a = await read();
await page.waitForTimeout(Number(seconds) * 1000);
const b = await read();
const dt = (b.t - a.t) / 1000;
console.log(JSON.stringify({ fps: (b.frames - a.frames) / dt, frames_per_s: (b.messages - a.messages) / dt,
  rigs: b.rigs, seconds: dt, errors }));
await browser.close();
