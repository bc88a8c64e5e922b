// The name of the person at this browser: asked once, kept in localStorage (every tab of the browser shares
// it), sent with every request (`X-Person`, the WebSocket's `person`) and recorded with their decisions,
// labels, leases and e-stops (docs/API.md). The header shows it with a way to change it.

import { h, replaceChildren } from "./dom.js";

const PERSON_KEY = "handover.person";
const MAX_NAME = 64;

export function personName() {
  return (localStorage.getItem(PERSON_KEY) || "").trim();
}

export function setPersonName(name) {
  const clean = name.replace(/\s+/g, " ").trim().slice(0, MAX_NAME);
  if (clean) localStorage.setItem(PERSON_KEY, clean);
  return clean;
}

// "Name: [....] Save" until a name is given, then "You: Ada · change". `onChange` runs after a new name.
export function renderPerson(container, onChange) {
  const name = personName();
  if (name) {
    const change = h("button", { class: "small link", id: "person-change", type: "button" }, "change");
    change.addEventListener("click", () => {
      localStorage.removeItem(PERSON_KEY);
      renderPerson(container, onChange);
    });
    replaceChildren(container, [h("span", { class: "pill ok", id: "person-name", title: "recorded with what you do" }, `You: ${name}`), change]);
    return;
  }
  const input = h("input", { id: "person-input", type: "text", maxlength: String(MAX_NAME), placeholder: "your name", "aria-label": "your name", autocomplete: "name" });
  const form = h("form", { class: "person-form", id: "person-form" }, h("span", { class: "pill warn" }, "Who are you?"), input,
    h("button", { class: "small", type: "submit" }, "Save"));
  form.addEventListener("submit", (event) => {
    event.preventDefault();
    if (!setPersonName(input.value)) return;
    renderPerson(container, onChange);
    onChange();
  });
  replaceChildren(container, [form]);
}
