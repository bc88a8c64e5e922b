"""The ROS side of the ROS backend: a rospy node that the bridge runs as its own process.

Run as `/usr/bin/python3 -m robot_bridge.ros.adapter CONFIG_JSON` by `channel.AdapterProcess`; it
imports only the standard library and rospy. It speaks JSON lines on stdin/stdout:

- out `{"k": "ready"}` once the node is up; `{"k": "error", "msg": ...}` then exit 1 if it cannot start;
- out `{"k": "robot", "base": [x, y, yaw] | null, "grip": [x, y, z, qx, qy, qz, qw] | null,
  "q": [joint angles] | null}` at `command_rate_hz` (tf map->base, tf base->gripper, /joint_states);
- out `{"k": "pose", "v": [100 floats]}` for every `/body_pose` message, as it arrives;
- out `{"k": "cam", "c": name, "s": stamp, "f": format, "d": base64}` for each `sensor_msgs/CompressedImage`
  of the config's `cameras`, at most `camera_max_hz` per camera (the others are dropped here);
- in `{"op": "move", "v": m/s, "w": rad/s, "arm": [rad/s per joint] | null}` publishes a Twist on
  the base topic and (if `arm`) a JointJog on the arm topic; `{"op": "halt"}` publishes zeros on both;
  `{"op": "gripper", "id": n, "position": m}` sends a gripper action goal (the robot report's
  `gripper_done` becomes n when it ends); `{"op": "gripper_cancel"}` cancels it.

Safety that does not depend on the bridge: after `command_timeout_s` without a command while the last
one moved, or when stdin closes (bridge gone), it publishes zero velocity at once.
"""

from __future__ import annotations

import base64
import json
import sys
import threading
import time

from robot_bridge.ros.config import RosConfig
from robot_bridge.ros.messages import (
    body_pose_class,
    body_pose_values,
    gripper_action_class,
    gripper_goal,
    joint_jog_class,
    yaw_of,
)


class Adapter:
    def __init__(self, config: RosConfig, out=sys.stdout):
        self.config = config
        self._out = out
        self._out_lock = threading.Lock()
        self._cmd_lock = threading.Lock()
        self._joints: list[float] | None = None
        self._last_command = time.monotonic()
        self._moving = False
        self._gripper_done = -1  # id of the last gripper goal that finished (any terminal state)
        self._camera_sent: dict[str, float] = {}  # camera -> monotonic time of its last forwarded frame

    def emit(self, message: dict) -> None:
        line = json.dumps(message, separators=(",", ":"))
        with self._out_lock:
            try:
                self._out.write(line + "\n")
                self._out.flush()
            except (BrokenPipeError, ValueError):
                pass

    def start(self) -> None:
        import rosgraph
        import rospy
        import tf2_ros
        from geometry_msgs.msg import Twist
        from sensor_msgs.msg import JointState

        c = self.config
        deadline = time.monotonic() + c.startup_timeout_s
        master = rosgraph.Master("/" + self.config.node_name)
        while not master.is_online():
            if time.monotonic() > deadline:
                raise RuntimeError(f"no ROS master at {rosgraph.get_master_uri()}: start roscore first")
            time.sleep(0.05)
        rospy.init_node(self.config.node_name, anonymous=False, disable_signals=True)
        self._twist = Twist
        self._jog = joint_jog_class()
        self._base_pub = rospy.Publisher(self.config.base_command_topic, Twist, queue_size=1)
        self._arm_pub = rospy.Publisher(self.config.arm_command_topic, self._jog, queue_size=1)
        self._tf = tf2_ros.Buffer()
        self._tf_listener = tf2_ros.TransformListener(self._tf)
        kind = self.config.body_pose_type
        rospy.Subscriber(
            self.config.body_pose_topic, body_pose_class(kind), self._on_body_pose, callback_args=kind
        )
        rospy.Subscriber(self.config.joint_states_topic, JointState, self._on_joint_states, queue_size=1)
        if c.cameras:
            from sensor_msgs.msg import CompressedImage

            for name, topic in c.cameras.items():  # newest only: a queue of one, a buffer for a large frame
                rospy.Subscriber(
                    topic,
                    CompressedImage,
                    self._on_camera,
                    callback_args=name,
                    queue_size=1,
                    buff_size=4 * 1024 * 1024,
                )
        self._gripper = None
        if c.gripper_action:
            import actionlib

            self._gripper = actionlib.SimpleActionClient(c.gripper_action, gripper_action_class())
            if not self._gripper.wait_for_server(rospy.Duration(max(0.1, deadline - time.monotonic()))):
                raise RuntimeError(
                    f'no gripper action server at {c.gripper_action} (set gripper_action = "" if none)'
                )
        # A command published before the robot's controllers have connected would be lost.
        for pub, topic in ((self._base_pub, c.base_command_topic), (self._arm_pub, c.arm_command_topic)):
            while pub.get_num_connections() == 0:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"nobody subscribes to {topic}: is the robot's controller running?")
                time.sleep(0.02)
        threading.Thread(target=self._report_loop, daemon=True, name="ros-report").start()
        self.emit({"k": "ready"})

    # ------------------------------------------------------------ ROS -> bridge

    def _on_body_pose(self, message, kind: str) -> None:
        values = body_pose_values(message, kind)
        if values is not None:
            self.emit({"k": "pose", "v": values})

    def _on_camera(self, message, name: str) -> None:
        now = time.monotonic()
        if now - self._camera_sent.get(name, -1e9) < 1.0 / self.config.camera_max_hz:
            return
        self._camera_sent[name] = now
        stamp = message.header.stamp.to_sec() or time.time()
        data = base64.b64encode(bytes(message.data)).decode("ascii")
        self.emit({"k": "cam", "c": name, "s": stamp, "f": message.format, "d": data})

    def _on_joint_states(self, message) -> None:
        index = {name: i for i, name in enumerate(message.name)}
        if all(name in index for name in self.config.arm_joints):
            self._joints = [float(message.position[index[name]]) for name in self.config.arm_joints]

    def _lookup(self, parent: str, child: str):
        import rospy

        try:
            return self._tf.lookup_transform(parent, child, rospy.Time(0)).transform
        except Exception:
            return None

    def _report_loop(self) -> None:
        import rospy

        period = 1.0 / self.config.command_rate_hz
        c = self.config
        while not rospy.is_shutdown():
            base = self._lookup(c.map_frame, c.base_frame)
            grip = self._lookup(c.base_frame, c.gripper_frame)
            self.emit(
                {
                    "k": "robot",
                    "base": None
                    if base is None
                    else [base.translation.x, base.translation.y, yaw_of(base.rotation)],
                    "grip": None
                    if grip is None
                    else [
                        grip.translation.x,
                        grip.translation.y,
                        grip.translation.z,
                        grip.rotation.x,
                        grip.rotation.y,
                        grip.rotation.z,
                        grip.rotation.w,
                    ],
                    "q": self._joints,
                    "gripper_done": self._gripper_done,
                }
            )
            with self._cmd_lock:
                if self._moving and time.monotonic() - self._last_command > c.command_timeout_s:
                    self._publish(0.0, 0.0, [0.0] * len(c.arm_joints))  # the bridge went quiet
                    self._moving = False
            time.sleep(period)

    # ------------------------------------------------------------ bridge -> ROS

    def _publish(self, v: float, w: float, arm: list[float] | None) -> None:
        import rospy

        twist = self._twist()
        twist.linear.x, twist.angular.z = float(v), float(w)
        self._base_pub.publish(twist)
        if arm is not None:
            jog = self._jog()
            jog.header.stamp = rospy.Time.now()
            jog.joint_names = list(self.config.arm_joints)
            jog.velocities = [float(x) for x in arm]
            self._arm_pub.publish(jog)

    def _gripper_command(self, message: dict) -> None:
        if self._gripper is None:
            return
        if message["op"] == "gripper_cancel":
            self._gripper.cancel_all_goals()
            return
        goal_id = int(message["id"])

        def done(_state, _result) -> None:
            self._gripper_done = goal_id

        self._gripper.send_goal(gripper_goal(message["position"], self.config.gripper_effort), done_cb=done)

    def command(self, message: dict) -> None:
        if message.get("op") in ("gripper", "gripper_cancel"):
            self._gripper_command(message)
            return
        zeros = [0.0] * len(self.config.arm_joints)
        with self._cmd_lock:
            self._last_command = time.monotonic()
            if message.get("op") == "move":
                arm = message.get("arm")
                self._publish(message.get("v", 0.0), message.get("w", 0.0), arm)
                self._moving = bool(message.get("v") or message.get("w") or (arm and any(arm)))
            else:  # halt, or anything not understood: stopping is always safe
                self._publish(0.0, 0.0, zeros)
                self._moving = False

    def serve(self, lines) -> None:
        for line in lines:
            try:
                self.command(json.loads(line))
            except ValueError:
                self.command({"op": "halt"})
        self.command({"op": "halt"})  # stdin closed: the bridge is gone
        self.command({"op": "gripper_cancel"})


def main(argv: list[str]) -> int:
    import rospy

    adapter = Adapter(RosConfig.from_dict(json.loads(argv[0]), where="adapter config"))
    try:
        adapter.start()
    except Exception as exc:
        adapter.emit({"k": "error", "msg": str(exc)})
        return 1
    try:
        adapter.serve(sys.stdin)
    finally:
        time.sleep(0.05)  # let the last zero-velocity messages leave
        rospy.signal_shutdown("bridge closed the adapter")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
