"""The robot side's rules, free of Zenoh: command gating, the safety watchdog, events.

`RobotRuntime` wraps a `RobotBackend`. The bridge feeds it decoded messages and
liveliness changes from Zenoh threads and ticks it from its loop; a lock
serialises everything, so the backend sees one caller at a time.

Rules (docs/PROTOCOL.md, "Robot-side rules"):
- ESTOP is always obeyed (stopping is always safe) and latches: until RESET every
  other command is refused with ESTOP_LATCHED.
- Any other command is refused if stamped too far in the future (CLOCK_SKEW),
  past its expiry or older than MAX_COMMAND_AGE_S (EXPIRED), or if its seq is
  not above the last one seen from the same sender (OUT_OF_ORDER).
- A moving primitive is held when the last controller liveliness token goes
  away (SERVER_LOST) or nothing valid arrived for HEARTBEAT_TIMEOUT_S
  (HEARTBEAT_STALE); only an explicit RESUME or a new primitive moves it again.
- A heartbeat counts as contact only if its sender holds a live controller token
  (`.../controller/<sender>`): a stranger's heartbeats cannot keep a robot moving.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import fields

import numpy as np

from policy.vocabulary import Control
from robot_bridge.backend import BackendRefusal, BackendState, RobotBackend
from robot_bridge.link import RateLimitedLog
from robot_bridge.protocol import (
    HEARTBEAT_TIMEOUT_S,
    MAX_CLOCK_SKEW_S,
    MAX_COMMAND_AGE_S,
    PROTOCOL_VERSION,
    BridgeCounters,
    CommandAck,
    ControlCommand,
    EventKind,
    Heartbeat,
    HoldReason,
    PoseFrame,
    PrimitiveCommand,
    ProgressEvent,
    RefusalReason,
    RobotInfo,
    RobotState,
)

log = logging.getLogger(__name__)

MALFORMED_LOG_INTERVAL_S = (
    5.0  # per (where, reason): the first is logged at once, then one summary per interval
)
MAX_MALFORMED_REASONS = 64  # distinct reasons tracked for rate limiting; more share one "other" entry
_CONTROL_EVENTS = {
    Control.HOLD: EventKind.HELD,
    Control.RESUME: EventKind.RESUMED,
    Control.REVERSE: EventKind.REVERSED,
    Control.ESTOP: EventKind.ESTOPPED,
    Control.RESET: EventKind.RESET,
}


class _Refused(Exception):
    def __init__(self, reason: RefusalReason, detail: str):
        super().__init__(detail)
        self.reason, self.detail = reason, detail


class RobotRuntime:
    def __init__(
        self,
        backend: RobotBackend,
        robot_id: str,
        emit_event: Callable[[ProgressEvent], None] = lambda event: None,
        clock: Callable[[], float] = time.time,
        monotonic: Callable[[], float] = time.monotonic,
        heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S,
    ):
        self.backend = backend
        self.robot_id = robot_id
        self._emit = emit_event
        self._clock, self._mono = clock, monotonic
        self._heartbeat_timeout_s = heartbeat_timeout_s
        self._lock = threading.RLock()
        self._last_seq: dict[str, int] = {}
        self._last_contact = monotonic()
        self._controllers: set[str] = set()
        self._estopped = False
        self._hold_reason: HoldReason | None = None
        self._command_id: str | None = None
        self._progress_bucket = 0
        self._state_seq = 0
        self._pose_seq = 0
        self._counts = {
            "malformed": 0,
            "accepted": 0,
            "refused": 0,
            "heartbeats": 0,
            "heartbeats_ignored": 0,
            "pose_frames": 0,
        }
        self._malformed_limiter = RateLimitedLog(log, MALFORMED_LOG_INTERVAL_S, monotonic)

    # ------------------------------------------------------------ inputs

    def handle_command(self, command: PrimitiveCommand | ControlCommand) -> CommandAck:
        with self._lock:
            now = self._clock()
            try:
                self._gate(command, now)
                self._apply(command)
            except _Refused as refusal:
                self._counts["refused"] += 1
                log.info("refused %s %s: %s", command.type, command.command_id, refusal.detail)
                return CommandAck(
                    robot_id=self.robot_id,
                    command_id=command.command_id,
                    seq=command.seq,
                    accepted=False,
                    reason=refusal.reason,
                    detail=refusal.detail,
                    received_at=now,
                )
            self._counts["accepted"] += 1
            self._last_contact = self._mono()
            return CommandAck(
                robot_id=self.robot_id,
                command_id=command.command_id,
                seq=command.seq,
                accepted=True,
                received_at=now,
            )

    def handle_heartbeat(self, heartbeat: Heartbeat) -> bool:
        """Counts a heartbeat as contact unless it speaks another protocol version or its sender holds
        no live controller token (a stranger's heartbeats must not keep a robot moving)."""
        with self._lock:
            if heartbeat.protocol_version != PROTOCOL_VERSION:
                self.note_malformed(
                    "heartbeat",
                    f"protocol version {heartbeat.protocol_version} != {PROTOCOL_VERSION}",
                    "protocol_version",
                )
                return False
            if heartbeat.sender not in {key.rsplit("/", 1)[-1] for key in self._controllers}:
                self._counts["heartbeats_ignored"] += 1
                self._malformed_limiter.warn(
                    ("heartbeat", "no controller token"),
                    "ignored heartbeat(s) from %r: it holds no live controller token",
                    heartbeat.sender,
                )
                return False
            self._counts["heartbeats"] += 1
            self._last_contact = self._mono()
            return True

    def controller_appeared(self, key: str) -> None:
        with self._lock:
            self._controllers.add(key)
            log.info("controller %s is live (%d live)", key, len(self._controllers))

    def controller_lost(self, key: str) -> None:
        with self._lock:
            self._controllers.discard(key)
            log.warning("controller %s is gone (%d live)", key, len(self._controllers))
            if not self._controllers:
                self._safety_hold(HoldReason.SERVER_LOST)

    def note_malformed(self, where: str, problem: str, reason: str | None = None) -> None:
        """Count a bad payload; log each (where, reason) at once, then at most one summary per interval."""
        with self._lock:
            self._counts["malformed"] += 1
            self._malformed_limiter.warn(
                (where, reason or problem[:80]),
                "ignored malformed payload(s) on %s (%d in all): %s",
                where,
                self._counts["malformed"],
                problem[:200],
            )

    # ------------------------------------------------------------ loop

    def tick(self, dt: float) -> None:
        """Advance the backend and enforce the heartbeat watchdog; call at >= 20 Hz."""
        with self._lock:
            before = self.backend.state()
            if before.moving and self._mono() - self._last_contact > self._heartbeat_timeout_s:
                self._safety_hold(HoldReason.HEARTBEAT_STALE)
            self.backend.step(dt)
            after = self.backend.state()
            if (
                before.primitive is not None
                and after.primitive is not before.primitive
                and not self._estopped
            ):
                self._event(EventKind.DONE, after, primitive=before.primitive, progress=1.0)
                self._command_id = None
            if after.primitive is not None and after.primitive is not before.primitive:
                # the backend chained one by itself (the sim's experimenter runs STORAGE_EXCHANGE)
                self._progress_bucket = 0
                self._event(EventKind.STARTED, after)
            elif after.moving and int(after.progress * 10) != self._progress_bucket:
                self._progress_bucket = int(after.progress * 10)
                self._event(EventKind.PROGRESS, after)

    # ------------------------------------------------------------ outputs

    def robot_state(self) -> RobotState:
        """The robot now, as a wire message."""
        with self._lock:
            return self._state_message(self.backend.state())

    def outgoing(self) -> list[tuple[RobotState, PoseFrame]]:
        """State + pose messages for every backend sample since the last call (replay: one per row)."""
        with self._lock:
            out = []
            for state, keypoints in self.backend.samples():
                out.append((self._state_message(state), self._pose_message(state.t, keypoints)))
            return out

    def _state_message(self, s: BackendState) -> RobotState:
        self._state_seq += 1
        facts = {f.name: getattr(s, f.name) for f in fields(s)}  # the backend's FACT columns, as they are
        facts["progress"] = min(1.0, max(0.0, s.progress))
        return RobotState(
            **facts,
            robot_id=self.robot_id,
            seq=self._state_seq,
            stamp=self._clock(),
            hold_reason=self._hold_reason if s.held else None,
            estopped=self._estopped,
            controllers=len(self._controllers),
        )

    def _pose_message(self, t: float, keypoints: np.ndarray | None) -> PoseFrame:
        self._pose_seq += 1
        self._counts["pose_frames"] += 1
        if keypoints is None:
            return PoseFrame(self._pose_seq, self._clock(), t, np.zeros((25, 4)), detected=False)
        return PoseFrame(self._pose_seq, self._clock(), t, keypoints, detected=True)

    def counters(self) -> BridgeCounters:
        with self._lock:
            return BridgeCounters(**self._counts)

    def info(self, pose_rate_hz: float, pose_dtype: str) -> RobotInfo:
        return RobotInfo(
            robot_id=self.robot_id,
            protocol_version=PROTOCOL_VERSION,
            backend=self.backend.name,
            primitives=self.backend.primitives,
            controls=self.backend.controls,
            pose_rate_hz=pose_rate_hz,
            pose_dtype=pose_dtype,
            heartbeat_timeout_s=self._heartbeat_timeout_s,
            counters=self.counters(),
        )

    # ------------------------------------------------------------ internals

    def _gate(self, command: PrimitiveCommand | ControlCommand, now: float) -> None:
        is_control = isinstance(command, ControlCommand)
        if is_control and command.control is Control.ESTOP:
            return  # always obeyed
        if self._estopped and not (is_control and command.control is Control.RESET):
            raise _Refused(RefusalReason.ESTOP_LATCHED, "e-stop is latched; send RESET first")
        if command.issued_at - now > MAX_CLOCK_SKEW_S:
            raise _Refused(
                RefusalReason.CLOCK_SKEW,
                f"issued {command.issued_at - now:.3f} s in the robot's future; synchronise the clocks",
            )
        if now > command.expires_at:
            raise _Refused(RefusalReason.EXPIRED, f"expired {now - command.expires_at:.3f} s ago")
        if now - command.issued_at > MAX_COMMAND_AGE_S:
            raise _Refused(
                RefusalReason.EXPIRED,
                f"issued {now - command.issued_at:.3f} s ago (limit {MAX_COMMAND_AGE_S} s)",
            )
        last = self._last_seq.get(command.sender)
        if last is not None and command.seq <= last:
            raise _Refused(
                RefusalReason.OUT_OF_ORDER, f"seq {command.seq} from {command.sender!r} is not after {last}"
            )
        self._last_seq[command.sender] = command.seq

    def _apply(self, command: PrimitiveCommand | ControlCommand) -> None:
        try:
            if isinstance(command, PrimitiveCommand):
                self.backend.execute(command.primitive, command.otp)
                self._hold_reason = None
                self._command_id = command.command_id
                self._progress_bucket = 0
                self._event(EventKind.STARTED, self.backend.state(), primitive=command.primitive)
                return
            self._apply_control(command.control)
        except BackendRefusal as exc:
            reason = RefusalReason.UNSUPPORTED if exc.unsupported else RefusalReason.NOT_POSSIBLE
            raise _Refused(reason, exc.reason) from None
        self._event(_CONTROL_EVENTS[command.control], self.backend.state(), hold_reason=self._hold_reason)

    def _apply_control(self, control: Control) -> None:
        if control is Control.ESTOP:
            self.backend.stop()
            self._estopped, self._hold_reason = True, HoldReason.ESTOP
        elif control is Control.RESET:
            self.backend.reset()
            self._estopped, self._hold_reason = False, None
        elif control is Control.HOLD:
            self.backend.hold()
            self._hold_reason = HoldReason.OPERATOR
        elif control is Control.RESUME:
            self.backend.resume()
            self._hold_reason = None
        elif control is Control.REVERSE:
            self.backend.reverse()

    def _safety_hold(self, reason: HoldReason) -> None:
        state = self.backend.state()
        if not state.moving:
            return
        log.warning("holding %s: %s", state.primitive.value if state.primitive else "-", reason.value)
        self.backend.hold()
        self._hold_reason = reason
        self._event(EventKind.HELD, self.backend.state(), hold_reason=reason)

    def _event(
        self, kind: EventKind, state: BackendState, primitive=None, progress=None, hold_reason=None
    ) -> None:
        event = ProgressEvent(
            robot_id=self.robot_id,
            kind=kind,
            primitive=primitive or state.primitive,
            command_id=self._command_id,
            progress=min(1.0, max(0.0, state.progress if progress is None else progress)),
            hold_reason=hold_reason,
            stamp=self._clock(),
            t=state.t,
        )
        try:
            self._emit(event)
        except Exception:  # a failing publisher must not break command handling
            log.exception("could not publish %s event", kind.value)
