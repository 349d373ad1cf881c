// The live panel: strip charts fed by the `/api/live` WebSocket, the running trial's status and
// its Stop button.
import { $, fmt } from "./dom.js";
import { api } from "./api.js";
import { state } from "./state.js";
import { StripChart, AXIS_COLORS, MOTOR_COLORS } from "../charts.js";
import { refreshBoard } from "./board.js";
import { refreshTrials } from "./trials.js";
import { refreshBatches } from "./batches.js";

export function makeLiveCharts() {
  state.charts = {
    euler: new StripChart($("#live-euler"), "Attitude", "deg", ["roll", "pitch", "yaw"], AXIS_COLORS),
    omega: new StripChart($("#live-omega"), "Body rates", "rad/s", ["p", "q", "r"], AXIS_COLORS),
    torque: new StripChart($("#live-torque"), "Control torque", "N·m", ["τx", "τy", "τz"], AXIS_COLORS),
    disturbance: new StripChart($("#live-disturbance"), "Disturbance torque", "N·m", ["dx", "dy", "dz"], AXIS_COLORS),
    pwm: new StripChart($("#live-pwm"), "PWM", "% duty", ["m1", "m2", "m3", "m4"], MOTOR_COLORS),
  };
}

/// Fit the live charts to their panel's width (before they exist: nothing).
export function resizeLiveCharts() {
  for (const c of Object.values(state.charts || {})) c.resize();
}

function onLive(msg) {
  const { charts } = state;
  switch (msg.type) {
    case "started":
      state.currentLive = msg.trial_id;
      for (const c of Object.values(charts)) c.clear();
      $("#live-trial").textContent = msg.trial_id;
      $("#live-status").textContent = `running: ${msg.controller} · ${msg.scenario} · ${msg.rate_hz} Hz on ${msg.board}`;
      $("#stop").disabled = false;
      $("#inject").disabled = false;
      refreshTrials();
      break;
    case "sample":
      if (msg.trial_id !== state.currentLive) {
        state.currentLive = msg.trial_id;
        $("#live-trial").textContent = msg.trial_id;
        $("#stop").disabled = false;
        $("#inject").disabled = false;
      }
      charts.euler.push(msg.t_s, msg.euler_deg);
      charts.omega.push(msg.t_s, msg.omega_rad_s);
      charts.torque.push(msg.t_s, msg.torque_nm);
      if (msg.disturbance_nm) charts.disturbance.push(msg.t_s, msg.disturbance_nm);
      charts.pwm.push(msg.t_s, msg.pwm_pct);
      $("#live-progress").value = msg.periods ? (msg.k + 1) / msg.periods : 0;
      $("#live").dataset.samples = String(charts.euler.count);
      $("#b-armed").textContent = msg.armed ? "ARMED" : "disarmed";
      $("#b-armed").dataset.armed = String(msg.armed);
      state.armedSeenAt = performance.now();
      if (msg.rtt_us != null) $("#b-rtt").textContent = `${fmt(msg.rtt_us, 0)} µs`;
      break;
    case "finished": {
      const r = msg.report;
      $("#live-status").textContent = `${msg.trial_id}: ${msg.status}` +
        (msg.abort_reason ? ` (${msg.abort_reason})` : "") +
        (r ? ` — peak error ${fmt(r.peak_error_deg, 2)}°, settle ${r.settle_time_s == null ? "never" : fmt(r.settle_time_s, 3) + " s"}` : "");
      $("#live").dataset.finished = msg.trial_id;
      $("#stop").disabled = true;
      $("#inject").disabled = true;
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

export function connectLive() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const ws = new WebSocket(`${proto}//${location.host}/api/live`);
  ws.onopen = () => { $("#conn").textContent = "live: connected"; };
  ws.onmessage = (m) => { try { onLive(JSON.parse(m.data)); } catch (e) { console.error(e); } };
  ws.onclose = () => {
    $("#conn").textContent = "live: reconnecting…";
    setTimeout(connectLive, 1000);
  };
}

/// The Stop button: stop the trial the live panel follows.
export async function stopLive() {
  if (state.currentLive) {
    try { await api("POST", `/api/trials/${state.currentLive}/stop`); } catch (e) { $("#live-status").textContent = e.message; }
  }
}

/// The "Disturbance now" form: one event of a schedule into the running trial, from its next
/// period on. The server checks it like a schedule's and answers with what it took or why not.
export async function injectLive(ev) {
  ev.preventDefault();
  if (!state.currentLive) return;
  const torque = [0, 0, 0];
  torque[Number($("#inject-axis").value)] = Number($("#inject-torque").value);
  const kind = $("#inject-kind").value;
  const body = { kind, start_s: 0, torque_body_nm: torque };
  if (kind === "torque-pulse") body.duration_s = Number($("#inject-duration").value);
  try {
    const r = await api("POST", `/api/trials/${state.currentLive}/inject`, body);
    $("#inject-msg").textContent = `injected ${r.injected}`;
  } catch (e) {
    $("#inject-msg").textContent = e.message;
  }
}
