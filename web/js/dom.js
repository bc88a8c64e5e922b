// Small DOM and formatting helpers shared by both pages (no framework: plain ES modules).

export const $ = (selector, root = document) => root.querySelector(selector);
export const $$ = (selector, root = document) => Array.from(root.querySelectorAll(selector));

// h("button", {class: "big", onclick: fn, dataset: {otp: "LEFT"}}, "text", childNode...)
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === undefined || value === null || value === false) continue;
    if (key === "class") el.className = value;
    else if (key === "dataset") Object.assign(el.dataset, value);
    else if (key === "style") el.style.cssText = value; // the CSSOM: the CSP forbids style attributes
    else if (key.startsWith("on")) el.addEventListener(key.slice(2), value);
    else if (value === true) el.setAttribute(key, "");
    else el.setAttribute(key, String(value));
  }
  for (const child of children.flat()) {
    if (child === null || child === undefined || child === false) continue;
    el.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return el;
}

// Write only on change: the pages redraw at the data rate and untouched nodes stay cheap.
export function setText(el, text) {
  const value = text === null || text === undefined ? "" : String(text);
  if (el && el.textContent !== value) el.textContent = value;
}

export function setClass(el, name, on) {
  if (el && el.classList.contains(name) !== Boolean(on)) el.classList.toggle(name, Boolean(on));
}

export function replaceChildren(el, children) {
  el.replaceChildren(...children.filter((c) => c !== null && c !== undefined));
}

export const pct = (p) => (p === null || p === undefined || Number.isNaN(p) ? "–" : `${Math.round(p * 100)}%`);

export function seconds(s, digits = 1) {
  return s === null || s === undefined ? "–" : `${Number(s).toFixed(digits)} s`;
}

// Session time as m:ss (or h:mm:ss past an hour).
export function clock(s) {
  if (s === null || s === undefined) return "–";
  const total = Math.max(0, Math.floor(s));
  const hh = Math.floor(total / 3600);
  const mm = Math.floor((total % 3600) / 60);
  const ss = String(total % 60).padStart(2, "0");
  return hh ? `${hh}:${String(mm).padStart(2, "0")}:${ss}` : `${mm}:${ss}`;
}

export function wallTime(epochS) {
  if (!epochS) return "–";
  return new Date(epochS * 1000).toLocaleTimeString([], { hour12: false });
}

export const LABELS = {
  quality: { GOOD: "Good", NEUTRAL: "Neutral", BAD: "Bad" },
  type: { "ROBOT TO HUMAN": "Robot → human", "HUMAN TO ROBOT": "Human → robot", BOTH: "Bidirectional" },
  errors: {
    timing_early: "Timing early",
    timing_late: "Timing late",
    wrong_location: "Wrong location",
    no_reaction: "Primitive could not react",
    other: "Other",
  },
  primitive: { APPROACH: "Approach", REACH: "Reach", RETRACT: "Retract", STORAGE_EXCHANGE: "Storage exchange" },
  decisionPoint: {
    START_EPISODE: "Start episode?",
    START_TRANSFER: "Start transfer?",
    TRANSFER_COMPLETE: "Transfer complete?",
  },
};

// A one-line text for an annotation, as shown in episode lists.
export function annotationSummary(annotation, { quality = true } = {}) {
  if (!annotation) return "not labelled";
  const parts = [];
  if (quality && annotation.quality) parts.push(LABELS.quality[annotation.quality] || annotation.quality);
  if (annotation.handover_type) parts.push(LABELS.type[annotation.handover_type] || annotation.handover_type);
  for (const e of annotation.errors || []) parts.push(LABELS.errors[e] || e);
  return parts.join(" · ") || "not labelled";
}
