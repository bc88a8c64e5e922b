"""The robot-side process: a `RobotBackend` on the Zenoh link.

Publishes pose frames and robot state at `rate_hz`, answers commands with acks,
reports progress events, declares the robot's liveliness token, serves the
robot-info queryable and watches the controllers' liveliness tokens. All rules
(command gating, e-stop latch, safety holds) are in `RobotRuntime`; this module
only wires it to Zenoh and runs the loop.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from robot_bridge.backend import RobotBackend
from robot_bridge.link import LinkConfig, open_session, undeclare_all
from robot_bridge.protocol import (
    HEARTBEAT_TIMEOUT_S,
    ControlCommand,
    Heartbeat,
    PrimitiveCommand,
    ProtocolError,
    ack_key,
    bridge_instance_key,
    bridge_instances_key,
    camera_key,
    command_key,
    controllers_key,
    event_key,
    heartbeat_key,
    info_key,
    parse_server_message,
    pose_key,
    robot_alive_key,
    state_key,
)
from robot_bridge.runtime import RobotRuntime

log = logging.getLogger(__name__)

SAFETY_TICK_HZ = 50.0  # the watchdog runs at least this often, whatever the pose rate
LOOP_ERROR_LOG_INTERVAL_S = 5.0


@dataclass(frozen=True)
class BridgeConfig:
    robot_id: str
    link: LinkConfig = field(default_factory=LinkConfig)
    rate_hz: float = 30.0  # pose frames and robot state
    pose_dtype: Literal["float32", "float64"] = "float64"
    speed: float = 1.0  # backend time per wall-clock second (replay faster than real time)
    heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S
    camera_hz: float = 4.0  # camera frames of a backend that has cameras (0: none are published)

    def __post_init__(self) -> None:
        if self.camera_hz and not 0.1 <= self.camera_hz <= 60.0:
            raise ValueError(f"camera rate {self.camera_hz} Hz: expected 0 (off) or 0.1-60 Hz")
        if not 1.0 <= self.rate_hz <= 200.0:
            raise ValueError(f"pose rate {self.rate_hz} Hz: expected 1-200 Hz")
        if not 0.01 <= self.speed <= 1000.0:
            raise ValueError(f"speed {self.speed}: expected 0.01-1000")
        if not 0.1 <= self.heartbeat_timeout_s <= 0.48:
            # above ~0.48 s a robot could no longer hold within 0.5 s of its server's last heartbeat
            raise ValueError(f"heartbeat timeout {self.heartbeat_timeout_s} s: expected 0.1-0.48 s")


class Bridge:
    """Run with `start()`, then `run(stop)` until `stop` is set; `close()` releases everything."""

    def __init__(self, config: BridgeConfig, backend: RobotBackend):
        self.config = config
        self.backend = backend
        self.runtime = RobotRuntime(
            backend,
            config.robot_id,
            emit_event=self._publish_event,
            heartbeat_timeout_s=config.heartbeat_timeout_s,
        )
        self._session = None
        self._entities: list = []
        self._event_pub = None
        self._camera_pubs: dict[str, object] = {}
        self._cameras = None  # the CameraPublisher thread, when the backend has cameras
        self._next_publish = 0.0  # monotonic time of the next pose + state publish
        self._stop = threading.Event()
        self.instance = ""
        self.duplicate_of: str | None = None  # set when an older bridge serves the same robot id

    # ------------------------------------------------------------ setup

    def start(self) -> None:
        import zenoh

        rid = self.config.robot_id
        self._session = session = open_session(self.config.link)
        # Acks may block on a full queue (they are sent outside the runtime's lock); a live robot's frames,
        # state and events are dropped instead, so a congested link never stalls the safety loop. A
        # recording (nothing moves) blocks instead, so that every row arrives.
        drop, block = zenoh.CongestionControl.DROP, zenoh.CongestionControl.BLOCK
        stream = block if self.backend.lossless_stream else drop
        high = zenoh.Priority.INTERACTIVE_HIGH
        self._pose_pub = session.declare_publisher(
            pose_key(rid), express=True, congestion_control=stream, priority=zenoh.Priority.DATA_HIGH
        )
        self._state_pub = session.declare_publisher(state_key(rid), congestion_control=stream, priority=high)
        self._ack_pub = session.declare_publisher(
            ack_key(rid), express=True, congestion_control=block, priority=high
        )
        self._event_pub = session.declare_publisher(
            event_key(rid), express=True, congestion_control=drop, priority=high
        )
        liveliness = session.liveliness()
        # Zenoh ids are hex; the start time orders two bridges that claim the same robot id.
        self.instance = f"{time.time_ns()}-{session.zid()}"
        self._entities += [
            liveliness.declare_subscriber(bridge_instances_key(rid), self._on_instance, history=True),
            liveliness.declare_token(bridge_instance_key(rid, self.instance)),
        ]
        self._entities += [
            self._pose_pub,
            self._state_pub,
            self._ack_pub,
            self._event_pub,
            session.declare_subscriber(command_key(rid), self._on_command),
            session.declare_subscriber(heartbeat_key(rid), self._on_heartbeat),
            session.declare_queryable(info_key(rid), self._on_info_query),
            liveliness.declare_subscriber(controllers_key(rid), self._on_controller, history=True),
            liveliness.declare_token(robot_alive_key(rid)),  # last: announce only when ready
        ]
        self._start_cameras()
        log.info("bridge for robot %s (%s backend) is up", rid, self.backend.name)

    def _start_cameras(self) -> None:
        """Camera frames (robot_bridge/camera.py) from their own thread: never a wait in the safety loop."""
        make_source = getattr(self.backend, "camera_source", None)
        if make_source is None or not self.config.camera_hz:
            return
        from robot_bridge.camera import CameraPublisher

        source = make_source(self.runtime._lock)  # None: this robot has no camera configured
        if source is not None:
            self._cameras = CameraPublisher(source, self._put_camera, self.config.camera_hz)
            self._cameras.start()

    def _put_camera(self, camera: str, payload: bytes) -> None:
        import zenoh

        pub = self._camera_pubs.get(camera)
        if pub is None:  # newest wins: dropped under congestion, below every other stream's priority
            pub = self._session.declare_publisher(
                camera_key(self.config.robot_id, camera),
                express=True,
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.BACKGROUND,
            )
            self._camera_pubs[camera] = pub
            self._entities.insert(0, pub)
        pub.put(payload)

    def close(self) -> None:
        if self._cameras is not None:
            self._cameras.stop()
        undeclare_all(self._entities)
        if self._session is not None:
            self._session.close()
            self._session = None
        self.backend.close()

    # ------------------------------------------------------------ loop

    def run(self, stop: threading.Event, max_seconds: float | None = None) -> None:
        """Tick the backend, publish at `rate_hz`; returns when `stop` is set (or a duplicate is found)."""
        self._stop = stop
        if self.duplicate_of is not None:
            stop.set()
        tick = 1.0 / max(self.config.rate_hz, SAFETY_TICK_HZ)
        start = last = time.monotonic()
        self._next_publish = start
        failures, failure_logged_at = 0, -1e9
        while not stop.is_set():
            now = time.monotonic()
            if max_seconds is not None and now - start >= max_seconds:
                return
            # A backend bug must stop neither the safety loop nor the state stream (the server should
            # see the robot is there but stuck); it is logged, though not 50 times a second.
            for step in (lambda: self.runtime.tick((now - last) * self.config.speed), self._publish_if_due):  # noqa: B023 (called at once)
                try:
                    step()
                except Exception:
                    failures += 1
                    if now - failure_logged_at >= LOOP_ERROR_LOG_INTERVAL_S:
                        log.exception("bridge loop step failed (%d failures so far)", failures)
                        failure_logged_at = now
            last = now
            stop.wait(max(0.0, min(self._next_publish, now + tick) - time.monotonic()))

    def _publish_if_due(self) -> None:
        now = time.monotonic()
        if now < self._next_publish:
            return
        self._next_publish += 1.0 / self.config.rate_hz
        if self._next_publish < now:  # fell behind (machine busy): skip, do not burst
            self._next_publish = now + 1.0 / self.config.rate_hz
        self._publish_frame_and_state()

    def _publish_frame_and_state(self) -> None:
        for state, frame in self.runtime.outgoing():
            self._pose_pub.put(frame.to_bytes(self.config.pose_dtype))
            self._state_pub.put(state.to_bytes())

    # ------------------------------------------------------------ Zenoh callbacks (Zenoh threads)

    def _decode(self, sample, where: str):
        try:
            return parse_server_message(sample.payload.to_bytes())
        except ProtocolError as exc:
            self.runtime.note_malformed(where, str(exc), exc.reason)
        except Exception as exc:  # e.g. bytes that are not UTF-8 JSON at all
            self.runtime.note_malformed(where, f"{type(exc).__name__}: {exc}", type(exc).__name__)
        return None

    def _on_command(self, sample) -> None:
        message = self._decode(sample, "cmd")
        try:
            if isinstance(message, (PrimitiveCommand, ControlCommand)):
                ack = self.runtime.handle_command(message)
                self._ack_pub.put(ack.to_bytes())
            elif message is not None:
                self.runtime.note_malformed(
                    "cmd", f"a {message.type!r} message on the command key", f"wrong key: {message.type}"
                )
        except Exception:
            log.exception("handling a command failed")

    def _on_heartbeat(self, sample) -> None:
        message = self._decode(sample, "heartbeat")
        if message is None:
            return
        if not isinstance(message, Heartbeat):
            self.runtime.note_malformed(
                "heartbeat", f"a {message.type!r} message on the heartbeat key", f"wrong key: {message.type}"
            )
            return
        self.runtime.handle_heartbeat(message)

    def _on_controller(self, sample) -> None:
        import zenoh

        key = str(sample.key_expr)
        if sample.kind == zenoh.SampleKind.PUT:
            self.runtime.controller_appeared(key)
        else:
            self.runtime.controller_lost(key)

    def _on_instance(self, sample) -> None:
        """Another bridge for the same robot id: the younger one stops (two would both obey commands)."""
        import zenoh

        other = str(sample.key_expr).rsplit("/", 1)[-1]
        if sample.kind != zenoh.SampleKind.PUT or other == self.instance:
            return
        if _started_ns(other) < _started_ns(self.instance):
            log.error(
                "robot %s is already served by bridge %s: this bridge stops", self.config.robot_id, other
            )
            self.duplicate_of = other
            self._stop.set()
        else:
            log.error(
                "a second bridge (%s) claims robot %s; it will stop itself", other, self.config.robot_id
            )

    def _on_info_query(self, query) -> None:
        try:
            info = self.runtime.info(self.config.rate_hz, self.config.pose_dtype)
            query.reply(info_key(self.config.robot_id), info.to_bytes())
        except Exception:
            log.exception("answering the info query failed")

    def _publish_event(self, event) -> None:
        if self._event_pub is not None:
            self._event_pub.put(event.to_bytes())


def build_backend(
    kind: str, *, seed: int = 0, participant: int = 0, file: Path | None = None, autoplay: bool = False
) -> RobotBackend:
    """The backend named on the command line; heavy imports happen only here."""
    if kind == "sim":
        from robot_bridge.sim.backend import SimBackend

        return SimBackend.create(seed=seed, participant=participant)
    if kind == "replay":
        if file is None:
            raise ValueError("the replay backend needs --file FACT.csv")
        from robot_bridge.replay_backend import ReplayBackend

        return ReplayBackend.from_file(file, autoplay=autoplay)
    raise ValueError(f"unknown backend {kind!r}: expected sim or replay")


def run_bridge(config: BridgeConfig, backend: RobotBackend, stop: threading.Event | None = None) -> None:
    """Start a bridge and run it until `stop` is set (or SIGINT / SIGTERM in the main thread)."""
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        import signal

        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, lambda *_: stop.set())
    bridge = Bridge(config, backend)
    try:
        bridge.start()
        bridge.run(stop)
    finally:
        bridge.close()
    if bridge.duplicate_of is not None:
        raise DuplicateRobotError(
            f"robot id {config.robot_id!r} is already served by another bridge ({bridge.duplicate_of}); "
            "stop that one or choose another --robot id"
        )


class DuplicateRobotError(RuntimeError):
    """Another bridge already serves this robot id."""


def _started_ns(instance: str) -> int:
    try:
        return int(instance.split("-", 1)[0])
    except ValueError:
        return 0  # not ours to judge: treat the stranger as older, and stop
