"""The viser lab scene: builds on a free port, follows updates in place, survives bad data."""

from __future__ import annotations

import math

import numpy as np
import pytest

from policy.keypoints import KEYPOINT_INDEX
from robot_bridge.lab import OTP_GOALS, TUCKED_GRIPPER
from server.scene import PATH_POINTS, LabScene
from server.scene_fetch import FOREARM, UPPER_ARM, WRIST_TO_GRIPPER, solve_arm


@pytest.fixture()
def scene():
    lab = LabScene(port=0, max_rate_hz=1000.0)
    yield lab
    lab.close()


def _state(i: int) -> dict:
    s = (math.sin(i / 50) + 1) / 2
    goal = (*OTP_GOALS["LEFT"][0], *OTP_GOALS["LEFT"][1])
    gripper = tuple(np.array((*TUCKED_GRIPPER, 0, 0, 0, 1)) * (1 - s) + np.array(goal) * s)
    return {
        "base_x": -0.4 - 1.45 * s,
        "base_y": 3.2,
        "base_theta": -3.07 * s + 0.15 * (1 - s),
        "gripper": gripper,
        "handover_goal": goal,
        "primitive": "REACH",
        "progress": s,
        "held": i % 7 == 0,
    }


def _buffer_size(lab: LabScene) -> int:
    return len(lab.server._websock_server._broadcast_buffer.message_from_id)


@pytest.mark.slow
def test_thousand_updates_add_no_nodes_and_no_buffered_messages(scene: LabScene) -> None:
    rng = np.random.default_rng(0)
    scene.update_robot(_state(0))
    scene.update_participant(rng.uniform(-1, 1, (25, 4)))
    scene.update_otp({"LEFT": 0.5, "MIDDLE": 0.3, "RIGHT": 0.2}, "LEFT")
    scene.flush()
    nodes, buffered = scene.node_count(), _buffer_size(scene)
    for i in range(1, 1001):
        scene.update_robot(_state(i))
        pose = rng.uniform(-1, 1, (25, 4))
        pose[:, 3] = rng.uniform(0, 1, 25)
        scene.update_participant(pose)
        p = rng.dirichlet([1, 1, 1])
        scene.update_otp(
            dict(zip(("LEFT", "MIDDLE", "RIGHT"), p)), ("LEFT", "MIDDLE", "RIGHT")[int(np.argmax(p))]
        )
        scene.flush()
    assert scene.node_count() == nodes
    # viser keeps only the newest update per node property for late-joining clients.
    assert _buffer_size(scene) <= buffered + 5
    assert len(scene._path) <= PATH_POINTS


def test_scene_is_served_on_the_port_it_reports(scene: LabScene) -> None:
    import httpx

    assert scene.port > 0
    page = httpx.get(scene.url, timeout=5.0)
    assert page.status_code == 200 and "<html" in page.text.lower()


def test_robot_state_moves_the_fetch_and_labels_it(scene: LabScene) -> None:
    state = _state(80)
    scene.update_robot(state)
    scene.flush()
    assert np.allclose(scene._robot.position, (state["base_x"], 3.2, 0.0))
    assert scene._status.text.startswith("REACH ")
    scene.update_robot({**state, "estopped": True})
    scene.flush()
    assert scene._status.text == "E-STOPPED"


def test_predicted_otp_is_highlighted_and_sized_by_probability(scene: LabScene) -> None:
    scene.update_otp({"LEFT": 0.1, "MIDDLE": 0.2, "RIGHT": 0.7}, "RIGHT")
    scene.flush()
    assert float(np.max(scene._otp["RIGHT"].scale)) > float(np.max(scene._otp["LEFT"].scale))
    assert tuple(scene._otp["RIGHT"].color) != tuple(scene._otp["LEFT"].color)
    assert scene._otp_label.text == "OTP RIGHT 70%" and scene._otp_label.visible


def test_otp_targets_stay_at_the_participant_while_the_robot_is_at_storage(scene: LabScene) -> None:
    lay = scene.layout
    at_storage = {
        "base_x": lay.storage_stop[0],
        "base_y": lay.storage_stop[1],
        "base_theta": lay.storage_stop[2],
    }
    scene.update_robot(at_storage)
    scene.update_otp({"LEFT": 0.7, "MIDDLE": 0.2, "RIGHT": 0.1}, "LEFT")
    scene.flush()
    stop, seat = np.array(lay.work_stop[:2]), np.array(scene._seat[0])
    for name in ("LEFT", "MIDDLE", "RIGHT"):
        target = np.array(scene._otp[name].position)
        # Between the robot's work-desk stop and the seat (OTP_GOALS x = 0.85 m ahead of the stop), not at storage.
        assert np.linalg.norm(target[:2] - stop) == pytest.approx(
            math.hypot(*OTP_GOALS[name][0][:2]), abs=1e-6
        )
        assert np.linalg.norm(target[:2] - seat) < lay.seat_distance
        assert target[2] == pytest.approx(OTP_GOALS[name][0][2])
    # LEFT is on the robot's left when it faces the participant (+y of its base frame).
    heading = lay.work_stop[2]
    left = np.array([-math.sin(heading), math.cos(heading)])
    offset = np.array(scene._otp["LEFT"].position[:2]) - np.array(scene._otp["MIDDLE"].position[:2])
    assert float(offset @ left) == pytest.approx(OTP_GOALS["LEFT"][0][1], abs=1e-6)
    assert np.allclose(scene._otp_label.position[:2], scene._otp["LEFT"].position[:2])


def test_participant_skeleton_faces_the_robot_with_confidence_colours(scene: LabScene) -> None:
    pose = np.zeros((25, 4))
    pose[:, 3] = 1.0
    pose[KEYPOINT_INDEX["left_shoulder"], :2] = (0.3, 0.0)  # image right = participant's left
    pose[KEYPOINT_INDEX["right_shoulder"], :2] = (-0.3, 0.0)
    pose[KEYPOINT_INDEX["nose"], :2] = (0.0, -0.5)  # image up
    pose[KEYPOINT_INDEX["right_wrist"], 3] = 0.0
    scene.update_participant(pose)
    scene.flush()
    pts = np.asarray(scene._keypoints.points, dtype=float)
    # The participant faces the robot (+x in the default layout): their left hand side is +y.
    assert pts[KEYPOINT_INDEX["left_shoulder"], 1] > pts[KEYPOINT_INDEX["right_shoulder"], 1]
    assert pts[KEYPOINT_INDEX["nose"], 2] > pts[KEYPOINT_INDEX["left_shoulder"], 2]
    colours = np.asarray(scene._keypoints.colors)
    assert (
        colours[KEYPOINT_INDEX["right_wrist"], 0] > colours[KEYPOINT_INDEX["right_wrist"], 1]
    )  # red: not seen
    assert scene._bones.visible


def test_bad_updates_are_ignored_and_the_scene_keeps_working(scene: LabScene, caplog) -> None:
    scene.update_participant(np.zeros(7))
    scene.update_otp({"UP": 1.0}, "UP")
    scene.update_robot({"base_x": float("nan")})
    scene.flush()
    assert "ignored a bad" in caplog.text
    scene.update_robot(_state(3))
    scene.flush()
    assert scene._status.text.startswith("REACH")


@pytest.mark.parametrize("otp", ["LEFT", "MIDDLE", "RIGHT"])
def test_arm_solution_reaches_every_otp_with_fetch_link_lengths(otp: str) -> None:
    goal = (*OTP_GOALS[otp][0], *OTP_GOALS[otp][1])
    arm = solve_arm(goal, np.array(goal[:3]))
    assert np.linalg.norm(arm.elbow - arm.shoulder) == pytest.approx(UPPER_ARM, abs=1e-6)
    assert np.linalg.norm(arm.wrist - arm.elbow) == pytest.approx(FOREARM, abs=1e-3)
    assert np.linalg.norm(arm.gripper - arm.wrist) == pytest.approx(WRIST_TO_GRIPPER, abs=1e-6)
    assert arm.elbow[2] >= arm.shoulder[2] - 1e-6  # elbow up, as the Fetch reaches


def test_the_view_follows_one_robot_and_ignores_the_others(scene: LabScene) -> None:
    scene.update_robot({**_state(0), "robot_id": "fetch1"})
    scene.flush()
    where = tuple(scene._robot.position)
    scene.update_robot({**_state(0), "robot_id": "fetch2", "base_x": -9.0})
    scene.update_otp({"LEFT": 1.0}, "LEFT", robot_id="fetch2")
    scene.flush()
    assert tuple(scene._robot.position) == where and not scene._otp_label.visible
    scene.follow("fetch2")
    scene.update_robot({**_state(0), "robot_id": "fetch2", "base_x": -2.0})
    scene.flush()
    assert scene._robot.position[0] == pytest.approx(-2.0)
