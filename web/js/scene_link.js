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
