// The dashboard in headless Chromium: run a trial against the virtual board, watch the live chart
// move, find it in the list with its metrics, download its MCAP, press the emergency stop, run
// a two-trial batch from the batch panel.
//
// HILRIG_BIN  the rig-server binary (required)
// CHROMIUM    the browser (default /usr/bin/chromium; missing = failure, never a skip)
// HILRIG_ARTIFACTS  where screenshots go (default <repo>/target/browser-artifacts)
import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import { spawn } from "node:child_process";
import fs from "node:fs";
import os from "node:os";
import path from "node:path";
import readline from "node:readline";
import { fileURLToPath } from "node:url";
import { chromium } from "playwright-core";

const here = path.dirname(fileURLToPath(import.meta.url));
const artifacts = process.env.HILRIG_ARTIFACTS || path.resolve(here, "../../target/browser-artifacts");
const chromiumPath = process.env.CHROMIUM || "/usr/bin/chromium";
const MCAP_MAGIC = Buffer.from([0x89, 0x4d, 0x43, 0x41, 0x50, 0x30, 0x0d, 0x0a]); // "\x89MCAP0\r\n"

let server, base, context, page, tmp;
let liveId; // the trial the live-chart test flew, which the list test then finds
const pageErrors = [];

async function shot(name) {
  await page.screenshot({ path: path.join(artifacts, `${name}.png`), fullPage: true });
}

function startServer(bin, dataDir) {
  const child = spawn(bin, ["serve", "--bind", "127.0.0.1:0", "--data-dir", dataDir], {
    stdio: ["ignore", "pipe", "pipe"],
    env: { ...process.env, RUST_LOG: process.env.RUST_LOG || "warn" },
  });
  const log = fs.createWriteStream(path.join(artifacts, "rig-server.log"));
  child.stderr.pipe(log);
  return new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error("rig-server printed no LISTENING line in 20 s")), 20000);
    child.on("exit", (code) => reject(new Error(`rig-server exited early with ${code}; see rig-server.log`)));
    readline.createInterface({ input: child.stdout }).on("line", (line) => {
      const m = line.match(/^LISTENING (http:\/\/\S+)$/);
      if (m) { clearTimeout(timer); resolve({ child, url: m[1] }); }
    });
  });
}

/// Press Run and wait for this press's answer: the page clears the last one when pressed and
/// says `queued` or `refused` on the form when the rig has answered.
async function submit(expect) {
  await page.click("#run");
  await page.waitForSelector("#trial-form:not([data-submit=pending])[data-submit]", { timeout: 10000 });
  assert.equal(await page.getAttribute("#trial-form", "data-submit"), expect,
    `the rig's answer: ${await page.textContent("#form-errors")} ${await page.textContent("#run-msg")}`);
  if (expect === "refused") assert.ok(await page.isVisible("#form-errors"));
  else return (await page.textContent("#run-msg")).match(/^queued (\S+)$/)[1];
}

async function apiGet(p) {
  const r = await fetch(base + p);
  assert.equal(r.status, 200, `${p}: ${r.status}`);
  return r.json();
}

async function apiPost(p, body) {
  const r = await fetch(base + p, {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    body: JSON.stringify(body),
  });
  assert.ok(r.status === 200 || r.status === 201, `${p}: ${r.status}`);
  return r.json();
}

before(async () => {
  const bin = process.env.HILRIG_BIN;
  assert.ok(bin, "set HILRIG_BIN to the rig-server binary");
  assert.ok(fs.existsSync(bin), `HILRIG_BIN ${bin} does not exist`);
  assert.ok(fs.existsSync(chromiumPath), `Chromium not found at ${chromiumPath} (apt-get install chromium)`);
  fs.mkdirSync(artifacts, { recursive: true });
  tmp = fs.mkdtempSync(path.join(os.tmpdir(), "hilrig-browser-"));
  ({ child: server, url: base } = await startServer(bin, path.join(tmp, "data")));
  context = await chromium.launchPersistentContext(path.join(tmp, "profile"), {
    executablePath: chromiumPath,
    headless: true,
    acceptDownloads: true,
    viewport: { width: 1400, height: 900 },
    args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
      "--disable-background-networking", "--disable-component-update", "--disable-sync"],
  });
  page = context.pages()[0] || (await context.newPage());
  page.on("pageerror", (e) => pageErrors.push(String(e)));
});

after(async () => {
  if (context) await context.close();
  if (server && server.exitCode === null) {
    const exited = new Promise((r) => server.once("exit", r));
    server.kill("SIGTERM");
    await Promise.race([exited, new Promise((r) => setTimeout(r, 5000))]);
    if (server.exitCode === null) server.kill("SIGKILL");
  }
  if (tmp) fs.rmSync(tmp, { recursive: true, force: true });
});

test("the page loads with the board panel and the form from the presets", async () => {
  await page.goto(base);
  await page.waitForSelector("body[data-ready=true]", { timeout: 10000 });
  assert.equal(await page.inputValue("select[name=controller]"), "clf");
  assert.equal(await page.inputValue("select[name=scenario]"), "paper-exp1");
  assert.equal(await page.locator("#gains [data-param='clf.alpha']").inputValue(), "0.26");
  assert.match(await page.textContent("#conn"), /connected/);
  assert.equal(await page.getAttribute("#b-armed", "data-armed"), "false");
  await shot("01-start");
});

test("a bad field is shown next to the form, not queued", async () => {
  await page.fill("input[name=rate_hz]", "10");
  await submit("refused");
  assert.match(await page.textContent("#form-errors"), /rate_hz/);
  assert.ok(await page.locator("input[name=rate_hz].invalid").count(), "the field is marked");
  await shot("02-field-error");
  await page.fill("input[name=rate_hz]", "1000");
});

test("the board's own controller takes NAME=VALUE parameters, each checked by name", async () => {
  await page.selectOption("select[name=controller]", "board");
  const field = page.locator("#gains [data-param='params']");
  assert.equal(await field.count(), 1, "a Parameters field for the board's own law");
  await field.fill("omega_n=fast, zeta=0.7");
  await submit("refused");
  assert.match(await page.textContent("#form-errors"), /params\.omega_n/);
  await page.selectOption("select[name=controller]", "clf");
  assert.equal(await page.locator("#gains [data-param='params']").count(), 0);
  assert.equal(await page.locator("#gains [data-param='clf.alpha']").inputValue(), "0.26");
});

test("a vehicle profile file is checked by field and then flies with the trial", async () => {
  await page.setInputFiles("#vehicle-file", {
    name: "typo.toml", mimeType: "text/plain", buffer: Buffer.from("kapa1_n_per_rpm2 = 7e-9\n"),
  });
  await submit("refused");
  assert.match(await page.textContent("#form-errors"), /vehicle/);
  assert.match(await page.textContent("#form-errors"), /kapa1/);
  const profile = 'name = "bench-quad"\nkappa1_n_per_rpm2 = 7.0e-9\n';
  await page.setInputFiles("#vehicle-file", {
    name: "bench-quad.toml", mimeType: "text/plain", buffer: Buffer.from(profile),
  });
  await page.fill("input[name=duration_s]", "0.5");
  const id = await submit("queued");
  const deadline = Date.now() + 20000;
  let t;
  do {
    t = await apiGet(`/api/trials/${id}`);
    if (["completed", "crashed", "aborted"].includes(t.status)) break;
    await new Promise((r) => setTimeout(r, 100));
  } while (Date.now() < deadline);
  assert.equal(t.status, "completed");
  assert.equal(t.config.vehicle.name, "bench-quad");
  assert.equal(t.config.vehicle.kappa1_n_per_rpm2, 7e-9);
  await page.setInputFiles("#vehicle-file", []);
  await page.fill("input[name=duration_s]", "");
  // The next test watches the live panel for its own trial's end.
  await page.waitForSelector(`#live[data-finished="${id}"]`, { timeout: 5000 });
  await page.evaluate(() => { delete document.querySelector("#live").dataset.finished; });
});

test("a trial on the virtual board moves the live charts and completes", async () => {
  // Real time, so 6 s of flight take 6 s to watch whatever the machine's speed (lockstep over a
  // pty runs at 40-100x real time on an idle machine: the trial would end before the first
  // look). clf-no-attenuation keeps a wide stability margin, so a late reply on a loaded CI
  // machine cannot turn the verdict.
  await page.setInputFiles("#vehicle-file", []); // whatever the test before left
  await page.selectOption("select[name=controller]", "clf-no-attenuation");
  await page.selectOption("select[name=timing]", "realtime");
  await page.fill("input[name=duration_s]", "6");
  liveId = await submit("queued");
  // This trial's samples, not the last one's still on the charts.
  await page.waitForFunction((id) => document.querySelector("#live-trial").textContent === id &&
    Number(document.querySelector("#live").dataset.samples || 0) > 25, liveId, { timeout: 15000 });
  const n1 = Number(await page.getAttribute("#live", "data-samples"));
  assert.equal(await page.getAttribute("#b-armed", "data-armed"), "true");
  await shot("03-live-running");
  await page.waitForTimeout(600);
  const n2 = Number(await page.getAttribute("#live", "data-samples"));
  assert.ok(n2 > n1, `the chart moved: ${n1} → ${n2} samples`);
  await page.waitForSelector(`#live[data-finished="${liveId}"]`, { timeout: 20000 });
  assert.match(await page.textContent("#live-status"), /completed — peak error/);
  // paper-exp1 under clf-no-attenuation: a fraction of a degree (0.13° from the CLI run).
  const { report } = await apiGet(`/api/trials/${liveId}`);
  assert.ok(report.peak_error_deg > 0.05 && report.peak_error_deg < 2, `the trial's report: ${JSON.stringify(report)}`);
  // 6 s at one sample per 20 ms of simulated time.
  const n = Number(await page.getAttribute("#live", "data-samples"));
  assert.ok(n >= 298 && n <= 302, `${n} live samples`);
  await shot("04-live-finished");
});

test("the trial is in the list with its metrics, and its page has the figures and the MCAP", async () => {
  await page.click("nav a[data-view=trials]");
  const row = page.locator(`#trials tbody tr[data-id="${liveId}"][data-status=completed]`);
  await row.waitFor({ timeout: 5000 });
  const { report } = await apiGet(`/api/trials/${liveId}`);
  assert.equal(Number(await row.locator("td.peak").textContent()), Number(report.peak_error_deg.toFixed(2)));
  await shot("05-trials");

  await row.locator("a").click();
  await page.waitForSelector("#fig-euler canvas", { timeout: 10000 });
  await page.waitForSelector("#fig-torque canvas");
  assert.match(await page.textContent("#t-metrics"), /peak error/);
  await shot("06-trial-page");
  // The attitude as the board saw it (its estimate), as the paper's flight log shows it.
  await page.selectOption("#t-attitude", "est");
  await page.waitForFunction(() => /as the board saw it/.test(document.querySelector("#fig-euler").textContent));
  await page.selectOption("#t-attitude", "truth");
  await page.waitForFunction(() => !/as the board saw it/.test(document.querySelector("#fig-euler").textContent));

  const [download] = await Promise.all([page.waitForEvent("download"), page.click("#t-mcap")]);
  const file = path.join(tmp, "download.mcap");
  await download.saveAs(file);
  const bytes = fs.readFileSync(file);
  assert.ok(bytes.length > 1000, `${bytes.length} bytes`);
  assert.deepEqual(bytes.subarray(0, 8), MCAP_MAGIC);
});

test("the emergency stop disarms the board and latches", async () => {
  await page.click("nav a[data-view=run]");
  // Still real time (the form keeps it): the trial is surely flying when the stop is pressed.
  await page.fill("input[name=duration_s]", "30");
  await page.click("#run");
  await page.waitForSelector("#b-armed[data-armed=true]", { timeout: 15000 });
  await page.click("#estop");
  await page.waitForSelector("#b-armed[data-armed=false]", { timeout: 5000 });
  await page.waitForSelector("#b-estop", { timeout: 5000 });
  assert.ok(await page.isVisible("#estop-banner"));
  const board = await apiGet("/api/board");
  assert.equal(board.armed, false);
  assert.equal(board.estop_latched, true);
  const { trials } = await apiGet("/api/trials?limit=1");
  assert.equal(trials[0].status, "aborted");
  assert.equal(trials[0].abort_reason, "emergency stop");
  assert.equal(trials[0].abort_code, "emergency_stop");
  assert.ok(trials[0].report.periods < 30000);
  await shot("07-estop");

  // Queuing does not release it: the new trial waits, queued.
  const queued = await apiPost("/api/trials", { board: "in-process", duration_s: 0.3 });
  await new Promise((r) => setTimeout(r, 700));
  assert.equal((await apiGet(`/api/trials/${queued.id}`)).status, "queued");
  assert.equal((await apiGet("/api/board")).estop_latched, true);

  // Only the release does; the queue is then held until resumed, so nothing starts by itself.
  await page.click("#estop-release");
  await page.waitForSelector("#estop-banner", { state: "hidden", timeout: 5000 });
  await page.waitForSelector("#queue-banner:not([hidden])", { timeout: 5000 });
  assert.equal((await apiGet(`/api/trials/${queued.id}`)).status, "queued");
  await shot("07b-queue-held");
  await page.click("#queue-resume");
  await page.waitForSelector("#queue-banner", { state: "hidden", timeout: 5000 });
  const deadline = Date.now() + 15000;
  let t;
  do {
    t = await apiGet(`/api/trials/${queued.id}`);
    if (t.status === "completed") break;
    await new Promise((r) => setTimeout(r, 100));
  } while (Date.now() < deadline);
  assert.equal(t.status, "completed");
});

test("a page on another origin cannot press the e-stop or stop a trial", async () => {
  // The same rig's page under another name (localhost rather than 127.0.0.1) is another
  // origin, as any foreign page is; it posts with `no-cors`, which needs no preflight, exactly
  // as a hostile page would.
  const other = await context.newPage();
  await other.goto(base.replace("127.0.0.1", "localhost") + "/");
  const before = await apiGet("/api/board");
  const status = await other.evaluate(async (url) => {
    try {
      const r = await fetch(url + "/api/estop", { method: "POST", mode: "cors" });
      return r.status;
    } catch (e) {
      return String(e);
    }
  }, base);
  await other.evaluate(async (url) => {
    try { await fetch(url + "/api/estop", { method: "POST", mode: "no-cors" }); } catch (_) { /* opaque */ }
  }, base);
  await new Promise((r) => setTimeout(r, 300));
  const after = await apiGet("/api/board");
  assert.equal(before.estop_latched, false);
  assert.equal(after.estop_latched, false, `a foreign page latched the e-stop (status ${status})`);
  await other.close();
});

test("a two-trial batch from the batch panel reaches 2/2 with a report", async () => {
  // After the emergency stop above was released and the queue resumed.
  await page.click("nav a[data-view=batches]");
  await page.waitForSelector("#batch-form");
  await page.fill("#batch-form input[name=board]", "in-process");
  await page.fill("#batch-form input[name=seeds]", "1");
  await page.fill("#batch-form input[name=duration_s]", "0.3");
  for (const cb of await page.locator("#batch-controllers input").all()) {
    const want = ["clf", "pid"].includes(await cb.getAttribute("value"));
    if ((await cb.isChecked()) !== want) await cb.click();
  }
  await page.click("#batch-run");
  await page.waitForSelector("#batches tbody tr[data-total='2'][data-done='2']", { timeout: 30000 });
  const { batches } = await apiGet("/api/batches");
  assert.equal(batches[0].total, 2);
  assert.equal(batches[0].completed, 2);
  const href = await page.getAttribute("#batches tbody tr a.report", "href");
  const r = await fetch(base + href);
  assert.equal(r.status, 200);
  assert.match(await r.text(), /<html/i);
  await shot("08-batch");
});

/// What sticks out of the left panel `panelSel` of the view `view`, or out of the page, at the
/// viewport's width: each element (shown) whose right edge lies past the panel's, a panel or
/// block that scrolls sideways, the panel past the view's next column, and the page wider than
/// the window. The largest overflow in px comes back with the list.
async function leftPanelOverflow(view, panelSel) {
  await page.click(`nav a[data-view=${view}]`);
  await page.waitForSelector(panelSel);
  return page.evaluate((sel) => {
    const problems = [];
    let worst = 0;
    const note = (what, by) => { problems.push(`${what} by ${by.toFixed(1)} px`); worst = Math.max(worst, by); };
    const name = (e) => e.tagName.toLowerCase() + (e.id ? `#${e.id}` : "") +
      (e.getAttribute("name") ? `[name=${e.getAttribute("name")}]` : "") +
      (e.dataset.param ? `[data-param=${e.dataset.param}]` : "") +
      (e.className && typeof e.className === "string" ? `.${e.className.split(" ")[0]}` : "");
    const doc = document.documentElement;
    if (doc.scrollWidth > doc.clientWidth) note(`the page scrolls sideways (${doc.scrollWidth} > ${doc.clientWidth})`, doc.scrollWidth - doc.clientWidth);
    const panel = document.querySelector(sel);
    const box = panel.getBoundingClientRect();
    if (box.right > doc.clientWidth + 0.5) note(`${sel} past the window`, box.right - doc.clientWidth);
    const next = panel.nextElementSibling;
    if (next && next.getClientRects().length) {
      const n = next.getBoundingClientRect();
      const beside = n.top < box.bottom && n.left > box.left;
      if (beside && box.right > n.left + 0.5) note(`${sel} into ${name(next)}`, box.right - n.left);
    }
    for (const e of [panel, ...panel.querySelectorAll("*")]) {
      if (!e.getClientRects().length || e.closest("[hidden]")) continue;
      const r = e.getBoundingClientRect();
      if (e !== panel && r.right > box.right + 0.5) note(`${name(e)} past ${sel}'s edge`, r.right - box.right);
      const control = ["INPUT", "SELECT", "TEXTAREA", "OPTION"].includes(e.tagName);
      if (!control && e.clientWidth > 0 && e.scrollWidth > e.clientWidth + 1) note(`${name(e)} scrolls sideways`, e.scrollWidth - e.clientWidth);
    }
    return { problems, worst };
  }, panelSel);
}

test("the left panels fit their column from 800 to 1920 px, whatever the controller", async () => {
  if (!page.url().startsWith(base)) { // run alone (--test-name-pattern)
    await page.goto(base);
    await page.waitForSelector("body[data-ready=true]", { timeout: 10000 });
  }
  const found = [];
  for (const width of [800, 1024, 1400, 1920]) {
    await page.setViewportSize({ width, height: 900 });
    let worst = 0;
    const before = found.length;
    const check = async (view, sel, what) => {
      const o = await leftPanelOverflow(view, sel);
      worst = Math.max(worst, o.worst);
      for (const p of o.problems) found.push(`${width} px, ${what}: ${p}`);
    };
    await page.click("nav a[data-view=run]");
    const controllers = await page.locator("select[name=controller] option").evaluateAll((os) => os.map((o) => o.value));
    assert.ok(controllers.length >= 3, `controllers: ${controllers}`);
    for (const c of controllers) {
      await page.selectOption("select[name=controller]", c);
      await check("run", "#trial-form", `controller ${c}`);
    }
    // The custom schedule's editor lives in the same panel.
    const scenario = await page.inputValue("select[name=scenario]");
    await page.selectOption("select[name=scenario]", "__schedule");
    await page.click("#event-add");
    await check("run", "#trial-form", "custom schedule");
    await page.selectOption("select[name=scenario]", scenario);
    await check("batches", "#batch-form", "batch form");
    console.log(`# ${width} px: ${found.length - before} overflowing, largest ${worst.toFixed(1)} px`);
    if (width === 1400) {
      await page.click("nav a[data-view=run]");
      await shot("09-left-panel-1400");
    }
  }
  await page.setViewportSize({ width: 1400, height: 900 });
  await page.click("nav a[data-view=run]");
  await page.selectOption("select[name=controller]", "clf");
  assert.deepEqual(found, []);
});

test("the page threw no script error", () => {
  assert.deepEqual(pageErrors, []);
});
