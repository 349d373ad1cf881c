// The batch report in headless Chromium: `rig-server batch paper --seeds 2` into a fresh data
// directory, then its report.html opened from the file (it is self-contained) at 800 and
// 1400 px: the summary, no sideways scrolling, each caption inside its own figure, the
// comparisons sorted by a header's click, the box plots without a controller, and the page
// read with scripts off.
//
// HILRIG_BIN  the rig-server binary (required)
// HILRIG_REPORT_SEEDS  seeds per controller and scenario (default 2)
// CHROMIUM    the browser (default /usr/bin/chromium; missing = failure, never a skip)
// HILRIG_ARTIFACTS  where screenshots go (default <repo>/target/browser-artifacts)
import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import { spawnSync } from "node:child_process";
import fs from "node:fs";
import os from "node:os";
import path from "node:path";
import { fileURLToPath, pathToFileURL } from "node:url";
import { chromium } from "playwright-core";

const here = path.dirname(fileURLToPath(import.meta.url));
const artifacts = process.env.HILRIG_ARTIFACTS || path.resolve(here, "../../target/browser-artifacts");
const chromiumPath = process.env.CHROMIUM || "/usr/bin/chromium";
const WIDTHS = [800, 1400];

let browser, page, tmp, reportUrl, result;
const pageErrors = [];

before(async () => {
  const bin = process.env.HILRIG_BIN;
  assert.ok(bin, "set HILRIG_BIN to the rig-server binary");
  assert.ok(fs.existsSync(bin), `HILRIG_BIN ${bin} does not exist`);
  assert.ok(fs.existsSync(chromiumPath), `Chromium not found at ${chromiumPath} (apt-get install chromium)`);
  fs.mkdirSync(artifacts, { recursive: true });
  tmp = fs.mkdtempSync(path.join(os.tmpdir(), "hilrig-report-"));
  // HILRIG_REPORT_SEEDS: more seeds for a report with winners (docs/batches.md's picture).
  const seeds = process.env.HILRIG_REPORT_SEEDS || "2";
  const run = spawnSync(bin, ["batch", "paper", "--seeds", seeds, "--data-dir", path.join(tmp, "data"), "--quiet"], {
    encoding: "utf8",
    env: { ...process.env, RUST_LOG: "warn" },
    timeout: 300000,
  });
  assert.equal(run.status, 0, `rig-server batch paper: ${run.stderr}`);
  result = JSON.parse(run.stdout.trim().split("\n").pop());
  const html = path.join(result.report_dir, "report.html");
  assert.ok(fs.existsSync(html), `${html} was written`);
  reportUrl = pathToFileURL(html).href;
  browser = await chromium.launch({
    executablePath: chromiumPath,
    headless: true,
    args: ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
      "--disable-background-networking", "--disable-component-update", "--disable-sync"],
  });
  page = await browser.newPage({ viewport: { width: 1400, height: 900 } });
  page.on("pageerror", (e) => pageErrors.push(String(e)));
  await page.goto(reportUrl);
});

after(async () => {
  if (browser) await browser.close();
  if (tmp) fs.rmSync(tmp, { recursive: true, force: true });
});

/// What sticks out sideways at the viewport's width: the page scrolling, and any figure whose
/// caption leaves its box, whose box leaves the window, or which shows other than one plot.
async function layoutProblems(p) {
  return p.evaluate(() => {
    const out = [];
    const doc = document.documentElement;
    if (doc.scrollWidth > doc.clientWidth) out.push(`the page scrolls sideways: ${doc.scrollWidth} > ${doc.clientWidth}`);
    const figures = [...document.querySelectorAll("figure")];
    if (!figures.length) out.push("no figure");
    figures.forEach((f, i) => {
      const fb = f.getBoundingClientRect();
      const caps = f.querySelectorAll("figcaption");
      if (caps.length !== 1) out.push(`figure ${i}: ${caps.length} captions`);
      for (const c of caps) {
        const cb = c.getBoundingClientRect();
        const inside = cb.left >= fb.left - 0.5 && cb.right <= fb.right + 0.5 && cb.top >= fb.top - 0.5 && cb.bottom <= fb.bottom + 0.5;
        if (!inside) out.push(`figure ${i}: caption [${cb.left},${cb.top},${cb.right},${cb.bottom}] outside [${fb.left},${fb.top},${fb.right},${fb.bottom}]`);
      }
      if (fb.right > doc.clientWidth + 0.5) out.push(`figure ${i} past the window: ${fb.right}`);
      const shown = [...f.querySelectorAll("svg")].filter((s) => s.getClientRects().length);
      if (shown.length !== 1) out.push(`figure ${i} shows ${shown.length} plots`);
      for (const s of shown) {
        if (s.getBoundingClientRect().right > fb.right + 0.5) out.push(`figure ${i}: its plot past its box`);
      }
    });
    return out;
  });
}

test("the report starts with the summary: one verdict per scenario and metric", async () => {
  const summary = page.locator("#summary");
  assert.equal(await summary.count(), 1, "a summary");
  const before = await page.evaluate(() => {
    const s = document.querySelector("#summary");
    const f = document.querySelector("figure");
    return Boolean(s.compareDocumentPosition(f) & Node.DOCUMENT_POSITION_FOLLOWING);
  });
  assert.ok(before, "the summary comes before the first figure");
  const json = JSON.parse(fs.readFileSync(path.join(result.report_dir, "report.json"), "utf8"));
  const cells = await page.locator("#summary tbody td:not(:first-child)").allTextContents();
  assert.equal(cells.length, json.scenarios.length * json.metrics.length);
  assert.equal(json.winners.length, cells.length);
  json.winners.forEach((w, i) => {
    // Scenario-major in the JSON, metric rows × scenario columns on the page.
    const cell = cells[json.metrics.findIndex((m) => m.key === w.metric) * json.scenarios.length + json.scenarios.indexOf(w.scenario)];
    if (w.winner) assert.ok(cell.startsWith(w.winner), `${i}: ${cell} names ${w.winner}`);
    else assert.match(cell, /^(no clear winner|not compared)/, `${i}: ${cell}`);
  });
});

for (const width of WIDTHS) {
  test(`at ${width} px nothing scrolls sideways and each caption stays in its figure`, async () => {
    await page.setViewportSize({ width, height: 1000 });
    assert.deepEqual(await layoutProblems(page), []);
    await page.screenshot({ path: path.join(artifacts, `report-${width}.png`) });
    await page.locator("figure").first().scrollIntoViewIfNeeded();
    await page.screenshot({ path: path.join(artifacts, `report-${width}-plots.png`) });
    await page.evaluate(() => window.scrollTo(0, 0));
  });
}

/// The values of column `col` of the first comparisons table, as its script sorts them (null:
/// a pair not compared, which sorts last either way).
const columnValues = (col) => page.locator("table.comparisons").first().evaluate((t, i) =>
  [...t.tBodies[0].rows].map((r) => (r.cells[i].dataset.v === "" ? null : Number(r.cells[i].dataset.v))), col);

/// In order `dir` (1 up, -1 down), the empty cells after the rest.
const sorted = (v, dir) => {
  const n = v.indexOf(null) < 0 ? v.length : v.indexOf(null);
  const head = v.slice(0, n);
  return v.slice(n).every((x) => x === null) && head.every((x, i) => i === 0 || dir * (x - head[i - 1]) >= 0);
};

test("a comparisons table sorts by the header clicked, then the other way", async () => {
  await page.setViewportSize({ width: 1400, height: 900 });
  const table = page.locator("table.comparisons").first();
  const header = table.locator("thead th").nth(2);
  assert.match(await header.textContent(), /median difference/);
  const start = await columnValues(2);
  assert.ok(start.filter(Number.isFinite).length >= 9, `values: ${start}`);
  assert.ok(!sorted(start, 1), "precondition: not already in ascending order");
  await header.locator("button").click();
  const up = await columnValues(2);
  assert.ok(sorted(up, 1), `ascending: ${up}`);
  assert.equal(await header.getAttribute("aria-sort"), "ascending");
  const bag = (v) => v.map(String).sort();
  assert.deepEqual(bag(up), bag(start), "the same rows");
  await header.locator("button").click();
  const down = await columnValues(2);
  assert.ok(sorted(down, -1), `descending: ${down}`);
  assert.equal(await header.getAttribute("aria-sort"), "descending");
  // Back to the plan's order by the metric column.
  await table.locator("thead th").first().locator("button").click();
  const metrics = await columnValues(0);
  assert.ok(sorted(metrics, 1), `by metric: ${metrics}`);
});

test("the box plots leave out a controller on request and re-scale to the rest", async () => {
  const json = JSON.parse(fs.readFileSync(path.join(result.report_dir, "report.json"), "utf8"));
  const pid = json.controllers.indexOf("pid");
  assert.ok(pid >= 0, `controllers: ${json.controllers}`);
  const shown = () => page.locator("figure").first().evaluate((f) => {
    const s = [...f.querySelectorAll("svg")].find((x) => x.getClientRects().length);
    const texts = [...s.querySelectorAll("text")].map((t) => t.textContent);
    return { names: texts.filter((t) => Number.isNaN(Number(t))), ticks: texts.filter((t) => !Number.isNaN(Number(t))) };
  });
  const all = await shown();
  assert.deepEqual(all.names, json.controllers);
  await page.check(`#plots-x${pid}`);
  const rest = await shown();
  assert.deepEqual(rest.names, json.controllers.filter((c) => c !== "pid"));
  assert.notDeepEqual(rest.ticks, all.ticks, "the axis re-scaled");
  for (const width of WIDTHS) {
    await page.setViewportSize({ width, height: 1000 });
    assert.deepEqual(await layoutProblems(page), [], `${width} px without pid`);
  }
  await page.setViewportSize({ width: 800, height: 1000 });
  await page.locator("figure").first().scrollIntoViewIfNeeded();
  await page.screenshot({ path: path.join(artifacts, "report-800-without-pid.png") });
  await page.check("#plots-all");
  assert.deepEqual((await shown()).names, json.controllers);
});

test("without scripts the report reads the same, its tables in plan order", async () => {
  const ctx = await browser.newContext({ javaScriptEnabled: false, viewport: { width: 800, height: 1000 } });
  const p = await ctx.newPage();
  await p.goto(reportUrl);
  assert.equal(await p.locator("#summary").count(), 1);
  assert.equal(await p.locator("table.comparisons thead button").count(), 0, "no sort buttons without the script");
  assert.ok(await p.locator("table.comparisons tbody tr").count() >= 9);
  assert.deepEqual(await layoutProblems(p), []);
  await ctx.close();
});

test("the report threw no script error", () => {
  assert.deepEqual(pageErrors, []);
});
