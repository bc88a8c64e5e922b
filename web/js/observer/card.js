// One episode's labels: quality, type, error categories and a note, each saved at once.
//
// A card is built once per episode and updated in place, so a note being typed survives
// the live updates around it. Every click posts an `AnnotationIn` with just that field;
// the server stores a new revision and broadcasts it, which the card then shows.

import { api } from "../api.js";
import { clock, h, LABELS, seconds, setClass, setText, wallTime } from "../dom.js";

const QUALITIES = ["GOOD", "NEUTRAL", "BAD"];
const TYPES = ["ROBOT TO HUMAN", "HUMAN TO ROBOT", "BOTH"];
const ERRORS = ["timing_early", "timing_late", "wrong_location", "no_reaction", "other"];

export function createEpisodeCard(page, sessionId, number) {
  let episode = null;
  let annotation = null;
  let noteStartedAt = null; // session time when the observer began this note
  const path = `/api/sessions/${sessionId}/episodes/${number}/annotations`;

  const title = h("span", { class: "title" }, `Episode ${number}`);
  const summary = h("span", { class: "muted" });
  const saveState = h("span", { class: "save-state" });
  const historyButton = h("button", { class: "small", type: "button" }, "History");
  const history = h("div", { class: "history", hidden: true });

  const choice = (group, value, label) => h("button", { type: "button", role: "radio", class: group === "quality" ? `q-${value}` : "", dataset: { [group]: value } }, label);
  const qualityButtons = QUALITIES.map((q) => choice("quality", q, LABELS.quality[q]));
  const typeButtons = TYPES.map((t) => choice("type", t, LABELS.type[t]));
  const errorButtons = ERRORS.map((e) => h("button", { type: "button", role: "checkbox", dataset: { error: e } }, LABELS.errors[e]));
  const noteBox = h("textarea", { placeholder: "Note (stamped with the session time when you start typing; Ctrl+Enter saves)", "aria-label": `note for episode ${number}` });
  const noteStamp = h("span", { class: "muted" });
  const noteSave = h("button", { type: "button" }, "Save note");

  const el = h("div", { class: "episode-card", dataset: { session: sessionId, episode: number } },
    h("div", { class: "episode-head" }, title, summary, saveState, historyButton),
    h("div", { class: "group quality" }, h("span", { class: "name" }, "Quality"), h("div", { class: "chips" }, qualityButtons)),
    h("div", { class: "group type" }, h("span", { class: "name" }, "Type"), h("div", { class: "chips" }, typeButtons)),
    h("div", { class: "group errors" }, h("span", { class: "name" }, "Errors"), h("div", { class: "chips" }, errorButtons)),
    h("div", { class: "group" }, h("span", { class: "name" }, "Notes"), h("div", {}, h("div", { class: "notes" }, noteBox, noteSave), noteStamp)),
    history);

  async function save(update, button) {
    if (!page.canLabel()) return;
    if (button) button.classList.add("saving");
    setText(saveState, "saving…");
    saveState.className = "save-state";
    try {
      const stored = await api("POST", path, update);
      accept(stored);
      setText(saveState, `saved · revision ${stored.revision} · ${wallTime(stored.created_at)}`);
      saveState.className = "save-state ok";
      if (!history.hidden) loadHistory();
      return stored;
    } catch (err) {
      setText(saveState, `not saved: ${err.detail || err.message}`);
      saveState.className = "save-state error";
      return null;
    } finally {
      if (button) button.classList.remove("saving");
    }
  }

  function accept(stored) {
    if (!annotation || stored.revision >= annotation.revision) annotation = stored;
    render();
  }

  for (const b of qualityButtons) b.addEventListener("click", () => save({ quality: b.dataset.quality }, b));
  for (const b of typeButtons) b.addEventListener("click", () => save({ handover_type: b.dataset.type }, b));
  for (const b of errorButtons) {
    b.addEventListener("click", () => {
      const errors = new Set(annotation ? annotation.errors : []);
      if (errors.has(b.dataset.error)) errors.delete(b.dataset.error);
      else errors.add(b.dataset.error);
      save({ errors: ERRORS.filter((e) => errors.has(e)) }, b);
    });
  }
  noteBox.addEventListener("input", () => {
    if (noteStartedAt === null) noteStartedAt = page.sessionTime();
    setText(noteStamp, `note at ${clock(noteStartedAt)} session time`);
  });
  async function saveNote() {
    const at = noteStartedAt === null ? page.sessionTime() : noteStartedAt;
    const stored = await save({ notes: noteBox.value, notes_time_s: Math.round(at * 10) / 10 }, noteSave);
    if (stored) noteStartedAt = null;
  }
  noteSave.addEventListener("click", saveNote);
  noteBox.addEventListener("keydown", (event) => {
    if (event.key === "Enter" && (event.ctrlKey || event.metaKey)) {
      event.preventDefault();
      saveNote();
    }
  });

  async function loadHistory() {
    try {
      const revisions = await api("GET", path);
      history.replaceChildren(...revisions.sort((a, b) => b.revision - a.revision).map((r) => h("div", {},
        `rev ${r.revision} · ${wallTime(r.created_at)} · ${r.person || r.author} · ${r.quality ? LABELS.quality[r.quality] : "–"} · ` +
        `${r.handover_type ? LABELS.type[r.handover_type] : "–"} · ${(r.errors || []).map((e) => LABELS.errors[e]).join(", ") || "no errors"}` +
        (r.notes ? ` · “${r.notes}”${r.notes_time_s != null ? " @" + clock(r.notes_time_s) : ""}` : ""))));
      if (!revisions.length) history.replaceChildren(h("div", {}, "no labels yet"));
    } catch (err) {
      history.replaceChildren(h("div", {}, `history unavailable: ${err.detail || err.message}`));
    }
  }
  historyButton.addEventListener("click", () => {
    history.hidden = !history.hidden;
    if (!history.hidden) loadHistory();
  });

  function render() {
    const a = annotation;
    for (const b of qualityButtons) b.setAttribute("aria-checked", a && a.quality === b.dataset.quality ? "true" : "false");
    for (const b of typeButtons) b.setAttribute("aria-checked", a && a.handover_type === b.dataset.type ? "true" : "false");
    for (const b of errorButtons) b.setAttribute("aria-checked", a && a.errors.includes(b.dataset.error) ? "true" : "false");
    const editable = page.canLabel();
    for (const b of [...qualityButtons, ...typeButtons, ...errorButtons, noteSave]) b.disabled = !editable;
    noteBox.disabled = !editable;
    // Show the stored note unless the observer is editing it right now.
    if (a && document.activeElement !== noteBox && noteStartedAt === null && noteBox.value !== a.notes) noteBox.value = a.notes;
    if (a && a.notes && noteStartedAt === null) setText(noteStamp, a.notes_time_s != null ? `note at ${clock(a.notes_time_s)} session time` : "");
    if (episode) {
      const running = episode.end_time_s == null;
      setText(title, `Episode ${number}${running ? " · running" : ""}`);
      setText(summary, [
        `start ${clock(episode.start_time_s)}`,
        episode.handover_type ? LABELS.type[episode.handover_type] || episode.handover_type : null,
        episode.otp ? `OTP ${episode.otp}` : null,
        episode.length_s != null ? `length ${seconds(episode.length_s)}` : null,
      ].filter(Boolean).join(" · "));
      setClass(el, "running", running);
    }
  }

  return {
    el,
    update(newEpisode, newAnnotation) {
      episode = newEpisode;
      if (newAnnotation && (!annotation || newAnnotation.revision >= annotation.revision)) annotation = newAnnotation;
      render();
    },
  };
}
