"""The ROS 1 backend for a real Fetch (docs/ROBOTS.md).

Two sides, two interpreters: `backend.py` and `channel.py` run inside the bridge (the project's venv);
`adapter.py` and `fake_fetch.py` run under the Python that has rospy (Debian's `/usr/bin/python3`) and
import only the standard library, rospy and the modules in this package that say so. `launch.py` starts
the ROS side from the venv (roscore, the fake Fetch) for `demo --backend ros` and the tests.
"""
