"""ROS bag -> FACT session (`handover-console import SESSION.bag`'s conversion) for a long session.

Writes a synthetic bag with the fake Fetch's rates (`/tf` 100 Hz, `/joint_states` 100 Hz, `/body_pose`
15 Hz, base and arm commands 50 Hz; the base driving back and forth, the arm swinging) with Debian's
rosbag under `/usr/bin/python3`, then times `bag_to_fact_session` on it (the reader subprocess + the
phase machine). Prints BENCH lines; figures go in docs/BENCHMARKS.md ("ROS bag import").

    .venv/bin/python bench/bench_bag_import.py [--minutes 60]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from robot_bridge.ros.bag_import import bag_to_fact_session  # noqa: E402
from robot_bridge.ros.config import RosConfig  # noqa: E402

WRITER = r"""
import math, sys
import rosbag, rospy
from geometry_msgs.msg import TransformStamped, Twist
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage
from robot_bridge.ros.config import RosConfig
from robot_bridge.ros.messages import body_pose_message, joint_jog_class

path, seconds = sys.argv[1], float(sys.argv[2])
c = RosConfig()
Jog = joint_jog_class()
t0 = 1.8e9
tuck = c.arm_poses["tuck"]
with rosbag.Bag(path, "w") as bag:
    for i in range(int(seconds * 100)):
        t = i / 100
        stamp = rospy.Time.from_sec(t0 + t)
        phase = math.sin(2 * math.pi * t / 60)  # one trip to the participant and back a minute
        x, yaw = -0.4 - 0.75 * (1 - math.cos(2 * math.pi * t / 60)), c.heading_to_participant
        tfs = []
        for parent, child, xyz in ((c.map_frame, c.base_frame, (x, 3.2, 0.0)), (c.base_frame, c.gripper_frame, (0.3, 0.0, 0.9))):
            m = TransformStamped()
            m.header.stamp, m.header.frame_id, m.child_frame_id = stamp, parent, child
            m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = xyz
            m.transform.rotation.z, m.transform.rotation.w = math.sin(yaw / 2), math.cos(yaw / 2)
            tfs.append(m)
        bag.write("/tf", TFMessage(transforms=tfs), stamp)
        q = [a + 0.2 * phase for a in tuck]
        bag.write(c.joint_states_topic, JointState(name=list(c.arm_joints), position=q), stamp)
        if i % 2 == 0:
            twist = Twist()
            twist.linear.x = 0.3 * phase
            bag.write(c.base_command_topic, twist, stamp)
            jog = Jog(joint_names=list(c.arm_joints), velocities=[0.05 * phase] * 7)
            bag.write(c.arm_command_topic, jog, stamp)
        if i % 7 == 0:
            bag.write(c.body_pose_topic, body_pose_message([0.1] * 100, c.body_pose_type), stamp)
"""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "p1_bench.bag"
        t = time.perf_counter()
        subprocess.run(
            ["/usr/bin/python3", "-c", WRITER, str(bag), str(args.minutes * 60)],
            check=True,
            env={"PYTHONPATH": str(REPO), "ROS_HOME": tmp},
        )
        print(f"# wrote {bag.stat().st_size / 1e6:.0f} MB in {time.perf_counter() - t:.1f} s")
        t = time.perf_counter()
        session = bag_to_fact_session(bag, RosConfig())
        seconds = time.perf_counter() - t
    print(f"BENCH bag_import_rows {len(session)} count")
    print(f"BENCH bag_import_{args.minutes:g}min {seconds:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
