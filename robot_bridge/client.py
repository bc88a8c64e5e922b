"""`RobotClient`: the server's end of one robot's link.

Subscribes to the robot's pose frames, state, acks and events (decoded into
protocol messages), sends commands with fresh ids and increasing sequence
numbers, sends heartbeats from a small thread, holds the controller liveliness
token the robot watches, and reports the robot's own liveliness.

Callbacks run on Zenoh threads; from asyncio wrap them with `link.to_loop`.
Blocking helpers (`send_and_wait`, `query_info`, `verify`) must stay off the event loop.

Trust: `verify()` queries the robot's `info` and checks its protocol version and
id; `watch_bridges()` follows the robot's bridge-instance tokens. `problem()`
says why the link must not be commanded (no or wrong `info`, two bridges with
one robot id, the state `seq` going backwards); `publish` then refuses every
command but ESTOP and HOLD (stopping is always safe).
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections.abc import Callable

from policy.fact_schema import Otp
from policy.vocabulary import Control, Primitive
from robot_bridge.link import MAX_LOG_KEYS, RateLimitedLog, undeclare_all
from robot_bridge.protocol import (
    HEARTBEAT_PERIOD_S,
    MAX_COMMAND_AGE_S,
    PROTOCOL_VERSION,
    Command,
    CommandAck,
    ControlCommand,
    Heartbeat,
    PoseFrame,
    ProgressEvent,
    ProtocolError,
    RobotInfo,
    RobotState,
    ack_key,
    bridge_instances_key,
    command_key,
    controller_alive_key,
    event_key,
    heartbeat_key,
    info_key,
    new_command,
    parse_robot_message,
    pose_key,
    robot_alive_key,
    state_key,
)

log = logging.getLogger(__name__)
MALFORMED_LOG_INTERVAL_S = 5.0  # per (robot, key, reason)
ALWAYS_ALLOWED = (Control.ESTOP, Control.HOLD)  # sent even to a robot whose link is in doubt


class LinkRefused(RuntimeError):
    """The link to this robot is in doubt (see `RobotClient.problem`): the command was not sent."""


class RobotClient:
    def __init__(self, session, robot_id: str, server_id: str | None = None):
        self.session = session
        self.robot_id = robot_id
        self.server_id = server_id or f"server-{uuid.uuid4().hex[:8]}"
        # Microseconds since the epoch: a restarted server keeps counting upward.
        self._seq = time.time_ns() // 1000
        self._seq_lock = threading.Lock()
        self._pending: dict[str, tuple[threading.Event, list[CommandAck]]] = {}
        self._entities: list = []
        self._heartbeat_stop = threading.Event()
        self._heartbeat_thread: threading.Thread | None = None
        self.malformed = 0  # robot -> server payloads that did not decode, in all
        self.malformed_by_reason: dict[str, int] = {}  # "<key> <reason>" -> count
        self.last_malformed: dict[str, str] = {}  # "<key> <reason>" -> the latest full error text
        self._malformed_log = RateLimitedLog(log, MALFORMED_LOG_INTERVAL_S)
        self._beats = 0
        self.info: RobotInfo | None = None  # set by a successful `verify()`
        self._info_problem: str | None = None  # a failed `verify()` says why (the server verifies first)
        self._bridges: set[str] = set()
        self._last_state_seq: int | None = None
        self._seq_problem: str | None = None
        import zenoh

        self._cmd_pub = session.declare_publisher(
            command_key(robot_id),
            express=True,
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.INTERACTIVE_HIGH,
        )
        self._hb_pub = session.declare_publisher(heartbeat_key(robot_id), express=True)
        self._entities += [self._cmd_pub, self._hb_pub]
        self._entities.append(session.declare_subscriber(ack_key(robot_id), self._on_ack))
        self._ack_listeners: list[Callable[[CommandAck], None]] = []

    # ------------------------------------------------------------ control presence

    def attach(self, heartbeat_period_s: float | None = HEARTBEAT_PERIOD_S) -> None:
        """Declare the controller token and start heartbeats: the robot may now move on our commands.

        With `heartbeat_period_s=None` no thread is started: call `beat()` yourself, best from the
        loop that makes the decisions (e.g. an asyncio task), so that if that loop hangs the
        heartbeats stop and the robot holds, even though this process is still alive.
        """
        self._entities.append(
            self.session.liveliness().declare_token(controller_alive_key(self.robot_id, self.server_id))
        )
        if heartbeat_period_s is None:
            return
        self._heartbeat_stop.clear()
        self._heartbeat_thread = threading.Thread(
            target=self._heartbeat_loop,
            args=(heartbeat_period_s,),
            name=f"heartbeat-{self.robot_id}",
            daemon=True,
        )
        self._heartbeat_thread.start()

    def beat(self) -> None:
        """Send one heartbeat now."""
        self._beats += 1
        beat = Heartbeat(
            sender=self.server_id, seq=self._beats, sent_at=time.time(), protocol_version=PROTOCOL_VERSION
        )
        try:
            self._hb_pub.put(beat.to_bytes())
        except Exception:
            log.exception("heartbeat to %s failed", self.robot_id)

    def _heartbeat_loop(self, period: float) -> None:
        while not self._heartbeat_stop.wait(period):
            self.beat()

    # ------------------------------------------------------------ subscriptions

    def on_pose(self, callback: Callable[[PoseFrame], None]) -> None:
        self._subscribe_raw(pose_key(self.robot_id), PoseFrame.from_bytes, callback)

    def on_state(self, callback: Callable[[RobotState], None]) -> None:
        """State messages in seq order: one whose `seq` is not above the last is dropped and puts the link in
        doubt (`problem()`: two state streams share the robot id, or one is spoofed)."""

        import zenoh

        def checked(state: RobotState) -> None:
            if self._check_state_seq(state):
                callback(state)

        def on_alive(sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT:  # every bridge is gone: a new one starts a new stream
                self._last_state_seq, self._seq_problem = None, None

        self._entities.append(
            self.session.liveliness().declare_subscriber(robot_alive_key(self.robot_id), on_alive)
        )
        self._subscribe_json(state_key(self.robot_id), RobotState, checked)

    def on_event(self, callback: Callable[[ProgressEvent], None]) -> None:
        self._subscribe_json(event_key(self.robot_id), ProgressEvent, callback)

    def on_ack(self, callback: Callable[[CommandAck], None]) -> None:
        self._ack_listeners.append(callback)

    def on_robot_liveliness(self, callback: Callable[[bool], None]) -> None:
        """`callback(True)` when the robot's bridge is up (also if it already was), `False` when it goes."""
        import zenoh

        def on_sample(sample) -> None:
            callback(sample.kind == zenoh.SampleKind.PUT)

        self._entities.append(
            self.session.liveliness().declare_subscriber(
                robot_alive_key(self.robot_id), on_sample, history=True
            )
        )

    def watch_bridges(self) -> None:
        """Follow the robot's bridge-instance tokens: two at once mean two bridges share this robot id."""
        import zenoh

        def on_sample(sample) -> None:
            instance = str(sample.key_expr).rsplit("/", 1)[-1]
            if sample.kind == zenoh.SampleKind.PUT:
                self._bridges.add(instance)
                if len(self._bridges) > 1:
                    log.error("robot %s: %s", self.robot_id, self.problem())
            else:
                self._bridges.discard(instance)
                self._last_state_seq, self._seq_problem = None, None  # a bridge left: judge the stream anew

        self._entities.append(
            self.session.liveliness().declare_subscriber(
                bridge_instances_key(self.robot_id), on_sample, history=True
            )
        )

    # ------------------------------------------------------------ trust

    def problem(self) -> str | None:
        """Why this robot must not be commanded now (None: the link looks sound)."""
        if self._info_problem is not None:
            return self._info_problem
        if len(self._bridges) > 1:
            return (
                f"{len(self._bridges)} bridges claim robot id {self.robot_id!r} "
                f"({', '.join(sorted(self._bridges))}): stop all but one"
            )
        return self._seq_problem

    def verify(self, timeout: float = 2.0) -> str | None:
        """Query `info` and check the robot's protocol version and id; returns `problem()`. Blocking."""
        info = self.query_info(timeout=timeout)
        if info is None:
            self._info_problem = f"robot {self.robot_id!r} did not answer its info query within {timeout} s"
        elif info.protocol_version != PROTOCOL_VERSION:
            self._info_problem = (
                f"robot {self.robot_id!r} speaks protocol version {info.protocol_version}; "
                f"this server speaks {PROTOCOL_VERSION}"
            )
        elif info.robot_id != self.robot_id:
            self._info_problem = f"the robot on {self.robot_id!r}'s keys calls itself {info.robot_id!r}"
        else:
            self.info, self._info_problem = info, None
        return self.problem()

    def _check_state_seq(self, state: RobotState) -> bool:
        """False (and the link in doubt) for a state whose seq is not above the last one: it is dropped."""
        last = self._last_state_seq
        self._last_state_seq = state.seq if last is None else max(last, state.seq)
        if last is not None and state.seq <= last and self._seq_problem is None:
            self._seq_problem = (
                f"robot {self.robot_id!r}'s state seq went backwards ({state.seq} after {last}): "
                "two bridges may share this robot id"
            )
            log.error("%s", self._seq_problem)
        return last is None or state.seq > last

    def _note_malformed(self, where: str, exc: ProtocolError) -> None:
        key = f"{where} {exc.reason}"
        if key not in self.malformed_by_reason and len(self.malformed_by_reason) >= MAX_LOG_KEYS:
            key = f"{where} other"  # a bounded health view, whatever a peer sends
        self.malformed += 1
        self.malformed_by_reason[key] = self.malformed_by_reason.get(key, 0) + 1
        self.last_malformed[key] = str(exc)[:300]
        self._malformed_log.warn(
            (where, exc.reason),
            "robot %s: malformed %s payload (%d in all): %s",
            self.robot_id,
            where,
            self.malformed,
            str(exc)[:200],
        )

    def _subscribe_json(self, key: str, cls: type, callback: Callable) -> None:
        def decode(payload: bytes):
            message = parse_robot_message(payload)
            if not isinstance(message, cls):
                raise ProtocolError(
                    f"expected {cls.__name__} on {key}, got {message.type!r}", f"wrong key: {message.type}"
                )
            if message.robot_id != self.robot_id:
                raise ProtocolError(
                    f"{message.type} of robot {message.robot_id!r} on {self.robot_id!r}'s key",
                    "robot_id mismatch",
                )
            return message

        self._subscribe_raw(key, decode, callback)

    def _subscribe_raw(self, key: str, decode: Callable[[bytes], object], callback: Callable) -> None:
        where = key.rsplit("/", 1)[-1]

        def on_sample(sample) -> None:
            try:
                message = decode(sample.payload.to_bytes())
            except ProtocolError as exc:
                self._note_malformed(where, exc)
                return
            try:
                callback(message)
            except Exception:
                log.exception("callback for %s failed", key)

        self._entities.append(self.session.declare_subscriber(key, on_sample))

    # ------------------------------------------------------------ commands

    def send(
        self, action: Primitive | Control, otp: Otp | None = None, ttl_s: float = MAX_COMMAND_AGE_S
    ) -> Command:
        """Stamp and publish a command; its ack arrives through `on_ack`."""
        command = self.make_command(action, otp, ttl_s)
        self.publish(command)
        return command

    def make_command(
        self, action: Primitive | Control, otp: Otp | None = None, ttl_s: float = MAX_COMMAND_AGE_S
    ) -> Command:
        """A command with a fresh id and the next sequence number, stamped now."""
        with self._seq_lock:
            self._seq += 1
            seq = self._seq
        return new_command(
            action, sender=self.server_id, seq=seq, command_id=uuid.uuid4().hex, otp=otp, ttl_s=ttl_s
        )

    def publish(self, command: Command) -> None:
        """Publish a prepared command as is (tests use it to send stale or reordered ones).

        Raises `LinkRefused` while `problem()` is set, unless the command is ESTOP or HOLD."""
        problem = self.problem()
        if problem is not None and not (
            isinstance(command, ControlCommand) and command.control in ALWAYS_ALLOWED
        ):
            raise LinkRefused(f"{command.type} not sent: {problem}")
        self._cmd_pub.put(command.to_bytes())

    def send_and_wait(
        self,
        action: Primitive | Control,
        otp: Otp | None = None,
        timeout: float = 1.0,
        ttl_s: float = MAX_COMMAND_AGE_S,
    ) -> CommandAck | None:
        """Send and block until the robot acknowledges (None on timeout). Not on the event loop."""
        return self.publish_and_wait(self.make_command(action, otp, ttl_s), timeout)

    def publish_and_wait(self, command: Command, timeout: float = 1.0) -> CommandAck | None:
        done, box = threading.Event(), []
        self._pending[command.command_id] = (done, box)
        try:
            self.publish(command)
            done.wait(timeout)
        finally:
            self._pending.pop(command.command_id, None)
        return box[0] if box else None

    def _on_ack(self, sample) -> None:
        try:
            ack = parse_robot_message(sample.payload.to_bytes())
            if not isinstance(ack, CommandAck):
                raise ProtocolError(f"expected CommandAck on ack, got {ack.type!r}", f"wrong key: {ack.type}")
            if ack.robot_id != self.robot_id:
                raise ProtocolError(
                    f"ack from robot {ack.robot_id!r} on {self.robot_id!r}'s key", "robot_id mismatch"
                )
        except ProtocolError as exc:
            self._note_malformed("ack", exc)
            return
        waiter = self._pending.get(ack.command_id)
        if waiter is not None:
            waiter[1].append(ack)
            waiter[0].set()
        for listener in self._ack_listeners:
            try:
                listener(ack)
            except Exception:
                log.exception("ack listener failed")

    # ------------------------------------------------------------ queries

    def query_info(self, timeout: float = 1.0) -> RobotInfo | None:
        """Ask the robot for its info and counters (None if it does not answer). Blocking."""
        for reply in self.session.get(info_key(self.robot_id), timeout=timeout):
            sample = reply.ok
            if sample is None:
                continue
            try:
                message = parse_robot_message(sample.payload.to_bytes())
            except ProtocolError as exc:
                self._note_malformed("info", exc)
                continue
            if isinstance(message, RobotInfo):
                return message
        return None

    def close(self) -> None:
        self._heartbeat_stop.set()
        if self._heartbeat_thread is not None:
            self._heartbeat_thread.join(timeout=1.0)
        undeclare_all(self._entities)
