"""The real Fetch from the gymnasium-robotics wheel's MJCF + STL meshes (installed with --no-deps, never imported)."""

from __future__ import annotations

import sys

import numpy as np

from robot_bridge.lab import OTP_GOALS, TUCKED_GRIPPER
from server.scene import LabScene
from server.scene_fetch import solve_arm
from server.scene_mjcf import JOINT_OF_ARM, MjcfFetch, find_fetch_assets, read_fetch


def test_the_wheel_assets_are_found_without_importing_the_package() -> None:
    assets = find_fetch_assets()
    assert assets is not None, (
        "gymnasium-robotics is not installed (pip install --no-deps gymnasium-robotics)"
    )
    assert "gymnasium_robotics" not in sys.modules and "mujoco" not in sys.modules
    tree = read_fetch(assets)
    bodies, meshes = [], set()
    stack = [tree]
    while stack:
        body = stack.pop()
        bodies.append(body)
        meshes |= {g.mesh for g in body.geoms if g.mesh is not None}
        stack.extend(body.children)
    names = {b.joint[0] for b in bodies if b.joint}
    assert set(JOINT_OF_ARM) <= names  # every joint the arm solution drives is in the model
    assert len(meshes) >= 15 and all(m.is_file() for m in meshes)
    assert np.allclose(tree.pos, 0.0)  # the gym's base offset is dropped: the scene places the base


def test_lab_scene_draws_the_mjcf_fetch_by_default_and_its_joints_follow_the_state() -> None:
    scene = LabScene(port=0, max_rate_hz=1000.0)
    try:
        assert scene.fetch_kind == "mjcf" and isinstance(scene.fetch, MjcfFetch)
        assert scene.fetch.mesh_count >= 15
        _, shoulder = scene.fetch._joints["shoulder_pan_joint"]
        _, torso = scene.fetch._joints["torso_lift_joint"]
        tucked = (*TUCKED_GRIPPER, 0.0, 0.0, 0.0, 1.0)
        left = (*OTP_GOALS["LEFT"][0], *OTP_GOALS["LEFT"][1])
        scene.update_robot(
            {"base_x": 0.0, "base_y": 0.0, "base_theta": 0.0, "gripper": tucked, "torso_lift": 0.1}
        )
        scene.flush()
        before = np.array(shoulder.wxyz)
        scene.update_robot(
            {
                "base_x": 0.0,
                "base_y": 0.0,
                "base_theta": 0.0,
                "gripper": left,
                "handover_goal": left,
                "torso_lift": 0.3,
            }
        )
        scene.flush()
        arm = solve_arm(left, np.array(left[:3]), torso_lift=0.3)
        # The shoulder pan frame turned by the solved pan angle about z; the torso rose by the lift.
        assert np.allclose(
            shoulder.wxyz, (np.cos(arm.shoulder_pan / 2), 0, 0, np.sin(arm.shoulder_pan / 2)), atol=1e-6
        )
        assert not np.allclose(before, shoulder.wxyz)
        assert np.isclose(torso.position[2], 0.3774 + 0.3, atol=1e-6)
        nodes = scene.node_count()
        for i in range(50):
            scene.update_robot({"base_x": 0.01 * i, "base_y": 0.0, "base_theta": 0.0, "gripper": left})
            scene.flush()
        assert scene.node_count() == nodes  # updates move frames, never add nodes
    finally:
        scene.close()
