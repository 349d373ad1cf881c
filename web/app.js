// The hilrig dashboard: board panel, trial form, live charts, trial list, batches and trial pages.
"use strict";

const $ = (sel, root) => (root || document).querySelector(sel);
const el = (tag, attrs, ...kids) => {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === "class") e.className = v;
    else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else if (v !== undefined && v !== null) e.setAttribute(k, v);
  }
  for (const k of kids) e.append(k instanceof Node ? k : document.createTextNode(k ?? ""));
  return e;
};
const fmt = (v, digits = 3) => (v == null || Number.isNaN(v) ? "—" : Number(v).toFixed(digits));
const when = (ms) => (ms ? new Date(ms).toLocaleString() : "—");

let presets = null;
let trialsCache = [];
let charts = null;
let currentLive = null;

// ---------------------------------------------------------------- API

async function api(method, path, body) {
  const opts = { method, headers: {} };
  if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  const r = await fetch(path, opts);
  if (r.status === 401) {
    $("#login").showModal();
    throw new Error("this rig needs its token");
  }
  const text = await r.text();
  let json = null;
  try { json = text ? JSON.parse(text) : null; } catch (_) { /* not JSON */ }
  if (!r.ok) {
    const err = new Error((json && json.error) || `${r.status} ${r.statusText}`);
    err.fields = (json && json.fields) || [];
    err.status = r.status;
    throw err;
  }
  return json;
}

// ---------------------------------------------------------------- board panel

function showBoard(b) {
  const h = b.hello;
  const kind = h ? h.board.toLowerCase() : b.board;
  $("#b-kind").textContent = kind === b.board ? kind : `${kind} (${b.board})`;
  $("#b-fw").textContent = h ? `${h.firmware_version.join(".")} · proto ${h.protocol_version}` : "—";
  $("#b-link").textContent = b.link;
  $("#b-link-dot").className = `dot ${b.link}`;
  $("#b-armed").textContent = b.armed ? "ARMED" : "disarmed";
  $("#b-armed").dataset.armed = String(b.armed);
  $("#b-rtt").textContent = b.last_rtt_us == null ? "—" : `${fmt(b.last_rtt_us, 0)} µs`;
  $("#b-queue").textContent = String(b.queued ?? 0);
  const flags = $("#b-flags");
  flags.innerHTML = "";
  if (b.estop_latched) flags.append(el("span", { class: "estop", id: "b-estop" }, "E-STOP LATCHED"));
  // From the board's status flags (failsafe also when the board fell silent), polled each second.
  if (b.failsafe) flags.append(el("span", { class: "failsafe", id: "b-failsafe" }, "FAILSAFE"));
  if (b.board_estop) flags.append(el("span", { class: "estop", id: "b-board-estop" }, "BOARD E-STOP"));
  $("#estop-banner").hidden = !b.estop_latched;
  // Held after a restart that found work queued, or after a release; never while latched.
  $("#queue-banner").hidden = b.estop_latched || !b.queue_paused;
  $("#queue-reason").textContent = `${b.paused_reason || "The queue is held."} (${b.queued ?? 0} queued)`;
}

async function refreshBoard() {
  try { showBoard(await api("GET", "/api/board")); } catch (_) { /* shown elsewhere */ }
}

async function emergencyStop() {
  try {
    const r = await api("POST", "/api/estop");
    const idle = r.idle_board ? ` — ${r.idle_board.detail}` : "";
    $("#live-status").textContent = r.stopped_trial
      ? `emergency stop: ${r.stopped_trial} stopped, ${r.queued} queued held`
      : `emergency stop latched (${r.queued} queued held)${idle}`;
  } catch (e) {
    alert(`Emergency stop failed: ${e.message}`);
  }
  refreshBoard();
}

async function releaseEstop() {
  try {
    const r = await api("POST", "/api/estop/release");
    const board = r.board ? ` — ${r.board.detail}` : "";
    $("#live-status").textContent = `emergency stop released${r.queue_paused ? `; ${r.queued} queued held until resumed` : ""}${board}`;
  } catch (e) {
    $("#live-status").textContent = `release refused: ${e.message}`;
  }
  refreshBoard();
}

async function resumeQueue() {
  try {
    await api("POST", "/api/queue/resume");
  } catch (e) {
    $("#live-status").textContent = `resume refused: ${e.message}`;
  }
  refreshBoard();
}

// ---------------------------------------------------------------- trial form

function fillSelect(sel, values, chosen) {
  sel.innerHTML = "";
  for (const v of values) {
    const [value, label] = Array.isArray(v) ? v : [v, v];
    sel.append(el("option", { value }, label));
  }
  if (chosen !== undefined) sel.value = chosen;
}

function renderGains() {
  const name = $("#trial-form").controller.value;
  const c = presets.controllers.find((x) => x.name === name);
  const box = $("#gains");
  box.innerHTML = "";
  for (const p of c.params) {
    const row = el("div", { class: "param", "data-field": p.field, title: p.help }, el("span", { class: "name" }, p.label));
    if (p.shape === "vec3") {
      const v = el("span", { class: "vec3" });
      p.default.forEach((d, i) => v.append(el("input", { type: "number", step: "any", "data-param": p.field, "data-index": i, value: d })));
      row.append(v);
    } else if (p.shape === "choice") {
      const s = el("select", { "data-param": p.field });
      fillSelect(s, p.options, p.default);
      row.append(s);
    } else {
      row.append(el("input", { type: "number", step: "any", "data-param": p.field, value: p.default }));
    }
    row.append(el("span", { class: "hint" }, p.help));
    box.append(row);
  }
}

function gainsConfig() {
  const out = {};
  for (const input of document.querySelectorAll("#gains [data-param]")) {
    const [group, key] = input.dataset.param.split(".");
    out[group] = out[group] || {};
    if (input.dataset.index !== undefined) {
      out[group][key] = out[group][key] || [];
      out[group][key][Number(input.dataset.index)] = Number(input.value);
    } else if (input.tagName === "SELECT") {
      out[group][key] = input.value;
    } else {
      out[group][key] = Number(input.value);
    }
  }
  return out;
}

// The schedule editor: one table row per event, its parameters from the server's examples.
function eventRow(ev) {
  const tr = el("tr");
  const kinds = presets.event_examples.map((e) => e.kind);
  const kind = el("select", { class: "ev-kind" });
  fillSelect(kind, kinds, ev.kind);
  kind.addEventListener("change", () => {
    const ex = presets.event_examples.find((e) => e.kind === kind.value);
    tr.replaceWith(eventRow({ ...ex, start_secs: Number(start.value) || ex.start_secs }));
  });
  const start = el("input", { type: "number", step: "any", class: "ev-start", value: ev.start_secs ?? 0 });
  const hasDuration = Object.prototype.hasOwnProperty.call(
    presets.event_examples.find((e) => e.kind === ev.kind) || {}, "duration_secs");
  const dur = el("input", { type: "number", step: "any", class: "ev-duration", value: ev.duration_secs ?? "",
    placeholder: hasDuration ? "to the end" : "n/a" });
  if (!hasDuration) dur.disabled = true;
  const params = el("td", { class: "params" });
  for (const [k, v] of Object.entries(ev)) {
    if (k === "kind" || k === "start_secs" || k === "duration_secs") continue;
    const text = typeof v === "object" ? JSON.stringify(v) : String(v);
    params.append(el("label", {}, `${k} `, el("input", { "data-key": k, "data-json": typeof v !== "string", value: text })));
  }
  tr.append(el("td", {}, kind), el("td", {}, start), el("td", {}, dur), params,
    el("td", {}, el("button", { type: "button", class: "small", onclick: () => tr.remove() }, "✕")));
  return tr;
}

function loadSchedule(s) {
  $("#sch-onset").value = s.onset_secs;
  $("#sch-duration").value = s.duration_secs;
  const body = $("#events tbody");
  body.innerHTML = "";
  for (const ev of s.events) body.append(eventRow(ev));
  $("#schedule-editor").dataset.base = JSON.stringify(s);
}

function scheduleConfig() {
  const base = JSON.parse($("#schedule-editor").dataset.base || "{}");
  const events = [];
  for (const tr of document.querySelectorAll("#events tbody tr")) {
    const ev = { kind: $(".ev-kind", tr).value, start_secs: Number($(".ev-start", tr).value) };
    const d = $(".ev-duration", tr);
    if (!d.disabled && d.value !== "") ev.duration_secs = Number(d.value);
    for (const input of tr.querySelectorAll("[data-key]")) {
      let v = input.value;
      if (input.dataset.json === "true") {
        try { v = JSON.parse(v); } catch (_) { throw new Error(`${ev.kind}: ${input.dataset.key} is not valid (${v})`); }
      }
      ev[input.dataset.key] = v;
    }
    events.push(ev);
  }
  return { ...base, name: "schedule", onset_secs: Number($("#sch-onset").value),
    duration_secs: Number($("#sch-duration").value), events };
}

function onScenarioChange() {
  const v = $("#trial-form").scenario.value;
  const custom = v === "__schedule";
  $("#schedule-editor").hidden = !custom;
  const p = presets.scenarios.find((s) => s.name === v);
  $("#scenario-desc").textContent = custom ? "Build a disturbance schedule event by event (times from the trial start)." : (p ? p.description : "");
  if (p) loadSchedule(p.scenario); // the editor starts from the last preset chosen
}

function formConfig() {
  const f = $("#trial-form");
  const cfg = { board: f.board.value.trim() || undefined, controller: f.controller.value };
  if (f.scenario.value === "__schedule") cfg.schedule = scheduleConfig();
  else cfg.scenario = f.scenario.value;
  for (const k of ["sensors", "actuators", "estimator", "timing"]) if (f[k].value) cfg[k] = f[k].value;
  if (f.rate_hz.value !== "") cfg.rate_hz = Number(f.rate_hz.value);
  if (f.seed.value !== "") cfg.seed = Number(f.seed.value);
  if (f.duration_s.value !== "") cfg.duration_s = Number(f.duration_s.value);
  Object.assign(cfg, gainsConfig());
  return cfg;
}

/// The API's field errors under a form: the message, one line per field, and the field's input
/// (or, for `clf.gamma` or `controllers[1]`, its top-level one) marked invalid.
function showErrors(formSel, boxSel, fields, message) {
  document.querySelectorAll(`${formSel} .invalid`).forEach((e) => e.classList.remove("invalid"));
  const box = $(boxSel);
  box.innerHTML = "";
  box.hidden = !message;
  if (!message) return;
  box.append(el("div", {}, message));
  const list = el("ul");
  for (const f of fields) {
    list.append(el("li", {}, el("b", {}, f.field), `: ${f.message}`));
    const target = $(`${formSel} [data-field="${f.field}"]`) ||
      $(`${formSel} [data-field="${f.field.split(/[.[ ]/)[0]}"]`);
    if (target) target.classList.add("invalid");
  }
  if (fields.length) box.append(list);
}

const showFieldErrors = (fields, message) => showErrors("#trial-form", "#form-errors", fields, message);

async function submitTrial(ev) {
  ev.preventDefault();
  let cfg;
  try { cfg = formConfig(); } catch (e) { showFieldErrors([], e.message); return; }
  // The profile file's TOML goes as it is; the rig parses and checks it.
  const vehicle = $("#vehicle-file").files[0];
  if (vehicle) cfg.vehicle = await vehicle.text();
  try {
    const row = await api("POST", "/api/trials", cfg);
    showFieldErrors([], "");
    $("#run-msg").textContent = `queued ${row.id}`;
    refreshBoard();
    refreshTrials();
  } catch (e) {
    showFieldErrors(e.fields || [], e.message);
  }
}

// ---------------------------------------------------------------- live

function makeLiveCharts() {
  const { StripChart, AXIS_COLORS, MOTOR_COLORS } = window.hilCharts;
  charts = {
    euler: new StripChart($("#live-euler"), "Attitude", "deg", ["roll", "pitch", "yaw"], AXIS_COLORS),
    omega: new StripChart($("#live-omega"), "Body rates", "rad/s", ["p", "q", "r"], AXIS_COLORS),
    torque: new StripChart($("#live-torque"), "Control torque", "N·m", ["τx", "τy", "τz"], AXIS_COLORS),
    pwm: new StripChart($("#live-pwm"), "PWM", "% duty", ["m1", "m2", "m3", "m4"], MOTOR_COLORS),
  };
}

function onLive(msg) {
  switch (msg.type) {
    case "started":
      currentLive = msg.trial_id;
      for (const c of Object.values(charts)) c.clear();
      $("#live-trial").textContent = msg.trial_id;
      $("#live-status").textContent = `running: ${msg.controller} · ${msg.scenario} · ${msg.rate_hz} Hz on ${msg.board}`;
      $("#stop").disabled = false;
      refreshTrials();
      break;
    case "sample":
      if (msg.trial_id !== currentLive) {
        currentLive = msg.trial_id;
        $("#live-trial").textContent = msg.trial_id;
        $("#stop").disabled = false;
      }
      charts.euler.push(msg.t_s, msg.euler_deg);
      charts.omega.push(msg.t_s, msg.omega_rad_s);
      charts.torque.push(msg.t_s, msg.torque_nm);
      charts.pwm.push(msg.t_s, msg.pwm_pct);
      $("#live-progress").value = msg.periods ? (msg.k + 1) / msg.periods : 0;
      $("#live").dataset.samples = String(charts.euler.count);
      $("#b-armed").textContent = msg.armed ? "ARMED" : "disarmed";
      $("#b-armed").dataset.armed = String(msg.armed);
      if (msg.rtt_us != null) $("#b-rtt").textContent = `${fmt(msg.rtt_us, 0)} µs`;
      break;
    case "finished": {
      const r = msg.report;
      $("#live-status").textContent = `${msg.trial_id}: ${msg.status}` +
        (msg.abort_reason ? ` (${msg.abort_reason})` : "") +
        (r ? ` — peak error ${fmt(r.peak_error_deg, 2)}°, settle ${r.settle_time_s == null ? "never" : fmt(r.settle_time_s, 3) + " s"}` : "");
      $("#live").dataset.finished = msg.trial_id;
      $("#stop").disabled = true;
      refreshBoard();
      refreshTrials();
      if (!$("#view-batches").hidden) refreshBatches();
      break;
    }
    case "estop":
    case "estop_released":
    case "queue":
      refreshBoard();
      refreshTrials();
      break;
    default:
      break;
  }
}

function connectLive() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const ws = new WebSocket(`${proto}//${location.host}/api/live`);
  ws.onopen = () => { $("#conn").textContent = "live: connected"; };
  ws.onmessage = (m) => { try { onLive(JSON.parse(m.data)); } catch (e) { console.error(e); } };
  ws.onclose = () => {
    $("#conn").textContent = "live: reconnecting…";
    setTimeout(connectLive, 1000);
  };
}

// ---------------------------------------------------------------- trials list

async function refreshTrials() {
  const q = new URLSearchParams({ limit: "200" });
  if ($("#f-status").value) q.set("status", $("#f-status").value);
  if ($("#f-controller").value) q.set("controller", $("#f-controller").value);
  const batch = (location.hash.match(/^#\/trials\?batch=([0-9a-z-]+)$/) || [])[1];
  if (batch) q.set("batch_id", batch);
  let list;
  try { list = await api("GET", `/api/trials?${q}`); } catch (_) { return; }
  trialsCache = list.trials;
  const body = $("#trials tbody");
  const checked = new Set([...document.querySelectorAll("#trials input:checked")].map((c) => c.value));
  body.innerHTML = "";
  for (const t of list.trials) {
    const r = t.report || {};
    const tr = el("tr", { "data-id": t.id, "data-status": t.status },
      el("td", {}, el("input", { type: "checkbox", value: t.id, onchange: updateCompare })),
      el("td", { class: "mono" }, el("a", { href: `#/trial/${t.id}` }, t.id)),
      el("td", {}, when(t.created_ms)),
      el("td", {}, el("span", { class: `badge ${t.status}`, title: t.abort_reason || "" }, t.status)),
      el("td", {}, t.controller), el("td", {}, t.scenario), el("td", {}, t.board),
      el("td", { class: "num peak" }, fmt(r.peak_error_deg, 2)),
      el("td", { class: "num" }, r.settle_time_s == null ? "—" : fmt(r.settle_time_s, 3)),
      el("td", { class: "num" }, fmt(r.rms_error_deg, 3)),
      el("td", { class: "num" }, r.deadline_misses ?? "—"),
      el("td", { class: "num" }, fmt(r.rtt_us_p99, 0)));
    if (checked.has(t.id)) tr.querySelector("input").checked = true;
    body.append(tr);
  }
  updateCompare();
}

function updateCompare() {
  const sel = [...document.querySelectorAll("#trials input:checked")].map((c) => c.value);
  const b = $("#compare");
  b.disabled = sel.length !== 2;
  b.onclick = () => { location.hash = `#/trial/${sel[0]}/vs/${sel[1]}`; };
}

// ---------------------------------------------------------------- batches

function renderBatchForm() {
  const f = $("#batch-form");
  const box = $("#batch-controllers");
  box.innerHTML = "";
  for (const c of presets.controllers) {
    const cb = el("input", { type: "checkbox", name: "batch-controller", value: c.name });
    cb.checked = c.name === "clf" || c.name === "pid";
    box.append(el("label", { title: c.label }, cb, ` ${c.name}`));
  }
  fillSelect(f.scenario, presets.scenarios.map((s) => s.name), presets.defaults.scenario);
}

function batchPlan() {
  const f = $("#batch-form");
  const text = f.plan_json.value.trim();
  if (text) {
    try { return JSON.parse(text); } catch (e) { throw new Error(`the plan is not JSON: ${e.message}`); }
  }
  const controllers = [...document.querySelectorAll("#batch-controllers input:checked")]
    .map((c) => ({ controller: c.value }));
  const plan = {
    name: f.name.value.trim(), board: f.board.value.trim() || "in-process",
    seeds: Number(f.seeds.value), controllers, scenarios: [{ scenario: f.scenario.value }],
  };
  if (f.duration_s.value !== "") plan.base = { duration_s: Number(f.duration_s.value) };
  return plan;
}

const showBatchErrors = (fields, message) => showErrors("#batch-form", "#batch-errors", fields, message);

async function submitBatch(ev) {
  ev.preventDefault();
  let plan;
  try { plan = batchPlan(); } catch (e) { showBatchErrors([], e.message); return; }
  try {
    const b = await api("POST", "/api/batches", plan);
    showBatchErrors([], "");
    $("#batch-msg").textContent = `queued ${b.batch_id}: ${b.total} trials`;
    refreshBatches();
    refreshBoard();
  } catch (e) {
    showBatchErrors(e.fields || [], e.message);
  }
}

function eta(s) {
  if (s == null) return "—";
  if (s < 90) return `${Math.round(s)} s`;
  if (s < 5400) return `${Math.round(s / 60)} min`;
  return `${(s / 3600).toFixed(1)} h`;
}

async function refreshBatches() {
  let list;
  try { list = await api("GET", "/api/batches"); } catch (_) { return; }
  const body = $("#batches tbody");
  body.innerHTML = "";
  for (const b of list.batches) {
    const bar = el("progress", { max: String(b.total || 1), value: String(b.done) });
    body.append(el("tr", { "data-id": b.batch_id, "data-done": b.done, "data-total": b.total },
      el("td", { class: "mono" }, el("a", { href: `#/trials?batch=${b.batch_id}` }, b.batch_id)),
      el("td", {}, b.name), el("td", {}, b.board),
      el("td", { class: "progress" }, bar, ` ${b.done}/${b.total}`),
      el("td", { class: "num", title: `${b.crashed} crashed, ${b.aborted} aborted, ${b.reruns} reruns` }, String(b.failures)),
      el("td", { class: "num" }, b.done < b.total ? eta(b.eta_s) : "done"),
      el("td", {}, el("a", { href: `/api/batches/${b.batch_id}/report`, target: "_blank", class: "report" }, "report"))));
  }
}

// ---------------------------------------------------------------- trial page

function kvTable(table, rows) {
  table.innerHTML = "";
  for (const [k, v] of rows) table.append(el("tr", {}, el("th", {}, k), el("td", {}, v)));
}

function seriesOf(s, name) {
  // The attitude as it was (the plant's truth), or as the board saw it (its own estimate, what
  // a flight log records).
  const est = $("#t-attitude").value === "est";
  return {
    name,
    euler: { name, t: s.t_s, ys: est ? s.euler_est_deg : s.euler_deg },
    omega: { name, t: s.t_s, ys: s.omega_rad_s },
    torque: { name, t: s.t_s, ys: s.torque_nm },
    pwm: { name, t: s.t_s, ys: s.pwm_pct },
  };
}

async function showTrial(id, otherId) {
  $("#t-id").textContent = id;
  let t;
  try { t = await api("GET", `/api/trials/${id}`); } catch (e) { $("#t-status").textContent = e.message; return; }
  $("#t-status").textContent = t.status;
  $("#t-status").className = `badge ${t.status}`;
  const a = $("#t-mcap");
  a.href = `/api/trials/${id}/mcap`;
  a.setAttribute("download", `${id}.mcap`);
  a.hidden = !t.has_mcap;
  const r = t.report || {};
  kvTable($("#t-config"), [
    ["controller", t.controller], ["scenario", t.scenario], ["board", t.board], ["seed", String(t.seed)],
    ["rate", `${t.rate_hz} Hz`], ["length", `${t.duration_s} s`], ["queued", when(t.created_ms)],
    ["finished", when(t.finished_ms)],
    ["abort reason", t.abort_reason ? `${t.abort_reason}${t.abort_code ? ` (${t.abort_code})` : ""}` : "—"],
    ["firmware", r.hello ? `${r.hello.board} ${r.hello.firmware_version.join(".")}` : "—"],
  ]);
  kvTable($("#t-metrics"), [
    ["peak error", `${fmt(r.peak_error_deg, 3)} °`], ["settle time", r.settle_time_s == null ? "never" : `${fmt(r.settle_time_s, 3)} s`],
    ["RMS error", `${fmt(r.rms_error_deg, 3)} °`],
    ["peak / RMS error as the board saw it", `${fmt(r.peak_error_est_deg, 3)} / ${fmt(r.rms_error_est_deg, 3)} °`],
    ["effort Σ‖τ‖²T", fmt(r.effort, 9)],
    ["max torque", `${fmt(r.max_torque_nm, 5)} N·m`], ["saturated", `${fmt(r.saturated_s, 3)} s`],
    ["periods", String(r.periods ?? "—")], ["deadline misses", String(r.deadline_misses ?? "—")],
    ["RTT p50 / p99", `${fmt(r.rtt_us_p50, 0)} / ${fmt(r.rtt_us_p99, 0)} µs`],
    ["real-time factor", `${fmt(r.realtime_factor, 1)}×`],
  ]);
  const ov = $("#t-overlay");
  fillSelect(ov, [["", "— none —"]].concat(trialsCache.filter((x) => x.id !== id && x.has_mcap).map((x) => [x.id, `${x.id} · ${x.controller} · ${x.scenario}`])));
  if (otherId) {
    if (![...ov.options].some((o) => o.value === otherId)) ov.append(el("option", { value: otherId }, otherId));
    ov.value = otherId;
  }
  ov.onchange = () => { location.hash = ov.value ? `#/trial/${id}/vs/${ov.value}` : `#/trial/${id}`; };
  $("#t-attitude").onchange = () => showTrial(id, otherId);
  if (!t.has_mcap) return;
  const s = await api("GET", `/api/trials/${id}/series`);
  const main = seriesOf(s, id.slice(-8));
  let other = null;
  if (otherId) {
    try { other = seriesOf(await api("GET", `/api/trials/${otherId}/series`), otherId.slice(-8)); } catch (_) { other = null; }
  }
  const { figure, AXIS_COLORS, MOTOR_COLORS } = window.hilCharts;
  const seen = $("#t-attitude").value === "est" ? " as the board saw it" : "";
  figure($("#fig-euler"), `(a) Euler angles${seen}`, "deg", ["roll", "pitch", "yaw"], AXIS_COLORS, main.euler, other && other.euler);
  figure($("#fig-omega"), "(b) Body rates", "rad/s", ["p", "q", "r"], AXIS_COLORS, main.omega, other && other.omega);
  figure($("#fig-torque"), "(c) Control torques", "N·m", ["τx", "τy", "τz"], AXIS_COLORS, main.torque, other && other.torque);
  figure($("#fig-pwm"), "PWM", "% duty", ["m1", "m2", "m3", "m4"], MOTOR_COLORS, main.pwm, other && other.pwm);
  const ev = $("#t-events tbody");
  ev.innerHTML = "";
  for (const e of s.events) ev.append(el("tr", {}, el("td", { class: "num" }, fmt(e.t_s, 3)), el("td", {}, e.kind), el("td", {}, e.detail)));
}

// ---------------------------------------------------------------- routing

function route() {
  const h = location.hash || "#/";
  const m = h.match(/^#\/trial\/([0-9a-z-]+)(?:\/vs\/([0-9a-z-]+))?$/);
  const view = m ? "trial" : h.startsWith("#/trials") ? "trials" : h.startsWith("#/batches") ? "batches" : "run";
  for (const v of ["run", "trials", "trial", "batches"]) $(`#view-${v}`).hidden = v !== view;
  document.querySelectorAll("nav a").forEach((a) => a.classList.toggle("active", a.dataset.view === (view === "trial" ? "trials" : view)));
  if (view === "trials") refreshTrials();
  if (view === "batches") refreshBatches();
  if (view === "trial") showTrial(m[1], m[2]);
  if (view === "run") for (const c of Object.values(charts || {})) c.resize();
}

async function init() {
  $("#estop").addEventListener("click", emergencyStop);
  $("#estop-release").addEventListener("click", releaseEstop);
  $("#queue-resume").addEventListener("click", resumeQueue);
  $("#stop").addEventListener("click", async () => {
    if (currentLive) { try { await api("POST", `/api/trials/${currentLive}/stop`); } catch (e) { $("#live-status").textContent = e.message; } }
  });
  $("#trial-form").addEventListener("submit", submitTrial);
  $("#batch-form").addEventListener("submit", submitBatch);
  $("#f-status").addEventListener("change", refreshTrials);
  $("#f-controller").addEventListener("change", refreshTrials);
  try { presets = await api("GET", "/api/presets"); } catch (e) { $("#run-msg").textContent = e.message; return; }
  const f = $("#trial-form");
  const d = presets.defaults;
  fillSelect($("#board-list"), presets.options.board);
  fillSelect(f.controller, presets.controllers.map((c) => [c.name, `${c.name} — ${c.label}`]), d.controller);
  fillSelect($("#f-controller"), [["", "any"]].concat(presets.controllers.map((c) => c.name)));
  fillSelect(f.scenario, presets.scenarios.map((s) => s.name).concat([["__schedule", "custom schedule…"]]), d.scenario);
  for (const k of ["sensors", "actuators", "estimator"]) fillSelect(f[k], presets.options[k], d[k]);
  fillSelect(f.timing, [["", "board default"]].concat(presets.options.timing));
  fillSelect($("#event-kind"), presets.event_examples.map((e) => e.kind));
  $("#event-add").addEventListener("click", () => {
    const ex = presets.event_examples.find((e) => e.kind === $("#event-kind").value);
    $("#events tbody").append(eventRow(ex));
  });
  f.controller.addEventListener("change", renderGains);
  f.scenario.addEventListener("change", onScenarioChange);
  $("#gains-reset").addEventListener("click", renderGains);
  renderGains();
  renderBatchForm();
  onScenarioChange();
  makeLiveCharts();
  window.addEventListener("resize", () => { for (const c of Object.values(charts)) c.resize(); });
  window.addEventListener("hashchange", route);
  route();
  connectLive();
  refreshBoard();
  refreshTrials();
  setInterval(refreshBoard, 1000);
  // Progress and ETA move between trials too (another process may run a batch): poll while shown.
  setInterval(() => { if (!$("#view-batches").hidden) refreshBatches(); }, 1000);
  document.body.dataset.ready = "true";
}

init();
