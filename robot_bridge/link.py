"""Opening the Zenoh link: peer mode, explicit endpoints, no multicast, optional secure config.

Both sides (bridge and server) build their session here so they agree on the
defaults. A lab that secures the link (TLS, user/password, access control)
writes a Zenoh JSON5 config file and names it in `LinkConfig.config_file`;
endpoints given here are then layered on top (see examples/zenoh-secure-*.json5).
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

log = logging.getLogger(__name__)
T = TypeVar("T")
MAX_LOG_KEYS = 64  # distinct keys a RateLimitedLog tracks; more share one "other" entry per `where`


class LinkConfigError(ValueError):
    """The link settings cannot make a Zenoh session; the text names the setting."""


@dataclass(frozen=True)
class LinkConfig:
    """How this process joins the Zenoh network."""

    connect: tuple[str, ...] = ()  # e.g. ("tcp/127.0.0.1:7447",)
    listen: tuple[str, ...] = ()  # a peer otherwise listens on every interface
    mode: str | None = None  # None: the config file's mode, else peer (behind a router: "client" in the file)
    multicast_scouting: bool = False  # labs share networks: find peers only by explicit endpoints
    config_file: Path | None = None  # Zenoh JSON5 file (TLS, transport/auth/usrpwd, access_control)
    extra: dict[str, Any] = field(default_factory=dict)  # more `key -> JSON value` overrides

    def __post_init__(self) -> None:
        if self.mode not in (None, "peer", "client", "router"):
            raise LinkConfigError(f"link mode {self.mode!r}: expected peer, client or router")
        for endpoint in (*self.connect, *self.listen):
            if "/" not in endpoint:
                raise LinkConfigError(
                    f"endpoint {endpoint!r}: expected <proto>/<address>, e.g. tcp/127.0.0.1:7447"
                )
        if self.config_file is not None and not Path(self.config_file).is_file():
            raise LinkConfigError(f"Zenoh config file {str(self.config_file)!r} does not exist")


def build_zenoh_config(link: LinkConfig):
    """A `zenoh.Config` for `link`: the file (if any) first, then our explicit settings."""
    import zenoh

    try:
        config = zenoh.Config.from_file(str(link.config_file)) if link.config_file else zenoh.Config()
    except Exception as exc:  # zenoh raises ZError with the parser's message
        raise LinkConfigError(f"Zenoh config file {str(link.config_file)!r}: {exc}") from exc
    settings: dict[str, Any] = {"scouting/multicast/enabled": link.multicast_scouting, **link.extra}
    if link.mode is not None or link.config_file is None:  # else the file's own mode (zenoh's default: peer)
        settings["mode"] = link.mode or "peer"
    if link.connect:
        settings["connect/endpoints"] = list(link.connect)
    if link.listen:
        settings["listen/endpoints"] = list(link.listen)
    for key, value in settings.items():
        try:
            config.insert_json5(key, json.dumps(value))  # JSON is valid JSON5
        except Exception as exc:
            raise LinkConfigError(f"Zenoh setting {key} = {value!r}: {exc}") from exc
    return config


def open_session(link: LinkConfig):
    """Open a Zenoh session. Note: a peer that fails authentication still opens; it reaches nobody."""
    import zenoh

    try:
        return zenoh.open(build_zenoh_config(link))
    except LinkConfigError:
        raise
    except Exception as exc:
        raise LinkConfigError(
            f"cannot open Zenoh session (listen {list(link.listen)}, connect {list(link.connect)}): {exc}"
        ) from exc


def to_loop(loop: asyncio.AbstractEventLoop, handler: Callable[[T], None]) -> Callable[[T], None]:
    """Wrap `handler` so a Zenoh-thread callback runs it on `loop` instead.

    After the loop closes (server shutdown) late callbacks are dropped quietly.
    """

    def on_zenoh_thread(item: T) -> None:
        try:
            loop.call_soon_threadsafe(handler, item)
        except RuntimeError:  # loop closed
            pass

    return on_zenoh_thread


def to_queue(loop: asyncio.AbstractEventLoop, queue: asyncio.Queue) -> Callable[[Any], None]:
    """A Zenoh callback that puts each item on an asyncio queue (dropping if the queue is full)."""

    def put(item: Any) -> None:
        try:
            queue.put_nowait(item)
        except asyncio.QueueFull:
            log.warning("asyncio queue full: dropped one item")

    return to_loop(loop, put)


def undeclare_all(entities: list) -> None:
    """Undeclare Zenoh entities newest first (a token before its subscribers); empties the list."""
    for entity in reversed(entities):
        try:
            entity.undeclare()
        except Exception:  # already gone with a closed session
            pass
    entities.clear()


class RateLimitedLog:
    """Warnings keyed by a (where, reason) pair: the first of each key is logged at once, later ones as
    one summary line per interval ("... (N more since)"). At most MAX_LOG_KEYS keys are tracked."""

    def __init__(
        self, logger: logging.Logger, interval_s: float, monotonic: Callable[[], float] = time.monotonic
    ):
        self._log, self._interval, self._mono = logger, interval_s, monotonic
        self._keys: dict[tuple[str, str], list] = {}  # key -> [last logged at, unlogged count]
        self._lock = threading.Lock()

    def warn(self, key: tuple[str, str], message: str, *args) -> bool:
        """Log `message % args` now if this key's interval has passed (True), else count it (False)."""
        with self._lock:
            if key not in self._keys and len(self._keys) >= MAX_LOG_KEYS:
                key = (key[0], "other")
            entry = self._keys.setdefault(key, [-1e18, 0])
            entry[1] += 1
            now = self._mono()
            if now - entry[0] < self._interval:
                return False
            unlogged, entry[0], entry[1] = entry[1], now, 0
        suffix = f" ({unlogged - 1} more like it since the last report)" if unlogged > 1 else ""
        self._log.warning(message + "%s", *args, suffix)
        return True
