// Talking to the server: the role token, this tab's client id, REST calls and the live WebSocket.
//
// The token arrives once in the login URL (`/?token=...`, as Jupyter does), is kept in
// sessionStorage for this tab and removed from the address bar so it does not end up in
// screenshots or bookmarks. REST calls send it as `Authorization: Bearer`, the WebSocket
// as the `token` query parameter (docs/API.md). The client id identifies this tab to the
// control lease; it survives a reload of the tab, so a reloaded console keeps its lease.
// The person's name (web/js/person.js) goes with every call: `X-Person`, URL-encoded.

import { personName } from "./person.js";

const TOKEN_KEY = "handover.token";
const CLIENT_KEY = "handover.client_id";

export function readToken() {
  const url = new URL(window.location.href);
  const fromUrl = url.searchParams.get("token");
  if (fromUrl) {
    sessionStorage.setItem(TOKEN_KEY, fromUrl);
    url.searchParams.delete("token");
    window.history.replaceState(null, "", url.pathname + url.search + url.hash);
  }
  return sessionStorage.getItem(TOKEN_KEY);
}

export function clientId() {
  let id = sessionStorage.getItem(CLIENT_KEY);
  if (!id) {
    const bytes = new Uint8Array(6);
    crypto.getRandomValues(bytes);
    id = "tab-" + Array.from(bytes, (b) => b.toString(16).padStart(2, "0")).join("");
    sessionStorage.setItem(CLIENT_KEY, id);
  }
  return id;
}

export class ApiError extends Error {
  constructor(status, detail) {
    super(`${status}: ${detail}`);
    this.status = status;
    this.detail = detail;
  }
}

function detailText(body) {
  if (!body || body.detail === undefined) return "";
  if (typeof body.detail === "string") return body.detail;
  // FastAPI validation errors: a list of {loc, msg}.
  if (Array.isArray(body.detail)) return body.detail.map((d) => `${(d.loc || []).join(".")}: ${d.msg}`).join("; ");
  return JSON.stringify(body.detail);
}

// The headers every REST call carries: this tab's client id, the person's name and the role token.
export function authHeaders() {
  const headers = { "X-Client-Id": clientId() };
  const person = personName();
  if (person) headers["X-Person"] = encodeURIComponent(person);
  const token = sessionStorage.getItem(TOKEN_KEY);
  if (token) headers["Authorization"] = `Bearer ${token}`;
  return headers;
}

// One REST call; resolves to the parsed JSON body, rejects with an ApiError naming the problem.
export async function api(method, path, body = undefined) {
  const headers = authHeaders();
  if (body !== undefined) headers["Content-Type"] = "application/json";
  let response;
  try {
    response = await fetch(path, {
      method,
      headers,
      body: body === undefined ? undefined : JSON.stringify(body),
      keepalive: method !== "GET",
    });
  } catch (err) {
    throw new ApiError(0, `server unreachable (${err.message})`);
  }
  const text = await response.text();
  let parsed = null;
  try {
    parsed = text ? JSON.parse(text) : null;
  } catch {
    parsed = { detail: text };
  }
  if (!response.ok) throw new ApiError(response.status, detailText(parsed) || response.statusText);
  return parsed;
}

// The live connection: reconnects with backoff, pings once a second for the round trip
// and the server clock offset, and hands every message to `onMessage`. The server sends a
// fresh `snapshot` after every (re)connect, so the page state recovers by itself.
const SILENT_MS = 2500;
const MAX_BACKOFF_MS = 1000; // a study cannot wait: recover within a second of the network coming back

export class LiveSocket {
  constructor({ onMessage, onStatus }) {
    this.onMessage = onMessage;
    this.onStatus = onStatus || (() => {});
    this.ws = null;
    this.backoff = 250;
    this.pingId = 0;
    this.rttMs = null;
    this.clockOffsetS = 0; // server clock - this browser's clock, seconds
    this.connected = false;
    this.closedByUser = false;
    this.reconnects = 0;
    this._pingTimer = null;
    this.lastReceivedAt = 0;
    // Back online: try now rather than after the back-off.
    window.addEventListener("online", () => { if (!this.connected && !this.closedByUser) this._reconnectNow(); });
  }

  url() {
    const scheme = window.location.protocol === "https:" ? "wss" : "ws";
    const params = new URLSearchParams({ client_id: clientId() });
    if (personName()) params.set("person", personName());
    const token = sessionStorage.getItem(TOKEN_KEY);
    if (token) params.set("token", token);
    return `${scheme}://${window.location.host}/ws?${params}`;
  }

  connect() {
    this.closedByUser = false;
    const ws = new WebSocket(this.url());
    this.ws = ws;
    this.onStatus({ state: "connecting" });
    ws.onopen = () => {
      if (this.ws !== ws) return ws.close(1000, "replaced"); // a newer attempt took over
      this.connected = true;
      this.backoff = 250;
      this.onStatus({ state: "open" });
      this.lastReceivedAt = Date.now();
      this._ping();
      clearInterval(this._pingTimer);
      this._pingTimer = setInterval(() => {
        // Pings are answered every second: silence past SILENT_MS is a dead network the socket has not
        // noticed yet; drop it, so the reconnect (and its snapshot) comes as soon as the network does.
        if (Date.now() - this.lastReceivedAt > SILENT_MS) this._abandon(ws);
        else this._ping();
      }, 1000);
    };
    ws.onmessage = (event) => {
      if (this.ws !== ws) return;
      this.lastReceivedAt = Date.now();
      let message;
      try {
        message = JSON.parse(event.data);
      } catch {
        return; // not JSON: nothing the page can use
      }
      if (message.type === "pong") this._pong(message);
      this.onMessage(message);
    };
    ws.onclose = (event) => {
      this.connected = false;
      clearInterval(this._pingTimer);
      if (this.ws !== ws) return;
      // 4401 bad token, 4403 origin refused: retrying cannot help.
      const fatal = event.code === 4401 || event.code === 4403;
      this.onStatus({ state: fatal ? "refused" : "closed", code: event.code, reason: event.reason });
      if (this.closedByUser || fatal) return;
      this.reconnects += 1;
      this._retry = setTimeout(() => this.connect(), this.backoff);
      this.backoff = Math.min(this.backoff * 2, MAX_BACKOFF_MS);
    };
  }

  // Give up on a silent socket at once (a close handshake cannot finish on a dead network) and retry.
  _abandon(ws) {
    clearInterval(this._pingTimer);
    ws.onclose = null;
    ws.onmessage = null;
    ws.close(4000, "silent");
    this.ws = null;
    this.connected = false;
    this.onStatus({ state: "closed", code: 4000, reason: "no data from the server" });
    this.reconnects += 1;
    this._retry = setTimeout(() => this.connect(), this.backoff);
    this.backoff = Math.min(this.backoff * 2, MAX_BACKOFF_MS);
  }

  _reconnectNow() {
    clearTimeout(this._retry);
    this.connect();
  }

  send(message) {
    if (!this.ws || this.ws.readyState !== WebSocket.OPEN) return false;
    this.ws.send(JSON.stringify(message));
    return true;
  }

  // Drop the connection as a network failure would (used by tests and the reconnect button).
  drop() {
    if (this.ws) this.ws.close(4000, "dropped by the page");
  }

  close() {
    this.closedByUser = true;
    if (this.ws) this.ws.close(1000, "page closed");
  }

  serverNow() {
    return Date.now() / 1000 + this.clockOffsetS;
  }

  _ping() {
    this.pingId += 1;
    this.send({ type: "ping", id: this.pingId, client_time: Date.now() / 1000 });
  }

  _pong(message) {
    const now = Date.now() / 1000;
    this.rttMs = (now - message.client_time) * 1000;
    // The server stamped the pong half a round trip ago (on average).
    const offset = message.server_time - (message.client_time + now) / 2;
    this.clockOffsetS = this.clockOffsetS === 0 ? offset : 0.8 * this.clockOffsetS + 0.2 * offset;
  }
}
