// The Model panel: the version the robot runs, switching to another registered one (hot swap),
// and retraining from the study record (a job on the server; its progress is polled here).

import { api } from "../api.js";
import { $, h, pct, setText } from "../dom.js";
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
  $("#retrain-line").hidden = !job;
  if (!job) return;
  $("#retrain-progress").style.width = `${Math.round(job.progress * 100)}%`;
  $("#retrain-bar").classList.toggle("failed", job.state === "failed");
  let status = `${job.state}: ${job.stage} (${pct(job.progress)})`;
  if (job.state === "done") status = `done: new version ${job.new_version} from ${job.sessions.length} session(s)`;
  if (job.state === "failed") status = `failed: ${job.error}`;
  setText($("#retrain-status"), status);
}

async function pollJob(ctx, render, notify, jobId) {
  while (true) {
    let job;
    try {
      job = await api("GET", `/api/models/retrain/${encodeURIComponent(jobId)}`);
    } catch (err) {
      notify(`Retraining status unavailable: ${err.detail || err.message}`, "error");
      return;
    }
    ctx.retrainJob = job;
    render();
    if (job.state === "done") {
      ctx.modelChoice = job.new_version; // offered in the select, not switched to by itself
      notify(`Retrained: ${job.new_version} (choose it and press Switch to use it)`, "info");
      await refreshModels(ctx, render);
      return;
    }
    if (job.state === "failed") {
      notify(`Retraining failed: ${job.error}`, "error");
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
  $("#retrain-start").addEventListener("click", async () => {
    try {
      // The parent is the version this robot runs (when it is a bundle: the scripted policy has none).
      const running = ctx.models.find((m) => m.version === currentVersion(ctx));
      const job = await api("POST", "/api/models/retrain", running && running.path ? { base: running.version } : {});
      ctx.retrainJob = job;
      render();
      pollJob(ctx, render, notify, job.job_id);
    } catch (err) {
      notify(`Retraining refused: ${err.detail || err.message}`, "error");
    }
  });
  // After a reload: show (and follow) a job that is still running.
  api("GET", "/api/models/retrain").then((jobs) => {
    const active = jobs.find((j) => j.state === "queued" || j.state === "running");
    if (active && !ctx.retrainJob) {
      ctx.retrainJob = active;
      pollJob(ctx, render, notify, active.job_id);
    }
  }).catch(() => {});
}
