"""The real server + sim bridge the browser tests drive, and helpers to read what they did.

Builds on tests/integration/server_rig.py (a `handover-console serve` subprocess
with fixed tokens and a `handover-console bridge --backend sim` subprocess per
robot). The sim runs at `SIM_SPEED` x real time: slow enough that a person-like
test can press keys while a primitive runs, fast enough to keep tests short.
"""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx

from tests.integration.bridge_rig import wait_until
from tests.integration.server_rig import TOKENS, ServerProcess, SimBridge

SIM_SPEED = 2.0
# Long enough that a loaded CI machine never lets a proposal expire under the test's fingers.
BROWSER_SETTINGS = dict(proposal_expiry_s=120.0, grace_period_s=3.0, reject_cooldown_s=0.5)


def start_server(tmp: Path, **settings) -> ServerProcess:
    return ServerProcess(tmp, **{**BROWSER_SETTINGS, **settings})


def start_robot(server: ServerProcess, robot_id: str) -> SimBridge:
    bridge = SimBridge(robot_id, server.zenoh_endpoint, SIM_SPEED)
    try:
        server.wait_robot(robot_id)
    except AssertionError:
        bridge.stop()
        raise
    return bridge


@contextmanager
def server_with_robot(tmp: Path, robot_id: str, **settings) -> Iterator[ServerProcess]:
    """A server and one sim robot on it, for a module fixture: `with server_with_robot(...) as server: yield server`."""
    server = start_server(tmp, **settings)
    try:
        bridge = start_robot(server, robot_id)
        try:
            yield server
        finally:
            bridge.stop()
    finally:
        server.stop()


def operator_url(server: ServerProcess, robot_id: str | None = None) -> str:
    robot = f"&robot={robot_id}" if robot_id else ""
    return f"{server.base}/?token={TOKENS['operator']}{robot}"


def observer_url(server: ServerProcess) -> str:
    return f"{server.base}/observer.html?token={TOKENS['observer']}"


def robot_view(server: ServerProcess, robot_id: str) -> dict:
    return server.robot(robot_id)


def wait_robot_state(
    server: ServerProcess, robot_id: str, predicate, timeout: float = 30.0, what: str = "robot state"
) -> dict:
    def check():
        state = server.robot(robot_id).get("state")
        return state if state and predicate(state) else None

    return wait_until(check, timeout, what, poll=0.05)


def record_caught_up(server: ServerProcess, timeout: float = 10.0) -> None:
    """Wait until every journal entry the server has made so far is committed to SQLite.

    The server sends a command once its journal entry is fsynced and commits it to SQLite
    after that (server/recorder.py), so what the page already shows can still be missing
    from a read of the database on a loaded machine."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            pending = server.http.get("/api/health").json()["recording"]["pending_journal_entries"]
        except (httpx.HTTPError, RuntimeError):  # RuntimeError: the rig closed its client
            return  # the server has stopped: it flushed its record on the way out
        if pending == 0:
            return
        if time.monotonic() > deadline:
            raise AssertionError(f"the study record still has {pending} journal entries to commit")
        time.sleep(0.05)


def query(server: ServerProcess, sql: str, params: tuple = ()) -> list[sqlite3.Row]:
    """Read the study record the server writes, with everything it journaled before this call
    (WAL: a reader sees every committed write)."""
    record_caught_up(server)
    con = sqlite3.connect(f"file:{server.db}?mode=ro", uri=True, timeout=5)
    con.row_factory = sqlite3.Row
    try:
        return con.execute(sql, params).fetchall()
    finally:
        con.close()


def wait_rows(
    server: ServerProcess, sql: str, params: tuple = (), count: int = 1, timeout: float = 10.0
) -> list[sqlite3.Row]:
    return wait_until(
        lambda: (rows := query(server, sql, params)) and len(rows) >= count and rows, timeout, sql, poll=0.1
    )


def moved_since(server: ServerProcess, robot_id: str, seconds: float) -> float:
    """How far the base moved (m) over `seconds`."""
    a = server.robot(robot_id)["state"]
    time.sleep(seconds)
    b = server.robot(robot_id)["state"]
    return abs(b["base_x"] - a["base_x"]) + abs(b["base_y"] - a["base_y"])


def reset_estop(page) -> None:
    """Reset a latched e-stop the way an operator must: reset, then confirm, until the banner goes."""
    page.click("#estop-reset")
    page.click("#estop-reset-confirm")
    page.wait_for_selector("#estop-banner", state="hidden")


def open_console(pages, server: ServerProcess, robot_id: str):
    """The operator console for `robot_id`, once it holds the control lease."""
    page = pages.open(operator_url(server, robot_id))
    page.wait_for_selector("#lease-text:text('You have control')")
    return page


def log_in(page, name: str) -> None:
    """Give the page a person's name the way a user does (kept in the browser, sent with every request)."""
    page.fill("#person-input", name)
    page.press("#person-input", "Enter")
    page.wait_for_selector(f"#person-name:text('You: {name}')")
