// A trial's archive opens in Foxglove with the shipped layout. The rig records a trial; the
// file and docs/foxglove/hilrig.json are served to Foxglove Studio 1.48.0 (the web app inside
// the npm package @foxglove/studio-base, the newest version there), which opens the file by
// URL, as its remote-file source does, in headless Chromium. The file must load with no problem
// reported, every channel must show the number of messages the trial wrote, and playing to
// 3.4 s gives the picture docs/foxglove.md shows.
//
// Live: Studio opens its own "Foxglove WebSocket" connection (subprotocol foxglove.websocket.v1)
// to `rig-server serve --foxglove 127.0.0.1:0` while a trial flies; it must list the four
// channels and no problem, and two shots of the 3D panel 1.2 s apart must differ
// (docs/figures/foxglove-live.png is the page between them).
//
// HILRIG_BIN            the rig-server binary (required)
// CHROMIUM              the browser (default /usr/bin/chromium; missing = failure, never a skip)
// HILRIG_ARTIFACTS      where the screenshot goes (default <repo>/target/browser-artifacts)
// HILRIG_FOXGLOVE_SHOT  also write the screenshot here (docs/figures/foxglove-trial.png)
// HILRIG_FOXGLOVE_LIVE_SHOT  the live case's screenshot too (docs/figures/foxglove-live.png)
import { test } from "node:test";
import assert from "node:assert/strict";
import { execFileSync } from "node:child_process";
import fs from "node:fs";
import os from "node:os";
import path from "node:path";
import { fileURLToPath } from "node:url";
import { chromium } from "playwright-core";

import { startRig, startTrial, waitTrial } from "./foxglove/rig.mjs";
import { serve } from "./foxglove/serve.mjs";

const here = path.dirname(fileURLToPath(import.meta.url));
const root = path.resolve(here, "../..");
const artifacts = process.env.HILRIG_ARTIFACTS || path.join(root, "target/browser-artifacts");
const chromiumPath = process.env.CHROMIUM || "/usr/bin/chromium";

/** The channels Foxglove live advertises. */
const TOPICS = ["/foxglove/log", "/foxglove/scene", "/foxglove/tf", "/hilrig/live"];

/** Headless Chromium with a fresh profile in `userDataDir`. */
const launch = (userDataDir, viewport = { width: 1600, height: 1000 }) =>
  chromium.launchPersistentContext(userDataDir, {
    executablePath: chromiumPath,
    headless: true,
    viewport,
    args: [
      "--no-sandbox",
      "--disable-gpu",
      "--disable-quic",
      "--no-first-run",
      "--disable-background-networking",
      "--disable-component-update",
      "--disable-sync",
    ],
  });

/** The player's time, s, as the playback bar shows it (time format "SEC"), or NaN. */
const playerTime = (page) =>
  page.evaluate(() => {
    const i = [...document.querySelectorAll("input")].find((e) => /^\d+\.\d{9}$/.test(e.value));
    return i ? Number(i.value) : NaN;
  });

test("a recorded trial opens in Foxglove Studio with the layout, every channel complete", async () => {
  const bin = process.env.HILRIG_BIN;
  assert.ok(bin, "HILRIG_BIN must name the rig-server binary");
  assert.ok(fs.existsSync(chromiumPath), `${chromiumPath} is missing (apt-get install chromium)`);
  fs.mkdirSync(artifacts, { recursive: true });
  const tmp = fs.mkdtempSync(path.join(os.tmpdir(), "hilrig-foxglove-"));
  const out = execFileSync(
    bin,
    ["trial", "--board", "in-process", "--scenario", "paper-exp2", "--out", tmp, "--json"],
    { encoding: "utf8" },
  );
  const report = JSON.parse(out.trim().split("\n").pop());
  assert.equal(report.status, "completed");
  const server = await serve({
    modules: path.join(here, "node_modules"),
    host: path.join(here, "foxglove"),
    mcap: report.mcap,
    layout: path.join(root, "docs/foxglove/hilrig.json"),
  });
  const userDataDir = fs.mkdtempSync(path.join(os.tmpdir(), "hilrig-foxglove-chromium-"));
  const context = await launch(userDataDir);
  const pageErrors = [];
  try {
    const page = context.pages()[0] ?? (await context.newPage());
    page.on("pageerror", (e) => pageErrors.push(e.message));
    const fileUrl = encodeURIComponent(`${server.url}/trial.mcap`);
    await page.goto(`${server.url}/?ds=remote-file&ds.url=${fileUrl}`, { timeout: 120000 });
    // Loaded once the sidebar shows the file's end (the time field shows 0 before that).
    await page
      .waitForFunction(() => /END TIME\s*\d/.test(document.body.innerText), null, { timeout: 120000 })
      .catch(() => {}); // the assertions below say what is missing
    await page.waitForTimeout(5000); // the topic list and the plots read the whole file
    const sidebar = await page.evaluate(() => document.body.innerText);
    fs.writeFileSync(path.join(artifacts, "foxglove-sidebar.txt"), sidebar);
    assert.doesNotMatch(sidebar, /not currently supported|Problems\s*\n?\s*\d/, "Foxglove reports a problem with the file");
    assert.ok((await playerTime(page)) >= 0, "the player never showed a time: the file did not load");
    assert.match(sidebar, /END TIME\s*3\.500000000/);
    // Every channel with the count the trial wrote: one per period, a tenth of that for the
    // 100 Hz Foxglove channels.
    const counts = {
      "/truth/attitude": report.periods,
      "/imu": report.periods,
      "/link": report.periods,
      "/board/actuators": report.frames_received,
      "/foxglove/tf": report.periods / 10,
      "/foxglove/scene": report.periods / 10,
    };
    for (const [topic, n] of Object.entries(counts)) {
      const count = n.toLocaleString("en-US");
      const shown = new RegExp(`${topic.replace(/\//g, "\\/")}\\s[^/]{0,80}?\\b${count}\\b`);
      assert.match(sidebar, shown, `${topic} should list ${n} messages`);
    }
    // Play to 3.4 s (the Log panel lists what has been played through), then the picture.
    await page.click('button[title="Play"]', { timeout: 10000 });
    await page.waitForFunction(
      () => {
        const i = [...document.querySelectorAll("input")].find((e) => /^\d+\.\d{9}$/.test(e.value));
        if (i && Number(i.value) >= 3.4) {
          document.querySelector('button[title="Pause"]')?.click();
          return true;
        }
        return false;
      },
      null,
      { polling: "raf", timeout: 60000 },
    );
    await page.click('button[title="Data source"]').catch(() => {});
    await page.mouse.move(1599, 999);
    await page.waitForTimeout(3000);
    const shot = path.join(artifacts, "foxglove-trial.png");
    await page.screenshot({ path: shot });
    if (process.env.HILRIG_FOXGLOVE_SHOT) fs.copyFileSync(shot, process.env.HILRIG_FOXGLOVE_SHOT);
    assert.deepEqual(pageErrors, [], "errors in the page");
  } finally {
    await context.close();
    server.close();
    fs.rmSync(userDataDir, { recursive: true, force: true });
    fs.rmSync(tmp, { recursive: true, force: true });
  }
});

test("Foxglove Studio follows a flying trial live over its Foxglove WebSocket connection", async () => {
  const bin = process.env.HILRIG_BIN;
  assert.ok(bin, "HILRIG_BIN must name the rig-server binary");
  assert.ok(fs.existsSync(chromiumPath), `${chromiumPath} is missing (apt-get install chromium)`);
  fs.mkdirSync(artifacts, { recursive: true });
  const tmp = fs.mkdtempSync(path.join(os.tmpdir(), "hilrig-foxglove-live-"));
  const rig = await startRig({
    bin,
    dataDir: path.join(tmp, "data"),
    hz: 25,
    log: path.join(artifacts, "rig-server-studio-live.log"),
  });
  const server = await serve({
    modules: path.join(here, "node_modules"),
    host: path.join(here, "foxglove"),
    mcap: path.join(tmp, "no-file.mcap"),
    layout: path.join(root, "docs/foxglove/hilrig.json"),
  });
  const context = await launch(path.join(tmp, "chromium"), { width: 1280, height: 800 });
  const pageErrors = [];
  try {
    const page = context.pages()[0] ?? (await context.newPage());
    page.on("pageerror", (e) => pageErrors.push(e.message));
    // Studio's own connection form, filled in by the deep link: Foxglove WebSocket, the rig's URL.
    await page.goto(`${server.url}/?ds=foxglove-websocket&ds.url=${encodeURIComponent(rig.ws)}`, { timeout: 120000 });
    const threeD = page.locator('[data-testid~="3D!hilrig"] canvas').first();
    await threeD.waitFor({ timeout: 60000 });
    // The connection's topics in the sidebar.
    await page.waitForFunction(
      (topics) => topics.every((t) => document.body.innerText.includes(t)),
      TOPICS,
      { timeout: 60000, polling: 500 },
    );
    const id = await startTrial(rig.http, { board: "in-process", timing: "realtime", duration_s: 40, scenario: "paper-exp2" });
    // The sidebar counts the scene messages Studio gets once its panels have subscribed (host.js
    // holds the player until the layout's panels are mounted); then a little of the flight.
    await page.waitForFunction(
      () => /\/foxglove\/scene\s*foxglove\.SceneUpdate\s*\d/.test(document.body.innerText),
      null,
      { timeout: 30000, polling: 500 },
    );
    await page.waitForTimeout(1000);
    await page.mouse.move(1279, 799);
    const box = await threeD.boundingBox();
    assert.ok(box && box.width > 100 && box.height > 100, `the 3D panel's canvas: ${JSON.stringify(box)}`);
    const first = await page.screenshot({ clip: box });
    await page.waitForTimeout(1200);
    const shot = path.join(artifacts, "foxglove-live.png");
    await page.screenshot({ path: shot });
    const second = await page.screenshot({ clip: box });
    const flying = (await (await fetch(`${rig.http}/api/trials/${id}`)).json()).status;
    assert.equal(flying, "running", "the trial ended before the second shot (a slow machine?)");
    fs.writeFileSync(path.join(artifacts, "foxglove-live-3d-a.png"), first);
    fs.writeFileSync(path.join(artifacts, "foxglove-live-3d-b.png"), second);
    const text = await page.evaluate(() => document.body.innerText);
    fs.writeFileSync(path.join(artifacts, "foxglove-live.txt"), text);
    if (process.env.HILRIG_FOXGLOVE_LIVE_SHOT) fs.copyFileSync(shot, process.env.HILRIG_FOXGLOVE_LIVE_SHOT);
    console.log(`Studio live: ${rig.ws}, trial ${id}; 3D panel ${Math.round(box.width)}x${Math.round(box.height)}, screenshots ${first.equals(second) ? "equal" : "differ"}; ${shot}`);
    assert.ok(!first.equals(second), "the 3D panel did not move in 1.2 s of a flying trial");
    for (const t of TOPICS) assert.ok(text.includes(t), `Studio does not list ${t}`);
    assert.ok(text.replace(/\s+/g, "").includes(`CURRENTSOURCE${rig.ws}`), "the source is the rig");
    assert.doesNotMatch(text, /Problems\s*\n?\s*\d/, "Foxglove reports a problem with the connection");
    assert.deepEqual(pageErrors, [], "errors in the page");
    // Seen flying: stopped from the rig's API rather than waited out (it is 40 s long only so
    // that a slow machine is still flying it at the second shot).
    const stop = await fetch(`${rig.http}/api/trials/${id}/stop`, { method: "POST" });
    assert.ok(stop.ok, `stopping the trial: ${stop.status}`);
    const trial = await waitTrial(rig.http, id);
    assert.equal(trial.status, "aborted");
    assert.equal(trial.abort_code, "operator_stop", JSON.stringify(trial));
    // The Log panel shows the trial's end, as the rig announced it.
    await page.waitForFunction((id) => document.body.innerText.includes(`trial ${id}: aborted`), id, { timeout: 30000, polling: 500 });
  } finally {
    await context.close();
    server.close();
    await rig.stop();
    fs.rmSync(tmp, { recursive: true, force: true });
  }
});
