"""`AdapterProcess`: the bridge's end of the pipe to the rospy adapter (`adapter.py`).

The adapter runs under `RosConfig.ros_python` (Debian's `/usr/bin/python3`, which has rospy) in its own
process group; a reader thread keeps the latest robot observation and body pose under a lock. `send`
writes one JSON line. Closing stdin makes the adapter publish zero velocity and exit.
"""

from __future__ import annotations

import base64
import binascii
import json
import logging
import os
import signal
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from robot_bridge.ros.config import RosConfig

log = logging.getLogger(__name__)
PACKAGE_ROOT = Path(__file__).resolve().parents[2]  # the directory holding robot_bridge/


class RosAdapterError(OSError):
    """The ROS side could not start or died; the message says why in one line."""


@dataclass(frozen=True)
class RobotObservation:
    """What ROS last said about the robot (None: not received yet)."""

    base: tuple[float, float, float] | None = None  # map x, y, yaw
    gripper: tuple[float, ...] | None = None  # 7-tuple in the base frame
    joints: tuple[float, ...] | None = None  # arm joint angles, RosConfig.arm_joints order
    received: float = 0.0  # monotonic time
    gripper_done: int = -1  # id of the last gripper goal that ended


class AdapterProcess:
    def __init__(self, config: RosConfig):
        self.config = config
        self._lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._robot = RobotObservation()
        self._pose: list[float] | None = None
        self._pose_count = 0
        self._cameras: dict[str, tuple[float, bytes]] = {}  # camera -> newest (stamp, JPEG) from ROS
        self._cameras_taken: dict[str, float] = {}  # camera -> stamp of the frame `camera_frames` gave last
        self._ready = threading.Event()
        self._error: str | None = None
        self._proc: subprocess.Popen | None = None
        self._closing = False

    def start(self) -> None:
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(PACKAGE_ROOT), env.get("PYTHONPATH", "")) if p)
        env["PYTHONUNBUFFERED"] = "1"
        cmd = [self.config.ros_python, "-m", "robot_bridge.ros.adapter", self.config.to_json()]
        try:
            self._proc = subprocess.Popen(
                cmd,
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                env=env,
                text=True,
                bufsize=1,
                start_new_session=True,
            )
        except OSError as exc:
            raise RosAdapterError(
                f"cannot run the ROS adapter with {self.config.ros_python}: {exc}"
            ) from None
        threading.Thread(target=self._read, daemon=True, name="ros-adapter-reader").start()
        deadline = time.monotonic() + self.config.startup_timeout_s + 10.0
        while not self._ready.wait(0.05):
            if self._error is not None or self._proc.poll() is not None or time.monotonic() > deadline:
                self.close()
                raise RosAdapterError(
                    f"the ROS adapter did not start: {self._error or 'it exited or timed out'} "
                    f"(ROS_MASTER_URI={os.environ.get('ROS_MASTER_URI', 'unset')})"
                )

    def _read(self) -> None:
        assert self._proc is not None and self._proc.stdout is not None
        for line in self._proc.stdout:
            try:
                message = json.loads(line)
            except ValueError:
                log.warning("ROS adapter: %s", line.rstrip())  # e.g. rospy's own warnings
                continue
            kind = message.get("k")
            if kind == "robot":
                obs = RobotObservation(
                    base=_tuple(message.get("base")),
                    gripper=_tuple(message.get("grip")),
                    joints=_tuple(message.get("q")),
                    gripper_done=int(message.get("gripper_done", -1)),
                    received=time.monotonic(),
                )
                with self._lock:
                    self._robot = obs
            elif kind == "pose":
                with self._lock:
                    self._pose = message["v"]
                    self._pose_count += 1
            elif kind == "cam":
                self._on_camera(message)
            elif kind == "ready":
                self._ready.set()
            elif kind == "error":
                self._error = message.get("msg", "unknown error")
                log.error("ROS adapter: %s", self._error)
        if self._ready.is_set() and not self._closing:
            log.error("the ROS adapter exited: the robot is no longer driven")

    def _on_camera(self, message: dict) -> None:
        fmt = str(message.get("f", ""))
        if "jpeg" not in fmt.lower() and "jpg" not in fmt.lower():
            log.warning("ROS camera %s: format %r is not JPEG; frame dropped", message.get("c"), fmt)
            return
        try:
            data = base64.b64decode(message["d"], validate=True)
            frame = (float(message["s"]), data)
        except (KeyError, TypeError, ValueError, binascii.Error):
            log.warning("ROS camera message without a readable frame: dropped")
            return
        with self._lock:
            self._cameras[str(message.get("c"))] = frame

    def camera_frames(self) -> list[tuple[str, float, bytes]]:
        """(camera, stamp, JPEG) of every camera whose newest frame has not been taken yet."""
        with self._lock:
            new = [
                (c, s, d) for c, (s, d) in sorted(self._cameras.items()) if self._cameras_taken.get(c) != s
            ]
            self._cameras_taken.update({c: s for c, s, _ in new})
        return new

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def robot(self) -> RobotObservation:
        with self._lock:
            return self._robot

    def body_pose(self) -> tuple[list[float] | None, int]:
        """The latest keypoints (100 floats) and how many have arrived in all."""
        with self._lock:
            return self._pose, self._pose_count

    def send(self, message: dict) -> None:
        if self._proc is None or self._proc.stdin is None:
            return
        line = json.dumps(message, separators=(",", ":")) + "\n"
        with self._write_lock:
            try:
                self._proc.stdin.write(line)
                self._proc.stdin.flush()
            except (BrokenPipeError, ValueError, OSError):
                pass

    def close(self) -> None:
        proc, self._proc = self._proc, None
        self._closing = True
        if proc is None:
            return
        try:
            if proc.stdin is not None:
                proc.stdin.close()  # the adapter publishes zero velocity and exits
            proc.wait(timeout=3.0)
        except (OSError, subprocess.TimeoutExpired):
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()


def _tuple(value) -> tuple[float, ...] | None:
    return None if value is None else tuple(float(v) for v in value)
