// The board panel (polled each second), the emergency stop and its release, and the queue resume.
import { $, el, fmt } from "./dom.js";
import { api } from "./api.js";
import { state } from "./state.js";

/// `asked`: when the request left. The answer to an older request than one already shown is
/// dropped, and the armed lamp keeps what the live stream said after the request left.
let shownAsked = -1;
function showBoard(b, asked) {
  if (asked < shownAsked) return;
  shownAsked = asked;
  const h = b.hello;
  const kind = h ? h.board.toLowerCase() : b.board;
  $("#b-kind").textContent = kind === b.board ? kind : `${kind} (${b.board})`;
  $("#b-fw").textContent = h ? `${h.firmware_version.join(".")} · proto ${h.protocol_version}` : "—";
  $("#b-link").textContent = b.link;
  $("#b-link-dot").className = `dot ${b.link}`;
  if (asked >= state.armedSeenAt) {
    $("#b-armed").textContent = b.armed ? "ARMED" : "disarmed";
    $("#b-armed").dataset.armed = String(b.armed);
  }
  $("#b-rtt").textContent = b.last_rtt_us == null ? "—" : `${fmt(b.last_rtt_us, 0)} µs`;
  $("#b-queue").textContent = String(b.queued ?? 0);
  // `serve --watch-board`: the physical board as the watch last saw it, while no trial runs.
  const w = b.watch;
  $("#b-watch-row").hidden = !w;
  if (w) {
    const fw = w.hello ? ` · ${w.hello.board.toLowerCase()} ${w.hello.firmware_version.join(".")}` : "";
    const state = w.in_use ? "in use by the trial"
      : !w.present ? "unplugged"
      : !w.answering ? "plugged in, not answering"
      : `answering${fw}${w.disarmed ? " · disarmed" : ""}${w.board_latched ? " · latched" : ""}`;
    $("#b-watch").textContent = state;
    $("#b-watch").dataset.present = String(w.present);
    $("#b-watch").title = `${w.board}: ${w.detail}`;
  }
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

export async function refreshBoard() {
  const asked = performance.now();
  try { showBoard(await api("GET", "/api/board"), asked); } catch (_) { /* shown elsewhere */ }
}

export async function emergencyStop() {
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

export async function releaseEstop() {
  try {
    const r = await api("POST", "/api/estop/release");
    const board = r.board ? ` — ${r.board.detail}` : "";
    $("#live-status").textContent = `emergency stop released${r.queue_paused ? `; ${r.queued} queued held until resumed` : ""}${board}`;
  } catch (e) {
    $("#live-status").textContent = `release refused: ${e.message}`;
  }
  refreshBoard();
}

export async function resumeQueue() {
  try {
    await api("POST", "/api/queue/resume");
  } catch (e) {
    $("#live-status").textContent = `resume refused: ${e.message}`;
  }
  refreshBoard();
}
