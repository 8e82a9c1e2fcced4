// Drives `flatland view --demo` in headless Chromium with Playwright
// (playwright-core, Debian's chromium): the checks of cli/tests/view.rs.
// Usage: node view.mjs URL SHOTS_DIR; PLAYWRIGHT_DIR names the folder whose
// node_modules holds playwright-core, CHROMIUM the browser. Prints one JSON
// line of what it saw; the Rust test asserts on it.
import { createRequire } from "module";
import { writeFileSync } from "fs";
import { resolve } from "path";

const [url, shots] = process.argv.slice(2);
const require = createRequire(resolve(process.env.PLAYWRIGHT_DIR || process.cwd()) + "/");
const { chromium } = require("playwright-core");

const out = { errors: [], steps: [] };
const step = (s) => out.steps.push(s);
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  headless: true,
  args: ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"],
});
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  page.on("console", (m) => { if (m.type() === "error") out.errors.push("console: " + m.text()); });
  page.on("pageerror", (e) => out.errors.push("page: " + e.message));
  page.on("requestfailed", (r) => out.errors.push("request: " + r.url() + " " + (r.failure() || {}).errorText));
  await page.goto(url, { waitUntil: "load" });
  step("loaded");
  const disk = () => page.evaluate(() => {
    const f = window.flatlandView.frame;
    const r = f && f.rigs.find((r) => r.name === "sim");
    return r && r.estimate ? r.estimate.disk : null;
  });
  await page.waitForFunction(() => {
    const f = window.flatlandView.frame;
    const r = f && f.rigs.find((r) => r.name === "sim");
    return r && r.estimate && r.status && r.plan;
  }, null, { timeout: 20000 });
  step("first frame with an estimate, a status and a plan");
  // Let it juggle a little so the page shows a flight.
  await page.waitForTimeout(1500);
  const a = await disk();
  const shot1 = await page.screenshot({ path: shots + "/view-1.png" });
  await page.waitForTimeout(300);
  const b = await disk();
  const shot2 = await page.screenshot({ path: shots + "/view-2.png" });
  out.disk = [a, b];
  out.screenshots_differ = !shot1.equals(shot2);
  step("two screenshots");

  await page.click("#reach");
  const t0 = Date.now();
  await page.waitForFunction(() => {
    const f = window.flatlandView.frame;
    const r = f && f.rigs.find((r) => r.name === "sim");
    return r && r.status && r.status.mode === "REACH" && r.goal_sent && r.goal_sent.taken === true
      && document.getElementById("facts").textContent.includes("REACH");
  }, null, { timeout: 5000, polling: "raf" });
  out.reach_shown_ms = Date.now() - t0;
  await page.screenshot({ path: shots + "/view-reach.png" });
  step("reach shown");

  await page.click("#planner-toggle");
  const t1 = Date.now();
  await page.waitForFunction(() => {
    const a = document.getElementById("alert");
    return a.classList.contains("on") && a.textContent.includes("no plan");
  }, null, { timeout: 5000, polling: "raf" });
  out.hold_shown_ms = Date.now() - t1;
  out.alert = await page.textContent("#alert");
  await page.screenshot({ path: shots + "/view-hold.png" });
  step("hold shown");

  // The planner back: the alert clears once plans flow again.
  await page.click("#planner-toggle");
  const t2 = Date.now();
  await page.waitForFunction(() => !document.getElementById("alert").textContent.includes("no plan"),
    null, { timeout: 10000, polling: "raf" });
  out.plans_again_ms = Date.now() - t2;
  step("planner back");

  await page.waitForTimeout(2000);
  out.fps = await page.evaluate(() => window.flatlandView.fps);
  out.messages = await page.evaluate(() => window.flatlandView.messages);
} catch (e) {
  out.failure = String(e && e.stack || e);
} finally {
  await browser.close();
}
writeFileSync(shots + "/view-result.json", JSON.stringify(out, null, 1));
console.log(JSON.stringify(out));
