// The observer page: the current episode on top, past ones below, every label one click. Any session can be
// picked, ended ones too (labelling after the session, from video); episodes without a label are counted
// and marked, and "Only unlabelled" hides the rest.

import { LiveSocket, readToken } from "./api.js";
import { $, h, clock, setText } from "./dom.js";
import { createEpisodeCard } from "./observer/card.js";
import { isLabelled, listSessions, loadSession, sessionLabel, unlabelled } from "./observer/sessions.js";
import { renderPerson } from "./person.js";
import { annotationOf, applyMessage, createState, episodeKey, episodesOfSession, sessionTime } from "./state.js";

const MAX_PAST = 80;

const page = {
  state: createState(),
  socket: null,
  sessionId: null,
  picked: false, // the observer chose a session: keep it, even after it ends
  known: [], // every session (REST), newest first
  onlyUnlabelled: false,
  cards: new Map(), // "sid:n" -> card
  wsStatus: "connecting",
  canLabel() {
    return page.state.role === "observer" || page.state.role === "operator";
  },
  session() {
    return page.sessionId == null ? null : page.state.sessions.get(page.sessionId) || null;
  },
  sessionTime() {
    const s = page.session();
    const t = sessionTime(s, page.socket.serverNow());
    return s && s.ended_at != null ? Math.min(t, s.ended_at - s.started_at) : t;
  },
};

function notify(text) {
  const toast = $("#toast");
  toast.textContent = text;
  toast.hidden = false;
  setTimeout(() => { toast.hidden = true; }, 6000);
}

async function refreshSessions() {
  try {
    page.known = await listSessions();
  } catch (err) {
    notify(`sessions unavailable: ${err.detail || err.message}`);
  }
  render();
}

async function pick(id, byHand) {
  page.sessionId = id;
  page.picked = page.picked || byHand;
  try {
    if (id != null) await loadSession(page.state, id);
  } catch (err) {
    notify(`session ${id}: ${err.detail || err.message}`);
  }
  render();
}

function chooseSession() {
  const live = [...page.state.sessions.values()].filter((s) => s.ended_at == null).sort((a, b) => b.started_at - a.started_at);
  const byId = new Map(page.known.map((s) => [s.id, s]));
  for (const s of page.state.sessions.values()) byId.set(s.id, s); // live updates win
  const sessions = [...byId.values()].sort((a, b) => (a.ended_at == null ? 0 : 1) - (b.ended_at == null ? 0 : 1) || b.started_at - a.started_at);
  if (!page.picked && (page.sessionId == null || !live.some((s) => s.id === page.sessionId))) {
    const next = live.length ? live[0].id : sessions.length ? sessions[0].id : null;
    if (next !== page.sessionId) {
      pick(next, false);
      return sessions;
    }
  }
  const select = $("#session-select");
  const texts = sessions.map((s) => `${s.id}|${sessionLabel(s)}`);
  if ([...select.options].map((o) => `${o.value}|${o.textContent}`).join() !== texts.join()) {
    select.replaceChildren(...sessions.map((s) => h("option", { value: s.id }, sessionLabel(s))));
  }
  select.value = page.sessionId == null ? "" : String(page.sessionId);
  return sessions;
}

function cardFor(episode) {
  const key = episodeKey(episode.session_id, episode.number);
  let card = page.cards.get(key);
  if (!card) {
    card = createEpisodeCard(page, episode.session_id, episode.number);
    page.cards.set(key, card);
  }
  card.update(episode, annotationOf(page.state, episode.session_id, episode.number));
  card.el.classList.toggle("unlabelled", !isLabelled(page.state, episode));
  return card;
}

function renderReview(session, episodes) {
  const missing = session ? unlabelled(page.state, session.id) : [];
  const count = $("#unlabelled-count");
  setText(count, !session ? "–" : missing.length ? `${missing.length} of ${episodes.length} episodes without a label: `
    + missing.slice().reverse().slice(0, 12).map((e) => e.number).join(", ") + (missing.length > 12 ? " …" : "")
    : `all ${episodes.length} episodes labelled`);
  count.className = "value " + (missing.length ? "warn" : "ok");
  $("#next-unlabelled").disabled = !missing.length;
  return missing;
}

function render() {
  const sessions = chooseSession();
  const session = page.session();
  setText($("#obs-participant"), session ? session.participant_code || "–" : sessions.length ? "–" : "no session yet");
  setText($("#obs-condition"), session ? session.condition : "–");
  setText($("#obs-stage"), session ? (session.ended_at != null ? "ended" : session.current_stage ? session.current_stage.name : "–") : "–");
  const ws = $("#obs-ws");
  setText(ws, page.wsStatus === "open" ? "live" : page.wsStatus);
  ws.className = "pill " + (page.wsStatus === "open" ? "ok" : "bad");
  const role = $("#obs-role");
  setText(role, page.state.role ? `signed in as ${page.state.role}` : "–");
  role.className = "pill " + (page.canLabel() ? "ok" : "warn");
  const episodes = session ? episodesOfSession(page.state, session.id) : [];
  renderReview(session, episodes);
  const current = $("#current-episode");
  const past = $("#past-episodes");
  const ended = session && session.ended_at != null;
  setText($("#current-title"), ended ? "Session ended · labelling from the record" : "Current episode");
  if (!session || !episodes.length) {
    current.replaceChildren(h("p", { class: "muted" }, session ? "no episodes in this session yet" : "waiting for a session…"));
    past.replaceChildren();
    return;
  }
  const shown = page.onlyUnlabelled ? episodes.filter((e) => !isLabelled(page.state, e)) : episodes;
  const top = ended ? null : cardFor(episodes[0]);
  if (top && current.firstElementChild !== top.el) current.replaceChildren(top.el);
  if (ended && !current.querySelector("p.ended")) {
    current.replaceChildren(h("p", { class: "muted ended" }, `${episodes.length} episodes recorded; every one can be labelled below`));
  }
  const rest = shown.filter((e) => !top || e.number !== episodes[0].number).slice(0, MAX_PAST).map((e) => cardFor(e).el);
  // Re-append only when the order changed, so a note being typed keeps its focus.
  const same = rest.length === past.childElementCount && rest.every((el, i) => past.children[i] === el);
  if (!rest.length) {
    if (!past.querySelector("p.muted")) past.replaceChildren(h("p", { class: "muted" }, page.onlyUnlabelled ? "every episode has a label" : "none yet"));
  } else if (!same) past.replaceChildren(...rest);
}

function nextUnlabelled() {
  const session = page.session();
  if (!session) return;
  const missing = unlabelled(page.state, session.id).reverse(); // oldest first
  if (!missing.length) return;
  const card = page.cards.get(episodeKey(session.id, missing[0].number));
  if (card) {
    card.el.scrollIntoView({ block: "center" });
    card.el.querySelector(".group.quality button").focus();
  }
}

function start() {
  if (!readToken()) notify("No token: open the observer login URL the server printed (…/observer.html?token=…)");
  page.socket = new LiveSocket({
    onMessage(message) {
      const kind = applyMessage(page.state, message);
      if (kind === "snapshot") {
        refreshSessions();
        const s = page.sessionId != null && !page.state.sessions.has(page.sessionId);
        if (s) pick(page.sessionId, false); // a snapshot holds live sessions only: load the chosen one again
      }
      if (kind === "session") refreshSessions();
      if (["snapshot", "episode", "annotation", "session", "robot"].includes(kind)) render();
    },
    onStatus(status) {
      page.wsStatus = status.state === "refused" ? "refused (token?)" : status.state;
      if (status.state === "refused") notify("The server refused this page's token or origin: use the observer login URL");
      render();
    },
  });
  $("#session-select").addEventListener("change", (event) => pick(Number(event.target.value), true));
  $("#only-unlabelled").addEventListener("change", (event) => { page.onlyUnlabelled = event.target.checked; render(); });
  $("#next-unlabelled").addEventListener("click", nextUnlabelled);
  renderPerson($("#person"), () => page.socket.drop()); // a new name: reconnect so the WebSocket carries it
  page.socket.connect();
  setInterval(() => setText($("#obs-clock"), page.session() ? clock(page.sessionTime()) : "–"), 250);
  window.__observer = page; // for the browser tests
}

start();
