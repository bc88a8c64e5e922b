"""A user-supplied URDF Fetch (optional `yourdfpy`): loaded through viser's ViserUrdf and posed from the arm solution."""

from __future__ import annotations

import numpy as np

from robot_bridge.lab import OTP_GOALS

JOINTS = (  # fetch_description's actuated joints this view drives, with simple geometry
    ("torso_lift_joint", "prismatic", "base_link", "torso_lift_link", "0 0 1"),
    ("head_pan_joint", "revolute", "torso_lift_link", "head_pan_link", "0 0 1"),
    ("head_tilt_joint", "revolute", "head_pan_link", "head_tilt_link", "0 1 0"),
    ("shoulder_pan_joint", "revolute", "torso_lift_link", "shoulder_pan_link", "0 0 1"),
    ("shoulder_lift_joint", "revolute", "shoulder_pan_link", "shoulder_lift_link", "0 1 0"),
    ("elbow_flex_joint", "revolute", "shoulder_lift_link", "elbow_flex_link", "0 1 0"),
    ("wrist_flex_joint", "revolute", "elbow_flex_link", "wrist_flex_link", "0 1 0"),
)


def tiny_fetch_urdf() -> str:
    links = {"base_link"} | {j[3] for j in JOINTS}
    link_xml = "".join(
        f'<link name="{name}"><visual><geometry><box size="0.1 0.1 0.1"/></geometry></visual></link>'
        for name in sorted(links)
    )
    joint_xml = "".join(
        f'<joint name="{n}" type="{t}"><parent link="{p}"/><child link="{c}"/><origin xyz="0.1 0 0.1"/>'
        f'<axis xyz="{a}"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'
        for n, t, p, c, a in JOINTS
    )
    return f'<?xml version="1.0"?><robot name="fetch">{link_xml}{joint_xml}</robot>'


def test_a_urdf_fetch_is_loaded_and_follows_the_robot(tmp_path) -> None:
    from server.scene import LabScene

    urdf = tmp_path / "fetch.urdf"
    urdf.write_text(tiny_fetch_urdf())
    scene = LabScene(urdf_path=urdf, max_rate_hz=1000.0)
    try:
        assert scene.fetch_kind == "urdf"
        goal = (*OTP_GOALS["LEFT"][0], *OTP_GOALS["LEFT"][1])
        scene.update_robot(
            {"base_x": -1.85, "base_y": 3.2, "base_theta": -3.07, "gripper": goal, "handover_goal": goal}
        )
        scene.flush()
        cfg = dict(zip(scene.fetch._names, scene.fetch._urdf._urdf.cfg))
        assert cfg["shoulder_pan_joint"] > 0.1  # LEFT lies to the robot's left
        assert np.isfinite(list(cfg.values())).all()
    finally:
        scene.close()


def test_a_missing_urdf_falls_back_to_the_primitive_fetch(tmp_path, caplog) -> None:
    from server.scene import LabScene

    scene = LabScene(urdf_path=tmp_path / "nope.urdf", mjcf_fetch=False)
    try:
        assert scene.fetch_kind == "primitive"
        assert "built-in Fetch" in caplog.text
    finally:
        scene.close()
