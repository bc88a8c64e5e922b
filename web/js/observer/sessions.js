// Any session for the observer: live ones from the WebSocket, ended ones loaded over REST, so labelling
// goes on after "End session" (video review). Episodes without a quality label are counted and marked.

import { api } from "../api.js";
import { applyMessage, episodesOfSession, annotationOf } from "../state.js";

// Every session the server has, newest first (live ones before ended ones).
export async function listSessions() {
  const sessions = await api("GET", "/api/sessions");
  const live = (s) => (s.ended_at == null ? 1 : 0);
  return sessions.sort((a, b) => live(b) - live(a) || b.started_at - a.started_at);
}

// Load one session and its episodes (with their latest labels) into the page state, as messages would.
export async function loadSession(state, sessionId) {
  const [session, episodes] = await Promise.all([
    api("GET", `/api/sessions/${sessionId}`),
    api("GET", `/api/sessions/${sessionId}/episodes`),
  ]);
  applyMessage(state, { type: "session", session });
  for (const episode of episodes) applyMessage(state, { type: "episode", episode });
  return session;
}

export function isLabelled(state, episode) {
  const a = annotationOf(state, episode.session_id, episode.number);
  return Boolean(a && a.quality);
}

export function unlabelled(state, sessionId) {
  return episodesOfSession(state, sessionId).filter((e) => !isLabelled(state, e));
}

export function sessionLabel(s) {
  return `${s.id} · ${s.participant_code || "?"} · ${s.condition} · ${s.robot_id || "import"} · ${s.ended_at == null ? "live" : "ended"}`;
}
