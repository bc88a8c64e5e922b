// The Model panel: the version the robot runs, switching to another registered one (hot swap),
// retraining from the study record and personalising for the active session's participant (jobs on the
// server, one at a time; their progress is polled here). A job never switches the model by itself.

import { api } from "../api.js";
import { $, h, pct, setText } from "../dom.js";
import { sessionOfRobot } from "../state.js";
import { holdsLease } from "./panels.js";

const POLL_MS = 500;

function shortVersion(version) {
  return version || "–";
}

function optionText(model) {
  const parts = [model.version];
  if (model.participant) parts.push(`for ${model.participant}`);
  if (model.sessions.length) parts.push(`${model.sessions.length} session${model.sessions.length === 1 ? "" : "s"}`);
  if (model.parent) parts.push(`← ${model.parent}`);
  if (model.default) parts.push("default");
  return parts.join(" · ");
}

// The registered versions, newest first; fetched at start, after a swap and after a retraining job.
async function refreshModels(ctx, render) {
  try {
    ctx.models = (await api("GET", "/api/models")).reverse();
  } catch (err) {
    ctx.modelsError = err.detail || err.message;
  }
  render();
}

// The proposal floor in force (GET .../policy): per timing classifier, the setting's or the model's own.
async function refreshFloor(ctx, render) {
  try {
    ctx.policyView = await api("GET", `/api/robots/${encodeURIComponent(ctx.robotId)}/policy`);
  } catch (err) {
    ctx.policyView = null;
  }
  render();
}

function floorText(view) {
  if (!view) return "–";
  const from = { setting: "setting", bundle: "the model's", none: "none recorded" }[view.proposal_floor_from];
  const parts = Object.entries(view.proposal_floor).map(([name, p]) => `${name.replace("_", " ")} ${p.toFixed(2)}`);
  return `${parts.join(" · ")} (${from})`;
}

function currentVersion(ctx) {
  const robot = ctx.state.robots.get(ctx.robotId);
  return (robot && robot.model_version) || (ctx.state.config && ctx.state.config.model_version) || null;
}

export function renderModel(ctx) {
  const robot = ctx.state.robots.get(ctx.robotId);
  const current = currentVersion(ctx);
  setText($("#model-current"), shortVersion(current));
  setText($("#model-version"), shortVersion(current));
  if (current && ctx.floorVersion !== current) {  // a swap brings the new model's floor
    ctx.floorVersion = current;
    refreshFloor(ctx, () => renderModel(ctx));
  }
  setText($("#model-floor"), floorText(ctx.policyView));
  const select = $("#model-select");
  const versions = ctx.models.map((m) => m.version);
  if (select.options.length !== versions.length || [...select.options].some((o, i) => o.value !== versions[i])) {
    const keep = select.value;
    select.replaceChildren(...ctx.models.map((m) => h("option", { value: m.version }, optionText(m))));
    select.value = versions.includes(ctx.modelChoice) ? ctx.modelChoice : versions.includes(keep) ? keep : current || "";
  }
  for (const option of select.options) setText(option, optionText(ctx.models[option.index]) + (option.value === current ? " · running" : ""));
  const operator = ctx.state.role === "operator";
  const leased = holdsLease(ctx, robot);
  const switchButton = $("#model-switch");
  switchButton.disabled = !(operator && leased && select.value && select.value !== current) || ctx.switchingModel;
  switchButton.title = !operator ? "needs the operator role" : !leased ? "take control of the robot first" : "";
  setText($("#model-note"), ctx.modelsError ? `list unavailable: ${ctx.modelsError}` : `${versions.length} registered`);
  const job = ctx.retrainJob;
  const running = Boolean(job) && (job.state === "queued" || job.state === "running");
  $("#retrain-start").disabled = !operator || running;
  // Personalise for the participant in front of the robot (the active session's; none in an automatic one).
  const session = sessionOfRobot(ctx.state, ctx.robotId);
  const participant = session ? session.participant_code : null;
  const personalise = $("#personalise-start");
  personalise.hidden = !participant;
  personalise.dataset.participant = participant || "";
  setText(personalise, `Personalise for ${participant || "–"}`);
  personalise.disabled = !operator || running || !participant || !(current && ctx.models.some((m) => m.version === current && m.path));
  personalise.title = !operator ? "needs the operator role" : "";
  $("#retrain-line").hidden = !job;
  if (!job) return;
  $("#retrain-progress").style.width = `${Math.round(job.progress * 100)}%`;
  $("#retrain-bar").classList.toggle("failed", job.state === "failed");
  let status = `${job.state}: ${job.stage} (${pct(job.progress)})`;
  const forWhom = job.participant ? ` for ${job.participant}` : "";
  if (job.state === "done") status = `done: new version ${job.new_version}${forWhom} from ${job.sessions.length} session(s)`;
  if (job.state === "failed") status = `failed: ${job.error}`;
  setText($("#retrain-status"), status);
}

async function pollJob(ctx, render, notify, jobId) {
  const what = () => (ctx.retrainJob && ctx.retrainJob.kind === "personalise" ? "Personalisation" : "Retraining");
  while (true) {
    let job;
    try {
      job = await api("GET", `/api/models/retrain/${encodeURIComponent(jobId)}`);
    } catch (err) {
      notify(`${what()} status unavailable: ${err.detail || err.message}`, "error");
      return;
    }
    ctx.retrainJob = job;
    render();
    if (job.state === "done") {
      ctx.modelChoice = job.new_version; // offered in the select, not switched to by itself
      const done = job.kind === "personalise" ? `Personalised for ${job.participant}` : "Retrained";
      notify(`${done}: ${job.new_version} (choose it and press Switch to use it)`, "info");
      await refreshModels(ctx, render);
      return;
    }
    if (job.state === "failed") {
      notify(`${what()} failed: ${job.error}`, "error");
      return;
    }
    await new Promise((resolve) => setTimeout(resolve, POLL_MS));
  }
}

export function wireModel(ctx, notify) {
  ctx.models = [];
  ctx.modelChoice = null;
  ctx.retrainJob = null;
  ctx.switchingModel = false;
  const render = () => renderModel(ctx);
  let lastVersion = null;
  // A robot message with another version (a swap from any console): the list's "running" marks change.
  ctx.onRobotChanged = () => {
    const version = currentVersion(ctx);
    if (version !== lastVersion) {
      lastVersion = version;
      refreshModels(ctx, render);
    }
  };
  $("#model-select").addEventListener("change", (event) => { ctx.modelChoice = event.target.value; render(); });
  // Another console may have registered a version (its retraining job): look again when the list is used.
  $("#model-select").addEventListener("focus", () => refreshModels(ctx, render));
  $("#model-switch").addEventListener("click", async () => {
    const version = $("#model-select").value;
    if (!version || !ctx.robotId) return;
    ctx.switchingModel = true;
    render();
    try {
      await api("PUT", `/api/robots/${encodeURIComponent(ctx.robotId)}/model`, { version });
      notify(`Model: ${version}`, "info");
    } catch (err) {
      notify(`Model switch refused: ${err.detail || err.message}`, "error");
    } finally {
      ctx.switchingModel = false;
      render();
    }
  });
  // Both jobs adapt the version this robot runs (when it is a bundle: the scripted policy has none).
  const startJob = async (what, path, body) => {
    try {
      const running = ctx.models.find((m) => m.version === currentVersion(ctx));
      const job = await api("POST", path, running && running.path ? { ...body, base: running.version } : body);
      ctx.retrainJob = job;
      render();
      pollJob(ctx, render, notify, job.job_id);
    } catch (err) {
      notify(`${what} refused: ${err.detail || err.message}`, "error");
    }
  };
  $("#retrain-start").addEventListener("click", () => startJob("Retraining", "/api/models/retrain", {}));
  $("#personalise-start").addEventListener("click", (event) =>
    startJob("Personalisation", "/api/models/personalise", { participant: event.currentTarget.dataset.participant }));
  // After a reload: show (and follow) a job that is still running.
  api("GET", "/api/models/retrain").then((jobs) => {
    const active = jobs.find((j) => j.state === "queued" || j.state === "running");
    if (active && !ctx.retrainJob) {
      ctx.retrainJob = active;
      pollJob(ctx, render, notify, active.job_id);
    }
  }).catch(() => {});
}
