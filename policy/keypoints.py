"""The 25 upper-body BlazePose keypoints used by FACT and the policy.

One place for the keypoint order, the left/right pairs (for mirroring) and the
skeleton bones (for drawing), so nothing else hard-codes indices.
"""

from __future__ import annotations

KEYPOINT_NAMES: tuple[str, ...] = (
    "nose",
    "left_eye_inner",
    "left_eye",
    "left_eye_outer",
    "right_eye_inner",
    "right_eye",
    "right_eye_outer",
    "left_ear",
    "right_ear",
    "mouth_left",
    "mouth_right",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_pinky",
    "right_pinky",
    "left_index",
    "right_index",
    "left_thumb",
    "right_thumb",
    "left_hip",
    "right_hip",
)
NUM_KEYPOINTS = len(KEYPOINT_NAMES)
KEYPOINT_FIELDS: tuple[str, ...] = ("x", "y", "z", "confidence")
VALUES_PER_KEYPOINT = len(KEYPOINT_FIELDS)
POSE_DIM = NUM_KEYPOINTS * VALUES_PER_KEYPOINT  # 100 features per time step

KEYPOINT_INDEX = {name: i for i, name in enumerate(KEYPOINT_NAMES)}


def _mirror_partner(name: str) -> str:
    if name.startswith("left_"):
        return "right_" + name[len("left_") :]
    if name.startswith("right_"):
        return "left_" + name[len("right_") :]
    if name == "mouth_left":
        return "mouth_right"
    if name == "mouth_right":
        return "mouth_left"
    return name


# MIRROR_PERMUTATION[i] is the keypoint that takes keypoint i's place in a
# left/right mirror image (the nose maps to itself).
MIRROR_PERMUTATION: tuple[int, ...] = tuple(KEYPOINT_INDEX[_mirror_partner(name)] for name in KEYPOINT_NAMES)

# Bones for drawing the skeleton (pairs of keypoint indices).
SKELETON_BONES: tuple[tuple[int, int], ...] = tuple(
    (KEYPOINT_INDEX[a], KEYPOINT_INDEX[b])
    for a, b in (
        ("nose", "left_eye_inner"),
        ("left_eye_inner", "left_eye"),
        ("left_eye", "left_eye_outer"),
        ("left_eye_outer", "left_ear"),
        ("nose", "right_eye_inner"),
        ("right_eye_inner", "right_eye"),
        ("right_eye", "right_eye_outer"),
        ("right_eye_outer", "right_ear"),
        ("mouth_left", "mouth_right"),
        ("left_shoulder", "right_shoulder"),
        ("left_shoulder", "left_elbow"),
        ("left_elbow", "left_wrist"),
        ("left_wrist", "left_pinky"),
        ("left_wrist", "left_index"),
        ("left_wrist", "left_thumb"),
        ("left_pinky", "left_index"),
        ("right_shoulder", "right_elbow"),
        ("right_elbow", "right_wrist"),
        ("right_wrist", "right_pinky"),
        ("right_wrist", "right_index"),
        ("right_wrist", "right_thumb"),
        ("right_pinky", "right_index"),
        ("left_shoulder", "left_hip"),
        ("right_shoulder", "right_hip"),
        ("left_hip", "right_hip"),
    )
)
