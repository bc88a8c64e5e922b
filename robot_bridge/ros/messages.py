"""ROS message types both ROS-side processes use (runs under the Python that has rospy).

`control_msgs` is not packaged in Debian, so `control_msgs/JointJog` (what the published teleop sent on
`/arm_controller/joint_velocity/command`) and `control_msgs/GripperCommandAction` (the gripper's
action) are generated at run time by genpy from their definitions; genpy derives the md5 sums from the
field lists, so they are the real messages'. The pose estimator's own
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
# control_msgs/GripperCommandAction with everything it uses, in genpy's concatenated form (`gendeps --cat`)
GRIPPER_ACTION_DEFINITION = """GripperCommandActionGoal action_goal
GripperCommandActionResult action_result
GripperCommandActionFeedback action_feedback

================================================================================
MSG: control_msgs/GripperCommandActionGoal
Header header
actionlib_msgs/GoalID goal_id
GripperCommandGoal goal

================================================================================
MSG: std_msgs/Header
uint32 seq
time stamp
string frame_id

================================================================================
MSG: actionlib_msgs/GoalID
time stamp
string id

================================================================================
MSG: control_msgs/GripperCommandGoal
GripperCommand command

================================================================================
MSG: control_msgs/GripperCommand
float64 position
float64 max_effort

================================================================================
MSG: control_msgs/GripperCommandActionResult
Header header
actionlib_msgs/GoalStatus status
GripperCommandResult result

================================================================================
MSG: actionlib_msgs/GoalStatus
GoalID goal_id
uint8 status
uint8 PENDING         = 0
uint8 ACTIVE          = 1
uint8 PREEMPTED       = 2
uint8 SUCCEEDED       = 3
uint8 ABORTED         = 4
uint8 REJECTED        = 5
uint8 PREEMPTING      = 6
uint8 RECALLING       = 7
uint8 RECALLED        = 8
uint8 LOST            = 9
string text

================================================================================
MSG: control_msgs/GripperCommandResult
float64 position
float64 effort
bool stalled
bool reached_goal

================================================================================
MSG: control_msgs/GripperCommandActionFeedback
Header header
actionlib_msgs/GoalStatus status
GripperCommandFeedback feedback

================================================================================
MSG: control_msgs/GripperCommandFeedback
float64 position
float64 effort
bool stalled
bool reached_goal
"""
_gripper_action = None


def joint_jog_class():
    global _joint_jog
    if _joint_jog is None:
        import genpy.dynamic

        _joint_jog = genpy.dynamic.generate_dynamic("control_msgs/JointJog", JOINT_JOG_DEFINITION)[
            "control_msgs/JointJog"
        ]
    return _joint_jog


def gripper_action_class():
    """`control_msgs/GripperCommandAction` (for actionlib's client and the fake Fetch's server)."""
    global _gripper_action
    if _gripper_action is None:
        import genpy.dynamic

        types = genpy.dynamic.generate_dynamic("control_msgs/GripperCommandAction", GRIPPER_ACTION_DEFINITION)
        _gripper_action = types["control_msgs/GripperCommandAction"]
    return _gripper_action


def gripper_goal(position: float, max_effort: float):
    goal = type(gripper_action_class()().action_goal.goal)()
    goal.command.position, goal.command.max_effort = float(position), float(max_effort)
    return goal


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
