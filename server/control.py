"""Who may command a robot, and whether anything may move: the control lease and the e-stop latch.

Kept free of I/O so the rules are easy to read and to test exhaustively.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from server.api_models import EstopView, LeaseView


class ActionError(Exception):
    """An operator action that cannot be done now; `status` is the HTTP status (404, 409, ...)."""

    def __init__(self, status: int, detail: str):
        super().__init__(detail)
        self.status, self.detail = status, detail


class Caller(str):
    """A client id (the browser tab's `X-Client-Id`) with the authenticated principal behind it.

    `key` names the credential the request was authenticated with (a prefix of its token's SHA-256):
    the lease binds both, so sending the holder's client id - which anyone can read from
    `/api/robots/{id}` - without the holder's credential gives no rights. A plain `str` is a caller
    with no key (in-process callers and tests)."""

    key: str

    def __new__(cls, client_id: str, key: str = "") -> Caller:
        caller = super().__new__(cls, client_id)
        caller.key = key
        return caller


def principal_key(client_id: str) -> str:
    return getattr(client_id, "key", "")


@dataclass
class Lease:
    """Exactly one client commands a robot (client id + principal); others watch until they take over explicitly."""

    holder: str | None = None
    since: float | None = None
    previous: str | None = None
    holder_key: str = ""

    def holds(self, client_id: str) -> bool:
        return self.holder == client_id and self.holder_key == principal_key(client_id)

    def acquire(self, client_id: str, take_over: bool, robot_id: str) -> str | None:
        """Take the lease; returns the client it was taken from (None if it was free or ours)."""
        if self.holder is None or self.holds(client_id):
            if self.holder is None:
                self.holder, self.holder_key, self.since = (
                    str(client_id),
                    principal_key(client_id),
                    time.time(),
                )
            return None
        if not take_over:
            raise ActionError(409, self._held_message(client_id, robot_id))
        self.previous, self.since = self.holder, time.time()
        self.holder, self.holder_key = str(client_id), principal_key(client_id)
        return self.previous

    def release(self, client_id: str, robot_id: str) -> None:
        if not self.holds(client_id):
            raise ActionError(409, f"client {client_id} does not hold the lease of robot {robot_id}")
        self.previous, self.holder, self.since, self.holder_key = str(client_id), None, None, ""

    def check(self, client_id: str, robot_id: str) -> None:
        if not self.holds(client_id):
            raise ActionError(409, self._held_message(client_id, robot_id))

    def _held_message(self, client_id: str, robot_id: str) -> str:
        if self.holder == client_id:
            return f"robot {robot_id} is commanded by client {self.holder} under another login; take over explicitly"
        return f"robot {robot_id} is commanded by client {self.holder}; take over explicitly"

    def view(self) -> LeaseView:
        return LeaseView(holder=self.holder, since=self.since, previous_holder=self.previous)


@dataclass
class EstopLatch:
    """Set the moment an e-stop is requested (before it is sent); cleared only by the robot accepting RESET."""

    latched: bool = False
    robot_confirmed: bool = False
    requested_at: float | None = None
    confirmed_at: float | None = None
    by: str | None = None

    def request(self, client_id: str) -> None:
        self.latched, self.robot_confirmed = True, False
        self.requested_at, self.confirmed_at, self.by = time.time(), None, client_id

    def confirm(self) -> None:
        if self.latched and not self.robot_confirmed:
            self.robot_confirmed, self.confirmed_at = True, time.time()

    def clear(self) -> None:
        self.latched = self.robot_confirmed = False

    def view(self) -> EstopView:
        return EstopView(
            latched=self.latched,
            robot_confirmed=self.robot_confirmed,
            requested_at=self.requested_at,
            confirmed_at=self.confirmed_at,
            by=self.by,
        )
