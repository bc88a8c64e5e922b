"""A LiveSession's operator actions: lease, mode, policy settings, e-stop, controls, manual primitives, approve,
reject, veto, and the auto-mode execution of a proposal.

`OperatorActions` is a mixin of `server.live.LiveSession`: the session state and
the session methods it uses are declared at the top of the class (set and
defined by `LiveSession`), so the seam between the two is written down. Each
action is `async` and raises `ActionError` (HTTP status + reason); commanding
needs the control lease (a free one goes to the first client that commands).
"""

from __future__ import annotations

import asyncio
import logging
import math
from typing import TYPE_CHECKING

from policy.fact_schema import Otp
from policy.vocabulary import NEEDS_OTP, Control, DecisionAction, Primitive
from server.api_models import ActionResult, Mode, ProposalStatus, ProposalView
from server.control import ActionError, Lease
from server.live_commands import CommandPath
from server.live_episodes import decision_point
from server.policy_port import PolicyLike, apply_policy_settings
from server.proposals import proposal_floors

if TYPE_CHECKING:
    from robot_bridge.protocol import RobotState
    from server.live_record import DecisionRow
    from server.recorder import Recorder
    from server.settings import Settings

log = logging.getLogger(__name__)


class OperatorActions(CommandPath):
    """The operator-facing half of a LiveSession (mixed into `server.live.LiveSession`); the decision rows and
    the record-then-send of its commands are `CommandPath`'s (server/live_commands.py)."""

    # The LiveSession state the actions read and change (set in `LiveSession.__init__`; more in CommandPath).
    settings: Settings
    recorder: Recorder
    policy: PolicyLike
    lease: Lease
    state: RobotState | None
    running_command: str | None
    last_prediction_at: float | None
    model_version: str | None
    armed_at: float | None
    armed_by: str | None
    motion_paused_for: str | None
    _auto_task: asyncio.Task | None
    _claimed: set[str]
    _next_policy_t: float

    if (
        TYPE_CHECKING
    ):  # the LiveSession methods the actions call (defined in server/live.py; more in CommandPath)

        def turned_down(self, p: ProposalView, now: float | None = None) -> None: ...

        def _resolve_proposal(
            self, status: ProposalStatus, decision: DecisionAction | None = None, actor: str = "server"
        ) -> None: ...

        async def _resolve_durably(
            self, p: ProposalView, status: ProposalStatus, decision: DecisionRow
        ) -> int | None: ...

    async def acquire_lease(self, client_id: str, take_over: bool = False) -> None:
        """Take the lease (bound to the client id and the caller's principal, `server.control.Caller`)."""
        previous = self.lease.acquire(client_id, take_over, self.robot_id)
        if previous is not None:
            await self.recorder.synced(
                self.record_event("lease", {"holder": client_id, "taken_from": previous})
            )
        else:
            self.record_event("lease", {"holder": client_id})
        self._publish_robot()

    async def release_lease(self, client_id: str) -> None:
        self.lease.release(client_id, self.robot_id)
        self.record_event("lease", {"holder": None, "released_by": client_id})
        self._publish_robot()

    async def _command_rights(self, client_id: str) -> None:
        if self.lease.holder is None:
            await self.acquire_lease(client_id)  # a free lease goes to the first client that commands
        self.lease.check(client_id, self.robot_id)

    def refuse_if_latched(self, what: str) -> None:
        """Latched means latched: while e-stopped nothing changes but the reset (409)."""
        if self.estop.latched:
            raise ActionError(
                409, f"robot {self.robot_id} is e-stopped: {what} is refused until the e-stop is reset"
            )

    def refuse_if_paused(self, what: str) -> None:
        """While a pause holds the robot (a questionnaire open beside the participant), nothing moves it."""
        if self.motion_paused_for is not None:
            raise ActionError(
                409, f"robot {self.robot_id} is held because {self.motion_paused_for}: {what} is refused"
            )

    async def session_rights(self, client_id: str, latched_refuses: str | None = None) -> None:
        """Session changes (start, stage, end) need the lease like commands; starting one also not while latched."""
        await self._command_rights(client_id)
        if latched_refuses:
            self.refuse_if_latched(latched_refuses)

    async def set_mode(self, client_id: str, mode: Mode) -> None:
        await self._command_rights(client_id)
        self.refuse_if_latched("changing the mode")
        if mode != self.mode:
            self._resolve_proposal(ProposalStatus.SUPERSEDED)
            self.disarm_now("mode change", client_id)
            previous, self.mode = self.mode, mode
            await self.recorder.synced(
                self.record_event("mode", {"from": previous.value, "to": mode.value, "by": client_id})
            )
        self._publish_robot()

    async def arm(self, client_id: str) -> None:
        """Arm autonomy (auto mode): the operator says the participant is ready. Recorded; the policy's
        window and votes start again, so no proposal comes from a window that began before it."""
        await self._command_rights(client_id)
        self.refuse_if_latched("arming")
        self.refuse_if_paused("arming")
        if self.mode != Mode.AUTO:
            raise ActionError(
                409, f"robot {self.robot_id} is in {self.mode.value} mode: only auto mode is armed"
            )
        if not self.alive:
            raise ActionError(409, f"robot {self.robot_id} is not alive (no liveliness token)")
        if self.armed_at is None:
            self._resolve_proposal(ProposalStatus.SUPERSEDED)
            self.policy.reset()
            self._next_policy_t = -math.inf
            self.armed_at, self.armed_by = self.clock(), str(client_id)
            await self.recorder.synced(self.record_event("armed", {"by": client_id}))
        self._publish_robot()

    async def disarm(self, client_id: str) -> None:
        await self._command_rights(client_id)
        self.disarm_now("operator", client_id)
        self._publish_robot()

    def disarm_now(self, reason: str, by: str | None = None) -> None:
        """Autonomy off (mode change, e-stop, new session, robot lost, operator): a pending auto proposal goes."""
        if self.armed_at is None:
            return
        self.armed_at = self.armed_by = None
        p = self.proposal
        if p is not None and p.status == ProposalStatus.PENDING and p.mode == Mode.AUTO:
            self._resolve_proposal(ProposalStatus.SUPERSEDED)
        self.record_event("disarmed", {"reason": reason, "by": by})

    def policy_view(self):
        from server.api_models import PolicyView

        thresholds = {k: list(v) for k, v in self.policy.thresholds.items()}
        bundle = self.policy.bundle
        source = (
            "setting"
            if self.settings.proposal_min_confidence is not None
            else "bundle"
            if bundle is not None and bundle.manifest.proposal_floor
            else "none"
        )
        return PolicyView(
            robot_id=self.robot_id,
            model_version=self.model_version,
            thresholds=thresholds,
            vote_window_s=self.policy.vote_window_s,
            proposal_floor=proposal_floors(self.settings, bundle),
            proposal_floor_from=source,
        )

    async def set_policy(
        self, client_id: str, thresholds: dict[str, list[float]] | None, vote_window_s: float | None
    ):
        """New thresholds / vote window for this robot's runner; every later prediction records them."""
        await self._command_rights(client_id)
        self.refuse_if_latched("changing the policy")
        try:
            apply_policy_settings(self.policy, thresholds, vote_window_s)
        except ValueError as exc:
            raise ActionError(422, str(exc)) from None
        view = self.policy_view()
        await self.recorder.synced(self.record_event("policy", {**view.model_dump(), "by": client_id}))
        return view

    async def set_model(self, client_id: str, bundle):
        """Hot swap to a loaded bundle (server.hot_swap): later predictions record its version; 409 if not possible."""
        from server.hot_swap import HotSwapError, ensure_swappable, hot_swap

        try:
            self.refuse_if_latched("switching the model")
            ensure_swappable(self)  # before the lease: a refused swap changes nothing
            await self._command_rights(client_id)
            hot_swap(self, bundle, by=client_id)
        except HotSwapError as exc:
            raise ActionError(409, str(exc)) from None
        self._publish_robot()
        return self.policy_view()

    async def estop_now(self, client_id: str) -> ActionResult:
        """Any operator client, no lease: latch first, then journal and send at once (never waits for SQLite)."""
        self.estop.request(client_id)
        self._resolve_proposal(ProposalStatus.SUPERSEDED)
        self.disarm_now("e-stop", client_id)
        self.running_command = None
        self._publish_robot()
        decision = self._decision(client_id, DecisionAction.ESTOP)
        result = await self._issue(Control.ESTOP, None, decision, event=("estop", {"by": client_id}))
        return result

    async def reset_estop(self, client_id: str) -> ActionResult:
        await self._command_rights(client_id)
        if not self.estop.latched:
            raise ActionError(409, f"robot {self.robot_id} is not e-stopped")
        return await self._issue(Control.RESET, None, self._decision(client_id, DecisionAction.RESET))

    async def control(self, client_id: str, control: Control) -> ActionResult:
        await self._command_rights(client_id)
        if control not in (Control.HOLD, Control.RESUME, Control.REVERSE):
            raise ActionError(422, f"{control.value} is not a primitive control; use the e-stop routes")
        if control is not Control.HOLD:
            self.refuse_if_paused(control.value)
        return await self._issue(control, None, self._decision(client_id, DecisionAction.of_control(control)))

    async def manual(self, client_id: str, primitive: Primitive, otp: Otp | None) -> ActionResult:
        """Wizard-of-Oz: any primitive, any mode. A pending proposal is superseded and recorded as corrected."""
        await self._command_rights(client_id)
        self.refuse_if_paused(primitive.value)
        otp = (otp or Otp.MIDDLE) if primitive in NEEDS_OTP else None
        pending = self.proposal if self.proposal and self.proposal.status == ProposalStatus.PENDING else None
        decision = self._decision(client_id, DecisionAction.MANUAL, pending, primitive, otp)
        # Where the robot stood: with no proposal this is the positive the policy missed, and retraining
        # (server/training_data.py) needs to know which decision point's classifier it belongs to.
        point = decision_point(self.state) if self.state is not None else None
        decision.details["decision_point"] = point.value if point is not None else None
        result = await self._issue(
            primitive, otp, decision, proposal_status=ProposalStatus.SUPERSEDED if pending else None
        )
        self.running_command = result.command_id
        return result

    async def approve(self, client_id: str, proposal_id: str, otp: Otp | None = None) -> ActionResult:
        await self._command_rights(client_id)
        p = self._pending(proposal_id)
        chosen = (otp or p.otp) if p.primitive in NEEDS_OTP else None
        action = DecisionAction.CHANGE_OTP if otp is not None and otp != p.otp else DecisionAction.APPROVE
        return await self._execute(p, client_id, action, chosen)

    async def reject(self, client_id: str, proposal_id: str) -> ActionResult:
        await self._command_rights(client_id)
        p = self._pending(proposal_id)
        decision_id = await self._resolve_durably(
            p, ProposalStatus.REJECTED, self._decision(client_id, DecisionAction.REJECT, p)
        )
        return ActionResult(decision_id=decision_id, detail="rejected")

    async def veto(self, client_id: str) -> ActionResult:
        """Stop the policy: a pending proposal is vetoed; a running one is held."""
        await self._command_rights(client_id)
        p = self.proposal
        if p is not None and p.status == ProposalStatus.PENDING and p.id not in self._claimed:
            decision_id = await self._resolve_durably(
                p, ProposalStatus.VETOED, self._decision(client_id, DecisionAction.VETO, p)
            )
            return ActionResult(decision_id=decision_id, detail="vetoed before execution")
        moving = self.state is not None and self.state.primitive is not None and not self.state.held
        if p is None and not moving and self.running_command is None:
            raise ActionError(
                409, f"robot {self.robot_id}: nothing to veto (no proposal, no running primitive)"
            )
        result = await self._issue(
            Control.HOLD,
            None,
            self._decision(client_id, DecisionAction.VETO, p),
            proposal_status=ProposalStatus.VETOED if p else None,
        )
        self.running_command = None
        return result

    # ------------------------------------------------------------ executing a proposal

    def _pending(self, proposal_id: str) -> ProposalView:
        p = self.proposal
        if p is None or p.id != proposal_id:
            raise ActionError(
                409, f"proposal {proposal_id} is not the current proposal of robot {self.robot_id}"
            )
        if p.status != ProposalStatus.PENDING:
            raise ActionError(409, f"proposal {proposal_id} is {p.status.value}, not pending")
        if p.id in self._claimed:
            raise ActionError(409, f"proposal {proposal_id} is already being executed")
        return p

    async def _auto_execute(self, proposal_id: str) -> None:
        try:
            p = self._pending(proposal_id)
            if self.mode == Mode.AUTO and self.armed_at is not None:
                await self._execute(p, "policy", DecisionAction.AUTO_EXECUTE, p.otp)
        except ActionError as exc:
            log.info("auto execution of %s not done: %s", proposal_id, exc.detail)
            if (
                self.proposal is not None
                and self.proposal.id == proposal_id
                and self.proposal.status == ProposalStatus.PENDING
            ):
                self._resolve_proposal(
                    ProposalStatus.SUPERSEDED, decision=DecisionAction.AUTO_SKIPPED, actor="policy"
                )
        finally:
            self._auto_task = None

    async def _execute(
        self, p: ProposalView, actor: str, action: DecisionAction, otp: Otp | None
    ) -> ActionResult:
        self.refuse_if_paused(p.primitive.value)
        age = math.inf if self.last_prediction_at is None else self.clock() - self.last_prediction_at
        if age > self.settings.max_prediction_age_s:
            raise ActionError(
                409,
                f"the latest prediction is {age:.2f} s old (limit {self.settings.max_prediction_age_s} s): not sending",
            )
        if self.state is None or decision_point(self.state) != p.decision_point:
            raise ActionError(409, f"robot {self.robot_id} is no longer at {p.decision_point.value}")
        decision = self._decision(actor, action, p, p.primitive, otp)
        if p.id in self._claimed:
            raise ActionError(409, f"proposal {p.id} is already being executed")
        auto = actor == "policy"

        def still_current() -> str | None:  # others may act while the decision is being written
            q = self.proposal
            if q is None or q.id != p.id or q.status != ProposalStatus.PENDING:
                return f"proposal {p.id} was resolved meanwhile"
            if auto and self.mode != Mode.AUTO:
                return f"mode changed to {self.mode.value} before the auto execution"
            if auto and self.armed_at is None:
                return "autonomy was disarmed before the auto execution"
            return None

        self._claimed.add(p.id)  # from here a veto holds the primitive instead of cancelling the proposal
        try:
            result = await self._issue(
                p.primitive, otp, decision, proposal_status=ProposalStatus.APPROVED, guard=still_current
            )
        finally:
            self._claimed.discard(p.id)
        self.running_command = result.command_id
        return result
