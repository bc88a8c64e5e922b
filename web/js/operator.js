// The operator console: wires the live state to the panels, the buttons and the keys.

import { LiveSocket, readToken } from "./api.js";
import { $, h, LABELS, setText } from "./dom.js";
import { createActions } from "./operator/actions.js";
import { startCameras } from "./operator/cameras.js";
import { renderEpisodes, renderSession, wireSession } from "./operator/episodes.js";
import { wireKeys } from "./operator/keys.js";
import { renderModel, wireModel } from "./operator/model.js";
import {
  dataAgeS, holdsLease, isStale, personOf, renderClassifiers, renderCountdown, renderEstop, renderHeader, renderProposal,
  renderRefusal, renderRunning, renderStale, renderTimeline,
} from "./operator/panels.js";
import { applyMessage, createState, pendingProposal } from "./state.js";
import { renderPerson } from "./person.js";
import { sceneSrc, showStillUntilLive } from "./scene_link.js";

const URGENT = new Set(["snapshot", "robot", "proposal", "command", "decision"]);
const BENCH_KEEP = 2000;

const ctx = {
  state: createState(),
  socket: null,
  robotId: new URL(window.location.href).searchParams.get("robot"),
  wsStatus: "connecting",
  selectedOtp: null,
  manualOtp: "MIDDLE",
  shownProposalId: null,
  estopRequested: false, // pressed, not yet latched on the server
  estopFailed: null, // why the last press did not reach the server
  annotationRevisions: new Map(),
  approvedOtp: new Map(), // proposal id -> the OTP this page approved it with
  refusal: null, // {text, at}: the newest refusal, shown near the controls until dismissed or superseded
  leaseHolder: undefined, // the lease holder last seen, to say when another operator takes control
  // Live proposals -> on screen, for bench/bench_dom_latency.py and the browser tests.
  proposalsShown: [],
};

const nowS = () => (performance.timeOrigin + performance.now()) / 1000;

// Times one live proposal: created on the server, sent, received, in the DOM, painted.
function timeProposal(message, receivedAt) {
  const record = {
    id: message.proposal.id, created_at: message.proposal.created_at, sent_at: message.server_time,
    received_at: receivedAt, shown_at: nowS(), painted_at: null,
  };
  ctx.proposalsShown.push(record);
  if (ctx.proposalsShown.length > BENCH_KEEP) ctx.proposalsShown.shift();
  requestAnimationFrame(() => { record.painted_at = nowS(); });
}

let toastTimer = null;
function notify(text, kind = "info") {
  const toast = $("#toast");
  toast.textContent = text;
  toast.className = "toast " + (kind === "error" ? "" : "info");
  toast.hidden = false;
  clearTimeout(toastTimer);
  toastTimer = setTimeout(() => { toast.hidden = true; }, kind === "error" ? 6000 : 2500);
}

// A refusal stays on screen near the controls (not only a toast) until dismissed or the next accepted action.
// `refuse(null, before)` clears only a refusal older than `before` (s): the robot's refusal of the very
// command whose REST call just succeeded stays.
function refuse(text, before = Infinity, notice = false) {
  if (!text && (!ctx.refusal || ctx.refusal.at >= before)) return;
  ctx.refusal = text ? { text, at: nowS(), notice } : null;
  renderRefusal(ctx);
}

const actions = createActions(ctx, notify, refuse);

// The robot's own refusal of a command (the command view's ack_reason and ack_detail, docs/API.md).
function robotRefusal(command) {
  const name = LABELS.primitive[command.name] || command.name;
  const detail = [command.ack_reason, command.ack_detail].filter(Boolean).join(": ");
  refuse(`The robot refused ${name}${command.otp ? " → " + command.otp : ""}: ${detail || "no reason given"}`);
}

// Losing the lease to another console is said where the operator looks, not only in the header pill.
function noticeLease() {
  const robot = ctx.state.robots.get(ctx.robotId);
  const holder = robot && robot.lease ? robot.lease.holder : null;
  const before = ctx.leaseHolder;
  ctx.leaseHolder = holder;
  if (before === ctx.state.clientId && holder && holder !== ctx.state.clientId) {
    refuse(`${personOf(robot, holder)} took control: you are watching (Take over to get it back)`, Infinity, true);
  }
}

function chooseRobot() {
  const ids = [...ctx.state.robots.keys()].sort();
  if (!ctx.robotId || (!ctx.state.robots.has(ctx.robotId) && ids.length)) ctx.robotId = ids[0] || null;
  const select = $("#robot-select");
  const options = ids.map((id) => h("option", { value: id, selected: id === ctx.robotId }, id));
  if (select.options.length !== ids.length || [...select.options].some((o, i) => o.value !== ids[i])) select.replaceChildren(...options);
  select.value = ctx.robotId || "";
}

function renderAll() {
  chooseRobot();
  renderHeader(ctx);
  renderEstop(ctx);
  renderProposal(ctx);
  renderRunning(ctx);
  renderClassifiers(ctx);
  renderTimeline(ctx);
  renderEpisodes(ctx);
  renderSession(ctx);
  renderModel(ctx);
  renderStale(ctx);
  renderRefusal(ctx);
  const scene = $("#scene");
  const src = sceneSrc(ctx.state.config);
  if (src && scene.dataset.src !== src) {
    scene.dataset.src = src;
    showStillUntilLive(scene, $("#scene-static"), $("#scene-static-note"));
    scene.src = src;
  }
  setText($("#scene-note"), src ? "" : "3D view off on this server");
  if (!src && ctx.state.config) for (const el of [$("#scene-static"), $("#scene-static-note")]) if (el) el.hidden = true;
}

// Telemetry redraws once per animation frame; decisions (proposal, robot, e-stop) at once.
let frameQueued = false;
function scheduleRender() {
  if (frameQueued) return;
  frameQueued = true;
  requestAnimationFrame(() => { frameQueued = false; renderAll(); });
}

let leaseAsked = false;
function onMessage(message) {
  const receivedAt = nowS();
  const kind = applyMessage(ctx.state, message);
  if (kind === "snapshot") {
    if (ctx.state.role !== "operator") notify(`signed in as ${ctx.state.role}: watching only`, "info");
    maybeTakeFreeLease();
  }
  if (kind === "snapshot" || kind === "robot") {
    ctx.onRobotChanged();
    noticeLease();
  }
  if (kind === "command" && message.command.acked === false && message.command.robot_id === ctx.robotId) robotRefusal(message.command);
  if (URGENT.has(kind)) {
    const robot = ctx.state.robots.get(ctx.robotId);
    if (robot && robot.estop && robot.estop.latched) {
      ctx.estopRequested = false;
      ctx.estopFailed = null;
    }
    renderAll();
    if (kind === "proposal" && message.proposal.status === "pending") timeProposal(message, receivedAt);
  } else scheduleRender();
}

// The first operator to open the console gets a free lease; taking a held one is explicit.
function maybeTakeFreeLease() {
  chooseRobot();
  const robot = ctx.state.robots.get(ctx.robotId);
  if (leaseAsked || ctx.state.role !== "operator" || !robot || robot.lease.holder) return;
  leaseAsked = true;
  actions.takeLease(false);
}

function currentProposal() {
  return pendingProposal(ctx.state, ctx.robotId);
}

// Commands that act on where the robot and participant are now wait for fresh data (keys included).
function notStale(what) {
  if (!isStale(ctx)) return true;
  const age = dataAgeS(ctx);
  refuse(`${what} not sent: the page is not live (${Number.isFinite(age) ? "data " + age.toFixed(1) + " s old" : "no data"})`);
  return false;
}

const handlers = {
  async estop() {
    if (!ctx.robotId) return;
    ctx.estopRequested = true;
    ctx.estopFailed = null;
    renderEstop(ctx);
    const failure = await actions.estop();
    if (failure) {
      ctx.estopRequested = false;
      ctx.estopFailed = failure;
      notify(`E-STOP NOT SENT: ${failure}`, "error");
      refuse(`E-STOP NOT SENT: ${failure}`);
    }
    renderEstop(ctx);
  },
  approve() {
    const proposal = currentProposal();
    if (proposal && notStale("Approve")) actions.approve(proposal, ctx.selectedOtp);
  },
  reject() {
    const proposal = currentProposal();
    if (!proposal) return;
    if (proposal.mode === "auto") actions.veto();
    else actions.reject(proposal);
  },
  chooseOtp(otp) {
    ctx.manualOtp = otp;
    const proposal = currentProposal();
    if (proposal && proposal.otp) ctx.selectedOtp = otp;
    renderProposal(ctx);
    renderRunning(ctx);
  },
  control(control) {
    if (holdsLease(ctx, ctx.state.robots.get(ctx.robotId))) actions.control(control);
  },
  veto() {
    if (holdsLease(ctx, ctx.state.robots.get(ctx.robotId))) actions.veto();
  },
  manual(primitive) {
    if (holdsLease(ctx, ctx.state.robots.get(ctx.robotId)) && notStale(`Manual ${LABELS.primitive[primitive]}`)) {
      actions.manual(primitive, ctx.manualOtp);
    }
  },
};

function wireButtons() {
  $("#estop").addEventListener("click", handlers.estop);
  $("#refusal-dismiss").addEventListener("click", () => refuse(null));
  $("#approve").addEventListener("click", handlers.approve);
  $("#reject").addEventListener("click", handlers.reject);
  for (const b of document.querySelectorAll("#otp-choice button")) b.addEventListener("click", () => handlers.chooseOtp(b.dataset.otp));
  for (const b of document.querySelectorAll("#manual-otp button")) b.addEventListener("click", () => handlers.chooseOtp(b.dataset.otp));
  $("#hold").addEventListener("click", () => handlers.control("HOLD"));
  $("#resume").addEventListener("click", () => handlers.control("RESUME"));
  $("#reverse").addEventListener("click", () => handlers.control("REVERSE"));
  $("#veto").addEventListener("click", handlers.veto);
  for (const b of document.querySelectorAll(".manual [data-primitive]")) b.addEventListener("click", () => handlers.manual(b.dataset.primitive));
  for (const b of document.querySelectorAll("#mode-switch button")) b.addEventListener("click", () => actions.setMode(b.dataset.mode));
  $("#arm").addEventListener("click", () => {
    const robot = ctx.state.robots.get(ctx.robotId);
    actions.arm(!(robot && robot.armed));
  });
  $("#lease-take").addEventListener("click", () => {
    const robot = ctx.state.robots.get(ctx.robotId);
    actions.takeLease(Boolean(robot && robot.lease.holder));
  });
  $("#robot-select").addEventListener("change", (event) => { ctx.robotId = event.target.value; leaseAsked = false; maybeTakeFreeLease(); ctx.onRobotChanged(); renderAll(); });
  // Resetting the e-stop takes two deliberate clicks: "Reset e-stop…" then "Yes, reset".
  $("#estop-reset").addEventListener("click", () => { $("#estop-reset").hidden = true; $("#estop-confirm").hidden = false; });
  $("#estop-reset-cancel").addEventListener("click", () => { $("#estop-reset").hidden = false; $("#estop-confirm").hidden = true; });
  $("#estop-reset-confirm").addEventListener("click", async () => {
    $("#estop-confirm").hidden = true;
    $("#estop-reset").hidden = false;
    await actions.estopReset();
  });
  wireSession(ctx, actions);
  wireModel(ctx, notify);
  wireKeys(handlers);
  wireSceneFocus();
}

// Keys typed while the (cross-origin) 3D view has focus go to viser, not to the console.
// Turning the camera needs the view focused; once the pointer leaves it, focus comes back
// here so Enter, Esc and the e-stop key work again. Until then the header says so.
function wireSceneFocus() {
  const scene = $("#scene");
  const note = $("#keys-note");
  const paused = () => document.activeElement === scene;
  window.addEventListener("blur", () => setTimeout(() => { note.hidden = !paused(); }, 0));
  window.addEventListener("focus", () => { note.hidden = true; });
  // The pointer back over any part of the console (this document gets mouse events again).
  document.addEventListener("mousemove", () => {
    if (!paused()) return;
    scene.blur();
    $("#topbar").focus({ preventScroll: true });
    note.hidden = true;
  });
}

// How far the study record is behind (GET /api/health, no token): "recording behind by N s" in the header.
async function pollRecording() {
  try {
    const response = await fetch("/api/health");
    const health = await response.json();
    ctx.recordingBehindS = health.recording ? health.recording.behind_s : 0;
  } catch (err) {
    ctx.recordingBehindS = 0; // the live connection's own pill shows a lost server
  }
  renderHeader(ctx);
  setTimeout(pollRecording, 2000);
}

function start() {
  const token = readToken();
  if (!token) notify("No token: open the login URL the server printed (…/?token=…)", "error");
  ctx.socket = new LiveSocket({
    onMessage,
    onStatus: (status) => {
      ctx.wsStatus = status.state === "refused" ? "refused (token?)" : status.state;
      if (status.state === "refused") notify("The server refused this page's token or origin: use the login URL it printed", "error");
      renderHeader(ctx);
    },
  });
  wireButtons();
  pollRecording();
  startCameras(ctx);
  renderPerson($("#person"), () => ctx.socket.drop()); // a new name: reconnect so the WebSocket carries it
  ctx.socket.connect();
  // Ages and countdowns move even when no message arrives.
  // The page going stale (or live again) redraws the panels whose buttons depend on fresh data.
  let wasStale = null;
  setInterval(() => {
    renderHeader(ctx);
    renderStale(ctx);
    renderCountdown(ctx, currentProposal());
    renderSession(ctx);
    const stale = isStale(ctx);
    if (stale !== wasStale) {
      wasStale = stale;
      renderProposal(ctx);
      renderRunning(ctx);
    }
  }, 100);
  window.__console = ctx; // for the browser tests and benchmarks
}

start();
