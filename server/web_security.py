"""The web surface's defences: security headers on every HTTP response, and secrets kept out of log lines.

`SecurityHeaders` is plain ASGI middleware (no body buffering, WebSockets pass
untouched). The Content-Security-Policy allows only the server's own scripts,
styles and connections, the 3D view's port as the one frame source, and no
framing of our pages by anyone (`frame-ancestors 'none'`). Pages never carry
inline scripts or style attributes (web/js sets styles through the CSSOM).

`RedactSecrets` is a logging filter for every handler the server logs through
(uvicorn's and the root logger's): a `token=`/`key=` query value or a bearer
token in any record becomes `[redacted]`, so uvicorn's per-WebSocket line
(`"WebSocket /ws?token=..." [accepted]`) and any library's debug output are
safe to keep. Login URLs are printed once to stdout at start-up, not logged.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable
from functools import lru_cache

SECRET_IN_TEXT = re.compile(r"((?:token|key)=)[^&\s\"'#]+|(Bearer\s+)[^\s\"',]+", re.IGNORECASE)
REDACTED = "[redacted]"
_HOST = re.compile(r"^[A-Za-z0-9.\-]+(?::\d{1,5})?$|^\[[0-9A-Fa-f:.]+\](?::\d{1,5})?$")
STATIC_HEADERS = [
    (b"referrer-policy", b"no-referrer"),  # login URLs carry the token: never pass them on
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"cross-origin-opener-policy", b"same-origin"),
    (b"permissions-policy", b"camera=(), microphone=(), geolocation=()"),
]


def redact(text: str) -> str:
    return SECRET_IN_TEXT.sub(lambda m: (m.group(1) or m.group(2)) + REDACTED, text)


class RedactSecrets(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        clean = redact(message)
        if clean != message:
            record.msg, record.args = clean, None
        if record.exc_info and not record.exc_text:
            record.exc_text = redact(logging.Formatter().formatException(record.exc_info))
        elif record.exc_text:
            record.exc_text = redact(record.exc_text)
        return True


def redact_logs(logger_names: tuple[str, ...] = ("", "uvicorn", "uvicorn.error", "uvicorn.access")) -> None:
    """Add `RedactSecrets` to every handler of these loggers (call after logging is configured)."""
    for name in logger_names:
        for handler in logging.getLogger(name).handlers:
            if not any(isinstance(f, RedactSecrets) for f in handler.filters):
                handler.addFilter(RedactSecrets())


@lru_cache(maxsize=64)  # a handful of host names in practice; bounded for forged ones
def content_security_policy(host: str | None, scene_port: int | None) -> str:
    own_ws = f" ws://{host} wss://{host}" if host and _HOST.match(host) else ""
    frames = f"http://*:{scene_port} https://*:{scene_port}" if scene_port else "'none'"
    return (
        "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; font-src 'self'; "
        f"connect-src 'self'{own_ws}; frame-src {frames}; frame-ancestors 'none'; base-uri 'none'; "
        "form-action 'self'; object-src 'none'"
    )


class SecurityHeaders:
    """ASGI middleware: the headers above on every HTTP response; `no-store` on the API's."""

    def __init__(self, app, scene_port: Callable[[], int | None]):
        self.app = app
        self.scene_port = scene_port

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        host = next((v.decode("latin-1") for k, v in scope["headers"] if k == b"host"), None)
        extra = [
            *STATIC_HEADERS,
            (b"content-security-policy", content_security_policy(host, self.scene_port()).encode()),
        ]
        if scope["path"].startswith("/api/"):
            extra.append((b"cache-control", b"no-store"))

        async def send_with_headers(message):
            if message["type"] == "http.response.start":
                names = {k.lower() for k, _ in message.get("headers", [])}
                message["headers"] = [*message.get("headers", []), *(h for h in extra if h[0] not in names)]
            await send(message)

        await self.app(scope, receive, send_with_headers)
