// The study report page: the tables of GET /api/report and the figures of /api/report/plots/{name}.png,
// the same numbers `handover-console report` writes (docs/REPORT.md). Any role's token may read it.

import { api, clientId, readToken } from "./api.js";
import { $, h, setText } from "./dom.js";

const page = { sessions: [], chosen: new Set(), report: null, urls: [] };
window.__report = page; // for the browser tests

function notify(text) {
  const toast = $("#toast");
  toast.textContent = text;
  toast.hidden = false;
  setTimeout(() => { toast.hidden = true; }, 6000);
}

function query() {
  return [...page.chosen].sort((a, b) => a - b).map((id) => `sessions=${id}`).join("&");
}

export function cell(value) {
  if (value === null || value === undefined) return "–";
  if (typeof value === "number") return Number.isInteger(value) ? String(value) : value.toPrecision(4).replace(/\.?0+$/, "");
  return String(value);
}

function csvOf(table) {
  const quote = (v) => (/[",\n]/.test(v) ? `"${v.replace(/"/g, '""')}"` : v);
  const lines = [table.columns.join(",")].concat(table.rows.map((r) => table.columns.map((c) => quote(r[c] == null ? "" : String(r[c]))).join(",")));
  return URL.createObjectURL(new Blob([lines.join("\n") + "\n"], { type: "text/csv" }));
}

function renderTables() {
  for (const url of page.urls) URL.revokeObjectURL(url);
  page.urls = [];
  const tables = page.report.tables.map((t) => {
    const url = csvOf(t);
    page.urls.push(url);
    const head = h("tr", {}, t.columns.map((c) => h("th", {}, c)));
    const rows = t.rows.length ? t.rows.map((r) => h("tr", {}, t.columns.map((c) => h("td", {}, cell(r[c])))))
      : [h("tr", {}, h("td", { colspan: t.columns.length }, "no data"))];
    return h("section", { class: "panel report-table", id: `table-${t.name}`, dataset: { table: t.name } },
      h("h2", {}, t.title, h("a", { href: url, download: `${t.name}.csv` }, `${t.name}.csv`)),
      h("table", {}, h("thead", {}, head), h("tbody", {}, rows)));
  });
  $("#r-tables").replaceChildren(...tables);
}

async function renderPlots() {
  const token = sessionStorage.getItem("handover.token");
  const q = query();
  const images = await Promise.all(page.report.plots.map(async (name) => {
    const response = await fetch(`/api/report/plots/${name}.png${q ? "?" + q : ""}`,
      { headers: { Authorization: `Bearer ${token}`, "X-Client-Id": clientId() } });
    if (!response.ok) throw new Error(`${name}: ${response.status}`);
    const url = URL.createObjectURL(await response.blob());
    page.urls.push(url);
    return h("img", { src: url, alt: name, dataset: { plot: name } });
  }));
  $("#r-plots").replaceChildren(...images);
}

function renderSessions() {
  $("#r-sessions").replaceChildren(...page.sessions.map((s) => {
    const box = h("input", { type: "checkbox", value: s.id, "aria-label": `session ${s.id}` });
    box.checked = page.chosen.has(s.id);
    box.addEventListener("change", () => {
      if (box.checked) page.chosen.add(s.id);
      else page.chosen.delete(s.id);
      load();
    });
    return h("label", {}, box, `${s.id} · ${s.participant_code || "?"} · ${s.condition}${s.ended_at == null ? " · live" : ""}`);
  }));
}

async function load() {
  const status = $("#r-status");
  setText(status, "computing…");
  status.className = "pill warn";
  setText($("#r-chosen"), page.chosen.size ? [...page.chosen].sort((a, b) => a - b).join(", ") : "all");
  try {
    page.sessions = await api("GET", "/api/sessions");
    renderSessions();
    const q = query();
    page.report = await api("GET", `/api/report${q ? "?" + q : ""}`);
    renderTables();
    await renderPlots();
    setText(status, `${page.report.sessions.length} session(s)`);
    status.className = "pill ok";
  } catch (err) {
    setText(status, "error");
    status.className = "pill bad";
    notify(`report unavailable: ${err.detail || err.message}`);
  }
}

if (!readToken()) notify("No token: open this page with ?token=… (any role's login token)");
$("#r-refresh").addEventListener("click", load);
load();
