// The trial form: controller gains and the schedule editor (both from the presets), the vehicle
// profile file, the submit, and the API's field errors under a form.
import { $, el, fillSelect } from "./dom.js";
import { api } from "./api.js";
import { state } from "./state.js";
import { refreshBoard } from "./board.js";
import { refreshTrials } from "./trials.js";

function renderGains() {
  const name = $("#trial-form").controller.value;
  const c = state.presets.controllers.find((x) => x.name === name);
  const box = $("#gains");
  box.innerHTML = "";
  for (const p of c.params) {
    const row = el("div", { class: "param", "data-field": p.field, title: p.help }, el("span", { class: "name" }, p.label));
    if (p.shape === "vec3") {
      const v = el("span", { class: "vec3" });
      p.default.forEach((d, i) => v.append(el("input", { type: "number", step: "any", "data-param": p.field, "data-index": i, value: d })));
      row.append(v);
    } else if (p.shape === "pairs") {
      row.append(el("input", { type: "text", "data-param": p.field, "data-shape": "pairs", placeholder: "omega_n=15, zeta=0.7", value: p.default }));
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
    if (input.dataset.shape === "pairs") {
      // `a=1, b=2` → { a: 1, b: 2 }; a value that is not a number goes as written, for the
      // rig to refuse by name.
      const pairs = input.value.split(/[,;\s]+/).filter((x) => x.includes("="));
      if (pairs.length) {
        out[input.dataset.param] = Object.fromEntries(pairs.map((x) => {
          const [k, v] = x.split("=");
          const n = Number(v);
          return [k.trim(), v.trim() !== "" && Number.isFinite(n) ? n : v.trim()];
        }));
      }
      continue;
    }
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
  const { presets } = state;
  const tr = el("tr");
  const kinds = presets.event_examples.map((e) => e.kind);
  const kind = el("select", { class: "ev-kind" });
  fillSelect(kind, kinds, ev.kind);
  kind.addEventListener("change", () => {
    const ex = presets.event_examples.find((e) => e.kind === kind.value);
    tr.replaceWith(eventRow({ ...ex, start_s: Number(start.value) || ex.start_s }));
  });
  const start = el("input", { type: "number", step: "any", class: "ev-start", value: ev.start_s ?? 0 });
  const hasDuration = Object.prototype.hasOwnProperty.call(
    presets.event_examples.find((e) => e.kind === ev.kind) || {}, "duration_s");
  const dur = el("input", { type: "number", step: "any", class: "ev-duration", value: ev.duration_s ?? "",
    placeholder: hasDuration ? "to the end" : "n/a" });
  if (!hasDuration) dur.disabled = true;
  const params = el("td", { class: "params" });
  for (const [k, v] of Object.entries(ev)) {
    if (k === "kind" || k === "start_s" || k === "duration_s") continue;
    const text = typeof v === "object" ? JSON.stringify(v) : String(v);
    params.append(el("label", {}, `${k} `, el("input", { "data-key": k, "data-json": typeof v !== "string", value: text })));
  }
  tr.append(el("td", {}, kind), el("td", {}, start), el("td", {}, dur), params,
    el("td", {}, el("button", { type: "button", class: "small", onclick: () => tr.remove() }, "✕")));
  return tr;
}

function loadSchedule(s) {
  $("#sch-onset").value = s.onset_s;
  $("#sch-duration").value = s.duration_s;
  const body = $("#events tbody");
  body.innerHTML = "";
  for (const ev of s.events) body.append(eventRow(ev));
  $("#schedule-editor").dataset.base = JSON.stringify(s);
}

function scheduleConfig() {
  const base = JSON.parse($("#schedule-editor").dataset.base || "{}");
  const events = [];
  for (const tr of document.querySelectorAll("#events tbody tr")) {
    const ev = { kind: $(".ev-kind", tr).value, start_s: Number($(".ev-start", tr).value) };
    const d = $(".ev-duration", tr);
    if (!d.disabled && d.value !== "") ev.duration_s = Number(d.value);
    for (const input of tr.querySelectorAll("[data-key]")) {
      let v = input.value;
      if (input.dataset.json === "true") {
        try { v = JSON.parse(v); } catch (_) { throw new Error(`${ev.kind}: ${input.dataset.key} is not valid (${v})`); }
      }
      ev[input.dataset.key] = v;
    }
    events.push(ev);
  }
  return { ...base, name: "schedule", onset_s: Number($("#sch-onset").value),
    duration_s: Number($("#sch-duration").value), events };
}

function onScenarioChange() {
  const v = $("#trial-form").scenario.value;
  const custom = v === "__schedule";
  $("#schedule-editor").hidden = !custom;
  const p = state.presets.scenarios.find((s) => s.name === v);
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
export function showErrors(formSel, boxSel, fields, message) {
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

/// One submission at a time. The last answer's errors and message go as soon as the button is
/// pressed, so what shows after it is always this submission's answer, never the one before;
/// the form's `data-submit` says where it is (`pending`, `queued`, `refused`).
export async function submitTrial(ev) {
  ev.preventDefault();
  const f = $("#trial-form");
  if (f.dataset.submit === "pending") return;
  showFieldErrors([], "");
  $("#run-msg").textContent = "";
  f.dataset.submit = "pending";
  $("#run").disabled = true;
  try {
    const cfg = formConfig();
    // The profile file's TOML goes as it is; the rig parses and checks it.
    const vehicle = $("#vehicle-file").files[0];
    if (vehicle) cfg.vehicle = await vehicle.text();
    const row = await api("POST", "/api/trials", cfg);
    $("#run-msg").textContent = `queued ${row.id}`;
    f.dataset.submit = "queued";
    refreshBoard();
    refreshTrials();
  } catch (e) {
    showFieldErrors(e.fields || [], e.message);
    f.dataset.submit = "refused";
  } finally {
    $("#run").disabled = false;
  }
}

/// The form's selects from the presets, its listeners, and the first gains and schedule editor.
export function initForm() {
  const { presets } = state;
  const f = $("#trial-form");
  const d = presets.defaults;
  fillSelect($("#board-list"), presets.options.board);
  fillSelect(f.controller, presets.controllers.map((c) => [c.name, `${c.name} — ${c.label}`]), d.controller);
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
  onScenarioChange();
}
