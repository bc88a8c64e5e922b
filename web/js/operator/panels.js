// Drawing the operator console from the state (web/js/state.js). Each function redraws
// one panel and writes only what changed, so calling them at the data rate is cheap.

import { $, clock, h, LABELS, pct, replaceChildren, setClass, setText, wallTime } from "../dom.js";
import { otpView, pendingProposal, proposalOutcome, sessionOfRobot } from "../state.js";

const OTPS = ["LEFT", "MIDDLE", "RIGHT"];
const CLASSIFIERS = [
  ["episode_start", "Episode start"],
  ["transfer_start", "Transfer start"],
  ["transfer_complete", "Transfer complete"],
  ["otp", "OTP"],
];
const NEGATIVE = new Set(["wait", "no", "negative", "stay", "none", "0"]);
export const PHASES = [
  "TO PARTICIPANT", "PARTICIPANT HANDOVER", "ROTATE TO OPERATOR", "TO OPERATOR", "OPERATOR HANDOVER", "ROTATE TO PARTICIPANT",
];
const phaseClass = (status) => "phase-" + (status ? status.replaceAll(" ", "_") : "NONE");
const STALE_PREDICTION_S = 2.0;
export const STALE_DATA_S = 1.0; // past this data age the page is not live: approve and manual commands are off

// How old the page's picture of the robot is (s): the newest robot state's age on the server clock, or the
// time since any message arrived (a dead network keeps a WebSocket "open" with nothing coming), whichever is
// older; Infinity without a connection or a robot state.
export function dataAgeS(ctx) {
  const robot = ctx.state.robots.get(ctx.robotId);
  if (ctx.wsStatus !== "open" || !robot || !robot.state) return Infinity;
  const stateAge = ctx.socket.serverNow() - robot.state.received_at;
  const quiet = (Date.now() - ctx.state.lastMessageAt) / 1000;
  return Math.max(0, stateAge, quiet);
}

export const isStale = (ctx) => dataAgeS(ctx) > STALE_DATA_S;

// "NOT LIVE" loudly, in the strip under the header (its place is kept, so nothing shifts).
export function renderStale(ctx) {
  const age = dataAgeS(ctx);
  const stale = age > STALE_DATA_S;
  const el = $("#stale");
  el.hidden = !stale;
  setClass(document.body, "stale", stale);
  if (!stale) return;
  const why = ctx.wsStatus !== "open" ? `connection ${ctx.wsStatus}` : Number.isFinite(age) ? `data ${age.toFixed(1)} s old` : "no robot data";
  setText(el, `NOT LIVE · ${why} · approve and manual commands are off until data flows again`);
}

// The newest refusal (server, robot or e-stop) near the controls, until dismissed or the next accepted action.
export function renderRefusal(ctx) {
  const r = ctx.refusal;
  const el = $("#refusal");
  setClass(el, "empty", !r); // its place is kept: nothing below moves when one appears
  if (!r) return setText($("#refusal-text"), "");
  setText($("#refusal-label"), r.notice ? "NOTICE" : "REFUSED");
  setText($("#refusal-text"), `${wallTime(r.at)} · ${r.text}`);
}

// A client id as the person behind it (the name given at login), else the id itself.
export function personOf(robot, clientId) {
  return (robot && robot.names && robot.names[clientId]) || clientId;
}

export function holdsLease(ctx, robot) {
  return Boolean(robot && robot.lease && robot.lease.holder === ctx.state.clientId);
}

export function renderHeader(ctx) {
  const { state, socket } = ctx;
  const robot = state.robots.get(ctx.robotId);
  const session = sessionOfRobot(state, ctx.robotId);
  setText($("#hdr-participant"), session ? session.participant_code || "–" : "no session");
  setText($("#hdr-condition"), session ? session.condition : "–");
  setText($("#hdr-stage"), session && session.current_stage ? session.current_stage.name : "–");
  for (const button of document.querySelectorAll("#mode-switch button")) {
    const on = robot && robot.mode === button.dataset.mode;
    button.setAttribute("aria-checked", on ? "true" : "false");
    button.disabled = !holdsLease(ctx, robot) || Boolean(robot.estop && robot.estop.latched); // latched means latched
  }
  // Auto mode acts only once the operator arms it (a recorded act), never by itself.
  const arm = $("#arm");
  arm.hidden = !robot || robot.mode !== "auto";
  setText(arm, robot && robot.armed ? "Armed · disarm" : "Arm auto");
  arm.className = "small" + (robot && robot.armed ? " armed" : "");
  arm.disabled = !holdsLease(ctx, robot) || Boolean(robot && robot.estop && robot.estop.latched);
  const recording = $("#h-recording");
  const behind = ctx.recordingBehindS || 0;
  recording.hidden = behind < 1;
  setText(recording, `recording behind by ${Math.round(behind)} s`);
  const alive = $("#h-robot");
  // "alive" only while data is fresh: an old liveliness token says nothing about the robot now.
  const stale = isStale(ctx);
  setText(alive, robot ? (!robot.alive ? "robot LOST" : stale ? "robot ?" : "robot alive") : "no robot");
  alive.className = "pill " + (robot && robot.alive && !stale ? "ok" : "bad");
  const age = $("#h-age");
  const st = robot && robot.state;
  if (st) {
    const ms = Math.max(0, dataAgeS(ctx) * 1000);
    setText(age, `age ${ms < 10000 ? Math.round(ms) + " ms" : "> 10 s"}`);
    age.className = "pill " + (ms < 300 ? "ok" : ms < 1000 ? "warn" : "bad");
  } else {
    setText(age, "age –");
    age.className = "pill";
  }
  const rtt = $("#h-rtt");
  setText(rtt, socket.rttMs === null ? "rtt –" : `rtt ${Math.round(socket.rttMs)} ms`);
  rtt.className = "pill " + (socket.rttMs === null ? "" : socket.rttMs < 100 ? "ok" : socket.rttMs < 500 ? "warn" : "bad");
  const ws = $("#h-ws");
  setText(ws, ctx.wsStatus !== "open" ? ctx.wsStatus : stale ? "NOT LIVE" : "live");
  ws.className = "pill " + (ctx.wsStatus === "open" && !stale ? "ok" : "bad");

  const holder = robot && robot.lease ? robot.lease.holder : null;
  const mine = holdsLease(ctx, robot);
  setText($("#lease-text"), mine ? "You have control" : holder ? `Watching · control: ${personOf(robot, holder)}` : "No one has control");
  $("#lease-text").className = mine ? "pill ok" : "pill warn";
  const take = $("#lease-take");
  take.hidden = mine || !robot || state.role !== "operator";
  setText(take, holder ? "Take over" : "Take control");
}

export function renderEstop(ctx) {
  const robot = ctx.state.robots.get(ctx.robotId);
  const estop = robot && robot.estop;
  const banner = $("#estop-banner");
  const latched = Boolean(estop && estop.latched);
  banner.hidden = !latched && !ctx.estopRequested && !ctx.estopFailed;
  if (banner.hidden) {
    $("#estop-confirm").hidden = true;
    $("#estop-reset").hidden = false;
    return;
  }
  const confirmed = latched && estop.robot_confirmed;
  setClass(banner, "pending", !confirmed && !ctx.estopFailed);
  let text;
  if (ctx.estopFailed && !latched) {
    text = `E-STOP DID NOT REACH THE SERVER (${ctx.estopFailed}): press again, or use the robot's own emergency stop`;
  } else if (confirmed) {
    const lag = estop.requested_at && estop.confirmed_at ? ` (${Math.round((estop.confirmed_at - estop.requested_at) * 1000)} ms)` : "";
    const by = estop.by ? ` · by ${personOf(robot, estop.by)}` : "";
    text = `E-STOPPED · robot confirmed at ${wallTime(estop.confirmed_at)}${lag}${by}`;
  } else if (latched) {
    text = "E-STOP SENT · waiting for the robot's acknowledgement…";
  } else {
    text = "E-STOP requested…";
  }
  setText($("#estop-text"), text);
  $("#estop-reset").disabled = !latched || !holdsLease(ctx, robot);
}

export function renderProposal(ctx) {
  const robot = ctx.state.robots.get(ctx.robotId);
  const pending = pendingProposal(ctx.state, ctx.robotId);
  const teleop = Boolean(robot && robot.mode === "teleop");
  // In teleop the operator commands; an old proposal's outcome would only distract.
  const proposal = teleop && !pending ? null : robot && robot.proposal;
  const card = $("#proposal-card");
  setClass(card, "pending", Boolean(pending));
  setClass(card, "auto", Boolean(pending && pending.mode === "auto"));
  if (proposal && proposal.id !== ctx.shownProposalId) {
    ctx.shownProposalId = proposal.id;
    ctx.selectedOtp = proposal.otp;
  }
  const idleText = teleop ? "Teleop: manual buttons" : "no proposal";
  setText($("#proposal-primitive"), proposal ? LABELS.primitive[proposal.primitive] || proposal.primitive : idleText);
  setText($("#proposal-point"), proposal ? LABELS.decisionPoint[proposal.decision_point] || proposal.decision_point : "");
  // After the decision the card shows what the robot was told (docs/UI.md "One OTP, one confidence").
  const outcome = proposalOutcome(ctx.state, proposal, proposal && ctx.approvedOtp.get(proposal.id));
  const otp = pending ? otpView(ctx.state, ctx.robotId) : null;
  const shownOtp = pending ? (otp && otp.source === "proposal" ? otp.otp : null) : outcome && outcome.otp;
  setText($("#proposal-otp"), shownOtp || "–");
  setText($("#proposal-confidence"), proposal ? pct(proposal.confidence) : "–");
  const timing = proposal ? CLASSIFIERS.find(([name]) => proposal.probabilities && name in proposal.probabilities && name !== "otp") : null;
  $("#proposal-confidence").title = timing ? `${timing[1]} "go" probability in the frame that made the proposal` : "";
  setText($("#proposal-status"), proposal ? (pending ? (pending.mode === "auto" ? "auto: executes unless vetoed" : "waiting for you") : outcome.status) : "–");
  card.dataset.proposalId = proposal ? proposal.id : "";
  card.dataset.status = proposal ? proposal.status : "";
  card.dataset.outcome = outcome ? outcome.status : "";
  renderCountdown(ctx, pending);

  const canAct = Boolean(pending) && holdsLease(ctx, robot) && !(robot.estop && robot.estop.latched) && !isStale(ctx);
  const otpMatters = Boolean(pending && pending.otp);
  for (const button of document.querySelectorAll("#otp-choice button")) {
    const otp = button.dataset.otp;
    button.disabled = !canAct || !otpMatters;
    button.setAttribute("aria-checked", otpMatters && ctx.selectedOtp === otp ? "true" : "false");
    setClass(button, "proposed", Boolean(proposal && proposal.otp === otp));
  }
  const approve = $("#approve");
  approve.disabled = !canAct;
  const changed = otpMatters && ctx.selectedOtp && ctx.selectedOtp !== pending.otp;
  approve.firstChild.textContent = changed ? `Approve as ${ctx.selectedOtp} ` : "Approve ";
  const reject = $("#reject");
  reject.disabled = !canAct;
  reject.firstChild.textContent = pending && pending.mode === "auto" ? "Veto " : "Reject ";
}

export function renderCountdown(ctx, pending) {
  const el = $("#proposal-countdown");
  if (!pending) return setText(el, "");
  const now = ctx.socket.serverNow();
  if (pending.mode === "auto" && pending.execute_at) {
    setText(el, `executes in ${Math.max(0, pending.execute_at - now).toFixed(1)} s`);
  } else if (pending.expires_at) {
    setText(el, `expires in ${Math.max(0, Math.ceil(pending.expires_at - now))} s`);
  } else setText(el, "");
}

export function renderRunning(ctx) {
  const robot = ctx.state.robots.get(ctx.robotId);
  const st = robot && robot.state;
  const running = Boolean(st && st.primitive);
  setText($("#run-primitive"), running ? LABELS.primitive[st.primitive] || st.primitive : "idle");
  $("#run-progress").style.width = `${Math.round((running ? st.progress : 0) * 100)}%`;
  setClass($("#run-progress").parentElement, "held", Boolean(st && st.held));
  setText($("#run-state"), !st ? "" : st.estopped ? "e-stopped" : st.held ? `held${st.hold_reason ? " (" + st.hold_reason.toLowerCase() + ")" : ""}` : running ? "moving" : "");
  const mine = holdsLease(ctx, robot);
  const latched = Boolean(robot && robot.estop && robot.estop.latched);
  $("#hold").disabled = !mine || latched || !running || st.held;
  $("#resume").disabled = !mine || latched || !running || !st.held;
  $("#reverse").disabled = !mine || latched || !running;
  $("#veto").disabled = !mine || latched || !robot || robot.mode !== "auto";
  const stale = isStale(ctx); // manual primitives act on where the robot and participant are now
  for (const button of document.querySelectorAll(".manual [data-primitive]")) button.disabled = !mine || latched || stale;
  for (const button of document.querySelectorAll("#manual-otp button")) {
    button.setAttribute("aria-checked", ctx.manualOtp === button.dataset.otp ? "true" : "false");
  }
}

function positiveIndex(classes) {
  const i = classes.findIndex((c) => !NEGATIVE.has(String(c).toLowerCase()));
  return i >= 0 ? i : classes.length - 1;
}

function bar(p, threshold) {
  const over = threshold !== undefined && p >= threshold;
  return h("div", { class: "bar" },
    h("div", { class: "fill" + (over ? " over" : ""), style: `width:${Math.round(Math.min(Math.max(p, 0), 1) * 100)}%` }),
    threshold === undefined ? null : h("div", { class: "threshold", style: `left:calc(${(threshold * 100).toFixed(1)}% - 1px)`, title: `threshold ${pct(threshold)}` }),
  );
}

export function renderClassifiers(ctx) {
  const entry = ctx.state.predictions.get(ctx.robotId);
  const now = ctx.socket.serverNow();
  const otp = otpView(ctx.state, ctx.robotId);
  const pending = pendingProposal(ctx.state, ctx.robotId);
  // The classifier that made the open proposal carries the proposal's confidence next to its live bar.
  const atProposal = (name) => (pending && name !== "otp" && pending.probabilities && name in pending.probabilities
    ? h("small", { class: "at-proposal", title: "its probability in the frame that made the proposal (the card's confidence)" }, `proposal ${pct(pending.confidence)}`)
    : null);
  const rows = CLASSIFIERS.map(([name, label]) => {
    const c = entry && entry.classifiers[name];
    const fresh = c && now - c.at < STALE_PREDICTION_S;
    if (!c) return h("div", { class: "bar-row idle", dataset: { classifier: name } }, h("span", { class: "bar-name" }, label), bar(0), h("span", { class: "bar-value" }, "–"));
    if (name === "otp") {
      const split = h("div", { class: "otp-split" }, c.classes.map((cls, i) =>
        h("div", {}, h("div", { class: "cls" }, `${cls} ${pct(c.probabilities[i])}`), bar(c.probabilities[i], c.thresholds[i]))));
      return h("div", { class: "bar-row" + (fresh ? "" : " idle"), dataset: { classifier: name } }, h("span", { class: "bar-name" }, label), split, h("span", { class: "bar-value" }, otp ? otp.otp : "–"));
    }
    const i = positiveIndex(c.classes);
    return h("div", { class: "bar-row" + (fresh ? "" : " idle"), dataset: { classifier: name } },
      h("span", { class: "bar-name" }, label, atProposal(name)), bar(c.probabilities[i], c.thresholds[i]), h("span", { class: "bar-value" }, pct(c.probabilities[i])));
  });
  replaceChildren($("#classifier-bars"), rows);
  setText($("#policy-note"), entry ? `${LABELS.decisionPoint[entry.decisionPoint] || "no decision point"} · ${entry.modelVersion || ""}` : "no predictions yet");
  const source = { proposal: "the proposal's", policy: "vote over the window", robot: "the robot's" };
  setText($("#otp-estimate"), otp ? `${otp.otp}${otp.p == null ? "" : " " + pct(otp.p)}` : "–");
  setText($("#otp-source"), otp ? `(${source[otp.source]})` : "");
}

const LABEL_PX_PER_CHAR = 8.5; // .75rem bold, with room to spare
let barWidth = 0;
let observed = false;
// The bar's width, kept by a ResizeObserver so the data-rate redraw never forces a layout.
function timelineWidth() {
  if (!observed) {
    observed = true;
    const bar = $("#timeline-bar");
    barWidth = bar.clientWidth;
    new ResizeObserver(() => { barWidth = bar.clientWidth; }).observe(bar);
  }
  return barWidth;
}

export function renderTimeline(ctx) {
  const track = ctx.state.phases.get(ctx.robotId);
  const robot = ctx.state.robots.get(ctx.robotId);
  // The server's numbering and session time (web/js/state.js trackPhase), as in the episode list.
  setText($("#timeline-episode"), track && track.episode != null ? track.episode : "–");
  const st = robot && robot.state;
  const at = track && track.episode != null ? ` · session ${clock(track.now)}` : "";
  setText($("#timeline-phase"), st ? `${st.status || "idle"}${st.primitive ? " · " + (LABELS.primitive[st.primitive] || st.primitive) : ""}${at}` : "");
  const items = track ? track.items : [];
  const ends = items.map((item, i) => (i + 1 < items.length ? items[i + 1].t : track.now));
  const durations = items.map((item, i) => Math.max(ends[i] - item.t, 0.05));
  const total = durations.reduce((a, b) => a + b, 0);
  const width = timelineWidth();
  const segs = items.map((item, i) => {
    const current = i === items.length - 1;
    const label = (item.status || "idle").toLowerCase();
    // A label only where it fits whole (the legend names every colour): never cut, never overlapping.
    const fits = (durations[i] / total) * width >= label.length * LABEL_PX_PER_CHAR + 14;
    return h("div", {
      class: `seg ${phaseClass(item.status)}${current ? " current" : ""}`,
      style: `flex:${durations[i].toFixed(2)} 1 0`,
      title: `${item.status || "idle"} ${durations[i].toFixed(1)} s`,
    }, fits ? label : "");
  });
  replaceChildren($("#timeline-bar"), segs);
  // The estimate above uses a typical glyph width; a wider font (another OS, a zoomed page) or the
  // padding of the newest, thinnest segment can still cut a label, so any that does not fit is dropped
  // (one layout read for the whole bar, after all writes).
  const cut = segs.filter((seg) => seg.textContent && seg.scrollWidth > seg.clientWidth);
  for (const seg of cut) seg.textContent = "";
  if (!$("#timeline-legend").childElementCount) {
    replaceChildren($("#timeline-legend"), PHASES.map((p) => h("span", {}, h("i", { class: phaseClass(p) }), p.toLowerCase())));
  }
}

export { OTPS };
