// The observer page: the current episode on top, past ones below, every label one click.

import { LiveSocket, readToken } from "./api.js";
import { $, h, clock, setText } from "./dom.js";
import { createEpisodeCard } from "./observer/card.js";
import { renderPerson } from "./person.js";
import { annotationOf, applyMessage, createState, episodeKey, episodesOfSession, sessionTime } from "./state.js";

const MAX_PAST = 80;

const page = {
  state: createState(),
  socket: null,
  sessionId: null,
  cards: new Map(), // "sid:n" -> card
  wsStatus: "connecting",
  canLabel() {
    return page.state.role === "observer" || page.state.role === "operator";
  },
  session() {
    return page.sessionId == null ? null : page.state.sessions.get(page.sessionId) || null;
  },
  sessionTime() {
    return sessionTime(page.session(), page.socket.serverNow());
  },
};

function notify(text) {
  const toast = $("#toast");
  toast.textContent = text;
  toast.hidden = false;
  setTimeout(() => { toast.hidden = true; }, 6000);
}

function chooseSession() {
  const sessions = [...page.state.sessions.values()].filter((s) => s.ended_at == null).sort((a, b) => b.started_at - a.started_at);
  if (page.sessionId == null || !page.state.sessions.has(page.sessionId)) page.sessionId = sessions.length ? sessions[0].id : null;
  const select = $("#session-select");
  const ids = sessions.map((s) => String(s.id));
  if ([...select.options].map((o) => o.value).join() !== ids.join()) {
    select.replaceChildren(...sessions.map((s) => h("option", { value: s.id }, `${s.id} · ${s.participant_code || "?"} · ${s.robot_id}`)));
  }
  select.value = page.sessionId == null ? "" : String(page.sessionId);
}

function cardFor(episode) {
  const key = episodeKey(episode.session_id, episode.number);
  let card = page.cards.get(key);
  if (!card) {
    card = createEpisodeCard(page, episode.session_id, episode.number);
    page.cards.set(key, card);
  }
  card.update(episode, annotationOf(page.state, episode.session_id, episode.number));
  return card;
}

function render() {
  chooseSession();
  const session = page.session();
  setText($("#obs-participant"), session ? session.participant_code || "–" : "no active session");
  setText($("#obs-condition"), session ? session.condition : "–");
  setText($("#obs-stage"), session && session.current_stage ? session.current_stage.name : "–");
  const ws = $("#obs-ws");
  setText(ws, page.wsStatus === "open" ? "live" : page.wsStatus);
  ws.className = "pill " + (page.wsStatus === "open" ? "ok" : "bad");
  const role = $("#obs-role");
  setText(role, page.state.role ? `signed in as ${page.state.role}` : "–");
  role.className = "pill " + (page.canLabel() ? "ok" : "warn");
  if (!session) return;
  const episodes = episodesOfSession(page.state, session.id);
  const current = $("#current-episode");
  const past = $("#past-episodes");
  if (!episodes.length) return;
  const top = cardFor(episodes[0]);
  if (current.firstElementChild !== top.el) current.replaceChildren(top.el);
  const rest = episodes.slice(1, MAX_PAST + 1).map((e) => cardFor(e).el);
  // Re-append only when the order changed, so a note being typed keeps its focus.
  const same = rest.length === past.childElementCount && rest.every((el, i) => past.children[i] === el);
  if (!rest.length) {
    if (!past.querySelector("p.muted")) past.replaceChildren(h("p", { class: "muted" }, "none yet"));
  } else if (!same) past.replaceChildren(...rest);
}

function start() {
  if (!readToken()) notify("No token: open the observer login URL the server printed (…/observer.html?token=…)");
  page.socket = new LiveSocket({
    onMessage(message) {
      const kind = applyMessage(page.state, message);
      if (["snapshot", "episode", "annotation", "session", "robot"].includes(kind)) render();
    },
    onStatus(status) {
      page.wsStatus = status.state === "refused" ? "refused (token?)" : status.state;
      if (status.state === "refused") notify("The server refused this page's token or origin: use the observer login URL");
      render();
    },
  });
  $("#session-select").addEventListener("change", (event) => { page.sessionId = Number(event.target.value); render(); });
  renderPerson($("#person"), () => page.socket.drop()); // a new name: reconnect so the WebSocket carries it
  page.socket.connect();
  setInterval(() => setText($("#obs-clock"), page.session() ? clock(page.sessionTime()) : "–"), 250);
  window.__observer = page; // for the browser tests
}

start();
