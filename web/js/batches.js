// The batch panel: the plan form (fields or JSON), its submit, and the progress list.
import { $, el, fillSelect } from "./dom.js";
import { api } from "./api.js";
import { state } from "./state.js";
import { refreshBoard } from "./board.js";
import { showErrors } from "./form.js";

export function renderBatchForm() {
  const { presets } = state;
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

export async function submitBatch(ev) {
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

export async function refreshBatches() {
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
