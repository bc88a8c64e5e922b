"""A Zenoh router between robots on one subnet and the console server on another.

The router is a Zenoh session in `router` mode (eclipse-zenoh runs the routing inside the session): robots
and the server connect to it and reach each other through it (docs/NETWORK.md). With a config file
(e.g. examples/zenoh-secure/router.json5: TLS, user/password, access control) its endpoints come from
the file unless `--listen` is given. The `handover-console router` subcommand is in robot_bridge/cli.py.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Callable
from pathlib import Path

from robot_bridge.link import LinkConfig, open_session

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


def router_link(listen: list[str], config_file: Path | None) -> LinkConfig:
    """The router's link: `listen` (default: the file's endpoints, else DEFAULT_LISTEN), no multicast.
    Gossip stays as the file has it (on by default): it lets peers learn routers, never bypass ACLs."""
    if not listen and config_file is None:
        listen = [DEFAULT_LISTEN]
    return LinkConfig(listen=tuple(listen), mode="router", config_file=config_file)


def run_router(link: LinkConfig, stop: threading.Event, on_ready: Callable[[str], None] = print) -> None:
    """Open the router session, report its id, and route until `stop` is set."""
    session = open_session(link)
    try:
        where = ", ".join(link.listen) or f"the endpoints of {link.config_file}"
        on_ready(f"router {session.zid()} listening on {where}")
        stop.wait()
    finally:
        session.close()


def one_line(exc: Exception) -> str:
    """Zenoh's message on one line, without the Rust source locations it appends."""
    return re.sub(r" at /\S+\.rs:\d+\.?", "", " ".join(str(exc).split()))
