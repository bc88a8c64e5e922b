"""Read a ROS 1 bag into 0.1 s steps (runs under the Python that has rosbag and tf2: `/usr/bin/python3`).

`python3 -m robot_bridge.ros.bag_reader BAG CONFIG_JSON` prints one JSON line per 0.1 s step of the
bag's time, from its first message to its last: `{"t": s since the start, "base": [x, y, yaw] | null,
"grip": [x, y, z, qx, qy, qz, qw] | null, "q": [arm joints] | null, "twist": [v, w], "arm": [joint
velocities], "pose": [100 floats] | null}`. Poses come from tf (`/tf` and `/tf_static` fed into a tf2
buffer, any chain of frames), `q` from `/joint_states`, `twist` and `arm` are the last commands on the
base and arm topics if younger than 0.5 s (zeros otherwise), `pose` the last `/body_pose` message.
On a bad bag it prints `{"error": ...}` and exits 1. `bag_import.py` (the venv side) makes FACT rows.
"""

from __future__ import annotations

import json
import sys

from policy.vocabulary import STEP_S
from robot_bridge.ros.config import RosConfig
from robot_bridge.ros.messages import body_pose_values, yaw_of

COMMAND_LIFETIME_S = 0.5  # as a Fetch's velocity controllers


def _pose7(t) -> list[float]:
    r = t.rotation
    return [t.translation.x, t.translation.y, t.translation.z, r.x, r.y, r.z, r.w]


def read_steps(path: str, config: RosConfig, out=sys.stdout) -> int:
    import warnings

    import rosbag
    import rospy
    import tf2_py

    # tf2 warns for every transform whose parts are the bag's own generated classes, not geometry_msgs'
    warnings.filterwarnings("ignore", message=".* should be of type", category=UserWarning)
    c = config
    buffer = tf2_py.BufferCore(rospy.Duration(1e6))
    topics = {
        "/tf",
        "/tf_static",
        c.joint_states_topic,
        c.base_command_topic,
        c.arm_command_topic,
        c.body_pose_topic,
    }
    joints = pose = None
    twist, twist_at = [0.0, 0.0], -1e9
    arm, arm_at = [0.0] * len(c.arm_joints), -1e9
    start = next_step = None
    steps = 0

    def lookup(parent: str, child: str):
        try:
            return buffer.lookup_transform_core(parent, child, rospy.Time(0)).transform
        except Exception:
            return None

    def emit(now: float) -> None:
        nonlocal steps
        base = lookup(c.map_frame, c.base_frame)
        grip = lookup(c.base_frame, c.gripper_frame)
        row = {
            "t": round(steps * STEP_S, 10),
            "base": None if base is None else [base.translation.x, base.translation.y, yaw_of(base.rotation)],
            "grip": None if grip is None else _pose7(grip),
            "q": joints,
            "twist": twist if now - twist_at <= COMMAND_LIFETIME_S else [0.0, 0.0],
            "arm": arm if now - arm_at <= COMMAND_LIFETIME_S else [0.0] * len(c.arm_joints),
            "pose": pose,
        }
        out.write(json.dumps(row, separators=(",", ":")) + "\n")
        steps += 1

    def apply(topic: str, message, now: float) -> None:
        nonlocal joints, pose, twist, twist_at, arm, arm_at
        if topic in ("/tf", "/tf_static"):
            for transform in message.transforms:
                if topic == "/tf_static":
                    buffer.set_transform_static(transform, "bag")
                else:
                    buffer.set_transform(transform, "bag")
        elif topic == c.joint_states_topic:
            index = {name: i for i, name in enumerate(message.name)}
            if all(name in index for name in c.arm_joints):
                joints = [float(message.position[index[name]]) for name in c.arm_joints]
        elif topic == c.base_command_topic:
            twist, twist_at = [message.linear.x, message.angular.z], now
        elif topic == c.arm_command_topic:
            named = dict(zip(message.joint_names, message.velocities, strict=False))
            arm, arm_at = [float(named.get(name, 0.0)) for name in c.arm_joints], now
        elif topic == c.body_pose_topic:
            values = body_pose_values(message, c.body_pose_type)
            if values is not None:
                pose = [float(v) for v in values]

    # Only the state at each 0.1 s step matters, and every handler above keeps just the latest value, so
    # messages are read raw and only the last one of each connection (topic + publisher: a tf publisher
    # sends a fixed set of frames) before a step is deserialised: ~10x fewer than a 100 Hz /tf holds.
    pending: dict[tuple[str, str], tuple[float, tuple]] = {}

    def flush() -> None:
        for (topic, _), (now, raw) in sorted(pending.items(), key=lambda item: item[1][0]):
            message = raw[4]()
            message.deserialize(raw[1])
            apply(topic, message, now)
        pending.clear()

    with rosbag.Bag(path) as bag:
        read = bag.read_messages(topics=sorted(topics), raw=True, return_connection_header=True)
        for topic, raw, stamp, header in read:
            now = stamp.to_sec()
            if start is None:
                start = next_step = now
            if now >= next_step:
                flush()
                while now >= next_step:  # the state at each step: everything before it
                    emit(next_step)
                    next_step = start + steps * STEP_S
            if topic == "/tf_static":  # latched, a few messages: every one counts
                message = raw[4]()
                message.deserialize(raw[1])
                apply(topic, message, now)
            else:
                pending[(topic, header.get("callerid", ""))] = (now, raw)
        if start is not None:
            flush()
            emit(next_step)  # the state at the last message
    return steps


def main(argv: list[str]) -> int:
    try:
        config = RosConfig.from_dict(json.loads(argv[1]), where="bag reader config")
        read_steps(argv[0], config)
    except Exception as exc:  # a bad bag: one line for the importer, no traceback
        print(json.dumps({"error": f"{type(exc).__name__}: {exc}"}), flush=True)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
