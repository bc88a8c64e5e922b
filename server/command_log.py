"""`CommandLog`: the commands one robot was sent - written durably, then published; their acks matched.

A LiveSession decides whether a command may go (lease, e-stop, liveliness);
this class does the record-then-send and keeps the views the console shows.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from policy.fact_schema import Otp
from robot_bridge.primitives import Control, Primitive
from robot_bridge.protocol import Command, CommandAck, PrimitiveCommand
from server import live_record as rec
from server.api_models import CommandMsg, CommandView

KEEP_COMMANDS = 500  # views kept for matching acks (the record keeps all)


class CommandLog:
    def __init__(self, robot_id: str, link, recorder, publish: Callable[[object], None]):
        self.robot_id, self.link, self.recorder, self.publish = robot_id, link, recorder, publish
        self.views: dict[str, CommandView] = {}
        self.last: CommandView | None = None
        self.sent_at = 0.0

    async def record_then_send(self, action: Primitive | Control, otp: Otp | None, decision: rec.DecisionRow,
                               session_id: int | None, extra_writes: Callable[[object, Command, float], None],
                               still_allowed: Callable[[Command], bool]) -> tuple[Command, int | None, float, bool]:  # fmt: skip
        """Durably record decision + command (+ `extra_writes`), then publish unless `still_allowed` says no.

        Returns (command, decision id, time of the record, whether it was sent)."""
        command = self.link.make_command(action, otp)
        now = time.time()

        def write(store):
            decision_id = rec.insert_decision(store, decision, now)
            rec.insert_command(store, command, self.robot_id, session_id, decision_id)
            extra_writes(store, command, now)
            return decision_id

        decision_id = await self.recorder.durable(write)
        if not still_allowed(command):
            return command, decision_id, now, False
        self.link.publish(command)
        self.sent_at = time.time()
        view = CommandView(
            command_id=command.command_id, robot_id=self.robot_id, kind=command.type,
            name=command.primitive.value if isinstance(command, PrimitiveCommand) else command.control.value,
            otp=otp.value if otp else None, issued_at=command.issued_at, acked=None,
        )  # fmt: skip
        self.views[command.command_id] = self.last = view
        if len(self.views) > KEEP_COMMANDS:
            self.views.pop(next(iter(self.views)))
        self.publish(CommandMsg(command=view))
        return command, decision_id, now, True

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
        self.recorder.telemetry(rec.INSERT_ACK, (ack.command_id, self.robot_id, time.time(), int(ack.accepted), reason,
                                                 ack.received_at))  # fmt: skip
        self.publish(CommandMsg(command=view))
        return view
