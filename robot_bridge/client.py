"""`RobotClient`: the server's end of one robot's link.

Subscribes to the robot's pose frames, state, acks and events (decoded into
protocol messages), sends commands with fresh ids and increasing sequence
numbers, sends heartbeats from a small thread, holds the controller liveliness
token the robot watches, and reports the robot's own liveliness.

Callbacks run on Zenoh threads; from asyncio wrap them with `link.to_loop`.
Blocking helpers (`send_and_wait`, `query_info`) must stay off the event loop.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections.abc import Callable

from policy.fact_schema import Otp
from robot_bridge.link import undeclare_all
from robot_bridge.primitives import Control, Primitive
from robot_bridge.protocol import (
    HEARTBEAT_PERIOD_S,
    MAX_COMMAND_AGE_S,
    PROTOCOL_VERSION,
    Command,
    CommandAck,
    Heartbeat,
    PoseFrame,
    ProgressEvent,
    ProtocolError,
    RobotInfo,
    RobotState,
    ack_key,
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
        self.malformed = 0
        self._beats = 0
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
        self._subscribe_json(state_key(self.robot_id), RobotState, callback)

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

    def _subscribe_json(self, key: str, cls: type, callback: Callable) -> None:
        def decode(payload: bytes):
            message = parse_robot_message(payload)
            if not isinstance(message, cls):
                raise ProtocolError(f"expected {cls.__name__} on {key}, got {message.type!r}")
            return message

        self._subscribe_raw(key, decode, callback)

    def _subscribe_raw(self, key: str, decode: Callable[[bytes], object], callback: Callable) -> None:
        def on_sample(sample) -> None:
            try:
                message = decode(sample.payload.to_bytes())
            except ProtocolError as exc:
                self.malformed += 1
                if self.malformed == 1 or self.malformed % 1000 == 0:
                    log.warning("malformed payload on %s (%d so far): %s", key, self.malformed, exc)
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
        """Publish a prepared command as is (tests use it to send stale or reordered ones)."""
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
        except ProtocolError as exc:
            self.malformed += 1
            log.warning("malformed ack: %s", exc)
            return
        if not isinstance(ack, CommandAck):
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
                log.warning("malformed robot info: %s", exc)
                continue
            if isinstance(message, RobotInfo):
                return message
        return None

    def close(self) -> None:
        self._heartbeat_stop.set()
        if self._heartbeat_thread is not None:
            self._heartbeat_thread.join(timeout=1.0)
        undeclare_all(self._entities)
