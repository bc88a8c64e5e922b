"""A fake Fetch on ROS: the project's simulated participant and a kinematic Fetch on a Fetch's topics.

Run under the Python that has rospy and numpy (Debian's `/usr/bin/python3`):
`/usr/bin/python3 -m robot_bridge.ros.fake_fetch [--config ros.toml]` with a roscore up. It

- integrates `geometry_msgs/Twist` from the base topic (x, y, yaw in `map`) and `control_msgs/JointJog`
  velocities from the arm topic (the arm joints), each zeroed after 0.5 s without a command as a Fetch's
  controllers do;
- broadcasts tf `map -> base_link` and `base_link -> gripper_link` and publishes `/joint_states`;
- serves the gripper action (`control_msgs/GripperCommandAction`), fingers moving at 0.1 m/s;
- publishes the simulated participant's 25 keypoints on `/body_pose` (`robot_bridge.sim`: the person
  works at the desk and breathes; unlike the sim backend they do not react to the robot);
- publishes the sim's head and room camera drawings as `sensor_msgs/CompressedImage` JPEGs on the
  config's camera topics (`--camera-rate`, 5 Hz; 0 for none).

The gripper pose is not Fetch kinematics: it is the tucked pose moved toward the OTP goal (or the
experimenter's) of the configured joint configuration the arm is heading to, by the fraction of the
joint-space way covered. `--record FILE` appends every command received as a JSON line (tests read it).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from pathlib import Path

from robot_bridge.ros.config import load_ros_config
from robot_bridge.ros.messages import (
    body_pose_class,
    body_pose_message,
    gripper_action_class,
    joint_jog_class,
)

STAMP_EPOCH = 1.7e9  # --stamp-pose: seconds since this epoch fit a float64 keypoint to ~0.1 us
COMMAND_TIMEOUT_S = 0.5  # Fetch's base and arm velocity controllers stop after this much silence
# Gripper position (base_link) at each configured joint configuration (primitives.OTP_GOALS, sim.fetch).
GRIPPER_AT = {
    "tuck": (0.30, 0.0, 0.90),
    "middle": (0.85, 0.0, 0.9),
    "left": (0.85, 0.35, 0.9),
    "right": (0.85, -0.35, 0.9),
    "exchange": (0.75, 0.0, 0.95),
}


class FakeFetch:
    def __init__(self, config, start=(None, 3.20, None), record: Path | None = None):
        self.config = config
        x, y, yaw = start
        self.base = [
            config.storage_x if x is None else x,
            y,
            config.heading_to_participant if yaw is None else yaw,
        ]
        self.joints = list(config.arm_poses["tuck"])
        self._twist = (0.0, 0.0, -1e9)  # v, w, received
        self._jog = ([0.0] * len(self.joints), -1e9)
        self._lock = threading.Lock()
        self._record = open(record, "a") if record else None  # noqa: SIM115 (closed at exit)

    def _log(self, what: str, values) -> None:
        if self._record is not None:
            self._record.write(json.dumps({"t": time.time(), "what": what, "values": values}) + "\n")
            self._record.flush()

    def on_twist(self, message) -> None:
        with self._lock:
            self._twist = (message.linear.x, message.angular.z, time.monotonic())
            self._log("twist", [message.linear.x, message.angular.z])

    def on_jog(self, message) -> None:
        index = {name: i for i, name in enumerate(message.joint_names)}
        velocities = [0.0] * len(self.joints)
        for j, name in enumerate(self.config.arm_joints):
            if name in index and index[name] < len(message.velocities):
                velocities[j] = float(message.velocities[index[name]])
        with self._lock:
            self._jog = (velocities, time.monotonic())
            self._log("jog", velocities)

    def integrate(self, dt: float) -> None:
        now = time.monotonic()
        with self._lock:
            v, w, at = self._twist
            jog, jog_at = self._jog
        if now - at > COMMAND_TIMEOUT_S:
            v = w = 0.0
        if now - jog_at > COMMAND_TIMEOUT_S:
            jog = [0.0] * len(self.joints)
        x, y, yaw = self.base
        yaw = math.atan2(math.sin(yaw + w * dt), math.cos(yaw + w * dt))
        self.base = [x + v * math.cos(yaw) * dt, y + v * math.sin(yaw) * dt, yaw]
        self.joints = [q + qd * dt for q, qd in zip(self.joints, jog, strict=True)]

    def gripper(self) -> tuple[float, float, float]:
        """Tucked pose moved toward the configuration nearest the arm's joint-space way (see the docstring)."""
        tuck = self.config.arm_poses["tuck"]
        best, fraction, residual = "tuck", 0.0, math.inf
        for name, pose in self.config.arm_poses.items():
            way = [p - t for p, t in zip(pose, tuck, strict=True)]
            length = sum(d * d for d in way)
            if name == "tuck" or name not in GRIPPER_AT or length == 0:
                continue
            s = sum((q - t) * d for q, t, d in zip(self.joints, tuck, way, strict=True)) / length
            s = min(max(s, 0.0), 1.0)
            off = sum((q - t - s * d) ** 2 for q, t, d in zip(self.joints, tuck, way, strict=True))
            if s > 0 and off < residual:
                best, fraction, residual = name, s, off
        a, b = GRIPPER_AT["tuck"], GRIPPER_AT[best]
        return tuple(p + fraction * (g - p) for p, g in zip(a, b, strict=True))


GRIPPER_SPEED = 0.1  # m/s of finger opening


def serve_gripper(fetch: FakeFetch, namespace: str):
    """A `control_msgs/GripperCommandAction` server that moves the fingers at GRIPPER_SPEED."""
    import actionlib
    import rospy

    action = gripper_action_class()
    result_type = type(action().action_result.result)
    state = {"position": fetch.config.gripper_closed}

    def execute(goal) -> None:
        target = goal.command.position
        fetch._log("gripper", [target])
        rate = rospy.Rate(50)
        while abs(state["position"] - target) > 1e-6:
            if server.is_preempt_requested() or rospy.is_shutdown():
                fetch._log("gripper_cancelled", [state["position"]])
                server.set_preempted(result_type(position=state["position"]))
                return
            step = GRIPPER_SPEED / 50
            state["position"] += max(-step, min(step, target - state["position"]))
            rate.sleep()
        server.set_succeeded(result_type(position=state["position"], reached_goal=True))

    server = actionlib.SimpleActionServer(namespace, action, execute_cb=execute, auto_start=False)
    server.start()
    return server


def _transform(parent: str, child: str, xyz, yaw: float, stamp):
    from geometry_msgs.msg import TransformStamped

    t = TransformStamped()
    t.header.stamp, t.header.frame_id, t.child_frame_id = stamp, parent, child
    t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = xyz
    t.transform.rotation.z, t.transform.rotation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    return t


def _camera_thread(world, config, rate_hz: float, lock: threading.Lock) -> None:
    """The sim's head and room cameras (robot_bridge/camera.py) as `sensor_msgs/CompressedImage` on the
    config's camera topics, from their own thread at `rate_hz`."""
    import rospy
    from PIL import Image, ImageDraw  # noqa: F401 (imported here, before "ready", not in the thread)
    from sensor_msgs.msg import CompressedImage

    from robot_bridge.camera import SimCameras

    cameras = SimCameras(world, lock=lock)
    pubs = {
        name: rospy.Publisher(topic, CompressedImage, queue_size=1) for name, topic in config.cameras.items()
    }

    def loop() -> None:
        while not rospy.is_shutdown():
            started = time.monotonic()
            for name, data, _w, _h, stamp in cameras.frames():
                if name in pubs:
                    message = CompressedImage(format="jpeg", data=data)
                    message.header.stamp = rospy.Time.from_sec(stamp)
                    pubs[name].publish(message)
            time.sleep(max(0.0, 1.0 / rate_hz - (time.monotonic() - started)))

    threading.Thread(target=loop, daemon=True, name="fake-fetch-cameras").start()


def run(args: argparse.Namespace) -> int:
    import numpy as np
    import rospy
    import tf2_ros
    from geometry_msgs.msg import Twist
    from sensor_msgs.msg import JointState

    from robot_bridge.sim.participant import ParticipantProfile
    from robot_bridge.sim.world import SimWorld

    config = load_ros_config(args.config)
    fetch = FakeFetch(config, start=(args.x, args.y, args.yaw), record=args.record)
    world = SimWorld(ParticipantProfile.sample(np.random.default_rng(args.seed), 0), args.seed)
    rospy.init_node("fake_fetch", disable_signals=True)
    rospy.Subscriber(config.base_command_topic, Twist, fetch.on_twist, queue_size=10)
    rospy.Subscriber(config.arm_command_topic, joint_jog_class(), fetch.on_jog, queue_size=10)
    gripper = serve_gripper(fetch, config.gripper_action) if config.gripper_action else None  # noqa: F841
    tf = tf2_ros.TransformBroadcaster()
    joint_pub = rospy.Publisher(config.joint_states_topic, JointState, queue_size=10)
    pose_pub = rospy.Publisher(config.body_pose_topic, body_pose_class(config.body_pose_type), queue_size=10)
    world_lock = threading.Lock()  # the camera thread draws the world between steps
    if args.camera_rate and config.cameras:
        _camera_thread(world, config, args.camera_rate, world_lock)
    period, pose_period = 1.0 / args.rate, 1.0 / args.pose_rate
    last = next_pose = time.monotonic()
    print(json.dumps({"k": "ready"}), flush=True)
    while not rospy.is_shutdown():
        now = time.monotonic()
        fetch.integrate(now - last)
        last = now
        stamp = rospy.Time.now()
        x, y, yaw = fetch.base
        tf.sendTransform(
            [
                _transform(config.map_frame, config.base_frame, (x, y, 0.0), yaw, stamp),
                _transform(config.base_frame, config.gripper_frame, fetch.gripper(), 0.0, stamp),
            ]
        )
        joint_pub.publish(JointState(name=list(config.arm_joints), position=list(fetch.joints)))
        if now >= next_pose:
            with world_lock:
                world.step(pose_period)
            next_pose = max(next_pose + pose_period, now)
            values = np.asarray(world.pose()).ravel().tolist()
            if args.stamp_pose:  # the latency benchmark: keypoint 0's x carries the publish time
                values[0] = time.time() - STAMP_EPOCH
            pose_pub.publish(body_pose_message(values, config.body_pose_type))
        time.sleep(max(0.0, min(next_pose, now + period) - time.monotonic()))
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python3 -m robot_bridge.ros.fake_fetch", description=__doc__.split("\n")[0]
    )
    p.add_argument("--config", type=Path, help="ROS backend config (TOML); Fetch defaults otherwise")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rate", type=float, default=100.0, help="integration, tf and joint_states rate (Hz)")
    p.add_argument("--pose-rate", type=float, default=15.0, help="/body_pose rate (Hz)")
    p.add_argument("--x", type=float, default=None, help="start x in map (default: the storage desk)")
    p.add_argument("--y", type=float, default=3.20)
    p.add_argument("--yaw", type=float, default=None, help="start heading (default: toward the participant)")
    p.add_argument(
        "--stamp-pose", action="store_true", help="keypoint 0 x = publish time - STAMP_EPOCH (bench)"
    )
    p.add_argument("--camera-rate", type=float, default=5.0, help="camera frames per camera and s (0: none)")
    p.add_argument("--record", type=Path, help="append every received command to this JSON-lines file")
    args = p.parse_args(argv)
    try:
        return run(args)
    except KeyboardInterrupt:  # SIGINT (the demo's Ctrl-C): rospy's threads would keep the process alive
        rospy = sys.modules.get("rospy")
        if rospy is not None:
            rospy.signal_shutdown("interrupted")
        return 0
    except ValueError as exc:
        print(f"fake_fetch: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
