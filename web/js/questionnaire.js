// The questionnaire tablet: the open questionnaire, one scale per screen, big touch targets. The operator's
// token shows a bar above it to open (which holds the robot) and close it; the participant's token can only
// answer (docs/REPORT.md). The page asks the server every second whether a questionnaire is open.

import { api, readToken } from "./api.js";
import { $, h, setText } from "./dom.js";

const POLL_MS = 1000;
const page = { role: null, open: null, key: "", screen: 0, answers: {}, saving: false };
window.__questionnaire = page; // for the browser tests

function notify(text) {
  const toast = $("#toast");
  toast.textContent = text;
  toast.hidden = false;
  setTimeout(() => { toast.hidden = true; }, 6000);
}

function screens(q) {
  return q.instruments.flatMap((inst) => inst.scales.map((scale) => ({ inst, scale })));
}

function pointLabel(scale, value) {
  const a = scale.anchors;
  if (a.length === scale.points) return a[value - 1];
  if (a.length === 2 && value === 1) return a[0];
  if (a.length === 2 && value === scale.points) return a[1];
  return "";
}

function itemRow(scale, item, chosen, onPick) {
  const buttons = [];
  for (let v = 1; v <= scale.points; v++) {
    const label = item.left ? "" : pointLabel(scale, v);
    const b = h("button", { type: "button", role: "radio", "aria-checked": chosen === v ? "true" : "false",
      "aria-label": `${item.text || item.left + " to " + item.right}: ${v}${label ? " " + label : ""}`, dataset: { value: v } },
    String(v), label ? h("small", {}, label) : null);
    b.addEventListener("click", () => {
      for (const other of buttons) other.setAttribute("aria-checked", other === b ? "true" : "false");
      onPick(v);
    });
    buttons.push(b);
  }
  const points = h("div", { class: "q-points", role: "radiogroup" }, buttons);
  if (item.left) {
    return h("div", { class: "q-item", dataset: { item: item.id } },
      h("div", { class: "q-diff" }, h("span", { class: "end left" }, item.left), points, h("span", { class: "end right" }, item.right)));
  }
  return h("div", { class: "q-item", dataset: { item: item.id } }, h("div", { class: "text" }, item.text), points);
}

function render() {
  const main = $("#q-main");
  const q = page.open;
  if (!q || !q.open) {
    main.replaceChildren(h("div", { class: "q-card waiting", id: "q-waiting" }, h("h1", {}, "Thank you"),
      h("p", {}, "The experimenter will start the questionnaire on this tablet.")));
    return;
  }
  const all = screens(q);
  if (page.screen >= all.length) {
    main.replaceChildren(h("div", { class: "q-card waiting", id: "q-done" }, h("h1", {}, "All done – thank you!"),
      h("p", {}, "Please let the experimenter know you have finished.")));
    return;
  }
  const { inst, scale } = all[page.screen];
  const key = `${inst.id}/${scale.id}`;
  const chosen = page.answers[key] || (page.answers[key] = {});
  const error = h("div", { class: "q-error", role: "alert" });
  const next = h("button", { type: "button", class: "go", id: "q-next" }, page.screen === all.length - 1 ? "Finish" : "Next");
  const update = () => { next.disabled = page.saving || scale.items.some((i) => !chosen[i.id]); };
  const rows = scale.items.map((item) => itemRow(scale, item, chosen[item.id], (v) => {
    chosen[item.id] = v;
    update();
  }));
  const ends = !scale.items[0].left && scale.anchors.length === 2
    ? h("div", { class: "q-ends" }, h("span", {}, `1 = ${scale.anchors[0]}`), h("span", {}, `${scale.points} = ${scale.anchors[1]}`)) : null;
  next.addEventListener("click", async () => {
    page.saving = true;
    update();
    try {
      page.open = await api("POST", "/api/questionnaires/answers", { instrument: inst.id, scale: scale.id, values: chosen });
      page.screen += 1;
    } catch (err) {
      setText(error, `Not saved: ${err.detail || err.message}. Please tell the experimenter.`);
    } finally {
      page.saving = false;
    }
    if (!error.textContent) render();
    else update();
  });
  const back = h("button", { type: "button", id: "q-back" }, "Back");
  back.disabled = page.screen === 0;
  back.addEventListener("click", () => { page.screen -= 1; render(); });
  update();
  main.replaceChildren(h("div", { class: "q-card", dataset: { instrument: inst.id, scale: scale.id } },
    h("div", { class: "q-progress" }, `${inst.title} · page ${page.screen + 1} of ${all.length}`),
    h("h1", {}, scale.title), h("p", { class: "prompt" }, scale.prompt), ends, ...rows, error,
    h("div", { class: "q-nav" }, back, next)));
}

async function poll() {
  try {
    const q = await api("GET", "/api/questionnaires/current");
    const key = q.open ? `${q.session_id}|${q.stage}|${q.opened_at}` : "";
    if (key !== page.key) { // a new questionnaire (or none): start from its first unanswered screen
      page.key = key;
      page.answers = {};
      page.screen = q.open ? Math.max(0, screens(q).findIndex((s) => !q.answered.includes(`${s.inst.id}/${s.scale.id}`))) : 0;
      if (q.open && screens(q).every((s) => q.answered.includes(`${s.inst.id}/${s.scale.id}`))) page.screen = screens(q).length;
      page.open = q;
      render();
    }
    renderOperator(q);
  } catch (err) {
    notify(`server: ${err.detail || err.message}`);
  }
}

function renderOperator(q) {
  if (page.role !== "operator") return;
  setText($("#q-operator-status"), q && q.open
    ? `open for session ${q.session_id} (${q.participant_code || "?"}), stage ${q.stage}; ${q.answered.length} page(s) answered${q.held_robot ? `; robot ${q.held_robot} held` : ""}`
    : "no questionnaire open");
  $("#q-close").disabled = !(q && q.open);
}

async function setUpOperator() {
  $("#operator-bar").hidden = false;
  const sessions = (await api("GET", "/api/sessions?active=true")).sort((a, b) => b.started_at - a.started_at);
  $("#q-session").replaceChildren(...sessions.map((s) => h("option", { value: s.id }, `${s.id} · ${s.participant_code || "?"} · ${s.robot_id}`)));
  $("#q-open").addEventListener("click", async () => {
    const body = { session_id: Number($("#q-session").value) };
    if ($("#q-stage").value) body.stage = $("#q-stage").value;
    try {
      await api("POST", "/api/questionnaires/open", body);
      notify("Questionnaire open; the robot is held");
    } catch (err) {
      notify(`Not opened: ${err.detail || err.message}`);
    }
    poll();
  });
  $("#q-close").addEventListener("click", async () => {
    try {
      await api("POST", "/api/questionnaires/close", {});
      notify("Questionnaire closed; the robot stays held until you resume it");
    } catch (err) {
      notify(`Not closed: ${err.detail || err.message}`);
    }
    poll();
  });
}

async function start() {
  if (!readToken()) notify("No token: open the tablet's login URL the server printed (…/questionnaire.html?token=…)");
  try {
    page.role = (await api("GET", "/api/me")).role;
  } catch (err) {
    page.role = err.status === 403 ? "participant" : null; // the tablet's token opens only the questionnaire
  }
  if (page.role === "operator") await setUpOperator();
  await poll();
  setInterval(poll, POLL_MS);
}

start();
