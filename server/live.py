"""`LiveSession`: one robot's live loop - state mirror, policy, proposals, modes, commands, record.

Inputs arrive on the event loop (Zenoh callbacks are handed over by the
runtime): `on_state`, `on_pose`, `on_ack`, `on_event`, `on_alive`, and `tick`
every ~50 ms. Operator actions are the `async` methods of its mixin
`server.live_actions.OperatorActions`; they raise `ActionError` (HTTP status + reason). Their decision rows
and the record-then-send of their commands are its base `server.live_commands.CommandPath`. Every command
is written durably before it is published; nothing but ESTOP/RESET is published while the e-stop latch
is set, and nothing from a prediction older than `max_prediction_age_s`.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np

from policy.fact_schema import Otp
from policy.vocabulary import (
    STEP_S,
    Control,
    DecisionAction,
    DecisionPoint,
    Primitive,
)
from robot_bridge.protocol import Command, CommandAck, EventKind, PoseFrame, ProgressEvent, RobotState
from server import live_record as rec
from server.api_models import (
    Mode,
    PoseMsg,
    PredictionMsg,
    PredictionView,
    ProposalMsg,
    ProposalStatus,
    ProposalView,
    RobotMsg,
    RobotStateMsg,
    RobotView,
)
from server.command_log import CommandLog
from server.control import EstopLatch, Lease
from server.live_actions import OperatorActions
from server.live_episodes import decision_point
from server.live_views import prediction_view, proposal_otp_probability, state_view
from server.people import PersonBook
from server.proposals import go_probability, new_proposal, proposal_floor
from server.recorder import RecordClosed
from server.session_log import SessionLog
from server.store import as_json

log = logging.getLogger(__name__)
RUNNING_GRACE_S = 1.0  # a primitive command counts as running at least this long


class CommandLink(Protocol):
    """The server's end of a robot link (robot_bridge.client.RobotClient)."""

    def make_command(self, action: Primitive | Control, otp: Otp | None = None) -> Command: ...

    def publish(self, command: Command) -> None: ...


class LiveSession(OperatorActions):
    def __init__(
        self,
        robot_id: str,
        *,
        settings,
        recorder,
        hub,
        policy,
        link: CommandLink,
        scene=None,
        model_version: str | None = None,
        people: PersonBook | None = None,
        clock: Callable[[], float] = time.time,
    ):
        self.clock = clock  # wall time; a simulated study (server/studies/console.py) passes its own
        self.robot_id, self.settings, self.recorder, self.hub = robot_id, settings, recorder, hub
        self.policy, self.link, self.scene = policy, link, scene
        self.people = people or PersonBook()  # client id -> name given at login
        self.model_version = model_version or policy.model_version
        self.mode: Mode = Mode(settings.default_mode)
        self.lease, self.estop = Lease(), EstopLatch()
        self.alive = False
        self.state: RobotState | None = None
        self.state_received_at: float | None = None
        self.pose: np.ndarray | None = None
        self.proposal: ProposalView | None = None  # pending, or approved and running
        self.running_command: str | None = None
        self.last_prediction: PredictionView | None = None
        self.last_prediction_at: float | None = None
        self.commands = CommandLog(robot_id, link, recorder, hub.publish, clock)
        self.cooldown_until = 0.0
        # Hysteresis: after a reject / veto / expiry at this decision point, no new proposal there until the
        # timing classifier's "go" probability has fallen below `settings.proposal_rearm_p` (and risen again).
        self.rearm_point: DecisionPoint | None = None
        self.turned_down_in_a_row = 0  # turn-downs since the last primitive was sent (the growing cooldown)
        self.session_id: int | None = None
        self.session_started_at = 0.0
        self.log: SessionLog | None = None
        self._next_policy_t = -math.inf
        self._last_pose_t = -math.inf
        self._sent_state_at = self._sent_pose_at = 0.0
        self._auto_task: asyncio.Task | None = None
        self._claimed: set[str] = set()  # proposals whose command is being recorded and sent
        self._reset_robot_time = 0.0  # robot clock when it accepted our last RESET
        self.armed_at: float | None = None  # auto mode acts only once the operator armed it (never by itself)
        self.armed_by: str | None = None
        # Why the robot must stay still (e.g. "a questionnaire is open"): nothing but HOLD and the e-stop
        # goes out until it is cleared (server/routes/questionnaires.py sets and clears it).
        self.motion_paused_for: str | None = None

    # ------------------------------------------------------------ session binding

    def session_time(self, now: float | None = None) -> float:
        return ((now or self.clock()) - self.session_started_at) if self.session_id is not None else 0.0

    def bind_session(self, session_id: int, started_at: float, condition: str | None = None) -> None:
        if self.proposal is not None and self.proposal.status == ProposalStatus.PENDING:
            self._resolve_proposal(ProposalStatus.SUPERSEDED)  # each session's record starts clean
        self.disarm_now("new session")
        self.unbind_session()
        self.session_id, self.session_started_at = session_id, started_at
        self.log = SessionLog(
            session_id, started_at, self.recorder, self.hub.publish, mode=lambda: self.mode.value
        )
        if condition in {m.value for m in Mode}:
            self.mode = Mode(condition)
        self._publish_robot()

    def unbind_session(self) -> None:
        if self.log is not None:
            self.log.finish()
        self.session_id, self.log = None, None

    # ------------------------------------------------------------ inputs from the robot

    def on_alive(self, alive: bool) -> None:
        if alive == self.alive:
            return
        self.alive = alive
        if not alive:
            running = self.state.primitive.value if self.state and self.state.primitive else None
            self._resolve_proposal(ProposalStatus.SUPERSEDED)
            self.disarm_now("robot lost")
            self.running_command = None
            self.record_event("robot_lost", {"running_primitive": running})
        else:
            self.record_event("robot_found", {})
        self._publish_robot()

    def on_state(self, state: RobotState) -> None:
        now = self.clock()
        self.state, self.state_received_at = state, now
        stale = state.stamp <= self._reset_robot_time  # sent before the robot handled our RESET
        if state.estopped and not stale and not (self.estop.latched and self.estop.robot_confirmed):
            if not self.estop.latched:  # e-stopped before we knew (server restart, another server): latch too
                self.estop.request("robot")
                self._resolve_proposal(ProposalStatus.SUPERSEDED)
                self.disarm_now("robot e-stop", "robot")
                self.record_event("estop", {"by": "robot", "reason": "robot reports a latched e-stop"})
            self.estop.confirm()
            self._publish_robot()
        point = decision_point(state)
        p = self.proposal
        if p and p.status == ProposalStatus.PENDING and point != p.decision_point:
            self._resolve_proposal(ProposalStatus.SUPERSEDED)
        elif point is not None and self.running_command and now - self.commands.sent_at > RUNNING_GRACE_S:
            # The robot is idle at a decision point again: the primitive ended even if its DONE event was lost.
            self.running_command = None
            if p and p.status == ProposalStatus.APPROVED:
                self._resolve_proposal(
                    ProposalStatus.EXECUTED if point != p.decision_point else ProposalStatus.SUPERSEDED
                )
        if now - self._sent_state_at >= 1.0 / self.settings.ws_state_hz:
            self._sent_state_at = now
            self.hub.publish(
                RobotStateMsg(robot_id=self.robot_id, state=state_view(self.state, self.state_received_at))
            )
        self._scene("update_robot", state)

    def on_pose(self, frame: PoseFrame) -> None:
        now = self.clock()
        self.pose = frame.keypoints
        if self.session_id is not None:
            self.recorder.telemetry(
                rec.INSERT_POSE, (self.session_id, frame.seq, frame.stamp, now, frame.keypoints.tobytes())
            )
        if now - self._sent_pose_at >= 1.0 / self.settings.ws_pose_hz:
            self._sent_pose_at = now
            self.hub.publish(
                PoseMsg(
                    robot_id=self.robot_id,
                    frame_seq=frame.seq,
                    stamp=frame.stamp,
                    keypoints=frame.keypoints.tolist(),
                    detected=frame.detected,
                )
            )
            self._scene("update_participant", frame.keypoints)
        if frame.t < self._last_pose_t - 1.0:
            self.policy.reset()  # the bridge restarted: its clock began again
            self._next_policy_t = -math.inf
        self._last_pose_t = frame.t
        if frame.t + 1e-6 >= self._next_policy_t:  # one policy step per 0.1 s of robot time
            self._next_policy_t = (math.floor(frame.t / STEP_S + 1e-6) + 1) * STEP_S
            self._policy_step(frame, now)

    def on_ack(self, ack: CommandAck) -> None:
        view = self.commands.on_ack(ack)
        if view is None:
            return
        if view.name == Control.ESTOP.value and ack.accepted:
            self.estop.confirm()
            self._publish_robot()
        elif view.name == Control.RESET.value and ack.accepted:
            self.estop.clear()
            self._reset_robot_time = ack.received_at
            self.record_event("estop_reset", {"command_id": ack.command_id})
            self._publish_robot()
        elif not ack.accepted:
            self.record_event(
                "fault",
                {
                    "command_id": ack.command_id,
                    "command": view.name,
                    "refused": view.ack_reason,
                    "detail": ack.detail,
                },
            )
            if ack.command_id == self.running_command:
                self.running_command = None
                self._resolve_proposal(ProposalStatus.SUPERSEDED)

    def on_event(self, event: ProgressEvent) -> None:
        if event.kind == EventKind.DONE and event.command_id and event.command_id == self.running_command:
            self.running_command = None
            self._resolve_proposal(ProposalStatus.EXECUTED)

    def tick(self, now: float | None = None) -> None:
        """Expiry, the auto-mode grace period and the 10 Hz FACT rows."""
        now = now or self.clock()
        p = self.proposal
        if p is not None and p.status == ProposalStatus.PENDING:
            if p.expires_at is not None and now >= p.expires_at:
                self._resolve_proposal(ProposalStatus.EXPIRED, decision=DecisionAction.EXPIRE, actor="server")
                self.turned_down(p, now)
            elif p.execute_at is not None and now >= p.execute_at and self._auto_task is None:
                self._auto_task = asyncio.get_running_loop().create_task(self._auto_execute(p.id))
        if self.log is not None:
            self.log.tick(now, self.state, self.pose)

    # ------------------------------------------------------------ proposals

    def _policy_step(self, frame: PoseFrame, received_at: float) -> None:
        point = decision_point(self.state) if self.state is not None and self.alive else None
        try:
            step = self.policy.push(frame.keypoints, frame.t, point)
        except ValueError as exc:  # FrameRejected: a bad frame never stops the loop
            log.warning("%s", exc)
            return
        if not step.ready:
            return
        self.last_prediction = prediction_view(self.robot_id, point, step, frame)
        self.last_prediction_at = received_at
        if self.session_id is not None:
            t = self.session_time(received_at)
            for o in step.outputs.values():
                self.recorder.telemetry(
                    rec.INSERT_PREDICTION,
                    (
                        self.session_id,
                        t,
                        received_at,
                        step.model_version,
                        point.value if point else "",
                        o.classifier,
                        as_json(list(o.probabilities)),
                        as_json(list(o.thresholds)),
                        step.vote_window_s,
                        o.decision,
                    ),
                )
        self.hub.publish(PredictionMsg(prediction=self.last_prediction))
        self._scene("update_otp", self.last_prediction.otp_probabilities, step.otp)
        if self.rearm_point is not None and (
            point != self.rearm_point or go_probability(step, point) < self.settings.proposal_rearm_p
        ):
            self.rearm_point = None  # the robot moved on, or the classifier let go: the next "go" may propose
        if point is not None and step.go:
            self._propose(point, step, frame.stamp)

    def turned_down(self, p: ProposalView, now: float | None = None) -> None:
        """A reject, veto or expiry: the cooldown (times `reject_cooldown_growth` for each earlier turn-down
        since the last command went out), and (with `proposal_rearm_p` > 0) the hysteresis."""
        growth = self.settings.reject_cooldown_growth**self.turned_down_in_a_row
        self.turned_down_in_a_row += 1
        self.cooldown_until = (now or self.clock()) + self.settings.reject_cooldown_s * growth
        if self.settings.proposal_rearm_p > 0:
            self.rearm_point = p.decision_point

    def _propose(self, point: DecisionPoint, step, frame_stamp: float) -> None:
        now = self.clock()
        if (
            self.mode == Mode.TELEOP
            or self.estop.latched
            or self.proposal is not None
            or now < self.cooldown_until
            or self.running_command is not None
            or self.commands.being_recorded  # an operator's command is on its way: it decides this step
            or (self.mode == Mode.AUTO and self.armed_at is None)
            or point == self.rearm_point
        ):
            return  # auto mode unarmed: predictions are hints, as in teleop
        confidence = go_probability(step, point)
        if confidence < proposal_floor(self.settings, self.policy.bundle, point):
            return  # the confidence floor: a "go" this unsure is not worth the operator's attention
        self.proposal = p = new_proposal(
            robot_id=self.robot_id,
            session_id=self.session_id,
            point=point,
            step=step,
            confidence=confidence,
            mode=self.mode,
            now=now,
            frame_stamp=frame_stamp,
            settings=self.settings,
        )
        if self.session_id is not None:
            self._note([rec.proposal_item(p, self.session_id, self.session_time(now))])
        self.hub.publish(ProposalMsg(proposal=p))
        self._publish_robot()

    def _resolve_proposal(
        self, status: ProposalStatus, decision: DecisionAction | None = None, actor: str = "server"
    ) -> None:
        """Non-durable status change (expiry, supersession, completion); the proposal stops being current."""
        p = self.proposal
        if p is None:
            return
        self.proposal = None
        now = self.clock()
        p = p.model_copy(update={"status": status, "resolved_at": now})
        if self.session_id is not None:
            items = [[rec.UPDATE_PROPOSAL, [status.value, now, p.id]]]
            if decision:
                row = self._decision(actor, decision, p)
                items += rec.decision_items(row, now, self.recorder.new_decision_id())
            self._note(items)
        self.hub.publish(ProposalMsg(proposal=p))
        self._publish_robot()

    async def _resolve_durably(
        self, p: ProposalView, status: ProposalStatus, decision: rec.DecisionRow
    ) -> int | None:
        """The operator turned `p` down (reject, veto): it stops being current and the cooldown starts at
        once, then the decision is written. Frames keep coming during the write; with no proposal and no
        cooldown yet, the policy would propose again at once."""
        now = self.clock()
        if self.proposal is not None and self.proposal.id == p.id:
            self.proposal = None  # at once: nothing may execute it while the decision is written
        self.turned_down(p, now)

        decision_id = None
        if self.session_id is not None:
            decision_id = self.recorder.new_decision_id()
            items = [
                [rec.UPDATE_PROPOSAL, [status.value, now, p.id]],
                *rec.decision_items(decision, now, decision_id),
            ]
            await self.recorder.synced(self.recorder.journal(items))  # the journal, never a SQLite lock
        self.hub.publish(ProposalMsg(proposal=p.model_copy(update={"status": status, "resolved_at": now})))
        self._publish_decision(decision, decision_id, now)
        self._publish_robot()
        return decision_id

    # ------------------------------------------------------------ record and views

    def _note(self, items: list[list]):
        """Journal records that send nothing; after shutdown has closed the record they are let go (logged)."""
        try:
            return self.recorder.journal(items)
        except RecordClosed:
            log.info("robot %s: not recorded, the study record is closed: %s", self.robot_id, items)
            return None

    def record_event(self, kind: str, details: dict):
        """Journal an event (never waits; `await self.recorder.synced(...)` the result to wait for its fsync)."""
        return self._note(
            [
                rec.event_item(
                    self.session_id, self.robot_id, self.session_time(), kind, self.people.stamp(details)
                )
            ]
        )

    def _publish_robot(self) -> None:
        self.hub.publish(RobotMsg(robot=self.view()))
        self._scene_proposal_otp()

    def _scene(self, method: str, *args) -> None:
        if self.scene is None:
            return
        try:
            getattr(self.scene, method)(*args)
        except Exception:  # the 3D view must never stop the live loop
            log.exception("scene.%s failed", method)

    def _scene_proposal_otp(self) -> None:
        """The 3D label shows the console's one OTP (web/js/state.js `otpView`): while a proposal with an OTP
        is pending, its OTP with the OTP classifier's probability of it in the proposal's frame."""
        p = self.proposal
        if self.scene is None or p is None or p.status != ProposalStatus.PENDING or p.otp is None:
            self._scene("update_proposal_otp", None)
            return
        probability = proposal_otp_probability(p, self.last_prediction)
        self._scene("update_proposal_otp", p.otp, probability)

    def view(self) -> RobotView:
        return RobotView(
            robot_id=self.robot_id,
            alive=self.alive,
            mode=self.mode,
            lease=self.lease.view(),
            estop=self.estop.view(),
            session_id=self.session_id,
            state=state_view(self.state, self.state_received_at),
            proposal=self.proposal,
            last_command=self.commands.last,
            model_version=self.model_version,
            armed=self.armed_at is not None,
            armed_at=self.armed_at,
            armed_by=self.armed_by,
            names=self.people.names(self.lease.holder, self.estop.by),
        )
