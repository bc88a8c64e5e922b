"""ROS message types both ROS-side processes use (runs under the Python that has rospy).

`control_msgs` is not packaged in Debian, so `control_msgs/JointJog` (what the published teleop sent on
`/arm_controller/joint_velocity/command`) is generated at run time by genpy from its definition; its
md5 is the real message's, so a Fetch's controller accepts it. The pose estimator's own
`pose_estimation/PoseArray` is not public: `/body_pose` carries 25 BlazePose keypoints either as a
`std_msgs/Float32MultiArray` of 100 values (x, y, z, visibility per keypoint, row-major) or as a
`geometry_msgs/PoseArray` of 25 poses (position = x, y, z; orientation.w = visibility).
"""

from __future__ import annotations

KEYPOINTS = 25
JOINT_JOG_DEFINITION = """Header header
string[] joint_names
float64[] displacements
float64[] velocities
float64 duration

================================================================================
MSG: std_msgs/Header
uint32 seq
time stamp
string frame_id
"""
_joint_jog = None


def joint_jog_class():
    global _joint_jog
    if _joint_jog is None:
        import genpy.dynamic

        _joint_jog = genpy.dynamic.generate_dynamic("control_msgs/JointJog", JOINT_JOG_DEFINITION)[
            "control_msgs/JointJog"
        ]
    return _joint_jog


def body_pose_class(kind: str):
    if kind == "pose_array":
        from geometry_msgs.msg import PoseArray

        return PoseArray
    from std_msgs.msg import Float32MultiArray

    return Float32MultiArray


def body_pose_values(message, kind: str) -> list[float] | None:
    """100 floats (25 x [x, y, z, visibility]) from a `/body_pose` message, None if malformed/empty."""
    if kind == "pose_array":
        poses = message.poses
        if len(poses) != KEYPOINTS:
            return None
        out = []
        for p in poses:
            out += [p.position.x, p.position.y, p.position.z, p.orientation.w]
        return out
    values = list(message.data)
    return values if len(values) == KEYPOINTS * 4 else None


def body_pose_message(values, kind: str, frame_id: str = "camera"):
    """The inverse of `body_pose_values` (the fake Fetch and the benchmark publish with it)."""
    import rospy

    if kind == "pose_array":
        from geometry_msgs.msg import Pose, PoseArray

        message = PoseArray()
        message.header.stamp = rospy.Time.now()
        message.header.frame_id = frame_id
        for i in range(KEYPOINTS):
            pose = Pose()
            pose.position.x, pose.position.y, pose.position.z = values[4 * i : 4 * i + 3]
            pose.orientation.w = values[4 * i + 3]
            message.poses.append(pose)
        return message
    from std_msgs.msg import Float32MultiArray, MultiArrayDimension

    message = Float32MultiArray()
    message.layout.dim = [
        MultiArrayDimension(label="keypoint", size=KEYPOINTS, stride=KEYPOINTS * 4),
        MultiArrayDimension(label="xyzv", size=4, stride=4),
    ]
    message.data = [float(v) for v in values]
    return message


def yaw_of(q) -> float:
    import math

    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
