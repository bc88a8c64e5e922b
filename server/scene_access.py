"""Who may open the 3D view's WebSocket: a per-start scene key and an Origin check, inside viser.

viser 1.1 serves its client page and its WebSocket on one port and checks
neither credentials nor Origin. A proxy in front of it would leave viser's own
port open on loopback, where any web page in the lab's browser can reach it, so
the check runs in viser's connection handler instead: `SceneGate.attach` adds a
connect callback (viser awaits it before it sends the client a single message)
that closes a connection without the key, or from a foreign Origin, at once.

The key is random per server start and grants nothing but this view; the
console gets it from the authenticated `/api/config` (`scene_url`,
`http://host:port/?key=...`) and puts it in the WebSocket URL it gives the
embedded viser client. Refusals use the console's own close codes (4401, 4403).
The page itself (viser's static client bundle) carries no data and stays open.
"""

from __future__ import annotations

import hmac
import logging
import secrets
from collections.abc import Iterable
from urllib.parse import parse_qs, urlsplit

log = logging.getLogger(__name__)
CLOSE_BAD_KEY, CLOSE_BAD_ORIGIN = 4401, 4403
LOOPBACK = ("127.0.0.1", "localhost")


def scene_origins(host: str, port: int, console_origins: Iterable[str] = ()) -> set[str]:
    """Origins a browser sends for the viser page itself: its own host names on its port, and the hosts of
    the console's allowed origins (a LAN address the lab configured) on the scene's port."""
    hosts = {host, *LOOPBACK} if host in LOOPBACK else {host}
    origins = {f"http://{h}:{port}" for h in hosts}
    for origin in console_origins:
        parts = urlsplit(origin)
        if parts.scheme in ("http", "https") and parts.hostname:
            name = f"[{parts.hostname}]" if ":" in parts.hostname else parts.hostname
            origins.add(f"{parts.scheme}://{name}:{port}")
    return origins


class SceneGate:
    """The key and the allowed Origins of one viser server; `refusal` is the rule, `attach` wires it in."""

    def __init__(self, origins: Iterable[str], key: str | None = None):
        self.key = key or secrets.token_urlsafe(24)
        self.origins = set(origins)

    def refusal(self, path: str, origin: str | None) -> tuple[int, str] | None:
        """None to let the connection in, else (close code, reason). Scripts may omit Origin; browsers never do."""
        if origin is not None and origin not in self.origins:
            return CLOSE_BAD_ORIGIN, f"origin {origin} not allowed"
        given = parse_qs(urlsplit(path).query).get("key", [""])[0]
        if not given or not hmac.compare_digest(given.encode(), self.key.encode()):
            return CLOSE_BAD_KEY, "missing or wrong scene key"
        return None

    def attach(self, viser_server) -> None:
        """Check every new connection of a `viser.ViserServer` before viser sends it anything."""
        infra = viser_server._websock_server  # viser's WebsockServer; on_client_connect is its public hook
        if not isinstance(getattr(infra, "_live_connections", None), dict):
            # Fail closed: a viser whose internals moved gets no view rather than an open one.
            raise RuntimeError("this viser version has no connection table: cannot guard the 3D view")

        async def check(client) -> None:
            connection = infra._live_connections.get(client.client_id)
            if connection is None or connection.request is None:
                return
            request = connection.request
            refused = self.refusal(request.path, request.headers.get("Origin"))
            if refused is not None:
                log.info("3D view: refused a connection (%s)", refused[1])
                await connection.close(*refused)

        infra.on_client_connect(check)
