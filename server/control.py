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


@dataclass
class Lease:
    """Exactly one client id commands a robot; others watch until they take over explicitly."""

    holder: str | None = None
    since: float | None = None
    previous: str | None = None

    def acquire(self, client_id: str, take_over: bool, robot_id: str) -> str | None:
        """Take the lease; returns the client it was taken from (None if it was free or ours)."""
        if self.holder in (None, client_id):
            if self.holder is None:
                self.holder, self.since = client_id, time.time()
            return None
        if not take_over:
            raise ActionError(
                409, f"robot {robot_id} is commanded by client {self.holder}; take over explicitly"
            )
        self.previous, self.holder, self.since = self.holder, client_id, time.time()
        return self.previous

    def release(self, client_id: str, robot_id: str) -> None:
        if self.holder != client_id:
            raise ActionError(409, f"client {client_id} does not hold the lease of robot {robot_id}")
        self.previous, self.holder, self.since = client_id, None, None

    def check(self, client_id: str, robot_id: str) -> None:
        if self.holder != client_id:
            raise ActionError(
                409, f"robot {robot_id} is commanded by client {self.holder}; take over explicitly"
            )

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
            latched=self.latched, robot_confirmed=self.robot_confirmed, requested_at=self.requested_at,
            confirmed_at=self.confirmed_at, by=self.by,
        )  # fmt: skip
