// The episode list (with the observer's labels as they arrive) and the session setup panel.

import { $, annotationSummary, clock, h, replaceChildren, seconds, setText } from "../dom.js";
import { annotationOf, episodesOfSession, sessionOfRobot, sessionTime } from "../state.js";

const MAX_ROWS = 60;
const TASK_STAGES = ["Preparation", "Assembly", "Painting"];

// The task stage after the last one begun (a questionnaire pause sits between tasks).
export function nextStage(session) {
  const tasks = (session ? session.stages : []).filter((s) => s.kind === "task" && TASK_STAGES.includes(s.name));
  if (!tasks.length) return TASK_STAGES[0];
  const i = TASK_STAGES.indexOf(tasks[tasks.length - 1].name);
  return i + 1 < TASK_STAGES.length ? TASK_STAGES[i + 1] : null;
}

export function renderEpisodes(ctx) {
  const session = sessionOfRobot(ctx.state, ctx.robotId);
  const body = $("#episode-rows");
  if (!session) {
    replaceChildren(body, [h("tr", {}, h("td", { colspan: 8, class: "muted" }, "no active session"))]);
    setText($("#episodes-note"), "");
    return;
  }
  const episodes = episodesOfSession(ctx.state, session.id);
  const labelled = episodes.filter((e) => annotationOf(ctx.state, session.id, e.number)).length;
  setText($("#episodes-note"), `${episodes.length} · ${labelled} labelled`);
  const seen = ctx.annotationRevisions;
  const rows = episodes.slice(0, MAX_ROWS).map((episode) => {
    const annotation = annotationOf(ctx.state, session.id, episode.number);
    const key = `${session.id}:${episode.number}`;
    const revision = annotation ? annotation.revision : 0;
    const fresh = seen.has(key) && seen.get(key) !== revision;
    seen.set(key, revision);
    const label = h("td", { class: "observer" },
      annotation && annotation.quality ? h("span", { class: `badge ${annotation.quality}` }, annotation.quality) : null,
      " ", annotation && annotation.quality ? annotationSummary(annotation, { quality: false }) : annotationSummary(annotation),
      annotation && annotation.notes ? h("div", { class: "muted" }, `“${annotation.notes}”`) : null,
      annotation && annotation.person ? h("span", { class: "muted by" }, ` · ${annotation.person}`) : null);
    const type = episode.handover_type || (annotation && annotation.handover_type);
    return h("tr", { class: (episode.end_time_s == null ? "running" : "") + (fresh ? " fresh" : ""), dataset: { episode: episode.number } },
      h("td", {}, episode.number),
      h("td", {}, type || (episode.end_time_s == null ? "running" : "–")),
      h("td", {}, episode.otp || "–"),
      h("td", { class: "mode" }, episode.modes || episode.mode || "–"),
      h("td", {}, seconds(episode.length_s)),
      h("td", {}, seconds(episode.pause_work_s)),
      h("td", {}, seconds(episode.pause_storage_s)),
      label);
  });
  replaceChildren(body, rows.length ? rows : [h("tr", {}, h("td", { colspan: 8, class: "muted" }, "no episodes yet"))]);
}

export function renderSession(ctx) {
  const session = sessionOfRobot(ctx.state, ctx.robotId);
  // Session changes need the robot's lease, like commands (a watching operator cannot end the session).
  const robot = ctx.state.robots.get(ctx.robotId);
  const operator = ctx.state.role === "operator" && Boolean(robot && robot.lease && robot.lease.holder === ctx.state.clientId);
  // Without a participant the server records into an automatic session: offer to start a real one.
  const automatic = Boolean(session) && !session.participant_code;
  $("#session-form").hidden = (Boolean(session) && !automatic) || !operator;
  $("#session-live").hidden = !session;
  if (!session) return;
  const stage = session.current_stage;
  const who = automatic ? "automatic session (no participant)" : session.participant_code;
  setText($("#session-title"), `${who} · ${session.condition} · ${stage ? stage.name : "no stage yet"}`);
  setText($("#session-clock"), `session ${clock(sessionTime(session, ctx.socket.serverNow()))}`);
  for (const button of document.querySelectorAll("#stage-buttons [data-stage]")) {
    button.setAttribute("aria-checked", stage && stage.name === button.dataset.stage ? "true" : "false");
    button.disabled = !operator;
  }
  $("#session-end").disabled = !operator;
  const next = nextStage(session);
  const nextButton = $("#stage-next");
  setText(nextButton, next ? `Next: ${next}` : "Last stage");
  nextButton.disabled = !operator || !next;
}

const CONFIRM_S = 10;

// Session form and stage buttons; "End session" asks once more on the button itself.
export function wireSession(ctx, actions) {
  $("#session-form").addEventListener("submit", (event) => {
    event.preventDefault();
    const code = $("#participant-code").value.trim();
    if (!code) return;
    actions.startSession(code, $("#condition").value);
  });
  for (const button of document.querySelectorAll("#stage-buttons [data-stage]")) {
    button.addEventListener("click", () => {
      const session = sessionOfRobot(ctx.state, ctx.robotId);
      if (session) actions.setStage(session.id, button.dataset.stage);
    });
  }
  $("#stage-next").addEventListener("click", () => {
    const session = sessionOfRobot(ctx.state, ctx.robotId);
    const next = nextStage(session);
    if (session && next) actions.setStage(session.id, next);
  });
  const end = $("#session-end");
  // The confirmation stays armed for CONFIRM_S (with a countdown on the button), then reverts.
  let armedUntil = 0;
  let timer = null;
  const disarm = () => {
    armedUntil = 0;
    clearInterval(timer);
    end.classList.remove("armed");
    end.textContent = "End session…";
  };
  end.addEventListener("click", () => {
    const session = sessionOfRobot(ctx.state, ctx.robotId);
    if (!session) return;
    if (Date.now() < armedUntil) {
      disarm();
      actions.endSession(session.id);
      return;
    }
    armedUntil = Date.now() + CONFIRM_S * 1000;
    end.classList.add("armed");
    const tick = () => {
      const left = Math.ceil((armedUntil - Date.now()) / 1000);
      if (left <= 0) disarm();
      else end.textContent = `Click again to end (${left} s)`;
    };
    tick();
    clearInterval(timer);
    timer = setInterval(tick, 250);
  });
}
