// Where the embedded 3D view (viser) lives, as seen from this browser.
//
// The server reports the viser page it started (`config.scene_url`, e.g.
// http://127.0.0.1:8081/). When the console is opened from another machine, a loopback
// host in that URL would point at the wrong computer, so the page's own host is used
// with viser's port instead.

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
  if (LOOPBACK.has(url.hostname) && !LOOPBACK.has(here)) url.hostname = here;
  return url.toString();
}
