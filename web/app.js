// The hilrig dashboard's entry module: hash routes between the run, trials, trial and batch views,
// and the start-up that wires every panel (board panel, trial form, live charts, trial list,
// trial page, batches; each its own module under js/).
import { $, fillSelect } from "./js/dom.js";
import { api } from "./js/api.js";
import { state } from "./js/state.js";
import { refreshBoard, emergencyStop, releaseEstop, resumeQueue } from "./js/board.js";
import { initForm, submitTrial } from "./js/form.js";
import { makeLiveCharts, resizeLiveCharts, connectLive, stopLive, injectLive } from "./js/live.js";
import { refreshTrials } from "./js/trials.js";
import { showTrial } from "./js/trial.js";
import { renderBatchForm, submitBatch, refreshBatches } from "./js/batches.js";
import { initFleet, refreshFleet } from "./js/fleet.js";

// Routes: #/ (run), #/trials, #/trials?batch=ID, #/trial/ID, #/trial/ID/vs/OTHER, #/batches.
function route() {
  const h = location.hash || "#/";
  const m = h.match(/^#\/trial\/([0-9a-z-]+)(?:\/vs\/([0-9a-z-]+))?$/);
  const view = m ? "trial" : h.startsWith("#/trials") ? "trials" : h.startsWith("#/batches") ? "batches"
    : h.startsWith("#/fleet") ? "fleet" : "run";
  for (const v of ["run", "trials", "trial", "batches", "fleet"]) $(`#view-${v}`).hidden = v !== view;
  document.querySelectorAll("nav a").forEach((a) => a.classList.toggle("active", a.dataset.view === (view === "trial" ? "trials" : view)));
  if (view === "trials") refreshTrials();
  if (view === "batches") refreshBatches();
  if (view === "fleet") refreshFleet();
  if (view === "trial") showTrial(m[1], m[2]);
  if (view === "run") resizeLiveCharts();
}

async function init() {
  $("#estop").addEventListener("click", emergencyStop);
  $("#estop-release").addEventListener("click", releaseEstop);
  $("#queue-resume").addEventListener("click", resumeQueue);
  $("#stop").addEventListener("click", stopLive);
  $("#inject-form").addEventListener("submit", injectLive);
  $("#trial-form").addEventListener("submit", submitTrial);
  $("#batch-form").addEventListener("submit", submitBatch);
  initFleet();
  $("#f-status").addEventListener("change", refreshTrials);
  $("#f-controller").addEventListener("change", refreshTrials);
  try { state.presets = await api("GET", "/api/presets"); } catch (e) { $("#run-msg").textContent = e.message; return; }
  initForm();
  fillSelect($("#f-controller"), [["", "any"]].concat(state.presets.controllers.map((c) => c.name)));
  renderBatchForm();
  makeLiveCharts();
  window.addEventListener("resize", resizeLiveCharts);
  window.addEventListener("hashchange", route);
  route();
  connectLive();
  refreshBoard();
  refreshTrials();
  setInterval(refreshBoard, 1000);
  // Progress and ETA move between trials too (another process may run a batch): poll while shown.
  setInterval(() => { if (!$("#view-batches").hidden) refreshBatches(); }, 1000);
  // The fleet: once to learn whether there is one (the nav link), then every 2 s while shown.
  refreshFleet();
  setInterval(() => { if (!$("#view-fleet").hidden) refreshFleet(); }, 2000);
  document.body.dataset.ready = "true";
}

init();
