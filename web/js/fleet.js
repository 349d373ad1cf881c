// The fleet view (`serve --catalog postgres://…`): every worker with its board, heartbeat, the
// trials it flies and whether it acknowledged the fleet's e-stop, and a stop for that worker
// alone; the newest fleet batches with their reports; the e-stop for every worker and its
// release; the rigs whose own catalog is in the same database, with their queue and latch.
// Hidden, nav link included, on a server with no fleet.
import { $, el, fmt, when } from "./dom.js";
import { api } from "./api.js";

/// A worker whose heartbeat is older than this is shown as silent (the default lease is 10 s).
const SILENT_S = 10;

function showFleet(f) {
  $("#fleet-catalog").textContent = f.catalog;
  $("#fleet-estop-state").textContent = f.estop_latched ? "LATCHED for every worker" : "released";
  $("#fleet-estop-state").dataset.latched = String(f.estop_latched);
  $("#fleet-estop-release").hidden = !f.estop_latched;
  const workers = $("#fleet-workers tbody");
  workers.innerHTML = "";
  for (const w of f.workers) {
    const silent = w.state === "up" && w.heartbeat_age_s > SILENT_S;
    const state = w.state !== "up" ? w.state : silent ? "silent" : "up";
    const ack = w.state !== "up" ? "—" : w.estop_acknowledged ? (w.estop_latched ? "latched" : "clear") : "NOT ACKNOWLEDGED";
    workers.append(el("tr", { "data-worker": w.name, "data-state": state },
      el("td", {}, w.name), el("td", {}, w.board + (w.tags ? ` · ${w.tags}` : "")),
      el("td", {}, w.host), el("td", { class: `state ${state}` }, state),
      el("td", {}, `${fmt(w.heartbeat_age_s, 1)} s`),
      el("td", {}, w.flying.length ? w.flying.join(", ") : "idle"),
      el("td", { class: "ack", "data-acknowledged": String(w.estop_acknowledged) }, ack),
      el("td", {}, workerStop(w))));
  }
  if (!f.workers.length) workers.append(el("tr", {}, el("td", { colspan: "8" }, "no worker has registered")));
  const batches = $("#fleet-batches tbody");
  batches.innerHTML = "";
  for (const b of f.batches) {
    const report = `/api/fleet/batches/${encodeURIComponent(b.batch_id)}/report`;
    batches.append(el("tr", { "data-batch": b.batch_id }, el("td", {}, b.batch_id), el("td", {}, b.name),
      el("td", {}, `${b.finished} / ${b.total}`), el("td", {}, String(b.flying)),
      el("td", {}, el("a", { href: report, target: "_blank", rel: "noopener" }, "report"))));
  }
  const rigs = $("#fleet-rigs tbody");
  rigs.innerHTML = "";
  for (const r of f.rigs) {
    const cells = r.error
      ? [el("td", { colspan: "5" }, r.error)]
      : [el("td", {}, String(r.trials)), el("td", {}, String(r.queued)), el("td", {}, r.running ?? "idle"),
        el("td", { "data-latched": String(r.estop_latched) }, r.estop_latched ? "LATCHED" : "released"),
        el("td", {}, when(r.last_finished_ms))];
    rigs.append(el("tr", { "data-rig": r.schema }, el("td", {}, r.schema), ...cells));
  }
  if (!f.rigs.length) rigs.append(el("tr", {}, el("td", { colspan: "6" }, "no rig keeps its catalog in this database")));
}

/// One worker's own stop, or its release once its own latch is set (the fleet's stays the
/// fleet's: released only by its own button).
function workerStop(w) {
  const path = `/api/fleet/workers/${encodeURIComponent(w.name)}/estop`;
  return w.estop_own
    ? el("button", { type: "button", "data-worker-release": w.name, onclick: () => setFleetEstop(`${path}/release`) }, "Release")
    : el("button", { type: "button", class: "estop-worker", "data-worker-estop": w.name, onclick: () => setFleetEstop(path) }, "Stop");
}

/// Poll once; a 404 means this server shows no fleet, and the view and its link stay hidden.
export async function refreshFleet() {
  try {
    const f = await api("GET", "/api/fleet");
    $("#nav-fleet").hidden = false;
    $("#fleet-msg").textContent = "";
    showFleet(f);
  } catch (e) {
    if (e.status === 404) { $("#nav-fleet").hidden = true; return; }
    $("#fleet-msg").textContent = e.message;
  }
}

async function setFleetEstop(path) {
  try { showFleet(await api("POST", path)); } catch (e) { $("#fleet-msg").textContent = e.message; }
}

export function initFleet() {
  $("#fleet-estop").addEventListener("click", () => setFleetEstop("/api/fleet/estop"));
  $("#fleet-estop-release").addEventListener("click", () => setFleetEstop("/api/fleet/estop/release"));
}
