// The robot's cameras beside the 3D view: the newest JPEG of each camera, polled from
// `GET /api/robots/{id}/cameras/{name}.jpg` (docs/API.md), with its age. The age is the
// server's `X-Frame-Age` (server clock - the robot's capture stamp) plus the time since that
// answer, so it keeps growing when nothing new arrives: past FROZEN_S the frame gets a loud
// FROZEN overlay and a red frame, whatever the reason (bridge stopped, link lost, server gone).

import { authHeaders } from "../api.js";
import { $, h } from "../dom.js";

const FRAME_MS = 200; // a poll per camera at most this often (the sim sends 4 Hz)
const LIST_MS = 2000; // which cameras the robot has
const AGE_MS = 100; // how often the age text is redone
export const FROZEN_S = 1.0;
const BENCH_KEEP = 2000;

const nowS = () => (performance.timeOrigin + performance.now()) / 1000;

export function startCameras(ctx) {
  const panel = $("#cameras");
  const views = new Map(); // camera name -> {figure, img, age, overlay, seq, ageAt, answeredAt, url, busy}
  let robotId = null;
  ctx.camerasShown = []; // {camera, seq, stamp, shown_at, painted_at} per new frame: bench_camera_latency.py

  function clear() {
    for (const view of views.values()) if (view.url) URL.revokeObjectURL(view.url);
    views.clear();
    panel.replaceChildren();
    panel.hidden = true;
  }

  function viewOf(camera) {
    let view = views.get(camera);
    if (!view) {
      const img = h("img", { alt: `${camera} camera`, class: "camera-img" });
      const age = h("span", { class: "camera-age" }, "–");
      const overlay = h("div", { class: "camera-frozen", hidden: true, role: "status" }, "FROZEN");
      const figure = h("figure", { class: "camera", dataset: { camera } }, img, overlay,
        h("figcaption", {}, h("span", { class: "camera-name" }, camera), " ", age));
      view = { figure, img, age, overlay, seq: null, ageAt: null, answeredAt: null, url: null, busy: false };
      views.set(camera, view);
      panel.append(figure);
      panel.hidden = false;
    }
    return view;
  }

  async function list() {
    if (ctx.robotId !== robotId) { clear(); robotId = ctx.robotId; }
    if (robotId) {
      try {
        const response = await fetch(`/api/robots/${encodeURIComponent(robotId)}/cameras`, { headers: authHeaders() });
        if (response.ok) for (const cam of await response.json()) viewOf(cam.camera);
      } catch (err) { /* the server's own status pill says it is gone; the ages grow */ }
    }
    setTimeout(list, LIST_MS);
  }

  async function poll(camera, view) {
    if (view.busy || robotId === null) return;
    view.busy = true;
    try {
      const response = await fetch(`/api/robots/${encodeURIComponent(robotId)}/cameras/${camera}.jpg`, { headers: authHeaders() });
      if (!response.ok) return;
      const seq = response.headers.get("X-Frame-Seq");
      const stamp = Number(response.headers.get("X-Frame-Stamp"));
      const blob = await response.blob();
      view.ageAt = Number(response.headers.get("X-Frame-Age"));
      view.answeredAt = performance.now();
      if (seq !== view.seq || stamp !== view.stamp) {
        view.seq = seq;
        view.stamp = stamp;
        const url = URL.createObjectURL(blob);
        const record = { camera, seq: Number(seq), stamp, shown_at: null, painted_at: null };
        view.img.onload = () => {
          record.shown_at = nowS();
          requestAnimationFrame(() => { record.painted_at = nowS(); });
        };
        view.img.src = url;
        if (view.url) URL.revokeObjectURL(view.url);
        view.url = url;
        ctx.camerasShown.push(record);
        if (ctx.camerasShown.length > BENCH_KEEP) ctx.camerasShown.shift();
      }
    } catch (err) {
      // unreachable: the age keeps growing from the last answer
    } finally {
      view.busy = false;
    }
  }

  function showAges() {
    for (const view of views.values()) {
      if (view.answeredAt === null) continue;
      const age = view.ageAt + (performance.now() - view.answeredAt) / 1000;
      const frozen = age > FROZEN_S;
      view.age.textContent = age < 10 ? `${age.toFixed(1)} s` : `${Math.round(age)} s`;
      view.figure.classList.toggle("frozen", frozen);
      view.overlay.hidden = !frozen;
      if (frozen) view.overlay.textContent = `FROZEN ${view.age.textContent}`;
    }
  }

  clear();
  list();
  setInterval(() => { for (const [camera, view] of views) poll(camera, view); }, FRAME_MS);
  setInterval(showAges, AGE_MS);
}
