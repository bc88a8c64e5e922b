"""A LiveSession's command path: the decision row an action writes, and record-then-send of its command.

`CommandPath` is a mixin of `server.live.LiveSession` (as `server.live_actions.OperatorActions` is): the
session state and methods it uses are declared at the top of the class, so the seam is written down
(tests/server/test_live_seams.py). `_decision` builds the `DecisionRow` (who, what, the proposal it answers,
what the policy thought at that moment); `_issue` refuses what the e-stop latch or a lost robot forbids,
records the decision and command durably, then sends, unless an e-stop, HOLD, veto or mode switch came while
the record was written (`server.command_log.CommandLog.record_then_send`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from policy.fact_schema import Otp
from policy.vocabulary import Control, DecisionAction, Primitive
from robot_bridge.protocol import Command
from server import live_record as rec
from server.api_models import ActionResult, DecisionMsg, Mode, PredictionView, ProposalMsg, ProposalStatus
from server.control import ActionError, EstopLatch
from server.live_views import decision_view

if TYPE_CHECKING:
    from server.api_models import ProposalView
    from server.command_log import CommandLog
    from server.hub import Hub
    from server.people import PersonBook

STOPPING = (Control.ESTOP, Control.HOLD)  # published before their record is fsynced: stopping is always safe


class CommandPath:
    """The command half of a LiveSession (mixed into `server.live.LiveSession`)."""

    # The LiveSession state the command path reads and changes (set in `LiveSession.__init__`).
    robot_id: str
    clock: Callable[[], float]
    hub: Hub
    people: PersonBook
    commands: CommandLog
    alive: bool
    mode: Mode
    estop: EstopLatch
    session_id: int | None
    proposal: ProposalView | None
    last_prediction: PredictionView | None
    turned_down_in_a_row: int

    if TYPE_CHECKING:  # the LiveSession methods the command path calls (defined in server/live.py)

        def session_time(self, now: float | None = None) -> float: ...

        def record_event(self, kind: str, details: dict): ...

        def _publish_robot(self) -> None: ...

    def _decision(
        self,
        actor: str,
        action: DecisionAction,
        p: ProposalView | None = None,
        primitive: Primitive | Control | None = None,
        otp: Otp | None = None,
    ) -> rec.DecisionRow:
        now = self.clock()
        details: dict[str, Any] = {"mode": self.mode.value, "person": self.people.name(actor)}
        if (
            self.last_prediction is not None
        ):  # what the policy thought at this moment: the correction's context
            details["prediction"] = {c.name: c.probabilities for c in self.last_prediction.classifiers}
            details["decision_point"] = (
                self.last_prediction.decision_point.value if self.last_prediction.decision_point else None
            )
        return rec.DecisionRow(
            session_id=self.session_id,
            time_s=self.session_time(now),
            actor=actor,
            action=DecisionAction(action).value,
            proposal_id=p.id if p else None,
            proposed_primitive=p.primitive.value if p else None,
            proposed_otp=p.otp.value if p and p.otp else None,
            executed_primitive=primitive.value if primitive is not None else None,
            executed_otp=otp.value if otp else None,
            reaction_time_s=round(now - p.created_at, 4) if p else None,
            details=details,
        )

    async def _issue(
        self,
        action: Primitive | Control,
        otp: Otp | None,
        decision: rec.DecisionRow,
        proposal_status: ProposalStatus | None = None,
        event: tuple[str, dict] | None = None,
        guard: Callable[[], str | None] | None = None,
    ) -> ActionResult:
        """Record, then send - unless the e-stop latched or `guard` gives a reason while the record was written."""
        safety = action in (Control.ESTOP, Control.RESET)
        stops = self.commands.stops  # a HOLD or ESTOP sent while this one is recorded withholds it (order!)
        if self.estop.latched and not safety:
            raise ActionError(409, f"robot {self.robot_id} is e-stopped: reset the e-stop first")
        if not self.alive and action != Control.ESTOP:
            raise ActionError(409, f"robot {self.robot_id} is not alive (no liveliness token)")
        if decision.executed_primitive is None:
            decision.executed_primitive = action.value
        proposal_id = decision.proposal_id if proposal_status is not None else None

        def extra_items(command: Command, now: float) -> list[list]:
            items = [[rec.UPDATE_PROPOSAL, [proposal_status.value, now, proposal_id]]] if proposal_id else []
            if event:
                items.append(
                    rec.event_item(
                        self.session_id,
                        self.robot_id,
                        decision.time_s,
                        event[0],
                        self.people.stamp({**event[1], "command_id": command.command_id}),
                    )
                )
            return items

        withheld: list[str] = []

        def still_allowed(command: Command) -> bool:  # an e-stop, veto or mode switch may have come meanwhile
            reason = "e-stop latched" if self.estop.latched and not safety else (guard() if guard else None)
            if reason is None and self.commands.stops != stops:
                reason = "a HOLD or e-stop was sent meanwhile"
            if reason:
                withheld.append(reason)
                self.record_event("command_withheld", {"command_id": command.command_id, "reason": reason})
                return False
            return True

        command, decision_id, now, sent = await self.commands.record_then_send(
            action, otp, decision, self.session_id, extra_items, still_allowed, send_first=action in STOPPING
        )
        if not sent:
            raise ActionError(409, f"robot {self.robot_id}: command withheld ({withheld[0]})")
        if isinstance(action, Primitive):
            self.turned_down_in_a_row = 0  # the robot acted: the next turn-down starts the cooldown afresh
        if (
            proposal_status is not None
            and self.proposal is not None
            and self.proposal.id == decision.proposal_id
        ):
            self.proposal = self.proposal.model_copy(update={"status": proposal_status, "resolved_at": now})
            self.hub.publish(ProposalMsg(proposal=self.proposal))
            if proposal_status != ProposalStatus.APPROVED:
                self.proposal = None
        self._publish_decision(decision, decision_id, now)
        self._publish_robot()
        return ActionResult(
            decision_id=decision_id, command_id=command.command_id, detail=f"sent {action.value}"
        )

    def _publish_decision(self, d: rec.DecisionRow, decision_id: int | None, now: float) -> None:
        self.hub.publish(DecisionMsg(decision=decision_view(d, decision_id, now)))
