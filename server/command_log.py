"""`CommandLog`: the commands one robot was sent - journaled, then published (ESTOP/HOLD first); acks matched.

A LiveSession decides whether a command may go (lease, e-stop, liveliness);
this class does the record-then-send (send-then-sync for ESTOP and HOLD) and keeps the views the console shows.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from policy.fact_schema import Otp
from policy.vocabulary import Control, Primitive
from robot_bridge.protocol import Command, CommandAck, PrimitiveCommand
from server import live_record as rec
from server.api_models import CommandMsg, CommandView

log = logging.getLogger(__name__)
KEEP_COMMANDS = 500  # views kept for matching acks (the record keeps all)


class CommandLog:
    def __init__(
        self,
        robot_id: str,
        link,
        recorder,
        publish: Callable[[object], None],
        clock: Callable[[], float] = time.time,
    ):
        self.robot_id, self.link, self.recorder, self.publish = robot_id, link, recorder, publish
        self.clock = clock
        self.views: dict[str, CommandView] = {}
        self.last: CommandView | None = None
        self.sent_at = 0.0
        self.stops = (
            0  # HOLD/ESTOP commands sent: a command recorded meanwhile is withheld (never after a stop)
        )
        self.being_recorded = 0  # commands journaled, not yet sent or withheld: the policy waits for them

    async def record_then_send(
        self,
        action: Primitive | Control,
        otp: Otp | None,
        decision: rec.DecisionRow,
        session_id: int | None,
        extra_items: Callable[[Command, float], list[list]],
        still_allowed: Callable[[Command], bool],
        send_first: bool = False,
    ) -> tuple[Command, int | None, float, bool]:
        """Journal decision + command (+ `extra_items`), then publish unless `still_allowed` says no.

        The record goes to the journal (server/journal.py), never waiting for SQLite. A command is
        published once its entry is fsynced; with `send_first` (ESTOP, HOLD: stopping is always safe)
        it is published right after the entry is written (a kill -9 cannot lose it) and fsynced after.
        Returns (command, decision id, time of the record, whether it was sent)."""
        command = self.link.make_command(action, otp)
        now = self.clock()
        decision_id = self.recorder.new_decision_id() if session_id is not None else None
        items = [
            *rec.decision_items(decision, now, decision_id),
            [rec.INSERT_COMMAND, rec.command_row(command, self.robot_id, session_id, decision_id)],
            *extra_items(command, now),
        ]
        if send_first:
            entry = None
            try:
                entry = self.recorder.journal(items)
            except Exception:  # the robot is told whatever happens to the journal; SQLite gets the record
                log.exception("journal write failed; recording %s through SQLite", command.command_id)
                self.recorder.durable_future(lambda s: [rec.apply_item(s, item) for item in items])
            self._send(command, otp)
            self.stops += 1
            await self.recorder.synced(entry)
            return command, decision_id, now, True
        self.being_recorded += 1
        try:
            await self.recorder.synced(self.recorder.journal(items))
        finally:
            self.being_recorded -= 1
        if not still_allowed(command):
            return command, decision_id, now, False
        self._send(command, otp)
        return command, decision_id, now, True

    def _send(self, command: Command, otp: Otp | None) -> None:
        """Publish, and keep the view its ack will update (before any await: the ack may come at once)."""
        self.link.publish(command)
        self.sent_at = self.clock()
        view = CommandView(
            command_id=command.command_id,
            robot_id=self.robot_id,
            kind=command.type,
            name=command.primitive.value if isinstance(command, PrimitiveCommand) else command.control.value,
            otp=otp.value if otp else None,
            issued_at=command.issued_at,
            acked=None,
        )
        self.views[command.command_id] = self.last = view
        if len(self.views) > KEEP_COMMANDS:
            self.views.pop(next(iter(self.views)))
        self.publish(CommandMsg(command=view))

    def on_ack(self, ack: CommandAck) -> CommandView | None:
        """Record the ack and update the command's view; None if the command was not ours."""
        view = self.views.get(ack.command_id)
        if view is None:
            return None  # another server's command
        view = view.model_copy(
            update={
                "acked": ack.accepted,
                "ack_reason": ack.reason.value if ack.reason else None,
                "ack_detail": ack.detail,
            }
        )
        self.views[ack.command_id] = view
        if self.last and self.last.command_id == ack.command_id:
            self.last = view
        reason = f"{ack.reason.value}: {ack.detail}" if ack.reason else ack.detail
        self.recorder.telemetry(
            rec.INSERT_ACK,
            (ack.command_id, self.robot_id, self.clock(), int(ack.accepted), reason, ack.received_at),
        )
        self.publish(CommandMsg(command=view))
        return view
