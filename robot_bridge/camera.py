"""Camera frames on the robot side: a cheap Pillow drawing of the simulated lab, and the publishing thread.

The simulated Fetch has a head camera (`head`: the participant's skeleton seen from the robot) and a room
camera (`room`: the lab from above, robot and participant). Frames are small JPEGs at a few Hz; the
`CameraPublisher` thread renders and publishes them so the bridge's safety loop never waits on an encoder.
A real robot's backend supplies frames from its own cameras through the same `CameraSource` shape (the
ROS backend: the `sensor_msgs/CompressedImage` topics of its config). Drawing needs only Pillow and numpy:
the ROS fake Fetch uses `SimCameras` under Debian's Python too.
"""

from __future__ import annotations

import io
import logging
import math
import threading
import time
from collections.abc import Callable

import numpy as np

log = logging.getLogger(__name__)

SIM_CAMERAS = ("head", "room")
SIM_CAMERA_SIZE = (320, 240)
SIM_CAMERA_HZ = 5.0
JPEG_QUALITY = 70

# A source returns (camera name, JPEG bytes, width, height, capture stamp) or None when it has nothing new.
CameraSource = Callable[[], list[tuple[str, bytes, int, int, float]]]

# BlazePose limbs drawn in the head camera (FACT keypoint indices, policy/keypoints.py order).
_LIMBS = ((11, 12), (11, 13), (13, 15), (12, 14), (14, 16), (11, 23), (12, 24), (23, 24), (0, 11), (0, 12))


def jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's start-of-frame marker, or None if `data` is not a readable JPEG."""
    if not data.startswith(b"\xff\xd8"):
        return None
    i = 2
    while i + 9 < len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # markers without a length
            i += 2
            continue
        length = int.from_bytes(data[i + 2 : i + 4], "big")
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):  # SOFn: precision, height, width
            height, width = (
                int.from_bytes(data[i + 5 : i + 7], "big"),
                int.from_bytes(data[i + 7 : i + 9], "big"),
            )
            return (width, height) if width and height else None
        i += 2 + length
    return None


def encode_jpeg(image, quality: int = JPEG_QUALITY) -> bytes:
    out = io.BytesIO()
    image.save(out, format="JPEG", quality=quality)
    return out.getvalue()


class SimCameras:
    """Draws the simulated world (`robot_bridge.sim.world.SimWorld`) from the robot's head and from the room."""

    def __init__(self, world, size: tuple[int, int] = SIM_CAMERA_SIZE, lock=None):
        self.world = world
        self.size = size
        self.lock = lock or threading.Lock()  # the bridge passes its runtime's lock: the world steps under it

    def snapshot(self):
        with self.lock:  # copies only; drawing and encoding happen outside the lock
            return self.world.robot(), np.array(self.world.pose(), dtype=np.float64), float(self.world.t)

    def render(self, camera: str, snapshot=None):
        from PIL import Image, ImageDraw

        w, h = self.size
        image = Image.new("RGB", self.size, (38, 42, 48))
        draw = ImageDraw.Draw(image)
        robot, pose, t = snapshot or self.snapshot()
        if camera == "head":
            draw.rectangle((0, int(h * 0.62), w, h), fill=(92, 84, 70))  # floor
            draw.rectangle(
                (int(w * 0.1), int(h * 0.55), int(w * 0.9), int(h * 0.66)), fill=(140, 110, 80)
            )  # desk
            if pose.any():
                points = [(w / 2 + 0.35 * w * x, h * 0.45 - 0.35 * h * y) for x, y in pose[:, :2]]
                for a, b in _LIMBS:
                    draw.line((*points[a], *points[b]), fill=(120, 220, 140), width=3)
                for px, py in points:
                    draw.ellipse((px - 2, py - 2, px + 2, py + 2), fill=(240, 240, 120))
        else:
            lab = self.world.fetch.lab
            scale = w / 2.6

            def to_px(x: float, y: float) -> tuple[float, float]:
                return (w * 0.75 + (x - lab.storage_x) * scale, h / 2 - (y - lab.y) * scale)

            sx, sy = to_px(lab.storage_x, lab.y)
            draw.rectangle((sx + 12, sy - 30, sx + 30, sy + 30), fill=(140, 110, 80))  # storage desk
            px, py = to_px(lab.participant_x, lab.y)
            draw.rectangle((px - 30, py - 30, px - 12, py + 30), fill=(140, 110, 80))  # work desk
            draw.ellipse((px - 40, py - 8, px - 24, py + 8), fill=(120, 220, 140))  # the participant
            bx, by = to_px(robot.base_x, robot.base_y)
            draw.ellipse((bx - 12, by - 12, bx + 12, by + 12), outline=(230, 230, 230), width=2)
            draw.line(
                (bx, by, bx + 16 * math.cos(robot.base_theta), by - 16 * math.sin(robot.base_theta)),
                fill=(230, 80, 60),
                width=3,
            )
        draw.text((4, 4), f"{camera}  t={t:7.2f}s", fill=(255, 255, 255))
        return image

    def frames(self) -> list[tuple[str, bytes, int, int, float]]:
        stamp, snapshot = time.time(), self.snapshot()  # the capture instant: both cameras see one world
        return [
            (camera, encode_jpeg(self.render(camera, snapshot)), *self.size, stamp) for camera in SIM_CAMERAS
        ]


class CameraPublisher:
    """A thread that takes frames from `source` at `rate_hz` and hands each encoded frame to `put(camera, bytes)`."""

    def __init__(
        self, source: CameraSource, put: Callable[[str, bytes], None], rate_hz: float = SIM_CAMERA_HZ
    ):
        if not 0.1 <= rate_hz <= 60.0:
            raise ValueError(f"camera rate {rate_hz} Hz: expected 0.1-60 Hz")
        self.source, self.put, self.period = source, put, 1.0 / rate_hz
        self.seq: dict[str, int] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="camera-publisher", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    def publish_once(self) -> int:
        from robot_bridge.protocol import CameraFrame, check_camera_name

        sent = 0
        for camera, data, width, height, stamp in self.source():
            seq = self.seq.get(check_camera_name(camera), 0)
            self.seq[camera] = seq + 1
            self.put(camera, CameraFrame(camera, seq, stamp, width, height, data).to_bytes())
            sent += 1
        return sent

    def _run(self) -> None:
        logged_at = -1e9
        next_at = time.monotonic()
        while not self._stop.is_set():
            try:
                self.publish_once()
            except Exception:  # a drawing bug must not kill the thread silently, nor flood the log
                if time.monotonic() - logged_at > 5.0:
                    log.exception("publishing camera frames failed")
                    logged_at = time.monotonic()
            next_at = max(next_at + self.period, time.monotonic())
            self._stop.wait(max(0.0, next_at - time.monotonic()))
