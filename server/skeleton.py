"""The participant's skeleton in the lab's `map` frame: where the 3D view (server/scene.py) and the MCAP
export's `/participant/skeleton` markers (server/mcap_export.py) draw the 25 keypoints.

The pose camera sits beside the robot at the work desk looking at the participant: image right is the
robot's right, image y points down, z grows away from the camera. Normalised keypoints become metres
around the seated chest (`POSE_SCALE_M` per unit, `POSE_CENTRE_HEIGHT_M` above the seat).
"""

from __future__ import annotations

import math

import numpy as np

from policy.keypoints import NUM_KEYPOINTS, VALUES_PER_KEYPOINT
from robot_bridge.lab import LabLayout

POSE_SCALE_M = 0.6
POSE_CENTRE_HEIGHT_M = 1.05


def along(stop: tuple[float, float, float], distance: float, lateral: float = 0.0) -> np.ndarray:
    """The map (x, y) `distance` ahead of a stop (x, y, heading) and `lateral` to its left."""
    x, y, theta = stop
    forward = np.array([math.cos(theta), math.sin(theta)])
    left = np.array([-math.sin(theta), math.cos(theta)])
    return np.array([x, y]) + forward * distance + left * lateral


def seat(layout: LabLayout) -> tuple[np.ndarray, float]:
    """The participant's seat (map x, y) and the heading of the robot facing it at the work desk."""
    return along(layout.work_stop, layout.seat_distance), layout.work_stop[2]


def confidence_colours(confidence: np.ndarray) -> np.ndarray:
    """uint8 RGB per value: red (0) through amber to green (1)."""
    c = np.clip(np.nan_to_num(confidence, nan=0.0), 0.0, 1.0)[..., None]
    low, mid, high = np.array([220, 40, 40]), np.array([240, 180, 30]), np.array([40, 190, 80])
    rgb = np.where(c < 0.5, low + (mid - low) * (c / 0.5), mid + (high - mid) * ((c - 0.5) / 0.5))
    return rgb.astype(np.uint8)


def skeleton_frame(seat_xy, heading: float) -> tuple[np.ndarray, np.ndarray]:
    """(M, c) with map position = keypoint (x, y, z) @ M + c, for a participant at `seat_xy` facing the robot
    that stands at `heading`."""
    toward_robot = -np.array([math.cos(heading), math.sin(heading), 0.0])
    robot_right = np.array([math.sin(heading), -math.cos(heading), 0.0])
    rows = (
        robot_right * POSE_SCALE_M,
        np.array([0.0, 0.0, -POSE_SCALE_M]),
        toward_robot * -POSE_SCALE_M * 0.5,
    )
    return np.stack(rows), np.array([seat_xy[0], seat_xy[1], POSE_CENTRE_HEIGHT_M])


def skeleton_points(keypoints: np.ndarray, frame: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(..., 25, 4) keypoints -> (..., 25, 3) map positions; a NaN coordinate counts as 0 (the chest)."""
    m, c = frame
    return np.nan_to_num(keypoints[..., :3]) @ m + c


def skeleton_in_map(pose, seat_xy, heading: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(25, 3) map positions and (25,) confidences of a pose ((25, 4) or 100 values); None before the first
    pose (every confidence 0)."""
    kp = np.asarray(pose, dtype=float).reshape(NUM_KEYPOINTS, VALUES_PER_KEYPOINT)
    if not (kp[:, 3] > 0).any():
        return None
    return skeleton_points(kp, skeleton_frame(seat_xy, heading)), kp[:, 3]
