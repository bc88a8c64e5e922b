// Where the embedded 3D view (viser) lives, as seen from this browser.
//
// The server reports the viser page it started with this start's scene key (`config.scene_url`,
// e.g. http://127.0.0.1:8081/?key=...). viser's WebSocket opens only with that key, so the key
// moves into the WebSocket URL the embedded client is given (`?websocket=ws://.../?key=...`,
// viser's own parameter). Two adjustments to the host:
// - opened from another machine, a loopback host in that URL would point at the wrong
//   computer, so the page's own host is used with viser's port;
// - on one machine, the view is embedded under the *other* loopback name (localhost for a
//   console at 127.0.0.1 and the other way round). That makes the iframe a different site,
//   so Chromium renders it in its own process: a slow (software) WebGL renderer can then
//   never stall the console's own buttons, the e-stop among them.

const LOOPBACK = new Set(["127.0.0.1", "localhost", "0.0.0.0", "::1", "[::1]"]);

export function sceneSrc(config) {
  if (!config || !config.scene_url) return null;
  let url;
  try {
    url = new URL(config.scene_url, window.location.href);
  } catch {
    return null;
  }
  const here = window.location.hostname;
  if (LOOPBACK.has(url.hostname)) {
    if (here === "127.0.0.1") url.hostname = "localhost";
    else if (here === "localhost") url.hostname = "127.0.0.1";
    else url.hostname = here;
  }
  const key = url.searchParams.get("key");
  url.search = "";
  if (key) {
    const socket = `${url.protocol === "https:" ? "wss" : "ws"}://${url.host}/?key=${encodeURIComponent(key)}`;
    url.searchParams.set("websocket", socket);
  }
  return url.toString();
}

// A still of the lab (web/img/lab_static.jpg: the live view of the default lab before any robot
// reports, made by `bench/bench_scene_first_frame.py --save-still`) covers the embedded view from the
// page's first paint (index.html) until the live view can have painted: the view's page loads its
// client, connects, receives the scene (the Fetch's 18 meshes) and compiles its shaders, which in
// software WebGL takes seconds during which the view would be a black box (docs/BENCHMARKS.md
// "3D view"). The console cannot see into the view's frame (another site), so the still goes
// `STILL_AFTER_LOAD_MS` after the frame's load event (connect -> first lit frame measured 2.9-3.7 s on
// the loaded 2-core test machine), or at once when the pointer enters the view to use it. With the
// 3D view off on the server the still is hidden.
export const STILL_AFTER_LOAD_MS = 4000;

export function showStillUntilLive(frame, still, note, afterLoadMs = STILL_AFTER_LOAD_MS) {
  if (!frame || !still) return;
  const hide = () => {
    still.hidden = true;
    if (note) note.hidden = true;
  };
  still.hidden = false;
  if (note) note.hidden = false;
  frame.addEventListener("load", () => setTimeout(hide, afterLoadMs), { once: true });
  frame.addEventListener("pointerenter", hide, { once: true });
}
