"""The newest camera frame of every robot's cameras, kept in memory for the console (docs/API.md, Cameras).

One Zenoh subscriber per robot on `handover/v1/robot/<id>/camera/*` (robot_bridge/protocol/keys.py), declared
when the server found the robot (a per-robot key, so the secure link's access rules can name it). Frames
are stored from the Zenoh thread under a lock, newest wins (a frame with an older stamp than the kept one
is dropped), nothing is queued; the console polls `GET /api/robots/{id}/cameras/{name}.jpg`. Frames are a
view for the wizard, never a safety input. With `record_cameras` on, every kept frame is also written as a
JPEG file (`<database>.cameras/<robot>/<camera>/<stamp>-<seq>.jpg`, 0600) by a writer thread behind a
bounded queue: a slow disk drops recorded frames (counted), never delays the live ones.
"""

from __future__ import annotations

import logging
import os
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from robot_bridge.protocol import CameraFrame, ProtocolError, cameras_key, robot_id_from_key

log = logging.getLogger(__name__)

MAX_CAMERAS = 64  # (robot, camera) pairs kept; a flood of forged names cannot grow memory past this
MALFORMED_LOG_INTERVAL_S = 5.0
RECORD_QUEUE = 256  # frames waiting for the disk; more are dropped (and counted)


@dataclass(frozen=True)
class StoredFrame:
    frame: CameraFrame
    received_at: float  # server wall clock


class CameraCache:
    def __init__(self, clock=time.time, record_dir: Path | None = None):
        self._clock = clock
        self._lock = threading.Lock()
        self._frames: dict[tuple[str, str], StoredFrame] = {}
        self.malformed = 0
        self.dropped_older = 0
        self.recorded = 0
        self.record_dropped = 0
        self._logged_at = -1e9
        self.record_dir = record_dir
        self._record_queue: queue.Queue = queue.Queue(RECORD_QUEUE)
        self._writer: threading.Thread | None = None
        if record_dir is not None:
            self._writer = threading.Thread(target=self._write_forever, name="camera-recorder", daemon=True)
            self._writer.start()

    def close(self) -> None:
        """Write what is queued, then stop the recorder (no-op when not recording)."""
        if self._writer is not None:
            self._record_queue.put(None)
            self._writer.join(timeout=10.0)
            self._writer = None

    def _write_forever(self) -> None:
        assert self.record_dir is not None
        while (item := self._record_queue.get()) is not None:
            robot_id, frame = item
            folder = self.record_dir / robot_id / frame.camera
            try:
                folder.mkdir(parents=True, exist_ok=True, mode=0o700)
                path = folder / f"{frame.stamp:.6f}-{frame.seq}.jpg"
                fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
                with os.fdopen(fd, "wb") as out:
                    out.write(frame.data)
                self.recorded += 1
            except OSError as exc:
                self.record_dropped += 1
                log.warning("could not record a camera frame in %s: %s", folder, exc)

    def subscribe(self, session, robot_id: str):
        """Declare the subscriber to `robot_id`'s cameras on `session`; returns it (the caller undeclares it)."""
        return session.declare_subscriber(cameras_key(robot_id), self.on_sample)

    def on_sample(self, sample) -> None:
        self.put(str(sample.key_expr), sample.payload.to_bytes())

    def put(self, key: str, payload: bytes) -> bool:
        """Keep `payload` if it is a valid frame newer than the one kept for its key; says whether it was."""
        try:
            robot_id = robot_id_from_key(key)
            frame = CameraFrame.from_bytes(payload)
            if key.rsplit("/", 1)[-1] != frame.camera:
                raise ProtocolError(f"camera frame {frame.camera!r} on the key {key!r}", "camera: key")
        except ProtocolError as exc:
            self.malformed += 1
            now = time.monotonic()
            if now - self._logged_at >= MALFORMED_LOG_INTERVAL_S:
                log.warning("malformed camera frame on %s: %s (%d so far)", key, exc, self.malformed)
                self._logged_at = now
            return False
        slot = (robot_id, frame.camera)
        with self._lock:
            kept = self._frames.get(slot)
            if kept is not None and frame.stamp < kept.frame.stamp:
                self.dropped_older += 1
                return False
            if kept is None and len(self._frames) >= MAX_CAMERAS:
                oldest = min(self._frames, key=lambda s: self._frames[s].received_at)
                del self._frames[oldest]
            self._frames[slot] = StoredFrame(frame, self._clock())
        if self._writer is not None:
            try:
                self._record_queue.put_nowait((robot_id, frame))
            except queue.Full:
                self.record_dropped += 1
        return True

    def get(self, robot_id: str, camera: str) -> StoredFrame | None:
        with self._lock:
            return self._frames.get((robot_id, camera))

    def cameras(self, robot_id: str) -> list[StoredFrame]:
        with self._lock:
            return [stored for (rid, _), stored in sorted(self._frames.items()) if rid == robot_id]
