#!/usr/bin/env bash
# Debian's ROS 1 for the ROS backend tests (tests/integration/test_ros_*.py): roscore, rospy, rosbag, tf2,
# the message packages, numpy and Pillow (its camera drawings) for the fake Fetch. Nothing is pip-installed
# into the system Python.
# Fails when ROS is missing and cannot be installed: the ROS tests must run, not be skipped.
set -euo pipefail
PACKAGES="ros-core python3-rospy python3-rosbag python3-actionlib python3-tf2-ros python3-geometry-msgs
python3-sensor-msgs python3-nav-msgs python3-numpy python3-pil"
check() {
    command -v roscore >/dev/null 2>&1 &&
        /usr/bin/python3 -c "import rospy, rosbag, tf2_ros, genpy.dynamic, geometry_msgs.msg, sensor_msgs.msg, numpy, PIL" \
            >/dev/null 2>&1
}
if check; then exit 0; fi
if [ "$(id -u)" != "0" ]; then
    echo "ROS 1 is missing: run 'sudo apt-get install -y $(echo $PACKAGES)' (the ROS tests need it)." >&2
    exit 1
fi
echo "Installing Debian ROS 1 for the ROS backend tests..."
apt-get update -qq
# shellcheck disable=SC2086
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $PACKAGES >/dev/null
if ! check; then
    echo "ROS 1 was installed but roscore or 'import rospy, rosbag, tf2_ros' under /usr/bin/python3 fails." >&2
    exit 1
fi
