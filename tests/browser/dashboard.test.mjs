// The dashboard in real headless Chromium (Debian's /usr/bin/chromium) against a running
// `site-server demo`: robots and a person on the map, the table, the time bar loading
// history, a worker's details, the heatmap, a proximity alert, a zone drawn in the UI and
// the intrusion it raises acknowledged, CSV export, the printed report, a stopped
// robot turning offline; then frame times with 20 robots at 10 Hz. Saves screenshots
// and the measured figures under $ARTIFACT_DIR (default tests/browser/artifacts).
//
// node tests/browser/dashboard.test.mjs   (SITE_SERVER_BIN: the binary, default target/debug/site-server)

import { spawn } from "node:child_process";
import { mkdirSync, mkdtempSync, readFileSync, writeFileSync } from "node:fs";
import { createServer } from "node:net";
import { tmpdir } from "node:os";
import { dirname, join, resolve } from "node:path";
import { fileURLToPath } from "node:url";
import { deflateSync } from "node:zlib";
import assert from "node:assert/strict";
import { chromium } from "playwright-core";

const here = dirname(fileURLToPath(import.meta.url));
const root = resolve(here, "../..");
const bin = process.env.SITE_SERVER_BIN || join(root, "target/debug/site-server");
const artifacts = process.env.ARTIFACT_DIR || join(here, "artifacts");
mkdirSync(artifacts, { recursive: true });

const freePort = () => new Promise((ok, fail) => {
  const s = createServer();
  s.once("error", fail);
  s.listen(0, "127.0.0.1", () => { const { port } = s.address(); s.close(() => ok(port)); });
});
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

// A real w x h RGB PNG (a plan drawing stand-in: a grey field, a dark frame and a cross),
// so the browser decodes and draws it.
function planPng(w, h) {
  const crcTable = Array.from({ length: 256 }, (_, n) => {
    let c = n;
    for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1;
    return c >>> 0;
  });
  const crc = (buf) => { let c = 0xffffffff; for (const b of buf) c = crcTable[(c ^ b) & 0xff] ^ (c >>> 8); return (c ^ 0xffffffff) >>> 0; };
  const chunk = (type, data) => {
    const out = Buffer.alloc(12 + data.length);
    out.writeUInt32BE(data.length, 0);
    out.write(type, 4, "ascii");
    data.copy(out, 8);
    out.writeUInt32BE(crc(out.subarray(4, 8 + data.length)), 8 + data.length);
    return out;
  };
  const ihdr = Buffer.alloc(13);
  ihdr.writeUInt32BE(w, 0); ihdr.writeUInt32BE(h, 4); ihdr[8] = 8; ihdr[9] = 2;
  const rows = Buffer.alloc((w * 3 + 1) * h);
  for (let y = 0; y < h; y++) {
    for (let x = 0; x < w; x++) {
      const line = x < 2 || y < 2 || x >= w - 2 || y >= h - 2 || x === y || x === w - 1 - y;
      rows.fill(line ? 40 : 170, y * (w * 3 + 1) + 1 + x * 3, y * (w * 3 + 1) + 4 + x * 3);
    }
  }
  return Buffer.concat([Buffer.from([0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a]), chunk("IHDR", ihdr), chunk("IDAT", deflateSync(rows)), chunk("IEND", Buffer.alloc(0))]);
}

async function startDemo(robots, extra = []) {
  const http = await freePort(), zenoh = await freePort();
  const dataDir = mkdtempSync(join(tmpdir(), "sitetrack-browser-"));
  const child = spawn(bin, ["demo", "--robots", String(robots), "--listen", `127.0.0.1:${http}`, "--zenoh", `tls/127.0.0.1:${zenoh}`, "--data-dir", dataDir, ...extra], {
    stdio: ["ignore", "pipe", "pipe"],
    env: { ...process.env, RUST_LOG: "warn" },
  });
  let log = "";
  child.stdout.on("data", (d) => { log += d; });
  child.stderr.on("data", (d) => { log += d; });
  const base = `http://127.0.0.1:${http}`;
  for (let i = 0; i < 150; i++) {
    try {
      if ((await fetch(`${base}/api/v1/health`)).ok) {
        // The demo's admin token, made on its first start (mutual TLS and tokens as in production).
        const token = readFileSync(join(dataDir, "admin.token"), "utf8").trim();
        const authed = (path, init = {}) => fetch(base + path, { ...init, headers: { ...(init.headers || {}), Authorization: `Bearer ${token}` } });
        return { child, base, token, authed, log: () => log };
      }
    } catch (_) { /* not up yet */ }
    if (child.exitCode !== null) break;
    await sleep(200);
  }
  child.kill("SIGINT");
  throw new Error(`demo did not start: ${log}`);
}

async function stopDemo(demo) {
  if (demo.child.exitCode !== null) return;
  const exited = new Promise((r) => demo.child.once("exit", r));
  demo.child.kill("SIGINT");
  const timer = setTimeout(() => { console.error("demo ignored SIGINT for 15 s; killing it"); demo.child.kill("SIGKILL"); }, 15000);
  await exited;
  clearTimeout(timer);
}

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  headless: true,
  args: ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync"],
});

async function frameStats(page, seconds) {
  await page.evaluate(() => { window.sitetrack.frameTimes.length = 0; window.sitetrack.events = 0; });
  await sleep(seconds * 1000);
  return page.evaluate((secs) => {
    const v = [...window.sitetrack.frameTimes].sort((a, b) => a - b);
    const q = (p) => v[Math.min(v.length - 1, Math.floor(p * (v.length - 1)))];
    return { frames: v.length, fps: v.length / secs, median_ms: q(0.5), p95_ms: q(0.95), p99_ms: q(0.99), max_ms: v[v.length - 1],
      long_frames_over_50ms: v.filter((x) => x > 50).length, stream_events: window.sitetrack.events, events_per_s: window.sitetrack.events / secs };
  }, seconds);
}

browser.on("disconnected", () => console.error("chromium disconnected"));
const results = {};
let failed = null;
const demo = await startDemo(2);
let page = null;
try {
  page = await browser.newPage({ viewport: { width: 1400, height: 950 } });
  const consoleErrors = [];
  page.on("pageerror", (e) => consoleErrors.push(String(e)));
  page.on("console", (m) => { if (m.type() === "error") consoleErrors.push(m.text()); });
  // The site plan (GeoJSON in site metres), set by the admin before the page opens: a
  // wall along the corridor's far side and a named area.
  const plan = { type: "FeatureCollection", features: [
    { type: "Feature", properties: { kind: "wall", name: "north wall" }, geometry: { type: "LineString", coordinates: [[0, 10.5], [10.5, 10.5]] } },
    { type: "Feature", properties: { kind: "area", name: "brick stock" }, geometry: { type: "Polygon", coordinates: [[[1, 1], [3, 1], [3, 2.5], [1, 2.5], [1, 1]]] } },
  ] };
  const planPut = await demo.authed("/api/v1/site/plan", { method: "PUT", headers: { "Content-Type": "application/json" }, body: JSON.stringify(plan) });
  assert.equal(planPut.status, 200, await planPut.text());
  // And a plan image under it: 210 x 210 px over the 10.5 m scene, north up.
  const image = { media_type: "image/png", data_base64: planPng(210, 210).toString("base64"),
    points: [{ pixel: [0, 0], site: [0, 10.5] }, { pixel: [210, 210], site: [10.5, 0] }] };
  const imagePut = await demo.authed("/api/v1/site/plan/image", { method: "PUT", headers: { "Content-Type": "application/json" }, body: JSON.stringify(image) });
  assert.equal(imagePut.status, 200, await imagePut.text());
  await page.goto(demo.base + "/");
  // The page asks for a token before it reads anything.
  await page.waitForSelector("#login[open]", { timeout: 10000 });
  await page.fill("#login-token", demo.token);
  await page.click("#login-submit");
  assert.equal(await page.evaluate(() => sessionStorage.getItem("sitetrack.token")), demo.token);
  assert.equal((await fetch(`${demo.base}/api/v1/robots`)).status, 401, "no token, no data");

  // The map draws the plan under it, and shows both robots and at least one person.
  await page.waitForSelector('#map[data-plan-features="2"]', { timeout: 20000 });
  await page.waitForSelector('#map[data-plan-image="drawn"]', { timeout: 20000 });
  await page.waitForSelector('#map[data-robots="2"]', { timeout: 40000 });
  await page.waitForFunction(() => Number(document.getElementById("map").dataset.persons) >= 1, null, { timeout: 40000 });
  // What no robot watches is shaded: both online robots' ranges are cut out of the shade.
  await page.waitForSelector('#map[data-monitoring="2"]', { timeout: 20000 });
  // The robot panel and the table fill.
  await page.waitForSelector('#robots tr[data-robot="robot-1"][data-state="online"]', { timeout: 10000 });
  // The robots' own safety output: a level in the robot panel, and a halo on the map
  // while a robot is in caution or stop (robot-1 walks the corridor beside worker 1).
  await page.waitForSelector('#robots tr[data-robot="robot-1"]:not([data-safety="none"])', { timeout: 20000 });
  await page.waitForFunction(() => {
    const m = document.getElementById("map").dataset;
    return Number(m.haloStop || 0) + Number(m.haloCaution || 0) >= 1;
  }, null, { timeout: 60000 });
  const safetyCell = await page.locator('#robots tr[data-robot="robot-1"] td:nth-child(3)').textContent();
  assert.match(safetyCell, /^(clear|caution|stop).* stops$/, `safety cell: ${safetyCell}`);
  // Aligning robot-1's map frame: its row shows the configured transform; "align", a drag
  // on the map and Save set the transform for its current run, as /robots then says.
  await page.waitForFunction(() => /^config/.test(document.querySelector('#robots tr[data-robot="robot-1"] td.map-frame')?.textContent || ""), null, { timeout: 10000 });
  const before = (await (await demo.authed("/api/v1/robots")).json()).find((r) => r.robot_id === "robot-1").transform;
  await page.click('#robots tr[data-robot="robot-1"] button.align');
  await page.waitForSelector("#align-bar:not([hidden])", { timeout: 5000 });
  const mapBox = await page.locator("#map").boundingBox();
  const px = await page.evaluate(() => window.sitetrack.view.scale);
  await page.mouse.move(mapBox.x + 100, mapBox.y + 100);
  await page.mouse.down();
  await page.mouse.move(mapBox.x + 100 + px, mapBox.y + 100, { steps: 5 });  // 1 m to the right
  await page.mouse.up();
  const dx = Number(await page.getAttribute("#align-bar", "data-dx"));
  assert.ok(Math.abs(dx - 1) < 0.1, `dragged ${dx} m`);
  await page.click("#align-save");
  await page.waitForSelector('#align-status[data-saved="robot-1"]', { timeout: 10000 });
  const after = (await (await demo.authed("/api/v1/robots")).json()).find((r) => r.robot_id === "robot-1").transform;
  assert.ok(after.run_id != null, `transform for the run: ${JSON.stringify(after)}`);
  assert.ok(Math.abs(after.x_m - before.x_m - dx) < 2e-3 && Math.abs(after.y_m - before.y_m) < 2e-3, `${JSON.stringify(before)} -> ${JSON.stringify(after)}`);
  await page.waitForFunction(() => /^run/.test(document.querySelector('#robots tr[data-robot="robot-1"] td.map-frame')?.textContent || ""), null, { timeout: 5000 });
  results.aligned_transform = after;
  await page.waitForSelector("#tracks tbody tr", { timeout: 10000 });
  const rows = await page.locator("#tracks tbody tr").count();
  assert.ok(rows >= 1, "track table rows");
  // Sorting by a column and filtering by label work on the table.
  await page.click('#tracks th[data-key="x"]');
  assert.equal(await page.getAttribute('#tracks th[data-key="x"]', "class"), "sorted asc");
  await page.selectOption("#filter-label", "person");
  const labels = await page.locator("#tracks tbody tr td:nth-child(2)").allTextContents();
  assert.ok(labels.length >= 1 && labels.every((l) => l === "person"), `filtered labels: ${labels}`);

  // Click a person on the map: its details show.
  const target = await page.evaluate(() => {
    const t = [...window.sitetrack.tracks.values()].find((x) => x.label === "person");
    const [x, y] = window.sitetrack.toScreen(t.x, t.y);
    return { id: t.id, x, y };
  });
  const box = await page.locator("#map").boundingBox();
  await page.mouse.click(box.x + target.x, box.y + target.y);
  await page.waitForFunction(() => document.querySelector('#details dd[data-field="id"]') !== null, null, { timeout: 5000 });
  const seenBy = await page.textContent('#details dd[data-field="seen by"]');
  assert.match(seenBy, /robot-/);

  // A proximity alert: on the map's list (robot 1 walks beside worker 1) and in the API.
  await page.waitForSelector("#alerts li.active", { timeout: 90000 });
  const apiAlerts = await (await demo.authed("/api/v1/alerts")).json();
  assert.ok(apiAlerts.length >= 1, "alerts served by the API");
  results.first_alert = apiAlerts[apiAlerts.length - 1];

  // A zone drawn in the UI: Draw zone, its corners clicked on the map, Save. An exclusion
  // zone over the corridor with a 1 s dwell; it shows on the map.
  await page.evaluate(() => { window.sitetrack.view = { cx: 5.25, cy: 5.25, scale: 20 }; });
  await page.click("#zone-draw");
  const corners = [[-1, -1], [11.5, -1], [11.5, 11.5], [-1, 11.5]];
  const mapAt = await page.locator("#map").boundingBox();
  for (const [x, y] of corners) {
    const [sx, sy] = await page.evaluate(([x, y]) => window.sitetrack.toScreen(x, y), [x, y]);
    await page.mouse.click(mapAt.x + sx, mapAt.y + sy);
  }
  const typed = (await page.inputValue("#zone-corners")).trim().split("\n").map((l) => l.split(",").map(Number));
  assert.equal(typed.length, 4, `corners: ${typed}`);
  typed.forEach(([x, y], i) => assert.ok(Math.hypot(x - corners[i][0], y - corners[i][1]) < 0.1, `corner ${i}: ${typed[i]}`));
  await page.fill("#zone-name", "slab edge");
  await page.selectOption("#zone-kind", "exclusion");
  await page.fill("#zone-dwell", "1");
  await page.click("#zone-save");
  await page.waitForFunction(() => (document.getElementById("zone-status").dataset.saved || "").startsWith("zone-"), null, { timeout: 10000 });
  await page.waitForSelector('#map[data-zones="1"]', { timeout: 5000 });
  await page.waitForSelector('#zones li[data-kind="exclusion"]', { timeout: 5000 });
  // A worker walking in it raises an intrusion; acknowledging it in the UI stores it
  // with the token's user and the comment.
  const intrusion = '#alerts li.active[data-kind="intrusion"]';
  await page.waitForSelector(intrusion, { timeout: 60000 });
  const intrusionId = await page.getAttribute(intrusion, "data-id");
  await page.click(`#alerts li[data-id="${intrusionId}"] button.acknowledge`);
  await page.waitForSelector("#alert-action[open]", { timeout: 5000 });
  await page.fill("#alert-action-comment", "on my way to the slab edge");
  await page.click("#alert-action-submit");
  await page.waitForSelector(`#alerts li[data-id="${intrusionId}"][data-state="acknowledged"]`, { timeout: 10000 });
  const acked = (await (await demo.authed(`/api/v1/alerts?kind=intrusion&state=acknowledged`)).json()).find((a) => a.id === intrusionId);
  assert.ok(acked, "the acknowledgement is stored");
  assert.equal(acked.acknowledged.by, "demo-admin");
  assert.equal(acked.acknowledged.comment, "on my way to the slab edge");
  results.intrusion = acked;
  // The list filters by kind and state: intrusions acknowledged show, proximity alerts not.
  await page.selectOption("#alert-kind", "intrusion");
  await page.selectOption("#alert-state", "acknowledged");
  await page.waitForSelector(`#alerts li[data-id="${intrusionId}"]`, { timeout: 5000 });
  assert.equal(await page.locator('#alerts li[data-kind="proximity"]').count(), 0);
  await page.selectOption("#alert-kind", "");
  await page.selectOption("#alert-state", "");
  // Edited in the UI: renamed, with a shift on every day, stored by PUT.
  const zoneId = await page.getAttribute('#zones li[data-kind="exclusion"]', "data-zone");
  await page.click(`#zones li[data-zone="${zoneId}"] button.edit`);
  await page.fill("#zone-name", "slab edge north");
  await page.fill("#zone-schedule", "mon,tue,wed,thu,fri,sat,sun 00:00-24:00");
  await page.click("#zone-save");
  await page.waitForFunction((id) => /slab edge north/.test(document.querySelector(`#zones li[data-zone="${id}"]`)?.textContent || ""), zoneId, { timeout: 10000 });
  const edited = (await (await demo.authed("/api/v1/zones")).json()).find((z) => z.id === zoneId);
  assert.equal(edited.name, "slab edge north");
  assert.deepEqual(edited.schedule, [{ days: ["mon", "tue", "wed", "thu", "fri", "sat", "sun"], start: "00:00", end: "24:00" }]);
  assert.equal(edited.polygon.length, 4, "the corners kept");
  await page.click("#fit");

  // Heatmap of the last 5 minutes.
  await page.selectOption("#heatmap-range", "300");
  await page.check("#heatmap-on");
  await page.waitForFunction(() => /[1-9]\d* cells/.test(document.getElementById("heatmap-status").textContent), null, { timeout: 10000 });
  await page.screenshot({ path: join(artifacts, "dashboard.png") });

  // The time bar: scrub 5 s back, history loads; follow live again. First make sure the
  // store holds more than 8 s of tracks, so the 10 s before that instant have some.
  const since = new Date(Date.now() - 600000).toISOString();
  const first = (await (await demo.authed(`/api/v1/tracks?from=${since}&limit=1`)).json()).items[0];
  const firstMs = first.stamp_ns / 1e6;
  if (Date.now() - firstMs < 8000) await sleep(8000 - (Date.now() - firstMs));
  await page.locator("#scrub").fill("-5");
  await page.waitForFunction(() => {
    const s = document.getElementById("timebar-status");
    return s.dataset.mode === "history" && Number(s.dataset.loadedUpdates) >= 1;
  }, null, { timeout: 10000 });
  // The robots of that moment, from their stored poses (not today's live positions).
  await page.waitForFunction(() => document.getElementById("timebar-status").dataset.loadedRobots === "2", null, { timeout: 5000 });
  await page.waitForSelector('#map[data-robots="2"]', { timeout: 5000 });
  // ...and the alerts active then, as the API has them for that instant.
  const at = new Date((await page.evaluate(() => window.sitetrack.historyAt)) / 1e6).toISOString();
  const alertsThen = await (await demo.authed(`/api/v1/alerts?from=${at}&to=${at}&limit=1000`)).json();
  assert.equal(await page.getAttribute("#timebar-status", "data-loaded-alerts"), String(alertsThen.length), `alerts at ${at}`);
  results.history_alerts = alertsThen.length;
  results.history_status = await page.textContent("#timebar-status");
  await page.screenshot({ path: join(artifacts, "dashboard-history.png") });
  await page.click("#follow");
  await page.waitForSelector('#timebar-status[data-mode="live"]');

  // CSV export of the range in the inputs.
  const href = await page.getAttribute("#export", "href");
  const csv = await (await demo.authed(href)).text();
  const lines = csv.trim().split("\n");
  assert.equal(lines[0], "stamp,stamp_ns,track_id,label,confidence,x,y,vx,vy,state,robots");
  assert.ok(lines.length > 1, "CSV has rows");

  // The printed report of the export's range: opened from the dashboard, it lists the
  // near misses (under 2 m: robot 1 walks beside worker 1), as the API has them; printed
  // to PDF by Chromium.
  await page.fill("#report-near", "2");
  const [report] = await Promise.all([page.context().waitForEvent("page", { timeout: 20000 }), page.click("#report")]);
  await report.waitForSelector("#near-misses", { timeout: 20000 });
  const printedRows = await report.locator("#near-misses tr[data-track]").count();
  assert.ok(printedRows >= 1, "the printed report lists near misses");
  const figures = await report.textContent("#figures");
  assert.match(figures, /near misses \(under 2 m\)\s*(\d+)/);
  assert.equal(Number(figures.match(/near misses \(under 2 m\)\s*(\d+)/)[1]), printedRows);
  await report.pdf({ path: join(artifacts, "report.pdf") });
  results.report_near_misses = printedRows;
  await report.close();

  // Stop robot-2: offline in the robot panel.
  // A cross-site form post (no token header, form encoding) cannot stop it.
  const forged = await fetch(`${demo.base}/api/v1/demo/robots/robot-2/stop`, {
    method: "POST", headers: { "Content-Type": "application/x-www-form-urlencoded" }, body: "x=1" });
  assert.equal(forged.status, 401);
  const stop = await demo.authed("/api/v1/demo/robots/robot-2/stop", { method: "POST", headers: { "Content-Type": "application/json" }, body: "{}" });
  assert.equal(stop.status, 200);
  const stoppedAt = Date.now();
  await page.waitForSelector('#robots tr[data-robot="robot-2"][data-state="offline"]', { timeout: 5000 });
  results.offline_in_panel_ms = Date.now() - stoppedAt;
  // Offline, robot-2 stays on the map at its last position, saying when it was seen, and
  // no longer counts as watching: only robot-1's range is cut out of the shade.
  await page.waitForSelector('#map[data-monitoring="1"]', { timeout: 5000 });
  await page.screenshot({ path: join(artifacts, "dashboard-offline.png") });

  results.frame_times_2_robots = await frameStats(page, 5);
  assert.deepEqual(consoleErrors, [], "no errors in the page");
  results.csv_rows = lines.length - 1;
  await page.close();
} catch (e) {
  failed = e;
  console.error(demo.log().slice(-4000));
  if (page) {
    console.error("page state:", await page.evaluate(() => ({
      status: document.getElementById("timebar-status").textContent,
      dataset: { ...document.getElementById("timebar-status").dataset },
      scrub: document.getElementById("scrub").value,
      mode: window.sitetrack.mode,
    })).catch((err) => String(err)));
    await page.screenshot({ path: join(artifacts, "failure.png") }).catch(() => {});
  }
} finally {
  if (page) await page.close().catch(() => {});
  await stopDemo(demo);
}

if (!failed) {
  // Responsiveness with 20 robots at 10 Hz.
  const big = await startDemo(20);
  try {
    const page = await browser.newPage({ viewport: { width: 1400, height: 950 } });
    await page.addInitScript((t) => sessionStorage.setItem("sitetrack.token", t), big.token);
    await page.goto(big.base + "/");
    await page.waitForSelector('#map[data-robots="20"]', { timeout: 60000 });
    await sleep(3000);
    // Robots' names do not pile up: of names at one place one is drawn, apart ones all.
    const names = await page.evaluate(() => Number(document.getElementById("map").dataset.robotNames));
    results.robot_names_drawn_of_20 = names;
    if (!(names >= 1 && names <= 20)) throw new Error(`robot names drawn with 20 robots: ${names}`);
    const kept = await page.evaluate(async () => {
      const { keepApart } = await import("/js/draw.js");
      const at = (x, y) => ({ x, y, w: 50, h: 13 });
      return [keepApart([at(0, 0), at(5, 3), at(10, 0), at(0, 6)]), keepApart([at(0, 0), at(60, 0), at(0, 20)])];
    });
    if (JSON.stringify(kept) !== JSON.stringify([[true, false, false, false], [true, true, true]])) {
      throw new Error(`keepApart: ${JSON.stringify(kept)}`);
    }
    results.frame_times_20_robots = await frameStats(page, 10);
    await page.screenshot({ path: join(artifacts, "dashboard-20-robots.png") });
  } catch (e) {
    failed = e;
    console.error(big.log().slice(-4000));
    const robots = await big.authed("/api/v1/robots").then((r) => r.json()).catch((err) => String(err));
    console.error("robots:", JSON.stringify(robots).slice(0, 6000));
    const metrics = await big.authed("/metrics").then((r) => r.text()).catch((err) => String(err));
    console.error("metrics:", metrics.split("\n").filter((l) => !l.startsWith("#") && !l.includes('robot="robot-')).join("\n"));
  } finally {
    await stopDemo(big);
  }
}
if (!failed) {
  // The robot panel's camera: a robot rendering its fisheye sends panorama thumbnails;
  // the dashboard shows the chosen robot's with the detector's boxes.
  const cam = await startDemo(1, ["--rendered-camera"]);
  try {
    const page = await browser.newPage({ viewport: { width: 1400, height: 950 } });
    await page.addInitScript((t) => sessionStorage.setItem("sitetrack.token", t), cam.token);
    await page.goto(cam.base + "/");
    await page.waitForSelector('#robots tr[data-robot="robot-1"] button.camera', { timeout: 60000 });
    await page.click('#robots tr[data-robot="robot-1"] button.camera');
    await page.waitForFunction(() => document.getElementById("camera-view").dataset.stamp, null, { timeout: 60000 });
    const shown = await page.evaluate(() => {
      const c = document.getElementById("camera-view");
      const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
      const grey = new Set();
      for (let i = 0; i < d.length; i += 4 * 97) grey.add(d[i] >> 4);
      return { width: c.width, height: c.height, levels: grey.size, boxes: Number(c.dataset.boxes), caption: document.getElementById("camera-caption").textContent };
    });
    results.camera = shown;
    if (shown.width !== 480 || shown.levels < 3) throw new Error(`camera view: ${JSON.stringify(shown)}`);
    const api = await (await cam.authed("/api/v1/robots/robot-1/panorama")).json();
    if (api.width !== 480 || !api.jpeg_base64.startsWith("/9j/")) throw new Error(`panorama API: width ${api.width}`);
    await page.screenshot({ path: join(artifacts, "dashboard-camera.png") });
    await page.close();
  } catch (e) {
    failed = e;
    console.error(cam.log().slice(-4000));
  } finally {
    await stopDemo(cam);
  }
}
await browser.close();
writeFileSync(join(artifacts, "results.json"), JSON.stringify(results, null, 2));
console.log(JSON.stringify(results, null, 2));
if (failed) {
  console.error("FAILED:", failed);
  process.exit(1);
}
console.log("dashboard test passed; screenshots in", artifacts);
