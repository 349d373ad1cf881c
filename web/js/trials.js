// The trial list: filters by status, controller and batch, metrics per row, and the two-trial compare.
import { $, el, fmt, when } from "./dom.js";
import { api } from "./api.js";
import { state } from "./state.js";

export async function refreshTrials() {
  const q = new URLSearchParams({ limit: "200" });
  if ($("#f-status").value) q.set("status", $("#f-status").value);
  if ($("#f-controller").value) q.set("controller", $("#f-controller").value);
  const batch = (location.hash.match(/^#\/trials\?batch=([0-9a-z-]+)$/) || [])[1];
  if (batch) q.set("batch_id", batch);
  let list;
  try { list = await api("GET", `/api/trials?${q}`); } catch (_) { return; }
  state.trialsCache = list.trials;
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
