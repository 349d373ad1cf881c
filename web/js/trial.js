// The trial page: configuration and metrics, the MCAP download, the paper's Fig. 8 panels with an
// optional overlay of a second trial, the attitude as it was or as the board saw it, and the events.
import { $, el, fmt, when, fillSelect } from "./dom.js";
import { api } from "./api.js";
import { state } from "./state.js";
import { figure, AXIS_COLORS, MOTOR_COLORS } from "../charts.js";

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

export async function showTrial(id, otherId) {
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
  fillSelect(ov, [["", "— none —"]].concat(state.trialsCache.filter((x) => x.id !== id && x.has_mcap).map((x) => [x.id, `${x.id} · ${x.controller} · ${x.scenario}`])));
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
  const seen = $("#t-attitude").value === "est" ? " as the board saw it" : "";
  figure($("#fig-euler"), `(a) Euler angles${seen}`, "deg", ["roll", "pitch", "yaw"], AXIS_COLORS, main.euler, other && other.euler);
  figure($("#fig-omega"), "(b) Body rates", "rad/s", ["p", "q", "r"], AXIS_COLORS, main.omega, other && other.omega);
  figure($("#fig-torque"), "(c) Control torques", "N·m", ["τx", "τy", "τz"], AXIS_COLORS, main.torque, other && other.torque);
  figure($("#fig-pwm"), "PWM", "% duty", ["m1", "m2", "m3", "m4"], MOTOR_COLORS, main.pwm, other && other.pwm);
  const ev = $("#t-events tbody");
  ev.innerHTML = "";
  for (const e of s.events) ev.append(el("tr", {}, el("td", { class: "num" }, fmt(e.t_s, 3)), el("td", {}, e.kind), el("td", {}, e.detail)));
}
