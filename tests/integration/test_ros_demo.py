"""`handover-console demo --backend ros`: roscore, the fake Fetch, the ROS bridge and the server from one
command; the console shows the robot live with pose frames that came through ROS, an operator drives an
approach over REST, the fake Fetch's odometry on ROS follows, and Ctrl-C leaves no process behind."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import sys

import httpx
import pytest
from websockets.sync.client import connect

from robot_bridge.ros.launch import ros_env
from tests.integration import ros_rig
from tests.integration.bridge_rig import REPO, wait_until
from tests.integration.test_server_demo import _zombie, start_demo

pytestmark = pytest.mark.integration
PARTICIPANT_X = -1.85  # RosConfig defaults: where APPROACH stops the base (map x), the heading it drives
HEADING_TO_PARTICIPANT = -3.07


def _descendants(pid: int) -> set[int]:
    """Every living process below `pid` (through /proc's parent ids)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry))
    found, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.add(child)
            todo.append(child)
    return found


def _pose_frames(base: str, token: str, count: int, timeout: float) -> list[dict]:
    """The first `count` detected `pose` messages of fetch1 on the operator's WebSocket."""
    url = base.replace("http://", "ws://") + f"/ws?token={token}&client_id=demo-test"
    frames: list[dict] = []
    with connect(url, origin=base, open_timeout=10) as ws:
        wait_until(lambda: _next_pose(ws, frames) >= count, timeout, f"{count} pose frames on the WebSocket")
    return frames


def _next_pose(ws, frames: list[dict]) -> int:
    message = json.loads(ws.recv(timeout=5))
    if message["type"] == "pose" and message["robot_id"] == "fetch1" and message["detected"]:
        frames.append(message)
    return len(frames)


@pytest.mark.slow
def test_demo_backend_ros_drives_the_fake_fetch_through_roscore_and_stops_on_ctrl_c(tmp_path):
    config = ros_rig.write_test_config(tmp_path)  # the fake Fetch and the bridge read the same file
    proc, lines = start_demo(
        tmp_path / "demo.db", REPO, None, "--backend", "ros", "--ros-config", str(config)
    )
    try:
        text = lambda: "".join(lines)  # noqa: E731
        wait_until(
            lambda: "bridge pid" in text() or proc.poll() is not None, 120, "the demo's URLs", poll=0.05
        )
        assert proc.poll() is None, text()
        operator = re.search(r"operator:\s+(http://127\.0\.0\.1:\d+)/\?token=(\S+)", text())
        master = re.search(
            r"roscore (http://127\.0\.0\.1:\d+) pid (\d+), fake Fetch pid (\d+)\): bridge pid (\d+)", text()
        )
        assert operator and master, text()
        base, token = operator.groups()
        children = {int(master.group(i)) for i in (2, 3, 4)}
        (tmp_path / "probe_home").mkdir()
        ros = ros_env(master.group(1), tmp_path / "probe_home")
        headers = {"Authorization": f"Bearer {token}", "X-Client-Id": "demo-test"}
        with httpx.Client(base_url=base, timeout=10, headers=headers) as http:
            wait_until(
                lambda: any(r["alive"] for r in http.get("/api/health").json()["robots"]),
                60,
                "fetch1 live",
                0.1,
            )
            frames = _pose_frames(base, token, 10, 60)  # the fake Fetch's participant, via /body_pose
            assert [f["frame_seq"] for f in frames] == sorted({f["frame_seq"] for f in frames})
            assert len({str(f["keypoints"]) for f in frames}) > 1 and all(
                len(f["keypoints"]) == 25 for f in frames
            )
            start = ros_rig.ros_base_pose(ros)  # odometry (tf map -> base_link) read on ROS itself
            assert start[0] == pytest.approx(-0.40, abs=0.05), start

            driven = http.post("/api/robots/fetch1/primitive", json={"primitive": "APPROACH", "otp": "LEFT"})
            assert driven.status_code == 200, driven.text
            assert driven.json()["ok"], driven.text
            wait_until(
                lambda: (
                    (s := http.get("/api/robots/fetch1").json()["state"]) and s["primitive"] == "APPROACH"
                ),
                30,
                "the approach under way",
                0.05,
            )
            done = wait_until(
                lambda: (
                    (s := http.get("/api/robots/fetch1").json()["state"]) and s["primitive"] is None and s
                ),
                60,
                "the approach done",
                0.05,
            )
            assert done["base_x"] == pytest.approx(PARTICIPANT_X, abs=0.05), done
        moved = ros_rig.ros_base_pose(ros)
        assert moved[:2] == pytest.approx((done["base_x"], done["base_y"]), abs=0.02)  # the console saw ROS's
        dx, dy = moved[0] - start[0], moved[1] - start[1]  # along the heading to the participant, 1.45 m in x
        assert dx == pytest.approx(PARTICIPANT_X - start[0], abs=0.05)
        assert math.atan2(dy, dx) == pytest.approx(HEADING_TO_PARTICIPANT, abs=0.05)

        every = _descendants(proc.pid)
        assert children <= every and len(every) >= 5, (children, every)  # + rosmaster, rosout, the adapter
        proc.send_signal(signal.SIGINT)
        assert proc.wait(60) == 0, text()
        wait_until(
            lambda: all(_zombie(pid) for pid in every), 15, f"every child of the demo to exit: {every}"
        )
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.parametrize(
    "env_change, config, expected",
    [
        ({"PATH": os.path.dirname(sys.executable)}, "", "ROS 1 is not installed (no roscore on PATH)"),
        ({}, 'ros_python = "/nonexistent/python3"\n', "cannot run ros_python /nonexistent/python3"),
    ],
)
def test_demo_backend_ros_without_ros_says_how_to_install_it_in_one_line(
    tmp_path, env_change, config, expected
):
    path = tmp_path / "ros.toml"
    path.write_text(f"[ros]\n{config}")
    proc, lines = start_demo(
        tmp_path / "d.db", REPO, {**os.environ, **env_change}, "--backend", "ros", "--ros-config", str(path)
    )
    assert proc.wait(60) != 0
    wait_until(lambda: "error:" in "".join(lines), 5, "the error line")
    out = [line for line in "".join(lines).splitlines() if line.strip()]
    assert len(out) == 1 and expected in out[0] and "run scripts/install-ros.sh" in out[0], out
    assert out[0].startswith("handover-console demo: error:"), out
    assert not (tmp_path / "d.db").exists()
